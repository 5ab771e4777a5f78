"""The ROS 2 nodes over real DDS, each in its own process, on an isolated domain (localhost)."""

from __future__ import annotations

import math

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('origami_rc_ros.msg')

from origami_rc_ros.config import load_config  # noqa: E402
from origami_rc_ros.bringup import (bringup, node_parameters, ros_env, stop,  # noqa: E402
                                    task_settings, write_parameters)
from origami_rc_ros.nodes.simulator import check_command, fault_window  # noqa: E402
from origami_rc_ros.reservoir.readout import Readout  # noqa: E402
from origami_rc_ros.reservoir.tasks import failure_recovery, pattern_generation, stability  # noqa: E402
from origami_rc_ros.reservoir.registry import default_settings  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_DOMAIN = [100 + os.getpid() % 50]


def next_domain() -> int:
    _DOMAIN[0] += 1
    return 100 + (_DOMAIN[0] % 130)


def node(name: str, params: Path | None, env: dict, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, '-m', f'origami_rc_ros.nodes.{name}', '--ros-args']
    if params is not None:
        cmd += ['--params-file', str(params)]
    cmd += list(extra)
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, cwd=ROOT)


def _shm_files() -> set[str]:
    return {f for f in os.listdir('/dev/shm') if f.startswith(('fastrtps', 'fast_datasharing'))} \
        if os.path.isdir('/dev/shm') else set()


def _shm_clean() -> None:
    """Removes the segments a SIGKILLed participant could not (the fastdds tool of the venv)."""
    tool = Path(sys.executable).with_name('fastdds')
    if tool.exists():
        subprocess.run([str(tool), 'shm', 'clean'], capture_output=True, timeout=60)


def test_solve_request_with_non_finite_spans_is_refused_not_a_crash():
    """SolveReadout with washout_s = NaN or fit_s = inf crashed the readout with a traceback
    (issue 13); it is answered with success = false and the field."""
    from origami_rc_ros.nodes.readout import check_solve_request
    assert check_solve_request(15.0, 51.0, 0.0, -1.0) is None
    for args, field in (((math.nan, 51.0, 0.0, 0.0), 'washout_s'),
                        ((15.0, math.inf, 0.0, 0.0), 'fit_s'),
                        ((-1.0, 51.0, 0.0, 0.0), 'washout_s'),
                        ((15.0, 0.0, 0.0, 0.0), 'fit_s'),
                        ((15.0, 51.0, math.nan, 0.0), 'ridge'),
                        ((15.0, 51.0, 0.0, math.inf), 'noise')):
        why = check_solve_request(*args)
        assert why is not None and why.startswith(field) and 'allowed' in why, (args, why)


def test_check_command_rules():
    assert check_command([1.0, 2.0], 2) is None
    assert 'expected 3' in check_command([1.0, 2.0], 3)
    assert 'NaN' in check_command([1.0, float('nan')], 2)
    assert 'outside' in check_command([1.0, 7.0], 2)
    # every angle 1e-9 rad passed the old (0, 2 pi) check and tore the sheet (exit 3)
    why = check_command([1e-9, 2.0], 2)
    assert 'outside [0.1, 2 pi - 0.1]' in why and 'flat' in why, why
    phi0 = np.array([1.0, 5.0])
    assert check_command([1.5, 4.5], 2, phi0, 0.6) is None
    why = check_command([1.0, 4.3], 2, phi0, 0.6)
    assert 'value 1' in why and 'max_command_deviation = 0.6' in why, why


def test_bad_parameter_stops_node_with_message(tmp_path):
    """A bad value, an unknown parameter (rclpy ignored it: a typo ran the defaults), an empty
    sensor list, a train_steps beyond memory and a malformed params file: each one line and
    exit 2, never a traceback (the last three were tracebacks at filing)."""
    env = ros_env(next_domain())
    malformed = tmp_path / 'bad.yaml'
    malformed.write_text('simulator:\n  ros__parameters:\n    dt: [0.001\n')
    empty = tmp_path / 'empty.yaml'
    empty.write_text('simulator:\n  ros__parameters:\n    sensor_creases: []\n')
    for name, args, field in (
            ('simulator', ['-p', 'dt:=0.5'], 'dt'), ('simulator', ['-p', 'mode:=fast'], 'mode'),
            ('simulator', ['-p', 'command_joints:=[crease_999]'], 'command_joints'),
            ('simulator', ['-p', 'comand_timeout:=5.0'], 'comand_timeout'),
            ('simulator', ['--params-file', str(empty)], 'sensor_creases'),
            ('readout', ['-p', 'train_steps:=8589934592'], 'train_steps'),
            ('task', ['-p', 'score_fil:=x.json'], 'score_fil')):
        p = node(name, None, env, *args)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 2, out
        assert 'invalid parameter' in out and field in out and 'allowed' in out, out
        assert 'Traceback' not in out, out
    p = node('simulator', None, env, '--params-file', str(malformed))
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 2 and 'invalid arguments' in out and 'Traceback' not in out, out


def test_fault_window_and_scenario_parameters():
    assert fault_window(13.0, 1.0, 1e-3) == (13000, 14000)
    assert fault_window(13.0, 0.0, 1e-3) == (0, 0)
    env = ros_env(next_domain())
    for args, field in ((['-p', 'task:=failure_recovery'], 'fault_duration_s'),
                        (['-p', 'task:=failure_recovery', '-p', 'fault_start_s:=5.0',
                          '-p', 'fault_duration_s:=1.0'], 'fault_start_s'),
                        (['-p', 'task:=stability', '-p', 'pattern:=circle'], 'pattern')):
        p = node('task', None, env, *args)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 2, out
        assert 'invalid parameter' in out and field in out, out


