"""Recording and replay over real DDS, in separate processes (isolated domain, localhost):
a recorded run replayed into a fresh readout gives the same weights and outputs bit for bit;
SIGTERM leaves a complete bag, SIGKILL everything but the last second; the player paces."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('origami_rc_ros.msg')

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402

from origami_rc_ros.bag import BagIncompleteError, BagReader, recover_bag  # noqa: E402
from origami_rc_ros.bringup import bringup, ros_env, stop  # noqa: E402
from test_bag import assert_rosbag2_layout, evil_bag  # noqa: E402
from test_nodes import _listen, next_domain, node, seconds_after_first  # noqa: E402

SPANS = {'train': 12.0, 'washout': 2.0, 'fit': 8.0, 'closed_loop': 3.0}


def _mcap_count(bag: Path, topic: str) -> int:
    (f,) = bag.glob('*.mcap')
    with f.open('rb') as fh:
        return sum(1 for _ in make_reader(fh, validate_crcs=True,
                                          decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(topics=[topic]))


def test_replayed_run_reproduces_weights_and_outputs(tmp_path):
    """Van der Pol (5x5, short spans) recorded to MCAP; the bag replayed in lockstep in the
    simulator's place into a fresh readout and task node: the solved weights and every
    closed-loop output equal the recorded ones bit for bit."""
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    bag = tmp_path / 'run_bag'
    first = bringup('van_der_pol', tmp_path / 'recorded', str(design), timeout=600,
                    domain_id=next_domain(), overrides=SPANS, record=bag)
    assert all(c == 0 for c in first['exit_codes'].values()), first['exit_codes']
    steps = 15000
    with AnyReader([bag]) as reader:      # rosbags, types from the definitions in the bag
        counts = {c.topic: c.msgcount for c in reader.connections}
        outs = {}
        for c, _, raw in reader.messages([c for c in reader.connections
                                          if c.topic == '/origami/readout_output']):
            m = reader.deserialize(raw, c.msgtype)
            outs[int(m.step)] = (np.array(m.output), bool(m.closed_loop))
    assert (counts['/joint_states'] == steps
            and counts['/crease_position_controller/commands'] >= steps)
    assert counts['/origami/task_score'] == 1 and counts['/origami/teacher'] > steps
    assert _mcap_count(bag, '/joint_states') == steps          # mcap + mcap-ros2-support
    assert_rosbag2_layout(bag)
    assert sorted(outs) == list(range(10000, 15000))    # every output after the fit span
    closed = [k for k in sorted(outs) if outs[k][1] and k >= 12000]     # the scored span
    assert closed == list(range(12000, 15000))

    second = bringup('van_der_pol', tmp_path / 'replayed', str(design), timeout=600,
                     domain_id=next_domain(), overrides=SPANS, replay=bag)
    assert all(c == 0 for c in second['exit_codes'].values()), second['exit_codes']
    w1 = np.load(first['files']['readout'], allow_pickle=False)['weights']
    w2 = np.load(second['files']['readout'], allow_pickle=False)['weights']
    assert np.array_equal(w1, w2)                                   # bit for bit
    with np.load(second['files']['closed_loop'], allow_pickle=False) as d:
        replayed = d['output']
    recorded = np.stack([outs[k][0] for k in closed])
    assert np.array_equal(replayed, recorded)
    assert second['score']['mse'] == first['score']['mse']


def _wait_until_unchanged(path: Path, quiet: float, timeout: float = 60.0) -> None:
    """Returns once the files under ``path`` have not changed size for ``quiet`` s."""
    def size() -> int:
        return sum(p.stat().st_size for p in Path(path).rglob('*') if p.is_file())
    deadline = time.monotonic() + timeout
    last, since = size(), time.monotonic()
    while time.monotonic() - since < quiet:
        assert time.monotonic() < deadline, f'{path} still growing after {timeout:g} s'
        time.sleep(0.1)
        now = size()
        if now != last:
            last, since = now, time.monotonic()


def test_sigterm_complete_bag_sigkill_loses_at_most_the_last_second(tmp_path):
    """Two recorders of a free-running simulator.  The simulator is stopped first and the
    recorder to be killed is given until its bag stops growing to take what DDS still holds
    for it (at nice 10 on a busy machine it lags the simulator by seconds: measured 2.1 s once
    in CI), so that what is tested is the bag, not the recorder's backlog: SIGTERM closes a
    complete bag with every sample, SIGKILL leaves an incomplete one that `recover` reads up
    to the last flush, at most flush_period_s (1 s) before the end."""
    from rosgraph_msgs.msg import Clock
    from origami_rc_ros.nodes.common import QOS_CLOCK
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 4, m: 4}\n')
    domain = next_domain()
    env = ros_env(domain)
    sim = node('simulator', None, env, '-p', f'design_file:={design}', '-p', 'mode:=free',
               '-p', 'real_time_factor:=1.0')
    term_bag, kill_bag = tmp_path / 'term', tmp_path / 'kill'
    rec_term = node('recorder', None, env, '-p', f'path:={term_bag}')
    rec_kill = node('recorder', None, env, '-p', f'path:={kill_bag}')
    try:
        for rec in (rec_term, rec_kill):
            assert 'recording' in rec.stdout.readline()
        clocks = _listen(domain, Clock, '/clock', QOS_CLOCK, seconds_after_first(4.0))
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=30)
        _wait_until_unchanged(kill_bag, 2.0)             # the recorder has drained its queue
        rec_kill.kill()                                  # SIGKILL: no goodbye
        t_kill = clocks[-1].clock.sec + clocks[-1].clock.nanosec * 1e-9   # <= the last sample
        rec_term.send_signal(signal.SIGTERM)
        out, _ = rec_term.communicate(timeout=60)
        rec_kill.wait(timeout=10)
    finally:
        stop({'simulator': sim, 'recorder_term': rec_term, 'recorder_kill': rec_kill})
    assert rec_term.returncode == 0, out
    assert 'closed' in out
    with BagReader(term_bag) as reader:                  # complete, as is
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                  for _, _, m in reader.messages(['joint_states'])]
    k = np.round(np.array(stamps) / 1e-3 - 0.5).astype(int)
    assert len(k) > 1000 and np.all(np.diff(k) == 1)     # every sample, in order
    with pytest.raises(BagIncompleteError):
        BagReader(kill_bag)
    rep = recover_bag(kill_bag)
    assert rep['last_log_time_ns'] * 1e-9 > t_kill - 1.5, (rep, t_kill)
    with AnyReader([Path(rep['output'])]) as reader:
        n_js = sum(c.msgcount for c in reader.connections if c.topic == '/joint_states')
    assert n_js > 500 and _mcap_count(Path(rep['output']), '/joint_states') == n_js


def test_a_stalled_recorder_slows_the_loop_instead_of_losing_messages(tmp_path):
    """The recorder frozen (SIGSTOP) for 2 s while the simulator steps as fast as it can: the
    lockstep history (1000) would overwrite what the frozen reader has not acknowledged; the
    simulator's acknowledgement gate waits for it instead, so the bag holds every sample."""
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 4, m: 4}\n')
    env = ros_env(next_domain())
    bag = tmp_path / 'stalled'
    rec = node('recorder', None, env, '-p', f'path:={bag}', '-p', "topics:=['joint_states']")
    sim = None
    try:
        assert 'recording' in rec.stdout.readline()
        # no readout: after 0.1 ms without a command each step holds the last one
        sim = node('simulator', None, env, '-p', f'design_file:={design}', '-p', 'max_steps:=6000',
                   '-p', 'command_timeout:=0.0001', '-p', 'start_timeout:=0.0001',
                   '-p', 'min_subscribers:=1',
                   '-p', 'marker_period:=0.0')
        time.sleep(3.0)                      # discovery, settling, the first steps
        rec.send_signal(signal.SIGSTOP)
        time.sleep(2.0)
        rec.send_signal(signal.SIGCONT)
        out, _ = sim.communicate(timeout=120)
        time.sleep(0.5)
    finally:
        rec.send_signal(signal.SIGCONT)
        codes = stop({'recorder': rec, **({'simulator': sim} if sim else {})})
    assert sim.returncode == 0, out
    assert 'has not acknowledged' not in out          # the gate waited less than its timeout
    with BagReader(bag) as reader:
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                  for _, _, m in reader.messages(['joint_states'])]
    k = np.round(np.array(stamps) / 1e-3 - 0.5).astype(int)
    assert len(k) == 6000 and np.all(np.diff(k) == 1), (len(k), codes)


