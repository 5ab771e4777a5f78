"""The readout against ros2_control (docs/NODES.md, "Hardware"): stand-ins named and set up as
joint_state_broadcaster and a forward_command_controller close the loop over real DDS."""

from __future__ import annotations

import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))

from origami_rc_ros.bringup import ros_env, stop  # noqa: E402
from origami_rc_ros.config import load_config  # noqa: E402
from origami_rc_ros.reservoir.registry import default_settings  # noqa: E402
from origami_rc_ros.reservoir.tasks import make_reservoir, pattern_generation  # noqa: E402

from test_nodes import next_domain, node  # noqa: E402

STEPS = 3000


@pytest.fixture(scope='module')
def trained(tmp_path_factory):
    """A Van der Pol readout trained in process on a 5x5 sheet: (design file, weights)."""
    tmp = tmp_path_factory.mktemp('hw')
    design = tmp / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    s = replace(default_settings('van_der_pol', quick=True), train=20.0, washout=2.0, fit=15.0,
                closed_loop=1.0)
    result = pattern_generation('van_der_pol', load_config(design), s)
    return design, result.readout.save(tmp / 'vdp.npz'), s


def test_readout_closes_the_loop_through_ros2_control_topics(trained, tmp_path):
    """The readout with interface ros2_control, its trained weights and nothing else, against
    stand-ins with the names and QoS of joint_state_broadcaster (/joint_states: every joint of
    the robot in another order, a joint that is no crease, wall-clock stamps) and of a
    forward_command_controller named crease_position_controller
    (/crease_position_controller/commands): every fold angle the stand-in measured equals the
    in-process closed loop from total rest bit for bit (no sample lost, none taken twice, no
    command for the wrong step)."""
    design, weights, s = trained
    out = tmp_path / 'standin.npz'
    env = ros_env(next_domain())
    readout = node('readout', None, env, '-p', f'design_file:={design}', '-p',
                   f'weights_file:={weights}', '-p', 'use_teacher:=false', '-p',
                   'interface:=ros2_control', '-p', f'layout_seed:={s.seed}', '-p',
                   f'feedback_fraction:={s.feedback_fraction}', '-p', f'w_fb:={s.w_fb}', '-p',
                   f'feedback_scale:={s.feedback_scale}')
    standin = subprocess.Popen([sys.executable, str(ROOT / 'test' / 'ros2_control_standin.py'),
                                str(design), str(weights), str(STEPS), str(out)], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               cwd=ROOT)
    try:
        text, _ = standin.communicate(timeout=180)
    finally:
        if standin.poll() is None:
            standin.kill()
        readout.send_signal(signal.SIGINT)
        codes = stop({'readout': readout})
    assert standin.returncode == 0, text
    assert codes['readout'] in (0, -2)
    with np.load(out, allow_pickle=False) as d:
        phi_hw, commands = d['phi'], d['commands']
    res = make_reservoir(load_config(design), s, n_outputs=2)
    from origami_rc_ros.reservoir.readout import Readout
    w = Readout.load(weights).weights
    z, phi = res.closed_loop(res.settled_state(), w, STEPS)
    assert phi_hw.shape == (STEPS, res.model.n_creases)
    np.testing.assert_array_equal(phi_hw[:, res.sensor_ids], phi)
    # command k + 1 is the feedback of output k (z = W^T [1 phi_k])
    np.testing.assert_array_equal(commands, res.feedback_commands(z[:STEPS - 1]))
    assert np.ptp(phi[-1000:, 0]) > 1e-3        # the sheet moves: the loop is closed


def test_ros2_control_interface_needs_trained_weights(tmp_path):
    """No weights, or teacher forcing, with the hardware interface: refused at start-up with
    the field and what is allowed."""
    env = ros_env(next_domain())
    for extra, field in ((('-p', 'interface:=ros2_control'), 'weights_file'),
                         (('-p', 'interface:=ros2_control', '-p', 'weights_file:=/x.npz'),
                          'use_teacher')):
        p = node('readout', None, env, *extra)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 2, out
        assert field in out and 'ros2_control' in out