def test_solve_waits_for_a_sample_after_the_fit_window():
    """The task calls SolveReadout on sample ``trigger``; the readout then holds only samples
    < trigger for certain (it may get sample ``trigger`` after the request), so the fit window
    must end at or before it: for every task a bringup runs, and for a fit up to train - dt."""
    from origami_rc_ros.nodes.task import solve_steps
    from origami_rc_ros.reservoir.registry import TASKS, task_names
    for task in task_names(bringup=True):
        if not TASKS[task].trained:              # trained weights: no solve
            continue
        for quick in (False, True):
            p = node_parameters(task, quick=quick)['task']['ros__parameters']
            dt = p['dt']
            n = int(round(p['train_s'] / dt))
            fit_end = int(round((p['washout_s'] + p['fit_s']) / dt))
            solve_step, trigger = solve_steps(TASKS[p['task']].closed_loop, n, fit_end)
            assert fit_end <= trigger < n, (task, quick, fit_end, trigger, n)
            assert trigger <= solve_step           # the trigger sample comes before the solve
    # emulation: the solve follows the fit window at once; the sample before it is not enough
    assert solve_steps(False, 12000, 10000) == (10000, 10000)       # emulation
    assert solve_steps(True, 12000, 11999) == (12000, 11999)
    env = ros_env(next_domain())
    p = node('task', None, env, '-p', 'train_s:=12.0', '-p', 'washout_s:=2.0', '-p', 'fit_s:=10.0')
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 2, out
    assert 'invalid parameter' in out and 'fit_s' in out and 'train_s - dt = 11.999' in out, out


def test_van_der_pol_over_dds_is_bit_identical_to_in_process(tmp_path):
    """The whole quick Van der Pol task through topics (teacher forcing, SolveReadout, closed
    loop) gives exactly the in-process closed-loop MSE: lockstep makes it deterministic."""
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 12.0, 'washout': 2.0, 'fit': 8.0, 'closed_loop': 3.0}
    shm_before = _shm_files()
    result = bringup('van_der_pol', tmp_path, str(design), timeout=600, domain_id=next_domain(),
                     overrides=spans)
    shm_left = _shm_files() - shm_before
    local = pattern_generation('van_der_pol', load_config(design),
                               task_settings('van_der_pol', overrides=spans))
    assert result['score']['steps_scored'] == local.metrics['M']
    assert result['score']['mse'] == local.metrics['mse']          # bit for bit
    assert result['score']['mse_combined'] == local.metrics['mse_combined']
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']
    assert not shm_left, f'Fast DDS shared memory left behind: {sorted(shm_left)}'


def test_realtime_task_fits_while_teacher_forcing_goes_on(tmp_path):
    """``bringup --realtime`` with the task node: the plant runs on the wall clock, the task
    node paces its teacher signals by the simulator's status (it reads no samples), the
    readout fits in a worker process from the end of the fit window on (shortened to leave
    REALTIME_SOLVE_S of teacher forcing) and every scored output fed back: the closed loop
    began on time.  The timing file has the three phases."""
    import yaml
    from origami_rc_ros.bringup.run import REALTIME_SOLVE_S
    from origami_rc_ros.errors import ParameterError
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 20.0, 'washout': 2.0, 'fit': 8.0, 'closed_loop': 2.0}
    with pytest.raises(ParameterError, match='train_s'):      # no room for the fit
        bringup('van_der_pol', tmp_path / 'short', str(design), domain_id=next_domain(),
                overrides={**spans, 'train': 12.0, 'fit': 3.0}, realtime=True)
    result = bringup('van_der_pol', tmp_path, str(design), timeout=600, domain_id=next_domain(),
                     overrides=spans, realtime=True)
    score = result['score']
    assert score['valid'] and score['steps_scored'] == 2000, score
    assert np.isfinite(score['mse_combined'])
    params = yaml.safe_load(Path(result['parameters']).read_text())
    assert params['task']['ros__parameters']['fit_s'] == 20.0 - 2.0 - REALTIME_SOLVE_S
    log = (tmp_path / 'readout.log').read_text()
    began = int(re.search(r'in the background from step (\d+)', log).group(1))
    installed = int(re.search(r'the last sample is (\d+)', log).group(1))
    assert 5000 <= began <= installed < 20000, (began, installed)
    timing = result['realtime']
    assert [p['phase'] for p in timing['phases']] == [
        'teacher forcing (fit window)', 'teacher forcing (the fit runs)', 'closed loop']
    assert [p['first_step'] for p in timing['phases']] == [0, 5000, 20000]
    assert sum(p['steps'] for p in timing['phases']) == timing['commands']['steps'] == 22000
    assert timing['commands']['commands'] == 22000       # one command a step, none lost
    assert sum(timing['misses_per_s']) == timing['commands']['deadline_misses']


def _stop_node_while(out_dir: Path, module: str, progress: Path, stop_when, last: int,
                     timeout: float = 120.0) -> dict:
    """In a thread: SIGSTOPs the node process ``module`` whose command line names a file in
    ``out_dir`` once ``stop_when()`` returns, and SIGCONTs it once the simulator's progress
    file passes step ``last`` (a busy machine that keeps the node from the cores).  Returns
    what it saw: the plant's steps when it stopped and resumed the node."""
    import json
    import signal
    import threading
    seen: dict = {}

    def step() -> int:
        try:
            return int(json.loads(progress.read_text())['step'])
        except (OSError, ValueError, KeyError):
            return -1

    def pid() -> int | None:
        for entry in Path('/proc').iterdir():
            try:
                cmd = (entry / 'cmdline').read_bytes().split(b'\0')
            except OSError:
                continue
            if module.encode() in cmd and any(str(out_dir).encode() in c for c in cmd):
                return int(entry.name)
        return None

    def run() -> None:
        end = time.monotonic() + timeout
        stop_when()
        target = pid()
        if target is None:
            return
        os.kill(target, signal.SIGSTOP)
        seen['stopped_at'] = step()
        try:
            while time.monotonic() < end and step() < last:
                time.sleep(0.05)
        finally:
            os.kill(target, signal.SIGCONT)
            seen['resumed_at'] = step()

    threading.Thread(target=run, daemon=True).start()
    return seen