def test_player_paces_at_the_rate_factor(tmp_path):
    """A recorded free run replayed at 4x: every sample in order, no faster than 4x."""
    from sensor_msgs.msg import JointState
    from origami_rc_ros.nodes.common import QOS_LOCKSTEP
    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 4, m: 4}\n')
    domain = next_domain()
    env = ros_env(domain)
    bag = tmp_path / 'free'
    # the free-running simulator waits for the recorder (min_subscribers): on a loaded machine
    # the 1.5 s run was over, or 50 samples in, before the recorder had been matched
    # the recorder's and the player's topics named as `bag info` shows them (fully qualified)
    rec = node('recorder', None, env, '-p', f'path:={bag}', '-p', "topics:=['/joint_states']")
    sim = node('simulator', None, env, '-p', f'design_file:={design}', '-p', 'mode:=free',
               '-p', 'real_time_factor:=1.0', '-p', 'max_steps:=1500', '-p',
               'min_subscribers:=1')
    sim.wait(timeout=120)
    time.sleep(1.0)
    stop({'recorder': rec})
    with BagReader(bag) as reader:
        (info,) = reader.topics()
        n = info.count
        span = (reader.end_ns - reader.start_ns) * 1e-9
    assert n == 1500 and info.topic == '/joint_states'
    domain = next_domain()
    env = ros_env(domain)
    player = node('player', None, env, '-p', f'bag:={bag}', '-p', 'rate:=4.0',
                  '-p', "topics:=['/joint_states']", '-p', 'min_subscribers:=1')
    t0 = [None]

    def until(got):
        if got and t0[0] is None:
            t0[0] = time.monotonic()
        return len(got) >= n
    got = _listen(domain, JointState, 'joint_states', QOS_LOCKSTEP, until)
    wall = time.monotonic() - t0[0]
    player.wait(timeout=60)
    assert player.returncode == 0
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got])
    assert np.all(np.diff(stamps) > 0)
    assert wall > 0.8 * span / 4.0, (wall, span)