def test_realtime_plant_keeps_its_clock_when_the_readout_stalls(trained, tmp_path):
    """Simulator mode realtime (1 kHz on the wall clock) with the trained readout: the plant
    does not wait for a readout that is SIGSTOPped for 0.5 s. Its timing file shows every
    step taken at 1 kHz, a run of at least 300 consecutive deadline misses (the stall) and
    latencies of the same size, while the steps before the stall met their deadlines."""
    import json
    import time
    design, weights, s = trained
    timing = tmp_path / 'timing.json'
    env = ros_env(next_domain())
    common = ('-p', f'design_file:={design}')
    from origami_rc_ros.bringup import write_parameters
    from origami_rc_ros.reservoir.readout import Readout
    lay = Readout.load(weights).layout
    joints = [f'crease_{k:03d}' for k in list(lay['input_ids']) + list(lay['feedback_ids'])]
    pfile = write_parameters(tmp_path / 'sim.yaml', {'simulator': {'ros__parameters': {
        'command_joints': joints}}})
    sim = node('simulator', pfile, env, *common, '-p', 'mode:=realtime', '-p',
               'max_steps:=6000', '-p', f'timing_file:={timing}', '-p', 'marker_period:=0.0')
    readout = node('readout', None, env, *common, '-p', f'weights_file:={weights}', '-p',
                   'use_teacher:=false', '-p', 'realtime:=true', '-p', f'layout_seed:={s.seed}',
                   '-p', f'feedback_fraction:={s.feedback_fraction}', '-p', f'w_fb:={s.w_fb}',
                   '-p', f'feedback_scale:={s.feedback_scale}')
    try:
        deadline = time.monotonic() + 90
        while 'free' not in (line := sim.stdout.readline()) and 'realtime' not in line:
            assert line and time.monotonic() < deadline, 'simulator did not start'
        time.sleep(3.0)                    # discovery and the first command; then the stall
        readout.send_signal(signal.SIGSTOP)
        time.sleep(0.5)
        readout.send_signal(signal.SIGCONT)
        out, _ = sim.communicate(timeout=60)
    finally:
        readout.send_signal(signal.SIGCONT)
        readout.send_signal(signal.SIGINT)
        codes = stop({'readout': readout, 'simulator': sim})
    assert sim.returncode == 0, out
    assert codes['readout'] in (0, -2)
    t = json.loads(timing.read_text())['commands']
    assert t['steps'] == 6000 and t['period_ms'] == 1.0
    assert 900 < t['achieved_rate_hz'] < 1100
    assert t['longest_miss_run'] >= 300 and t['latency_max_ms'] >= 300
    assert t['deadline_misses'] < 0.5 * t['steps']       # outside the stall it keeps up


def test_realtime_plant_behind_its_clock_still_takes_every_command(trained, tmp_path):
    """A stand-in that cannot keep its clock (real_time_factor 1000: every step is overdue)
    steps back to back, and still reads and applies the commands that arrive meanwhile
    (at filing it skipped its wait, and with it its reader, whenever it was behind)."""
    import json
    from origami_rc_ros.bringup import write_parameters
    from origami_rc_ros.reservoir.readout import Readout
    design, weights, s = trained
    timing = tmp_path / 'timing.json'
    env = ros_env(next_domain())
    lay = Readout.load(weights).layout
    joints = [f'crease_{k:03d}' for k in list(lay['input_ids']) + list(lay['feedback_ids'])]
    pfile = write_parameters(tmp_path / 'sim.yaml', {'simulator': {'ros__parameters': {
        'command_joints': joints}}})
    sim = node('simulator', pfile, env, '-p', f'design_file:={design}', '-p', 'mode:=realtime',
               '-p', 'real_time_factor:=1000.0', '-p', 'max_steps:=20000', '-p',
               f'timing_file:={timing}', '-p', 'marker_period:=0.0')
    readout = node('readout', None, env, '-p', f'design_file:={design}', '-p',
                   f'weights_file:={weights}', '-p', 'use_teacher:=false', '-p',
                   'realtime:=true', '-p', f'layout_seed:={s.seed}', '-p',
                   f'feedback_fraction:={s.feedback_fraction}', '-p', f'w_fb:={s.w_fb}', '-p',
                   f'feedback_scale:={s.feedback_scale}')
    try:
        out, _ = sim.communicate(timeout=120)
    finally:
        readout.send_signal(signal.SIGINT)
        stop({'readout': readout, 'simulator': sim})
    assert sim.returncode == 0, out
    t = json.loads(timing.read_text())['commands']
    assert t['steps'] == 20000 and t['overruns'] > 10000      # behind its clock throughout
    assert t['commands'] > 1000, t                 # yet the readout's commands were taken