def test_realtime_fit_waits_for_teacher_signals_behind_the_plant(tmp_path):
    """The task node SIGSTOPped in a real-time run from the plant's first steps until it is
    past the fit window [500, 6500), as a busy machine may keep it (nice 19) from the cores:
    its teacher signals are at most LEAD_REALTIME (5,000) steps ahead of the plant, so the
    plant overtakes them, and the fit window ends with its samples in and its targets not (at
    filing, CI: "1127 of 3000 samples/targets of the fit window never arrived", the readout
    exited 3).  The readout waits for them, the task node catches up once it runs again, the
    fit runs on the window, the closed loop is scored, valid, and every command went out.  The
    plant at half speed (real_time_factor 0.5): on a loaded machine the readout must have the
    headroom to work off the commands that piled up while it waited (at 1 kHz in CI it did
    not)."""
    from origami_rc_ros.nodes.task import LEAD_REALTIME
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 22.0, 'washout': 0.5, 'fit': 6.0, 'closed_loop': 2.0}
    progress = tmp_path / 'van_der_pol_progress.json'

    def plant_running() -> None:
        # the progress file is written every 0.5 s: the first step it shows is a few hundred
        end = time.monotonic() + 120
        while time.monotonic() < end and '"running"' not in (
                progress.read_text() if progress.is_file() else ''):
            time.sleep(0.02)

    seen = _stop_node_while(tmp_path, 'origami_rc_ros.nodes.task', progress, plant_running,
                            6600)
    result = bringup('van_der_pol', tmp_path, str(design), timeout=600, domain_id=next_domain(),
                     overrides=spans, realtime=True, real_time_factor=0.5)
    assert 0 < seen.get('stopped_at', -1) < 6500 - LEAD_REALTIME - 200, seen
    assert seen.get('resumed_at', -1) >= 6600, seen
    score = result['score']
    assert score['valid'] and score['steps_scored'] == 2000, score
    log = (tmp_path / 'readout.log').read_text()
    assert re.search(r'the fit waits for \d+ targets of the fit window \[500, 6500\)', log), log
    began = int(re.search(r'in the background from step (\d+)', log).group(1))
    assert 6500 <= began < 22000, began
    timing = result['realtime']
    assert timing['commands']['commands'] == 24000       # late, but none lost
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']


def test_failure_recovery_over_dds_is_bit_identical_to_in_process(tmp_path):
    """The failure test over DDS: the simulator injects the sensor and actuator failure
    (commands dropped, sensors read 0) and reports it; the closed-loop outputs, the MSE and the
    recovery time equal the in-process failure_recovery's bit for bit."""
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 12.0, 'washout': 2.0, 'fit': 8.0}
    failure = {'before': 1.0, 'outage': 1.0, 'after': 4.0}
    result = bringup('failure_recovery', tmp_path, str(design), timeout=600,
                     domain_id=next_domain(), overrides=spans, spans=failure)
    local = failure_recovery(load_config(design), task_settings('van_der_pol', overrides=spans),
                             **failure)
    with np.load(result['files']['closed_loop'], allow_pickle=False) as d:
        output = d['output']
    assert output.shape == (6000, 2)
    assert np.array_equal(output[::5], local.arrays['output'])          # bit for bit
    for key in ('recovery_time_s', 'recovered', 'mse', 'mse_combined', 'M'):   # one scorer
        assert result['score'][key] == local.metrics[key], key
    fault = output[1000:2000]                     # the failure: the readout sees zeros, so its
    assert np.all(fault == fault[0])              # output is the bias throughout
    assert not np.all(output[2000:] == fault[0])
    sim_log = (tmp_path / 'simulator.log').read_text()
    assert 'step 13000: sensor and actuator failure starts' in sim_log
    assert 'step 14000: sensor and actuator failure ends' in sim_log
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']


def test_stability_over_dds_is_bit_identical_to_in_process(tmp_path):
    """Stability over DDS: a readout saved by a DDS training run drives a fresh simulator from
    total rest; the outputs and the stability verdict equal the in-process stability() run with
    the same weights file."""
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 12.0, 'washout': 2.0, 'fit': 8.0, 'closed_loop': 1.0}
    result = bringup('stability', tmp_path, str(design), timeout=600, domain_id=next_domain(),
                     overrides=spans, spans={'duration': 14.0})
    weights = Path(result['training_run']['files']['readout'])
    assert weights.is_file() and result['files']['readout'] == str(weights)
    local = stability('van_der_pol', load_config(design), duration=14.0,
                      readout=Readout.load(weights))
    with np.load(result['files']['closed_loop'], allow_pickle=False) as d:
        output = d['output']
    assert output.shape == (14000, 2)
    assert np.array_equal(output[::10], local.arrays['output'])         # bit for bit
    sc = result['score']
    assert sc['pass'] == local.metrics['pass'] and sc['recovered'] == local.metrics['pass']
    for key in ('recovered_by_s', 'windows', 'mse', 'mse_combined', 'M'):      # one scorer
        assert sc[key] == local.metrics[key], key
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']


