"""Reservoir computing building blocks: crease layout, linear readout (fit, errors, npz files),
the teacher-forced and closed loops, and the target signals (paper sections 2.2 and 3)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import origami_rc_ros
from origami_rc_ros.config import DesignConfig
from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.physics.geometry import build_sheet
from origami_rc_ros.physics.model import BoundaryCondition, build_model
from origami_rc_ros.reservoir.layout import ReservoirLayout, draw_layout, weight_margin
from origami_rc_ros.reservoir.loop import Reservoir
from origami_rc_ros.reservoir.readout import (READOUT_FORMAT, Readout, combined_mse,
                                              fit_readout, mse)
from origami_rc_ros.reservoir.targets import (emulation_targets, limit_cycle_period,
                                              quadratic_limit_cycle, van_der_pol)
from origami_rc_ros.signals import emulation_input

BASE = DesignConfig()
SMALL = DesignConfig().with_overrides(geometry={'n': 5, 'm': 5})


def _rest(design):
    sheet = build_sheet(design.geometry, design.imperfection)
    return sheet.rest_angles[:sheet.n_creases]


@pytest.fixture(scope='module')
def rest9():
    return _rest(BASE)


@pytest.fixture(scope='module')
def rest5():
    return _rest(SMALL)


# ============================================================================= layout

def test_layout_default_counts_base_design(rest9):
    n = len(rest9)
    assert n == 112
    lay = draw_layout(rest9, input_fraction=0.15)
    assert len(lay.feedback_ids) == round(0.3 * n) == 34
    assert len(lay.input_ids) == round(0.15 * n) == 17
    assert not set(lay.feedback_ids) & set(lay.input_ids)
    assert len(set(lay.feedback_ids)) == 34 and len(set(lay.input_ids)) == 17
    assert lay.sensor_ids == tuple(range(n))
    assert lay.n_creases == n and lay.n_outputs == 2
    assert len(lay.w_fb) == 34 and len(lay.w_in) == 17
    # the actuation command order: inputs first, then feedback creases
    assert lay.actuated_ids.tolist() == list(lay.input_ids) + list(lay.feedback_ids)
    # default: no input creases (pattern generation)
    assert draw_layout(rest9).input_ids == ()


def test_layout_seeded_reproducible(rest9):
    a = draw_layout(rest9, input_fraction=0.15, seed=11)
    b = draw_layout(rest9, input_fraction=0.15, seed=11)
    c = draw_layout(rest9, input_fraction=0.15, seed=12)
    assert a == b
    assert a.feedback_ids != c.feedback_ids
    assert a.w_fb != c.w_fb
    assert ReservoirLayout.from_dict(a.to_dict()) == a
    json.dumps(a.to_dict())        # the dict is JSON-able (it goes into readout headers)


@pytest.mark.parametrize('n_outputs', [1, 2, 3, 5])
def test_layout_groups_split_evenly(rest9, n_outputs):
    lay = draw_layout(rest9, n_outputs=n_outputs, seed=3)
    counts = np.bincount(lay.feedback_group, minlength=n_outputs)
    assert len(counts) == n_outputs
    assert counts.sum() == 34
    assert counts.max() - counts.min() <= 1


def test_layout_explicit_ids_honoured(rest9):
    lay = draw_layout(rest9, n_outputs=2, feedback_ids=[7, 3, 50, 90], input_ids=[1, 2, 60],
                      groups=[1, 0, 0, 1], sensors=[3, 7, 1, 100])
    assert lay.feedback_ids == (7, 3, 50, 90)
    assert lay.input_ids == (1, 2, 60)
    assert lay.feedback_group == (1, 0, 0, 1)
    assert lay.sensor_ids == (3, 7, 1, 100)
    assert lay.actuated_ids.tolist() == [1, 2, 60, 7, 3, 50, 90]
    # explicit feedback ids, random inputs: drawn from the other creases
    lay = draw_layout(rest9, feedback_ids=list(range(30)), input_fraction=0.15, seed=5)
    assert lay.feedback_ids == tuple(range(30))
    assert len(lay.input_ids) == 17 and min(lay.input_ids) >= 30
    # 'actuated' sensors: the input and feedback creases
    lay = draw_layout(rest9, input_fraction=0.15, sensors='actuated', seed=5)
    assert set(lay.sensor_ids) == set(lay.input_ids) | set(lay.feedback_ids)
    assert len(lay.sensor_ids) == 51
    # a fraction of sensors
    lay = draw_layout(rest9, sensors=0.3, seed=5)
    assert len(lay.sensor_ids) == 34 and len(set(lay.sensor_ids)) == 34


@pytest.mark.parametrize('seed', range(5))
def test_layout_weights_inside_margin_and_angle_range(rest9, seed):
    lay = draw_layout(rest9, input_fraction=0.15, w_in=0.9, w_fb=0.9, seed=seed)
    margin = weight_margin(rest9)
    for ids, ws in ((lay.input_ids, lay.w_in), (lay.feedback_ids, lay.w_fb)):
        ids, ws = np.array(ids), np.array(ws)
        assert np.all(np.abs(ws) < margin[ids])
        assert np.all(np.abs(ws) >= 0.5 * 0.9 - 1e-12) and np.all(np.abs(ws) <= 0.9)
        phi0 = rest9[ids]
        for th in (-1.0, -0.3, 0.0, 0.7, 1.0):          # tanh(s) over its whole range
            phi = phi0 + ws * th
            assert np.all((phi > 0) & (phi < 2 * np.pi))
            assert np.all(np.sign(phi - np.pi) == np.sign(phi0 - np.pi))   # stays on its side
    # both signs occur
    assert (np.array(lay.w_fb) > 0).any() and (np.array(lay.w_fb) < 0).any()


def test_weight_margin_values():
    phi0 = np.array([0.5, np.pi - 0.2, np.pi + 0.3, 2 * np.pi - 0.1])
    np.testing.assert_allclose(weight_margin(phi0), [0.5, 0.2, 0.3, 0.1], atol=1e-12)


@pytest.mark.parametrize('kwargs, field', [
    ({'feedback_fraction': 0.9, 'input_fraction': 0.2}, 'feedback_fraction + input_fraction'),
    ({'feedback_fraction': 0.05, 'n_outputs': 7}, 'n_outputs'),       # 6 feedback creases
    ({'n_outputs': 0}, 'n_outputs'),
    ({'feedback_fraction': 1.5}, 'feedback_fraction'),
    ({'feedback_fraction': -0.1}, 'feedback_fraction'),
    ({'input_fraction': 1.01}, 'input_fraction'),
    ({'sensors': 1.5}, 'sensors'),
    ({'sensors': 'bogus'}, 'sensors'),
    ({'w_fb': 3.0}, 'w_fb'),                                          # margin <= 1.42 rad
    ({'input_fraction': 0.15, 'w_in': 3.0}, 'w_in'),
    ({'w_fb': -0.1}, 'w_fb'),
    ({'sensors': [0, 112]}, 'sensor_ids'),
    ({'sensors': [-1, 3]}, 'sensor_ids'),
    ({'feedback_ids': [-1, 3]}, 'feedback_ids'),
    ({'feedback_ids': [1, 2], 'input_ids': [2, 5]}, 'feedback_ids'),  # overlapping sets
    ({'feedback_ids': [1, 2], 'groups': [0, 2]}, 'feedback_group'),   # output index 2 of 2
])
def test_layout_bad_input_names_the_field(rest9, kwargs, field):
    with pytest.raises(ParameterError) as exc:
        draw_layout(rest9, **kwargs)
    assert field in exc.value.field
    assert field in str(exc.value)


@pytest.mark.parametrize('kwargs, field', [
    ({'feedback_ids': [200, 3]}, 'feedback_ids'),
    ({'feedback_ids': [1, 2, 3, 4], 'input_ids': [500]}, 'input_ids'),
])
def test_layout_explicit_ids_out_of_range(rest9, kwargs, field):
    """Crease ids >= N must give a ParameterError naming the field, not an IndexError."""
    with pytest.raises(ParameterError) as exc:
        draw_layout(rest9, **kwargs)
    assert field in exc.value.field


def test_layout_validate_rejects_weight_beyond_margin(rest9):
    lay = draw_layout(rest9, seed=0)
    k = lay.feedback_ids[0]
    bad = ReservoirLayout(**{**lay.__dict__,
                             'w_fb': (float(weight_margin(rest9)[k]),) + lay.w_fb[1:]})
    with pytest.raises(ParameterError) as exc:
        bad.validate(rest9)
    assert 'w_fb' in exc.value.field and str(k) in exc.value.field


# ============================================================================= readout

def _synthetic(m=300, n_s=6, n_out=2, seed=0):
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(m, n_s))
    w = rng.normal(size=(1 + n_s, n_out))
    return states, w, w[0] + states @ w[1:]


def test_fit_readout_recovers_exact_weights():
    states, w, z = _synthetic()
    np.testing.assert_allclose(fit_readout(states, z, noise=0.0), w, atol=1e-10)
    w1 = fit_readout(states, z[:, 0], noise=0.0)          # 1-D target: one output column
    assert w1.shape == (7, 1)
    np.testing.assert_allclose(w1[:, 0], w[:, 0], atol=1e-10)


def test_fit_readout_ridge_shrinks_but_keeps_bias():
    states, w, z = _synthetic()
    z = z + 5.0                                             # a constant offset
    w0 = fit_readout(states, z, noise=0.0)
    wr = fit_readout(states, z, noise=0.0, ridge=50.0)
    assert np.linalg.norm(wr[1:]) < 0.9 * np.linalg.norm(w0[1:])
    # tiny ridge = pseudo-inverse
    np.testing.assert_allclose(fit_readout(states, z, noise=0.0, ridge=1e-9), w0, atol=1e-8)
    # huge ridge: slopes -> 0, the (unpenalised) bias -> the mean of the targets, not 0
    wh = fit_readout(states, z, noise=0.0, ridge=1e12)
    assert np.abs(wh[1:]).max() < 1e-6
    np.testing.assert_allclose(wh[0], z.mean(axis=0), atol=1e-6)
    assert np.all(wh[0] > 4.0)
    # ridge fit minimises ||A W - Z||^2 + lam ||W[1:]||^2: gradient zero
    a = np.hstack([np.ones((len(states), 1)), states])
    grad = a.T @ (a @ wr - z) + 50.0 * np.vstack([np.zeros((1, 2)), wr[1:]])
    assert np.abs(grad).max() < 1e-8


def test_fit_readout_noise_changes_weights_slightly_and_is_seeded():
    states, w, z = _synthetic()
    wn = fit_readout(states, z, noise=1e-3, rng=np.random.default_rng(4))
    diff = np.abs(wn - w).max()
    assert 0 < diff < 1e-2
    np.testing.assert_array_equal(wn, fit_readout(states, z, noise=1e-3,
                                                  rng=np.random.default_rng(4)))
    assert not np.array_equal(wn, fit_readout(states, z, noise=1e-3,
                                              rng=np.random.default_rng(5)))


@pytest.mark.parametrize('kwargs, field', [
    ({'states': np.zeros((10, 3)), 'targets': np.zeros((9, 2))}, 'states'),
    ({'states': np.zeros((0, 3)), 'targets': np.zeros((0, 2))}, 'states'),
    ({'states': np.zeros((10, 3)), 'targets': np.zeros((10, 2)), 'noise': -1.0}, 'noise'),
    ({'states': np.zeros((10, 3)), 'targets': np.zeros((10, 2)), 'ridge': -1.0}, 'ridge'),
    ({'states': np.zeros((10, 3)), 'targets': np.zeros((10, 2)), 'ridge': np.nan}, 'ridge'),
])
def test_fit_readout_bad_input(kwargs, field):
    with pytest.raises(ParameterError) as exc:
        fit_readout(**kwargs)
    assert exc.value.field == field


def test_mse_per_output_and_combined():
    target = np.zeros((4, 2))
    out = np.tile([1.0, 2.0], (4, 1))
    out[0, 0] = 3.0
    per = mse(target, out)
    np.testing.assert_allclose(per, [(9 + 1 + 1 + 1) / 4, 4.0])
    assert combined_mse(per) == pytest.approx(math.hypot(3.0, 4.0))
    assert combined_mse([2.0]) == 2.0
    np.testing.assert_allclose(mse(np.arange(4.0), np.arange(4.0) + 0.5), [0.25])


@pytest.fixture()
def readout5(rest5):
    lay = draw_layout(rest5, sensors=0.5, seed=4)
    w = np.random.default_rng(0).normal(size=(1 + len(lay.sensor_ids), 2))
    return Readout(weights=w, layout=lay.to_dict(), design=SMALL.to_dict(), task='pattern:x',
                   meta={'note': 1})


def test_readout_save_load_round_trip(tmp_path, readout5):
    path = readout5.save(tmp_path / 'sub' / 'r.npz')
    assert path.is_file() and sorted(p.name for p in path.parent.iterdir()) == ['r.npz']
    back = Readout.load(path, design=SMALL.to_dict(), layout=readout5.layout)
    assert back.weights.dtype == np.float64
    np.testing.assert_array_equal(back.weights, readout5.weights)
    assert back.layout == readout5.layout and back.design == readout5.design
    assert back.task == 'pattern:x' and back.meta == {'note': 1}
    with np.load(path, allow_pickle=False) as npz:
        assert sorted(npz.files) == ['header', 'weights']
        header = json.loads(str(npz['header']))
    assert header['format'] == READOUT_FORMAT == 'origami_rc_ros.readout/1'
    assert header['version'] == origami_rc_ros.__version__
    assert set(header) >= {'format', 'version', 'task', 'layout', 'design', 'meta'}
    phi = np.random.default_rng(1).normal(size=(3, len(readout5.layout['sensor_ids'])))
    np.testing.assert_allclose(back.output(phi), readout5.weights[0] + phi @ readout5.weights[1:])


def _load_error(path, **kw) -> ParameterError:
    with pytest.raises(ParameterError) as exc:
        Readout.load(path, **kw)
    assert exc.value.field.startswith('weights')
    return exc.value


def test_readout_load_refuses_missing_and_text(tmp_path):
    _load_error(tmp_path / 'nope.npz')
    _load_error(tmp_path)                       # a directory
    (tmp_path / 't.npz').write_text('not a readout\n')
    _load_error(tmp_path / 't.npz')
    np.savez(tmp_path / 'nohdr.npz', weights=np.zeros((2, 1)))
    _load_error(tmp_path / 'nohdr.npz')
    np.savez(tmp_path / 'badjson.npz', weights=np.zeros((2, 1)), header=np.array('{oops'))
    _load_error(tmp_path / 'badjson.npz')


@pytest.mark.parametrize('name', ['arr.npz', 'arr.npy'])
def test_readout_load_refuses_plain_npy_array(tmp_path, name):
    """np.save of a random array (whatever it is called) is not a readout: ParameterError."""
    with open(tmp_path / name, 'wb') as fh:
        np.save(fh, np.random.default_rng(0).normal(size=(3, 3)))
    _load_error(tmp_path / name)


@pytest.mark.parametrize('header', [
    {'format': READOUT_FORMAT},                      # no layout / design
    [1, 2, 3],                                       # JSON, but not an object
])
def test_readout_load_refuses_incomplete_header(tmp_path, header):
    np.savez(tmp_path / 'h.npz', weights=np.zeros((2, 1)), header=np.array(json.dumps(header)))
    _load_error(tmp_path / 'h.npz')


def test_readout_load_refuses_wrong_format_and_shape(tmp_path, readout5):
    bad = Readout(weights=np.zeros((3, 2)), layout=readout5.layout, design=readout5.design)
    assert _load_error(bad.save(tmp_path / 'shape.npz')).field == 'weights.shape'
    bad = Readout(weights=readout5.weights[:, :1], layout=readout5.layout, design=readout5.design)
    assert _load_error(bad.save(tmp_path / 'shape2.npz')).field == 'weights.shape'
    path = readout5.save(tmp_path / 'fmt.npz')
    with np.load(path) as npz:
        header = json.loads(str(npz['header']))
        weights = npz['weights']
    header['format'] = 'something/else'
    np.savez(path, weights=weights, header=np.array(json.dumps(header)))
    assert _load_error(path).field == 'weights.format'


def test_readout_load_refuses_other_design_and_layout(tmp_path, rest5, readout5):
    path = readout5.save(tmp_path / 'r.npz')
    other = DesignConfig().with_overrides(geometry={'n': 5, 'm': 5, 'gamma_deg': 50.0})
    err = _load_error(path, design=other.to_dict())
    assert err.field == 'weights.design' and 'geometry' in str(err)
    other_layout = draw_layout(rest5, sensors=0.5, seed=5).to_dict()
    err = _load_error(path, layout=other_layout)
    assert err.field == 'weights.layout'
    # the matching ones load
    Readout.load(path, design=SMALL.to_dict(), layout=readout5.layout)


@pytest.mark.parametrize('key', ['weights', 'header'])
def test_readout_load_never_unpickles(tmp_path, readout5, key):
    marker = tmp_path / f'executed_{key}'

    class Evil:
        def __reduce__(self):
            return (exec, (f'import pathlib; pathlib.Path({str(marker)!r}).touch()',))

    arrays = {'weights': readout5.weights,
              'header': np.array(json.dumps({'format': READOUT_FORMAT,
                                             'layout': readout5.layout,
                                             'design': readout5.design}))}
    arrays[key] = np.array([Evil()], dtype=object)
    path = tmp_path / 'evil.npz'
    np.savez(path, **arrays)                   # object arrays are pickled inside the npz
    _load_error(path)
    assert not marker.exists()
    # sanity: the file really executes code when unpickled
    with np.load(path, allow_pickle=True) as npz:
        npz[key]
    assert marker.exists()


# ============================================================================= loop

def _reservoir(design=SMALL, seed=3, **kw):
    sheet = build_sheet(design.geometry, design.imperfection)
    kw.setdefault('input_fraction', 0.15)
    lay = draw_layout(sheet.rest_angles[:sheet.n_creases], seed=seed, **kw)
    model = build_model(sheet, design.materials, design.boundary, actuated=lay.actuated_ids)
    return Reservoir(model, lay, 1e-3)


def test_reservoir_requires_model_actuated_as_layout():
    sheet = build_sheet(SMALL.geometry)
    lay = draw_layout(sheet.rest_angles[:sheet.n_creases], input_fraction=0.15, seed=3)
    for act in ((), lay.feedback_ids, lay.actuated_ids[:-1]):
        model = build_model(sheet, SMALL.materials, SMALL.boundary, actuated=act)
        with pytest.raises(ParameterError) as exc:
            Reservoir(model, lay)
        assert exc.value.field == 'model.actuated'
    # order does not matter, only the set
    model = build_model(sheet, SMALL.materials, SMALL.boundary, actuated=lay.actuated_ids[::-1])
    Reservoir(model, lay)


def test_teacher_forced_shape_and_sensor_columns():
    full = _reservoir(sensors='all')
    sens = [20, 3, 11, 0]
    sub = _reservoir(sensors=sens)
    assert sub.layout.feedback_ids == full.layout.feedback_ids
    n = 200
    t = (np.arange(n) + 0.5) * 1e-3
    z = 0.5 * np.column_stack([np.sin(20 * t), np.cos(15 * t)])
    u = 0.3 * np.sin(30 * t)
    st = full.settled_state()
    phi_full = full.teacher_forced(st, z, n, u=u)
    assert phi_full.shape == (n, full.model.n_creases) == (n, 24)
    assert st.step == n and st.t == pytest.approx(n * 1e-3)
    phi_sub = sub.teacher_forced(sub.settled_state(), z, n, u=u)
    assert phi_sub.shape == (n, 4)
    np.testing.assert_array_equal(phi_sub, phi_full[:, sens])
    with pytest.raises(ParameterError) as exc:
        full.teacher_forced(full.settled_state(), z[:-1], n)
    assert exc.value.field == 'teacher'


def test_closed_loop_constant_output_sets_rest_angles():
    res = _reservoir()
    lay, m = res.layout, res.model
    c = np.array([0.7, -0.4])
    w = np.zeros((1 + len(lay.sensor_ids), 2))
    w[0] = c
    fb = np.array(lay.feedback_ids)
    phi0 = m.sheet.rest_angles[fb]
    expected = phi0 + np.array(lay.w_fb) * np.array([math.tanh(c[g]) for g in lay.feedback_group])
    assert set(lay.feedback_group) == {0, 1}
    z, phi = res.closed_loop(res.settled_state(), w, 1, z_prev=c)
    np.testing.assert_array_equal(m.rest_angles[fb], expected)
    np.testing.assert_array_equal(z, [c])
    # input creases without u: their rest angle phi0
    ids = np.array(lay.input_ids)
    np.testing.assert_array_equal(m.rest_angles[ids], m.sheet.rest_angles[ids])
    # with u: phi0 + W_in tanh(u) of the last step
    u = np.array([0.1, 0.2, -0.6])
    res.closed_loop(res.settled_state(), w, 3, z_prev=c, u=u)
    np.testing.assert_allclose(m.rest_angles[ids],
                               m.sheet.rest_angles[ids] + np.array(lay.w_in) * math.tanh(-0.6),
                               rtol=0, atol=1e-15)
    # sensors of the closed loop are real fold angles
    assert np.all((phi > 0) & (phi < 2 * np.pi))


@pytest.mark.parametrize('substeps', [1, 3])
def test_closed_loop_holds_supports_given_a_velocity(substeps):
    """The compiled loops zero the velocity of held coordinates once on entry (no test per
    step): a state that enters with a velocity everywhere keeps its supports where they are,
    in the one-step path and the sub-stepped one."""
    sheet = build_sheet(SMALL.geometry)
    lay = draw_layout(sheet.rest_angles[:sheet.n_creases], input_fraction=0.15, seed=3)
    model = build_model(sheet, SMALL.materials, BoundaryCondition('clamp_x_edges'),
                        actuated=lay.actuated_ids)
    res = Reservoir(model, lay, 1e-3, substeps=substeps)
    state = res.settled_state()
    held = model.free == 0.0
    assert held.any() and not held.all()
    x0 = state.x.copy()
    state.v[:] = 0.02
    w = np.zeros((1 + len(lay.sensor_ids), 2))
    w[0] = [0.3, -0.2]
    res.closed_loop(state, w, 50)
    np.testing.assert_array_equal(state.x[held], x0[held])
    assert np.all(state.v[held] == 0.0)
    assert np.max(np.abs(state.x[~held] - x0[~held])) > 1e-4      # the rest did move


def test_closed_loop_fail_mask_zeroes_feedback_and_sensors():
    res = _reservoir()
    lay, m = res.layout, res.model
    w = np.random.default_rng(2).normal(scale=0.01, size=(1 + len(lay.sensor_ids), 2))
    w[0] = [0.3, -0.2]
    fb = np.array(lay.feedback_ids)
    n = 20
    fail = np.zeros(n, dtype=bool)
    fail[5:] = True
    z, phi = res.closed_loop(res.settled_state(), w, n, z_prev=[1.0, 1.0], fail=fail)
    np.testing.assert_array_equal(m.rest_angles[fb], m.sheet.rest_angles[fb])  # zero feedback
    np.testing.assert_array_equal(phi[5:], 0.0)       # failed sensors read zero
    assert np.all(phi[:5] > 0)
    np.testing.assert_array_equal(z[5:], np.tile(w[0], (n - 5, 1)))   # output = bias only
    with pytest.raises(ParameterError) as exc:
        res.closed_loop(res.settled_state(), w, n, fail=fail[:-1])
    assert exc.value.field == 'fail'
    with pytest.raises(ParameterError) as exc:
        res.closed_loop(res.settled_state(), w[:-1], n)
    assert exc.value.field == 'weights'


def test_closed_loop_constant_output_equals_teacher_forcing_bit_for_bit():
    """Teacher forcing feeds z_{k-1} (0 at step 0); the closed loop z*_{k-1} (z_prev at 0)."""
    res = _reservoir()
    n = 400
    c = np.array([0.9, -0.6])
    w = np.zeros((1 + len(res.sensor_ids), 2))
    w[0] = c
    phi_tf = res.teacher_forced(res.settled_state(), np.tile(c, (n, 1)), n)
    z, phi_cl = res.closed_loop(res.settled_state(), w, n, z_prev=np.zeros(2))
    np.testing.assert_array_equal(phi_cl, phi_tf)
    # and the run really moved (the test can tell the two timings apart)
    z2, phi_cl2 = res.closed_loop(res.settled_state(), w, n, z_prev=c)
    assert np.abs(phi_cl2 - phi_tf).max() > 1e-6


def test_closed_loop_dynamic_feedback_equals_teacher_forcing_of_its_output():
    """With a readout that depends on the sensors, teacher-forcing the closed loop's own
    output z* must reproduce the closed-loop sensor angles exactly (same one-step delay)."""
    res = _reservoir()
    n_s = len(res.sensor_ids)
    rng = np.random.default_rng(7)
    w = np.zeros((1 + n_s, 2))
    w[1:] = rng.normal(scale=2.0, size=(n_s, 2))
    w[0] = -res.model.sheet.rest_angles[list(res.sensor_ids)] @ w[1:] + [0.5, -0.5]
    n = 600
    st = res.settled_state()
    z, phi_cl = res.closed_loop(st, w, n)
    assert st.step == n
    np.testing.assert_allclose(z, w[0] + phi_cl @ w[1:], rtol=0, atol=1e-12)
    assert z.std(axis=0).min() > 1e-3           # the output really varies
    phi_tf = res.teacher_forced(res.settled_state(), z, n)
    # bit for bit: both phases compute phi0 + W tanh(z) with the same compiled tanh
    np.testing.assert_array_equal(phi_tf, phi_cl)
    # a one-step timing error would be seen: feed z_k instead of z_{k-1} during step k
    shifted = res.teacher_forced(res.settled_state(), np.vstack([z[1:], z[-1:]]), n)
    assert np.abs(shifted - phi_cl).max() > 1e-6


# ============================================================================= targets

def _central_diff(x, h):
    return (x[2:] - x[:-2]) / (2 * h)


def test_van_der_pol_target_satisfies_ode():
    h = 1e-3
    t = (np.arange(20000) + 0.5) * h
    x = van_der_pol(t)
    dx = _central_diff(x, h)
    x = x[1:-1]
    rhs = np.column_stack([x[:, 1], -x[:, 0] + (1 - x[:, 0] ** 2) * x[:, 1]])
    assert np.abs(dx - rhs).max() < 1e-4
    assert np.abs(x[:, 0]).max() == pytest.approx(2.0086, abs=2e-3)   # on the limit cycle


@pytest.mark.parametrize('eps', [1.0, 'fn'])
def test_quadratic_target_satisfies_ode(eps):
    h = 1e-3
    t = (np.arange(15000) + 0.5) * h
    eps_fn = (lambda tt: 1.0 + 0.5 * np.sin(0.7 * tt)) if eps == 'fn' else (lambda tt: 1.0)
    x = quadratic_limit_cycle(t, epsilon=eps_fn if eps == 'fn' else 1.0)
    dx = _central_diff(x, h)
    x, tm = x[1:-1], t[1:-1]
    r2 = x[:, 0] ** 2 + x[:, 1] ** 2
    rhs = np.column_stack([x[:, 0] + x[:, 1] - eps_fn(tm) * x[:, 0] * r2,
                           -2 * x[:, 0] + x[:, 1] - x[:, 1] * r2])
    assert np.abs(dx - rhs).max() < 1e-4
    assert np.abs(x).max() > 0.5                  # not the trivial fixed point


@pytest.mark.slow
def test_limit_cycle_periods():
    assert limit_cycle_period('van_der_pol') == pytest.approx(6.6633, abs=0.01)
    assert limit_cycle_period('lissajous') == pytest.approx(4 * np.pi)
    p = limit_cycle_period('quadratic')
    t = 100.0 + np.arange(0, 3 * p, 1e-3)
    x = quadratic_limit_cycle(t)
    k = int(round(p / 1e-3))
    assert np.abs(x[k:] - x[:-k]).max() < 5e-3    # periodic with that period


def _table2(steps, dt=1e-3):
    """Table 2 recursions written out directly, z(j) = 0 for j <= 0, u(j) = 0 for j < 0.
    The 10th-order system is the standard NARMA-10 (Atiya & Parlos 2000): Table 2's
    z2(j+1) = 0.3 z2(j-1) + ... read with the left side at j, i.e.
    z2(j) = 0.3 z2(j-1) + 0.05 z2(j-1) sum_{i=1}^{10} z2(j-i) + 1.5 u(j-10) u(j-1) + 0.1."""
    u = emulation_input((np.arange(steps) + 0.5) * dt)

    def U(j):
        return u[j] if j >= 0 else 0.0

    z1 = {j: 0.0 for j in range(-2, 1)}
    z2 = {j: 0.0 for j in range(-12, 1)}
    for j in range(steps):
        z1[j + 1] = 0.4 * z1[j] + 0.4 * z1[j] * z1[j - 1] + 0.6 * U(j) ** 3 + 0.1
    for jj in range(1, steps + 1):
        z2[jj] = (0.3 * z2[jj - 1] + 0.05 * z2[jj - 1] * sum(z2[jj - i] for i in range(1, 11))
                  + 1.5 * U(jj - 10) * U(jj - 1) + 0.1)
    return (u, np.array([z1[j + 1] for j in range(steps)]),
            np.array([z2[j + 1] for j in range(steps)]))


def test_emulation_targets_match_table2():
    steps = 3000
    u, z = emulation_targets(steps)
    assert u.shape == (steps,) and z.shape == (steps, 3)
    u_ref, z1, z2 = _table2(steps)
    np.testing.assert_array_equal(u, u_ref)
    np.testing.assert_allclose(z[:, 0], z1, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(z[:, 1], z2, rtol=1e-13, atol=1e-15)
    assert z[0, 0] == pytest.approx(0.6 * u[0] ** 3 + 0.1)
    assert z[0, 1] == pytest.approx(0.1)
    assert z[1, 1] == pytest.approx(0.3 * 0.1 + 0.05 * 0.1 * 0.1 + 0.1)
    # the targets vary with the input (memory of u, not a constant)
    assert z[1000:, 0].std() > 1e-4 and z[1000:, 1].std() > 1e-5


@pytest.mark.slow
def test_emulation_volterra_matches_double_sum():
    steps, dt = 1200, 1e-3
    u, z = emulation_targets(steps, dt)
    tau = np.arange(201)                         # window T dt = 0.2 s
    for k in (0, 3, 150, 199, 200, 640, 1199):
        total = 0.0
        for t1 in tau:
            if k - t1 < 0:
                continue
            for t2 in tau:
                if k - t2 < 0:
                    continue
                h = math.exp(-(t1 * dt - 0.1) ** 2 / (2 * 0.05 ** 2)
                             - (t2 * dt - 0.1) ** 2 / (2 * 0.05 ** 2))
                total += h * u[k - t1] * u[k - t2]
        # the double integral: the double sum times dt^2 (docs/RESERVOIR.md)
        assert z[k, 2] == pytest.approx(100.0 * dt * dt * total, rel=1e-10, abs=1e-21), k
    assert z[600:, 2].max() > 1e-3


def test_emulation_volterra_is_a_continuous_integral_of_order_1e_3():
    """z3 = 100 int int h u u dt1 dt2: its size does not depend on the step (the bare double
    sum of Table 2 grows as 1/dt^2: std 2.9e3 at 1 ms).  Measured std over 5-20 s: 2.9e-3."""
    stds = []
    for dt in (1e-3, 5e-4):
        _, z = emulation_targets(int(round(20.0 / dt)), dt)
        stds.append(z[int(round(5.0 / dt)):, 2].std())
    assert 1e-3 < stds[0] < 1e-2                  # not 1e3
    assert stds[1] == pytest.approx(stds[0], rel=0.02)


@pytest.mark.parametrize('eps', ['const', 'fn'])
def test_quadratic_family_rk4_matches_rk45_target(eps):
    from origami_rc_ros.reservoir.targets import quadratic_family
    eps_fn = (lambda tt: 1.0 + 0.5 * np.sin(0.7 * np.asarray(tt))) if eps == 'fn' else 1.0
    t = 3.0 + np.arange(0, 30.0, 0.01)
    ref = quadratic_limit_cycle(t, epsilon=(lambda tt: float(eps_fn(tt))) if eps == 'fn' else 1.0)
    fam = quadratic_family(np.vstack([ref[0], [0.3, -0.2]]), t[0], 0.01, len(t) - 1, eps_fn)
    assert fam.shape == (len(t), 2, 2)
    assert np.abs(fam[:, 0] - ref).max() < 1e-6   # measured 3e-8
    if eps == 'const':             # (a periodic epsilon(t) entrains the phases: not here)
        assert np.abs(fam[-500:, 1] - ref[-500:]).max() > 0.1    # another phase