def test_bad_bag_parameters_stop_nodes_with_message(tmp_path):
    env = ros_env(next_domain())
    (tmp_path / 'exists').mkdir()
    foreign = tmp_path / 'foreign.mcap'
    foreign.write_text('not a bag')
    for name, args, words in (('player', ['-p', f'bag:={tmp_path / "missing"}'], 'does not exist'),
                              ('player', ['-p', f'bag:={foreign}'], 'not an MCAP file'),
                              ('recorder', ['-p', f'path:={tmp_path / "exists"}'], 'exists'),
                              ('recorder', ['-p', f'path:={tmp_path / "new"}', '-p',
                                            "topics:=['chatter']"], 'topics'),
                              # a traceback at filing
                              ('recorder', ['-p', 'path:=/proc/origami/bag'], 'cannot create')):
        p = node(name, None, env, *args)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 2, out
        assert 'invalid parameter' in out and words in out and 'Traceback' not in out, out


def test_a_full_disk_stops_the_recorder_with_a_message_and_a_recoverable_bag(tmp_path):
    """The recorder's file size limit (RLIMIT_FSIZE, as a full disk: the write fails) is
    reached while it records a free-running simulator: it logs why, exits 3 without a
    traceback (at filing: an OSError traceback), and `bag recover` reads what was flushed."""
    import resource
    import subprocess
    import sys
    from rosgraph_msgs.msg import Clock
    from origami_rc_ros.nodes.common import QOS_CLOCK
    from test_nodes import ROOT

    def limit_file_size():              # in the recorder, before exec: 3 MB per file
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)     # EFBIG instead of a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (3 << 20, 3 << 20))

    design = tmp_path / 'small.yaml'
    design.write_text('geometry: {n: 5, m: 5}\n')
    domain = next_domain()
    env = ros_env(domain)
    bag = tmp_path / 'full'
    sim = node('simulator', None, env, '-p', f'design_file:={design}', '-p', 'mode:=free',
               '-p', 'real_time_factor:=2.0')
    rec = subprocess.Popen([sys.executable, '-m', 'origami_rc_ros.nodes.recorder', '--ros-args',
                            '-p', f'path:={bag}'], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                           preexec_fn=limit_file_size)
    try:
        assert 'recording' in rec.stdout.readline()
        _listen(domain, Clock, '/clock', QOS_CLOCK, seconds_after_first(0.5))
        out, _ = rec.communicate(timeout=120)          # it stops by itself at the limit
    finally:
        stop({'simulator': sim, 'recorder': rec})
    assert rec.returncode == 3, out[-2000:]
    assert 'Traceback' not in out and 'File too large' in out and 'bag recover' in out, out
    rep = recover_bag(bag)
    with AnyReader([Path(rep['output'])]) as reader:
        n_js = sum(c.msgcount for c in reader.connections if c.topic == '/joint_states')
    assert n_js > 100, rep


def test_the_player_never_imports_a_module_a_bag_names(tmp_path):
    """A bag whose joint_states are of type evilpkg/msg/Foo, with an evilpkg/ package beside
    it that writes a marker when imported: the player refuses the bag (exit 2, the topic and
    the types it replays) and the package's code never runs (at filing it did, through
    `origami-rc bringup van_der_pol --replay BAG`)."""
    bag, marker = evil_bag(tmp_path, 'joint_states')     # a bag with the old relative name
    import subprocess
    import sys
    p = subprocess.run([sys.executable, '-m', 'origami_rc_ros.nodes.player', '--ros-args', '-p',
                        f'bag:={bag}'], env={**ros_env(next_domain()), 'PYTHONPATH':
                                             f'{tmp_path}:{os.environ.get("PYTHONPATH", "")}'},
                       capture_output=True, text=True, cwd=tmp_path, timeout=60)
    out = p.stdout + p.stderr
    assert p.returncode == 2 and 'joint_states of type evilpkg/msg/Foo' in out, out
    assert 'Traceback' not in out and not marker.exists()