def _cpu_hog(n: int = 2) -> list[subprocess.Popen]:
    """n busy processes: a machine loaded beyond its cores (2 here)."""
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def test_slow_readout_beside_a_cpu_hog_is_waited_for_not_held(tmp_path):
    """Two busy processes load the 2 cores for the whole run; the readout starts 2 s after the
    simulator began waiting for the first command and is SIGSTOPped for 12 s mid-training:
    both longer than command_timeout (1 s).  The simulator waits while the readout is alive, so
    nothing is missed and the score stays bit-identical to the in-process run and valid (at
    filing: a readout stopped 12 s beyond a 10 s timeout cost one command, MSE 80.8 instead of
    93.78, exit 0; on a loaded machine bringup scored 0.396 instead of 4.04e-4)."""
    import json
    import signal
    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_STATUS, TOPICS

    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 12.0, 'washout': 2.0, 'fit': 8.0, 'closed_loop': 3.0}
    params = node_parameters('van_der_pol', str(design), overrides=spans)
    params['simulator']['ros__parameters']['command_timeout'] = 1.0
    pfile = write_parameters(tmp_path / 'p.yaml', params)
    domain = next_domain()
    env = ros_env(domain)
    hog = _cpu_hog()
    procs = {'simulator': node('simulator', pfile, env)}
    try:
        _listen(domain, SimulatorStatus, TOPICS['status'], QOS_STATUS,
                lambda g: any(m.state == SimulatorStatus.WAITING for m in g), timeout=120)
        time.sleep(2.0)
        procs['readout'] = node('readout', pfile, env)
        procs['task'] = node('task', pfile, env)
        _listen(domain, SimulatorStatus, TOPICS['status'], QOS_STATUS,
                lambda g: any(m.state == SimulatorStatus.RUNNING and m.step > 0 for m in g),
                timeout=180)
        procs['readout'].send_signal(signal.SIGSTOP)
        time.sleep(12.0)
        procs['readout'].send_signal(signal.SIGCONT)
        out, _ = procs['task'].communicate(timeout=400)
    finally:
        for p in hog:
            p.kill()
        if 'readout' in procs:
            procs['readout'].send_signal(signal.SIGCONT)
        codes = stop(procs, natural=30.0)
    score = json.loads([ln for ln in out.splitlines() if ln.startswith('{')][-1])
    local = pattern_generation('van_der_pol', load_config(design),
                               task_settings('van_der_pol', overrides=spans))
    sim_log = procs['simulator'].stdout.read()
    assert 'waiting for readout (alive)' in sim_log, sim_log[-2000:]   # the stop was felt
    assert 'no command for step' not in sim_log, sim_log[-2000:]       # and waited out
    assert score['mse'] == local.metrics['mse']          # bit for bit: nothing was held
    assert score['valid'] is True and score['lockstep'] == {
        'missed_commands': 0, 'refused_commands': 0, 'late_commands': 0}, score
    assert all(c == 0 for c in codes.values()), (codes, sim_log[-2000:])


