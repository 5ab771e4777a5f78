"""Control latency and control rate of the feedback (docs/RESERVOIR.md, "Control latency and
rate tolerance"): the command of step k comes from the output (closed loop) or teacher
(teacher forcing) of step P floor(k / P) - 1 - L.  Checked against hand-stepping with the
plain integrator, one step at a time, which never sees the latency or hold."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from origami_rc_ros.config import DesignConfig
from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.physics.geometry import build_sheet
from origami_rc_ros.physics.model import build_model
from origami_rc_ros.reservoir.layout import draw_layout
from origami_rc_ros.reservoir.loop import Reservoir
from origami_rc_ros.reservoir.registry import TaskSettings
from origami_rc_ros.reservoir.tasks import pattern_generation, stability

SMALL = DesignConfig().with_overrides(geometry={'n': 5, 'm': 5})
SHORT = dict(train=20.0, washout=5.0, fit=12.0, closed_loop=5.0)


def _reservoir(**timing):
    sheet = build_sheet(SMALL.geometry, SMALL.imperfection)
    lay = draw_layout(sheet.rest_angles[:sheet.n_creases], seed=3)
    model = build_model(sheet, SMALL.materials, SMALL.boundary, actuated=lay.actuated_ids)
    return Reservoir(model, lay, 1e-3, **timing)


def _weights(res, seed=7):
    """A readout that depends on the sensors, so that the fed-back output really varies."""
    n_s = len(res.sensor_ids)
    w = np.zeros((1 + n_s, 2))
    w[1:] = np.random.default_rng(seed).normal(scale=2.0, size=(n_s, 2))
    w[0] = -res.model.sheet.rest_angles[list(res.sensor_ids)] @ w[1:] + [0.5, -0.5]
    return w


def _hand_stepped(res, w, n, z0, latency, period):
    """The closed loop by hand: one integrator step at a time, the command of the feedback
    creases recomputed only when the step count is a multiple of ``period``, from the output
    ``latency`` steps older than the newest one (z0 before the first step).  Returns the
    outputs, the sensor angles and the commanded feedback rest angles of every step."""
    state = res.settled_state()
    z_hist = []                                  # z_hist[k]: output of step k
    held = None
    zs, phis, commands = [], [], []
    for k in range(n):
        if k % period == 0:
            src = k - 1 - latency
            held = res.feedback_commands((z_hist[src] if src >= 0 else z0)[None, :])
        traj = res.integrator.run(state, 1, res.feedback_ids, held, sensors=res.sensor_ids,
                                  with_rates=False, absolute=True)
        phi = traj.phi[0]
        z = res.output(w, phi)
        z_hist.append(z)
        zs.append(z)
        phis.append(phi)
        commands.append(held[0])
    return np.array(zs), np.array(phis), np.array(commands)


def test_default_timing_is_the_old_one_step_delay_bit_for_bit():
    """L = 0, P = 1: step k is driven by z_{k-1}, z_prev before the first step; the closed
    loop and the teacher forcing are the old path (old teacher forcing: the teacher shifted by
    one row) to the last bit."""
    res = _reservoir()
    assert (res.latency_steps, res.control_period, res.lookback) == (0, 1, 1)
    w = _weights(res)
    n, z0 = 300, np.array([0.2, -0.1])
    z_hand, phi_hand, _ = _hand_stepped(res, w, n, z0, 0, 1)
    z, phi = res.closed_loop(res.settled_state(), w, n, z_prev=z0)
    np.testing.assert_array_equal(phi, phi_hand)
    np.testing.assert_array_equal(z, z_hand)
    assert z.std(axis=0).min() > 1e-3            # the fed-back output really varies
    # the old teacher forcing: rest angles from [z_before, z_0 .. z_{n-2}]
    old_commands = res.feedback_commands(np.vstack([z0, z[:-1]]))
    traj = res.integrator.run(res.settled_state(), n, res.layout.actuated_ids, old_commands,
                              sensors=res.sensor_ids, with_rates=False, absolute=True)
    np.testing.assert_array_equal(res.teacher_forced(res.settled_state(), z, n, z_before=z0),
                                  traj.phi)
    np.testing.assert_array_equal(traj.phi, phi)
    # given explicitly, the defaults are the same reservoir
    z1, _ = _reservoir(latency_steps=0, control_period=1).closed_loop(
        res.settled_state(), w, n, z_prev=z0)
    np.testing.assert_array_equal(z1, z)


def test_latency_delays_the_feedback_by_exactly_L_steps():
    """L = 3: the closed loop is the hand-stepped loop fed with z_{k-4}; fed with z_{k-1} or
    z_{k-3} instead it is not (so the comparison can tell latencies apart)."""
    res = _reservoir(latency_steps=3)
    w = _weights(res)
    n, z0 = 300, np.array([0.2, -0.1])
    z, phi = res.closed_loop(res.settled_state(), w, n, z_prev=z0)
    z_hand, phi_hand, _ = _hand_stepped(res, w, n, z0, 3, 1)
    np.testing.assert_array_equal(phi, phi_hand)
    np.testing.assert_array_equal(z, z_hand)
    for other in (0, 2):
        z_other, _, _ = _hand_stepped(res, w, n, z0, other, 1)
        assert np.abs(z_other - z).max() > 1e-6
    # the first L + 1 steps are driven by the value the run starts with: they are the
    # teacher-forced run with z0 held, without latency
    held = _reservoir().teacher_forced(res.settled_state(), np.tile(z0, (4, 1)), 4, z_before=z0)
    np.testing.assert_array_equal(phi[:4], held)


def test_hold_keeps_the_command_for_P_steps_and_updates_from_the_newest_output():
    """P = 4 (with L = 2): the commanded feedback rest angles are constant over each block of
    4 steps of the run's clock and change between blocks; the loop equals the hand-stepped
    one.  Run one step per call (continuing the clock and the output history), the command
    the model holds after each call is that of the step."""
    res = _reservoir(latency_steps=2, control_period=4)
    assert res.lookback == 6
    w = _weights(res)
    n, z0 = 200, np.array([0.2, -0.1])
    z, phi = res.closed_loop(res.settled_state(), w, n, z_prev=z0)
    z_hand, phi_hand, cmd_hand = _hand_stepped(res, w, n, z0, 2, 4)
    np.testing.assert_array_equal(phi, phi_hand)
    np.testing.assert_array_equal(z, z_hand)
    fb = np.array(res.feedback_ids)
    state = res.settled_state()
    seen, outs = [], []
    for k in range(n):
        hist = np.vstack([np.tile(z0, (res.lookback, 1))] + [o[None, :] for o in outs])
        zk, _ = res.closed_loop(state, w, 1, z_prev=hist[-res.lookback:])
        outs.append(zk[0])
        seen.append(res.model.rest_angles[fb].copy())
    seen = np.array(seen)
    assert state.step == n
    np.testing.assert_array_equal(seen, cmd_hand)
    np.testing.assert_array_equal(np.array(outs), z)           # split run = one run
    blocks = seen.reshape(-1, 4, len(fb))
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 4, axis=1))
    assert np.all(np.abs(np.diff(blocks[:, 0], axis=0)).max(axis=1) > 0)


def test_teacher_forcing_applies_the_same_latency_and_hold():
    """Trained and run consistently: teacher-forcing the closed loop's own output through a
    reservoir with the same L and P reproduces the closed loop bit for bit; a run split in two
    at a step inside a hold block, continued with the last ``lookback`` teacher rows, equals
    the run in one piece."""
    res = _reservoir(latency_steps=3, control_period=4)
    w = _weights(res)
    n, z0 = 300, np.array([0.2, -0.1])
    z, phi_cl = res.closed_loop(res.settled_state(), w, n, z_prev=z0)
    phi_tf = res.teacher_forced(res.settled_state(), z, n, z_before=z0)
    np.testing.assert_array_equal(phi_tf, phi_cl)
    # the default timing would not: teacher forcing without latency and hold differs
    plain = _reservoir().teacher_forced(res.settled_state(), z, n, z_before=z0)
    assert np.abs(plain - phi_cl).max() > 1e-6
    st = res.settled_state()
    cut = 101                                    # inside the block 100 .. 103
    first = res.teacher_forced(st, z[:cut], cut, z_before=z0)
    assert st.step == cut
    second = res.teacher_forced(st, z[cut:], n - cut, z_before=z[cut - res.lookback:cut])
    np.testing.assert_array_equal(np.vstack([first, second]), phi_tf)
    np.testing.assert_array_equal(res.feedback_sources(cut, 4), [96 - cut] * 3 + [100 - cut])


@pytest.mark.parametrize('kw, field, allowed', [
    ({'latency_steps': -1}, 'latency_steps', '>= 0'),
    ({'latency_steps': 1.5}, 'latency_steps', '>= 0'),
    ({'latency_steps': True}, 'latency_steps', '>= 0'),
    ({'control_period': 0}, 'control_period', '>= 1'),
    ({'control_period': 2.0}, 'control_period', '>= 1'),
])
def test_bad_timing_is_refused_with_the_field_and_range(kw, field, allowed):
    with pytest.raises(ParameterError) as exc:
        TaskSettings(**kw).validate()
    assert exc.value.field == f'settings.{field}' and allowed in exc.value.allowed
    with pytest.raises(ParameterError) as exc:
        _reservoir(**kw)
    assert exc.value.field == field and allowed in exc.value.allowed
    with pytest.raises(ParameterError) as exc:
        pattern_generation('quadratic', SMALL, TaskSettings(**SHORT, **kw))
    assert exc.value.field == f'settings.{field}'


def test_bad_history_is_refused():
    res = _reservoir(latency_steps=2)
    w = _weights(res)
    for bad in (np.zeros(3), np.zeros((2, 3)), np.zeros((0, 2))):
        with pytest.raises(ParameterError) as exc:
            res.closed_loop(res.settled_state(), w, 5, z_prev=bad)
        assert exc.value.field == 'z_prev'
    with pytest.raises(ParameterError) as exc:
        res.teacher_forced(res.settled_state(), np.zeros((5, 2)), 5, z_before=np.zeros((1, 3)))
    assert exc.value.field == 'z_before'


def test_pattern_generation_trains_and_runs_with_the_timing():
    """The settings reach the reservoir of the training, the closed loop and a stability run
    from the saved readout; the run differs from the default timing."""
    base = TaskSettings(**SHORT)
    late = replace(base, latency_steps=5, control_period=2)
    r0 = pattern_generation('quadratic', SMALL, base)
    r1 = pattern_generation('quadratic', SMALL, late)
    assert r1.settings['latency_steps'] == 5 and r1.settings['control_period'] == 2
    assert r1.readout.meta['settings']['latency_steps'] == 5
    assert not np.array_equal(r0.readout.weights, r1.readout.weights)
    assert np.all(np.isfinite(r1.arrays['output_closed']))
    st = stability('quadratic', SMALL, duration=20.0, readout=r1.readout)
    assert st.settings['latency_steps'] == 5 and st.settings['control_period'] == 2


def test_dds_bringup_refuses_a_latency_it_cannot_run():
    from origami_rc_ros.bringup.parameters import node_parameters
    for over, field in (({'latency_steps': 2}, 'settings.latency_steps'),
                        ({'control_period': 4}, 'settings.control_period')):
        with pytest.raises(ParameterError) as exc:
            node_parameters('quadratic', overrides=over)
        assert exc.value.field == field


def test_cli_task_takes_the_timing_and_refuses_bad_values(tmp_path, cli):
    code, _, err = cli(['task', 'quadratic', '--size', 5, '--train', 20, '--washout', 5,
                        '--fit', 12, '--closed-loop', 2, '--latency-steps', 3,
                        '--control-period', 2, '--out-dir', tmp_path / 'o',
                        '--json', tmp_path / 'r.json'])
    assert code == 0, err
    data = json.loads((tmp_path / 'r.json').read_text())
    assert data['settings']['latency_steps'] == 3 and data['settings']['control_period'] == 2
    weights = tmp_path / 'o' / 'quadratic_readout.npz'
    for args, needle in ((['--latency-steps', -1], '--latency-steps'),
                         (['--control-period', 0], '--control-period')):
        code, _, err = cli(['task', 'quadratic', '--size', 5, '--out-dir', tmp_path / 'x']
                           + args)
        assert code == 2 and needle in err
    # a stability run with the trained readout keeps its timing; another one is refused
    code, _, err = cli(['task', 'stability', '--pattern', 'quadratic', '--size', 5,
                        '--weights', weights, '--latency-steps', 0, '--duration', 20,
                        '--out-dir', tmp_path / 's'])
    assert code == 2 and '--latency-steps' in err and "the readout's own, 3" in err