FIGHTER = """
import json, os, sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from origami_rc_ros.msg import SimulatorStatus
from origami_rc_ros.nodes.common import QOS_LOCKSTEP, QOS_STATUS, TOPICS
phi0, n_commands = json.loads(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('fighter')
running = []
node.create_subscription(SimulatorStatus, TOPICS['status'],
                         lambda m: running.append(m.state == SimulatorStatus.RUNNING), QOS_STATUS)
pub = node.create_publisher(Float64MultiArray, TOPICS['commands'], QOS_LOCKSTEP)
while not any(running):
    rclpy.spin_once(node, timeout_sec=0.05)
for i in range(n_commands):          # valid commands: the right length, angles near phi0
    pub.publish(Float64MultiArray(data=[p + 0.2 * (-1) ** i for p in phi0]))
    time.sleep(0.001)
# and samples the readout cannot use: other names, too few positions (exit 2 and an
# IndexError traceback at filing)
from sensor_msgs.msg import JointState
states = node.create_publisher(JointState, TOPICS['joint_states'], QOS_LOCKSTEP)
states.publish(JointState(name=['a', 'b'], position=[1.0, 2.0]))
states.publish(JointState(name=[f'crease_{k:03d}' for k in range(24)], position=[1.0] * 3))
states.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
print('fighter: published', n_commands, flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def test_a_fighting_publisher_makes_the_run_invalid_not_a_different_score(tmp_path):
    """A second process publishes 300 valid commands on the command topic during training.
    The simulator tells them from the readout's by their DDS sequence numbers and refuses
    them; the score is marked invalid with the cause, the task node exits 4 and bringup raises
    InvalidRun (the CLI exits 4).  At filing every exit code was 0 and the MSE was 254.6
    instead of 93.78."""
    from origami_rc_ros.errors import InvalidRun

    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 12.0, 'washout': 2.0, 'fit': 8.0, 'closed_loop': 3.0}
    domain = next_domain()
    import json
    from origami_rc_ros.physics.geometry import build_sheet
    joints = node_parameters('van_der_pol', str(design), overrides=spans)[
        'simulator']['ros__parameters']['command_joints']
    cfg = load_config(design)
    rest = build_sheet(cfg.geometry, cfg.imperfection).rest_angles
    phi0 = [float(rest[int(j[7:])]) for j in joints]
    fighter = subprocess.Popen([sys.executable, '-c', FIGHTER, json.dumps(phi0), '300'],
                               env=ros_env(domain), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        with pytest.raises(InvalidRun) as exc:
            bringup('van_der_pol', tmp_path, str(design), timeout=600, domain_id=domain,
                    overrides=spans)
    finally:
        codes = stop({'fighter': fighter}, natural=30.0)
        fighter_out = fighter.stdout.read()
    assert 'published 300' in fighter_out and codes['fighter'] == 0, fighter_out
    result = exc.value.result
    score = result['score']
    assert score['valid'] is False and score['lockstep']['refused_commands'] >= 1, score
    assert any('refused' in p for p in score['invalid']), score['invalid']
    assert 'INVALID RUN' in str(exc.value)
    assert result['exit_codes']['task'] == 4, result['exit_codes']
    sim_log = (tmp_path / 'simulator.log').read_text()
    # the warning names the publishers on the topic (the fighter's name once discovery has it)
    assert 'refused command' in sim_log and re.search(
        r'publishers on crease_position_controller/commands: [^)]*, [^)]*\)', sim_log), \
        sim_log[-2000:]
    readout_log = (tmp_path / 'readout.log').read_text()
    assert result['exit_codes']['readout'] == 0 and 'refused message' in readout_log, \
        readout_log[-2000:]
    assert any('the readout refused' in p for p in score['invalid']), score['invalid']


def test_readout_killed_mid_run_simulator_applies_policy(tmp_path):
    """A readout node runs the closed loop from saved weights; it is SIGKILLed mid-run.  The
    simulator waits on while the readout is in the DDS graph (a probe's publisher on the same
    topic is no command source), then, once the dead readout's lease has run out, applies 'zero'
    after each timeout and reports the missed commands; commands of the wrong length or with
    NaN are rejected with a warning and never reach the physics."""
    from std_msgs.msg import Float64MultiArray
    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_LOCKSTEP, QOS_STATUS, TOPICS

    trained = pattern_generation('quadratic', settings=default_settings('quadratic', quick=True))
    weights = trained.readout.save(tmp_path / 'w.npz')
    domain = next_domain()
    env = ros_env(domain)
    params = node_parameters('quadratic', quick=True)
    params['simulator']['ros__parameters'].update(
        {'command_timeout': 0.2, 'missing_command_policy': 'zero', 'max_steps': 0})
    params['readout']['ros__parameters'].update({'weights_file': str(weights),
                                                 'use_teacher': False})
    pfile = write_parameters(tmp_path / 'p.yaml', params)
    joints = params['simulator']['ros__parameters']['command_joints']
    sim = node('simulator', pfile, env)
    readout = node('readout', pfile, env)
    os.environ.update(ros_env(domain))   # the nodes' domain and loopback-only DDS
    rclpy.init()
    statuses = []
    try:
        n = rclpy.create_node('probe')
        pub = n.create_publisher(Float64MultiArray, TOPICS['commands'], QOS_LOCKSTEP)
        n.create_subscription(SimulatorStatus, TOPICS['status'], statuses.append, QOS_STATUS)
        deadline = time.monotonic() + 90
        while not any(s.state == SimulatorStatus.RUNNING for s in statuses):
            rclpy.spin_once(n, timeout_sec=0.1)
            assert time.monotonic() < deadline, 'closed loop did not start'
        while pub.get_subscription_count() < 1:          # the simulator hears the probe
            rclpy.spin_once(n, timeout_sec=0.1)
            assert time.monotonic() < deadline, 'probe publisher not matched'
        time.sleep(1.0)
        readout.kill()                                   # SIGKILL: no goodbye
        readout.wait(timeout=10)
        pub.publish(Float64MultiArray(data=[1.0, 2.0]))
        pub.publish(Float64MultiArray(data=[float('nan')] * len(joints)))
        pub.publish(Float64MultiArray(data=[1e-9] * len(joints)))   # tore the sheet at filing
        deadline = time.monotonic() + 90          # the lease (20 s), then 3 timeouts
        while not any(s.missed_commands >= 3 for s in statuses):
            rclpy.spin_once(n, timeout_sec=0.1)
            assert time.monotonic() < deadline, [s.missed_commands for s in statuses[-3:]]
        last = statuses[-1]
        assert last.missing_command_policy == 'zero' and last.step > 100
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
        codes = stop({'simulator': sim, 'readout': readout})
        _shm_clean()                                     # the killed readout's segments
    out = sim.stdout.read()
    assert 'refused command' in out and 'expected' in out and 'NaN' in out
    assert 'fold the crease flat' in out
    assert 'no command for step' in out and 'zero' in out
    assert codes['simulator'] in (0, -2), out


def spin_until(n, cond, what: str, timeout: float = 60.0) -> None:
    """Spins the probe node ``n`` until ``cond()``; fails naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not cond():
        rclpy.spin_once(n, timeout_sec=0.05)
        assert time.monotonic() < deadline, what


def _listen(domain: int, topic_type, topic: str, qos, until, timeout: float = 60.0,
            start=None):
    """Collects messages of one topic in this process until ``until(messages)`` holds;
    ``start()``, if given, runs once the subscription exists (a node that may die at once)."""
    os.environ.update(ros_env(domain))   # the nodes' domain and loopback-only DDS
    rclpy.init()
    got = []
    try:
        n = rclpy.create_node('listener')
        n.create_subscription(topic_type, topic, got.append, qos)
        if start is not None:
            start()
        deadline = time.monotonic() + timeout
        while not until(got):
            rclpy.spin_once(n, timeout_sec=0.1)
            assert time.monotonic() < deadline, f'{topic}: {len(got)} messages'
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
    return got


def seconds_after_first(seconds: float):
    """A ``_listen`` condition: ``seconds`` s from the first message heard.  The listener's own
    discovery (a new participant, a best-effort volatile topic) takes a varying part of a
    window timed from its start, on a loaded machine all of it.  ``.first`` holds the time
    of the first message."""
    first: list[float] = []

    def until(got) -> bool:
        if got and not first:
            first.append(time.monotonic())
        return bool(first) and time.monotonic() - first[0] > seconds
    until.first = first
    return until


def test_free_running_markers_and_clock(tmp_path):
    """Free running at a real-time factor publishes /clock at that rate and the sheet markers."""
    from rosgraph_msgs.msg import Clock
    from visualization_msgs.msg import MarkerArray
    from origami_rc_ros.nodes.common import QOS_CLOCK, QOS_MARKERS, TOPICS

    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 4, m: 4}\n')
    domain = next_domain()
    env = ros_env(domain)
    sim = node('simulator', None, env, '-p', f'design_file:={design}', '-p', 'mode:=free',
               '-p', 'real_time_factor:=0.5', '-p', 'marker_period:=0.05')
    try:
        markers = _listen(domain, MarkerArray, TOPICS['markers'], QOS_MARKERS,
                          lambda g: len(g) >= 2)
        m = markers[-1].markers[0]
        assert len(m.points) == 3 * 18          # 4x4 sheet: 9 facets, 18 triangles
        three_seconds = seconds_after_first(3.0)
        clocks = _listen(domain, Clock, '/clock', QOS_CLOCK, three_seconds)
        wall = time.monotonic() - three_seconds.first[0]
    finally:
        codes = stop({'simulator': sim})
    sim_t = [c.clock.sec + c.clock.nanosec * 1e-9 for c in clocks]
    rate = (sim_t[-1] - sim_t[0]) / wall
    assert 0.2 < rate < 0.6                       # about 0.5 sim s per wall s (timer jitter)
    assert codes['simulator'] in (0, -2)


def test_divergence_stops_simulator_with_status(tmp_path):
    """dt beyond the stability limit in one step (auto sub-steps would resolve it): the
    simulator publishes DIVERGED with the step and cause, and exits with status 3 (no NaN is
    ever published).  It diverges within a second of starting, before a new reader can be
    discovered: the status must still reach the listener (status_linger)."""
    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_STATUS, TOPICS

    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 4, m: 4}\nsimulation: {substeps: 1}\n')
    domain = next_domain()
    procs = []

    def start():
        procs.append(node('simulator', None, ros_env(domain), '-p', f'design_file:={design}',
                          '-p', 'mode:=free', '-p', 'real_time_factor:=100.0', '-p', 'dt:=0.008'))
    try:
        status = _listen(domain, SimulatorStatus, TOPICS['status'], QOS_STATUS,
                         lambda g: any(s.state == SimulatorStatus.DIVERGED for s in g),
                         start=start)
    except BaseException:
        for p in procs:        # no orphan left to load the rest of the suite
            p.kill()
        raise
    sim = procs[0]
    out, _ = sim.communicate(timeout=60)
    diverged = [s for s in status if s.state == SimulatorStatus.DIVERGED][0]
    assert 'diverged at step' in diverged.message and ('strain' in diverged.message
                                                        or 'NaN' in diverged.message)
    assert sim.returncode == 3 and 'diverged at step' in out


def test_modulation_over_dds_is_bit_identical_to_in_process(tmp_path):
    """Output modulation: epsilon(t) - 1 travels in TeacherSignal.input to the input creases."""
    from origami_rc_ros.reservoir.tasks import modulation

    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 12.0, 'washout': 2.0, 'fit': 8.0, 'closed_loop': 3.0}
    result = bringup('modulation', tmp_path, str(design), timeout=600, domain_id=next_domain(),
                     overrides=spans)
    local = modulation(load_config(design), task_settings('modulation', overrides=spans))
    assert local.settings['input_fraction'] == 0.15
    assert result['score']['mse'] == local.metrics['mse']          # bit for bit
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']


def test_emulation_over_dds_is_bit_identical_to_in_process(tmp_path):
    """Emulation: u(t) to the input creases, three readouts fitted over SolveReadout in the
    middle of the open-loop run and scored on the rest, exactly as in process."""
    from origami_rc_ros.reservoir.tasks import emulation

    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    spans = {'train': 12.0, 'washout': 4.0, 'fit': 6.0}
    result = bringup('emulation', tmp_path, str(design), timeout=600, domain_id=next_domain(),
                     overrides=spans)
    local = emulation(load_config(design), task_settings('emulation', overrides=spans))
    assert result['score']['steps_scored'] == local.metrics['M'] == 2000
    assert result['score']['mse'] == local.metrics['mse']          # bit for bit, 3 outputs
    assert all(code == 0 for code in result['exit_codes'].values()), result['exit_codes']


def test_parameter_set_takes_effect_or_is_refused():
    """`ros2 param set` on the running simulator (its set_parameters service, from another
    process): a read-only parameter is refused; a choice outside its list is refused with the
    allowed values and changes nothing; a valid missing_command_policy takes effect, and the
    latched status reports it at once (before: every value was accepted and ignored)."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_STATUS, TOPICS

    domain = next_domain()
    sim = node('simulator', None, ros_env(domain), '-p', 'start_timeout:=120.0')
    os.environ.update(ros_env(domain))   # the nodes' domain and loopback-only DDS
    rclpy.init()
    statuses: list = []
    try:
        n = rclpy.create_node('param_probe')
        n.create_subscription(SimulatorStatus, TOPICS['status'], statuses.append, QOS_STATUS)
        set_client = n.create_client(SetParameters, '/simulator/set_parameters')
        get_client = n.create_client(GetParameters, '/simulator/get_parameters')

        def call(client, request):
            assert client.wait_for_service(timeout_sec=60.0)
            future = client.call_async(request)
            spin_until(n, future.done, 'parameter service answer')
            return future.result()

        def set_param(name: str, value):
            v = (ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
                 if isinstance(value, str) else
                 ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
            req = SetParameters.Request(parameters=[Parameter(name=name, value=v)])
            return call(set_client, req).results[0]

        def get_param(name: str):
            return call(get_client, GetParameters.Request(names=[name])).values[0]

        spin_until(n, lambda: any(s.state == SimulatorStatus.WAITING for s in statuses),
                   'simulator WAITING', timeout=120.0)
        assert statuses[-1].missing_command_policy == 'hold'
        refused = set_param('dt', 0.002)                        # read-only
        assert not refused.successful
        refused = set_param('missing_command_policy', 'bogus')
        assert not refused.successful
        assert 'missing_command_policy' in refused.reason and 'hold' in refused.reason, refused
        assert get_param('missing_command_policy').string_value == 'hold'
        refused = set_param('command_timeout', 100.0)            # outside (1e-4, 60)
        assert not refused.successful
        assert get_param('command_timeout').double_value == 1.0
        statuses.clear()
        assert set_param('missing_command_policy', 'zero').successful
        spin_until(n, lambda: any(s.missing_command_policy == 'zero' for s in statuses),
                   'status with the new policy')
        assert get_param('missing_command_policy').string_value == 'zero'
        assert set_param('command_timeout', 0.5).successful
        assert get_param('command_timeout').double_value == 0.5
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
        codes = stop({'simulator': sim})
    assert codes['simulator'] == 0, codes          # Ctrl-C while waiting: a clean exit


def _running(domain: int, timeout: float = 180.0) -> None:
    """Returns once the simulator of ``domain`` reports RUNNING past step 0."""
    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_STATUS, TOPICS
    _listen(domain, SimulatorStatus, TOPICS['status'], QOS_STATUS,
            lambda g: any(m.state == SimulatorStatus.RUNNING and m.step > 0 for m in g),
            timeout=timeout)


def _quiet_exit(name: str, code: int, out: str) -> None:
    if code != 0:      # the whole output in the report (the assertion's repr is cut short)
        print(f'--- {name} exited {code}:\n{out}')
    assert code == 0, (name, code, out[-3000:])
    for bad in ('Traceback', 'Segmentation', 'RCLError', 'InvalidHandle'):
        assert bad not in out, (name, bad, out[-3000:])


def _three_nodes(tmp_path):
    """Simulator, readout and task of a 30 s training on a 5x5 sheet: (domain, the /dev/shm
    files before, the processes)."""
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    params = node_parameters('van_der_pol', str(design),
                             overrides={'train': 30.0, 'washout': 2.0, 'fit': 20.0,
                                        'closed_loop': 3.0})
    pfile = write_parameters(tmp_path / 'p.yaml', params)
    domain = next_domain()
    env = ros_env(domain)
    shm_before = _shm_files()
    return domain, shm_before, {n: node(n, pfile, env) for n in ('simulator', 'readout', 'task')}


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_a_signal_to_every_node_at_once_ends_them_cleanly(tmp_path, sig):
    """As `ros2 launch` does on Ctrl-C: SIGINT (or SIGTERM, as a supervisor sends) to
    simulator, readout and task at the same moment, mid-training.  Every node exits 0 without
    a traceback or a segfault, and no Fast DDS segment is left in /dev/shm (at filing: the task
    node died with RCLError 'publisher's context is invalid' 3 of 3 times, once simulator and
    readout segfaulted)."""
    import signal
    domain, shm_before, procs = _three_nodes(tmp_path)
    try:
        _running(domain)
        time.sleep(1.0 + np.random.default_rng(domain).uniform(0, 2))   # a moment mid-run
        for p in procs.values():
            p.send_signal(getattr(signal, sig))
        outs = {n: p.communicate(timeout=60)[0] for n, p in procs.items()}
    finally:
        codes = stop(procs)
    for n in procs:
        _quiet_exit(n, codes[n], outs[n])
    assert not _shm_files() - shm_before, sorted(_shm_files() - shm_before)


def test_free_running_simulator_ends_cleanly_on_sigint(tmp_path):
    """SIGINT to a free-running simulator, at three moments (1 of 4 ended in a traceback at
    filing)."""
    import signal
    params = node_parameters('quadratic', quick=True)
    params['simulator']['ros__parameters'].update({'mode': 'free', 'max_steps': 0})
    pfile = write_parameters(tmp_path / 'p.yaml', params)
    env = ros_env(next_domain())
    for delay in (0.3, 1.5, 3.0):
        sim = node('simulator', pfile, env)
        deadline = time.monotonic() + 60
        while 'free mode' not in (line := sim.stdout.readline()):
            assert line and time.monotonic() < deadline, 'simulator did not start'
        time.sleep(delay)
        sim.send_signal(signal.SIGINT)
        out, _ = sim.communicate(timeout=30)
        _quiet_exit(f'simulator after {delay} s', sim.returncode, out)


def test_a_killed_task_node_leaves_no_traceback_and_no_shared_memory(tmp_path):
    """The task node is SIGKILLed mid-run; simulator and readout are then stopped with SIGINT
    as bringup stops them: both exit 0 without a traceback, and bringup's stop() removes the
    dead node's shared memory (26 Fast DDS files were left in /dev/shm at filing)."""
    import signal
    domain, shm_before, procs = _three_nodes(tmp_path)
    try:
        _running(domain)
        procs['task'].send_signal(signal.SIGKILL)
        procs['task'].wait(timeout=10)
        time.sleep(1.0)
        for n in ('simulator', 'readout'):
            procs[n].send_signal(signal.SIGINT)
        outs = {n: procs[n].communicate(timeout=60)[0] for n in ('simulator', 'readout')}
    finally:
        codes = stop(procs)           # the SIGKILLed task: stop() cleans its segments
    assert codes['task'] == -9
    for n in ('simulator', 'readout'):
        _quiet_exit(n, codes[n], outs[n])
    assert not _shm_files() - shm_before, sorted(_shm_files() - shm_before)


def _udp_sockets(pid: int) -> list[str]:
    out = subprocess.run(['ss', '-uanpH'], capture_output=True, text=True, check=True).stdout
    return [ln.split()[3] for ln in out.splitlines() if f'pid={pid},' in ln]


@pytest.mark.skipif(not Path('/usr/bin/ss').exists() and not Path('/usr/sbin/ss').exists(),
                    reason='needs ss (iproute2) to list sockets')
def test_nodes_bind_the_loopback_interface_only(tmp_path):
    """Every UDP socket of a node is bound to 127.0.0.1 (at filing: 0.0.0.0 and the eth0
    address, "localhost only" being discovery only)."""
    params = node_parameters('quadratic', quick=True)
    pfile = write_parameters(tmp_path / 'p.yaml', params)
    sim = node('simulator', pfile, ros_env(next_domain()))
    try:
        deadline = time.monotonic() + 60
        while 'lockstep mode' not in (line := sim.stdout.readline()):
            assert line and time.monotonic() < deadline, 'simulator did not start'
        time.sleep(1.0)
        sockets = _udp_sockets(sim.pid)
    finally:
        stop({'simulator': sim})
    assert sockets, 'no UDP socket found'
    assert all(s.startswith('127.0.0.1:') for s in sockets), sockets


ATTACKER = """
import sys, time, rclpy
from std_msgs.msg import Float64MultiArray
from origami_rc_ros.nodes.common import QOS_LOCKSTEP, TOPICS
rclpy.init()
node = rclpy.create_node('attacker')
pub = node.create_publisher(Float64MultiArray, TOPICS['commands'], QOS_LOCKSTEP)
deadline = time.monotonic() + float(sys.argv[2])
while time.monotonic() < deadline and pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.1)
matched = pub.get_subscription_count()
for _ in range(50):
    pub.publish(Float64MultiArray(data=[2.0] * int(sys.argv[1])))
print('attacker matched', matched, flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def _netns(name: str, host_ip: str, ns_ip: str):
    """A network namespace joined to this one by a veth pair; None where the machine does not
    allow one (no CAP_NET_ADMIN, no iproute2)."""
    cmds = [['ip', 'netns', 'add', name],
            ['ip', 'link', 'add', f'{name}h', 'type', 'veth', 'peer', 'name', f'{name}n'],
            ['ip', 'link', 'set', f'{name}n', 'netns', name],
            ['ip', 'addr', 'add', f'{host_ip}/30', 'dev', f'{name}h'],
            ['ip', 'link', 'set', f'{name}h', 'up'],
            ['ip', 'netns', 'exec', name, 'ip', 'addr', 'add', f'{ns_ip}/30', 'dev', f'{name}n'],
            ['ip', 'netns', 'exec', name, 'ip', 'link', 'set', f'{name}n', 'up'],
            ['ip', 'netns', 'exec', name, 'ip', 'link', 'set', 'lo', 'up']]
    for c in cmds:
        r = subprocess.run(c, capture_output=True, text=True)
        if r.returncode != 0:
            _netns_remove(name)
            return f'{" ".join(c)}: {r.stderr.strip()}'
    return None


def _netns_remove(name: str) -> None:
    subprocess.run(['ip', 'link', 'del', f'{name}h'], capture_output=True)
    subprocess.run(['ip', 'netns', 'del', name], capture_output=True)


def test_a_publisher_in_another_network_namespace_cannot_reach_the_nodes(tmp_path):
    """A namespace joined to this one by a veth pair, its publisher pointed at this side's
    address (static peers, SUBNET discovery, no isolation): it never matches the simulator's
    command subscription and the simulator never hears a command (at filing such a publisher
    found the simulator and stopped it with one command)."""
    import shutil
    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_STATUS, TOPICS
    if shutil.which('ip') is None:
        pytest.skip('needs iproute2 (ip netns) to create a network namespace')
    name = f'orc{os.getpid() % 10000}'
    host_ip, ns_ip = '10.213.77.1', '10.213.77.2'
    why = _netns(name, host_ip, ns_ip)
    if why is not None:
        pytest.skip(f'this machine does not allow a network namespace: {why}')
    params = node_parameters('quadratic', quick=True)
    joints = params['simulator']['ros__parameters']['command_joints']
    pfile = write_parameters(tmp_path / 'p.yaml', params)
    domain = next_domain()
    sim = node('simulator', pfile, ros_env(domain))
    try:
        deadline = time.monotonic() + 60
        while 'lockstep mode' not in (line := sim.stdout.readline()):
            assert line and time.monotonic() < deadline, 'simulator did not start'
        attacker_env = {**os.environ, 'ROS_DOMAIN_ID': str(domain), 'ORIGAMI_RC_DDS': 'network',
                        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': host_ip}
        for var in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
            attacker_env.pop(var, None)
        attack = subprocess.run(['ip', 'netns', 'exec', name, sys.executable, '-c', ATTACKER,
                                 str(len(joints)), '8'], env=attacker_env, capture_output=True,
                                text=True, timeout=120, cwd=ROOT)
        statuses = _listen(domain, SimulatorStatus, TOPICS['status'], QOS_STATUS,
                           lambda g: bool(g), timeout=30)
    finally:
        stop({'simulator': sim})
        _netns_remove(name)
    assert 'attacker matched 0' in attack.stdout, attack.stdout + attack.stderr
    last = statuses[-1]
    assert last.state == SimulatorStatus.WAITING and last.step == 0
    assert last.refused_commands == 0 and last.missed_commands == 0
