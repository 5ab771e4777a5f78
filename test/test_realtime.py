"""Real-time bookkeeping and the per-step message templates, without DDS."""

from __future__ import annotations

import numpy as np
import pytest

from origami_rc_ros.nodes.lockstep import FOLD_MARGIN, check_command
from origami_rc_ros.nodes.realtime import DeadlineMeter


def _run(arrivals: dict[int, float], n: int, period: float = 1e-3, latency: float = 0.0,
         lateness: dict[int, float] | None = None) -> DeadlineMeter:
    """n steps on a perfect clock: sample k leaves at (k + 1) period (after step k), command
    k arrives at arrivals[k]; step k runs at k period with the newest command in by then."""
    m = DeadlineMeter(period, capacity=4)           # grows past its capacity
    newest = -1
    for k in range(n):
        t = k * period + (lateness or {}).get(k, 0.0)
        newest = max([j for j, a in arrivals.items() if a <= t] + [newest])
        for j, a in arrivals.items():
            if a <= t:
                m.command_arrived(j, a)
        m.step_started(k, newest, (lateness or {}).get(k, 0.0), t)
        m.sample_published(k, t + 1e-4)
    return m


def test_every_command_in_time():
    # command k computed from sample k - 1 (published at (k - 1) + 0.1 ms) arrives 0.3 ms later
    arrivals = {0: -1e-3, **{k: (k - 1) * 1e-3 + 4e-4 for k in range(1, 100)}}
    s = _run(arrivals, 100).summary()
    assert s.steps == 100 and s.deadline_misses == 0 and s.longest_miss_run == 0
    assert s.latency_p50_ms == pytest.approx(0.3) and s.latency_max_ms == pytest.approx(0.3)
    assert s.overruns == 0 and s.never_applied == 0
    assert s.achieved_rate_hz == pytest.approx(1000.0, rel=0.01)


def test_late_commands_are_misses_and_a_stall_is_one_run():
    arrivals = {0: -1e-3, **{k: (k - 1) * 1e-3 + 4e-4 for k in range(1, 100)}}
    for k in range(40, 50):          # a 10-step stall: commands 40..49 come together at 49.5
        arrivals[k] = 49.5e-3
    arrivals[70] = 70.2e-3           # one command 0.2 ms after its step
    s = _run(arrivals, 100).summary()
    # steps 40..49 ran on command 39, step 70 on 69
    assert s.deadline_misses == 11 and s.longest_miss_run == 10
    # step 50 took command 50 (in time), so 40..49 never drove a step; step 71 took 71, so
    # neither did 70
    assert s.never_applied == 11
    assert s.latency_max_ms == pytest.approx(49.5 - 39.1)


def test_phase_summaries_split_the_run_where_the_misses_were():
    """The timing file's phases: the summary of steps [first, end) counts only their misses,
    commands and latencies, and the phases add up to the whole run; the misses per second
    show where a stall was."""
    arrivals = {0: -1e-3, **{k: (k - 1) * 1e-3 + 4e-4 for k in range(1, 3000)}}
    for k in range(2100, 2400):      # a 300-step stall in the second phase
        arrivals[k] = 2399.5e-3
    m = _run(arrivals, 3000)
    whole, first, second = m.summary(), m.summary(0, 2000), m.summary(2000, 3000)
    assert (first.steps, second.steps) == (2000, 1000)
    assert first.deadline_misses == 0 and first.latency_max_ms == pytest.approx(0.3)
    assert second.deadline_misses == whole.deadline_misses == 300
    assert second.longest_miss_run == 300 and second.miss_fraction == pytest.approx(0.3)
    assert first.commands + second.commands == whole.commands == 3000
    assert second.latency_max_ms == whole.latency_max_ms == pytest.approx(2399.5 - 2099.1)
    assert first.achieved_rate_hz == pytest.approx(1000.0, rel=0.01)
    assert m.misses_per_second() == [0, 0, 300]


def test_overruns_count_steps_that_began_a_period_late():
    arrivals = {k: (k - 1) * 1e-3 + 4e-4 for k in range(0, 50)}
    s = _run(arrivals, 50, lateness={10: 0.5e-3, 20: 2.5e-3}).summary()
    assert s.overruns == 1 and s.max_lateness_ms == pytest.approx(2.5)


def test_check_command_fast_path_agrees_with_the_rules():
    """The compiled pass and the rules it stands for give the same verdict on random
    commands around every limit."""
    rng = np.random.default_rng(3)
    phi0 = rng.uniform(1.0, 5.0, 34)
    for _ in range(2000):
        cmd = phi0 + rng.choice([0.0, 0.3, 0.59, 0.61, 2.0]) * rng.standard_normal(34)
        if rng.random() < 0.05:
            cmd[rng.integers(34)] = rng.choice([np.nan, np.inf, FOLD_MARGIN / 2, 6.25])
        ok = bool(np.all(np.isfinite(cmd)) and np.all((cmd >= FOLD_MARGIN)
                                                       & (cmd <= 2 * np.pi - FOLD_MARGIN))
                  and np.all(np.abs(cmd - phi0) <= 0.6))
        assert (check_command(cmd, 34, phi0, 0.6) is None) == ok
        assert (check_command(list(cmd), 34, phi0, 0.6) is None) == ok    # the slow path


def test_raw_readout_output_and_clock_are_the_typed_messages():
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    from builtin_interfaces.msg import Time
    from origami_rc_ros.msg import ReadoutOutput
    from origami_rc_ros.nodes.raw import RawReadoutOutput, clock_bytes
    assert clock_bytes(3, 7) == serialize_message(Clock(clock=Time(sec=3, nanosec=7)))
    raw = RawReadoutOutput(3)
    for closed in (True, False):
        data = raw.serialize((5, 6), 2**40 + 3, np.array([1.5, -2.0, 1e-300]), float('nan'),
                             closed, 17)
        msg = deserialize_message(data, ReadoutOutput)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.step) == (5, 6, 2**40 + 3)
        assert list(msg.output) == [1.5, -2.0, 1e-300] and np.isnan(msg.phase)
        assert msg.closed_loop is closed and msg.refused_messages == 17


def test_anchor_state_template_round_trips_and_reads_its_bools():
    from rclpy.serialization import deserialize_message
    from origami_rc_ros.errors import MessageRefused
    from origami_rc_ros.msg import AnchorState
    from origami_rc_ros.nodes.raw import RawMessage, RawPoseStamped
    names = [f'anchor_{i}' for i in range(10)]
    raw = RawMessage(AnchorState(segment=names, anchored=[False] * 10, crease_angle=[0.0] * 10,
                                 grip_strength=[1.0] * 10),
                     ['crease_angle', 'grip_strength'], bools=['anchored'])
    rng = np.random.default_rng(5)
    for _ in range(20):
        on = rng.random(10) < 0.5
        data = raw.serialize((2, 3000000), anchored=on, crease_angle=rng.random(10),
                             grip_strength=rng.random(10) * 2)
        msg = deserialize_message(data, AnchorState)
        assert list(msg.anchored) == on.tolist() and list(msg.segment) == names
        assert raw.layout.matches(data)
        np.testing.assert_array_equal(raw.layout.read_bools(data, 'anchored'), on)
    bad = bytearray(data)
    bad[raw.layout.bool_offsets['anchored']] = 2
    with pytest.raises(MessageRefused):
        raw.layout.read_bools(bytes(bad), 'anchored')
    other = RawMessage(AnchorState(segment=names[::-1], anchored=[False] * 10,
                                   crease_angle=[0.0] * 10, grip_strength=[1.0] * 10),
                       ['crease_angle', 'grip_strength'], bools=['anchored'])
    assert not raw.layout.matches(other.serialize((0, 0)))      # other segment names
    from geometry_msgs.msg import PoseStamped
    pose = deserialize_message(RawPoseStamped('odom').serialize(
        (4, 5), (0.1, 0.2, 0.3), (0.0, 0.0, 0.28, 0.96)), PoseStamped)
    assert pose.header.frame_id == 'odom' and pose.pose.position.y == 0.2
    assert pose.pose.orientation.z == 0.28 and pose.header.stamp.nanosec == 5


def test_bringup_phase_tracker_reports_the_phase_from_the_progress_file(tmp_path):
    """The simulator's progress file (step, state) becomes the phase, its sim time done and
    in all, and the steps done in it; nothing is reported as progress before the first step
    or while the step does not move (a solve), only the reporter's heartbeat line."""
    import json
    from origami_rc_ros.bringup.run import PhaseTracker, run_phases
    from origami_rc_ros.nodes.common import write_json
    params = {'simulator': {'ros__parameters': {'max_steps': 60000, 'dt': 1e-3}},
              'task': {'ros__parameters': {'train_s': 50.0, 'dt': 1e-3}}}
    phases = run_phases(params, trained=True)
    assert phases == [('teacher forcing', 0, 50000), ('closed loop', 50000, 60000)]
    assert run_phases(params, trained=False) == [('closed loop from rest', 0, 60000)]
    calls, ticks = [], []

    class Reporter:
        def __call__(self, *a):
            calls.append(a)

        def tick(self):
            ticks.append(1)
    path = tmp_path / 'p.json'
    tr = PhaseTracker('vdp', phases, 1e-3, path, Reporter())
    tr.update()                                       # no file yet
    for step, state in ((0, 'waiting'), (100, 'running'), (2100, 'running'),
                        (2100, 'running'), (51000, 'running')):
        write_json(path, {'step': step, 'state': state, 'sim_time': step * 1e-3})
        tr.update()
    # no file, waiting, first sight of teacher forcing, stalled, first sight of the closed loop
    assert len(ticks) == 5
    (name, done, total, steps, wall), = calls
    assert (name, steps, total) == ('vdp: teacher forcing', 2100, 50.0)
    assert abs(done - 2.1) < 1e-9 and wall >= 0
    write_json(path, {'step': 53000, 'state': 'running', 'sim_time': 53.0})
    tr.update()
    assert calls[-1][0] == 'vdp: closed loop' and calls[-1][3] == 3000
    assert json.loads(path.read_text())['step'] == 53000


def test_readout_output_and_pose_templates_read_back_what_they_wrote():
    """The gait and task nodes read outputs and poses from their bytes: a message of the
    template's layout gives its values back, any other layout None (read typed instead)."""
    from rclpy.serialization import serialize_message
    from geometry_msgs.msg import PoseStamped
    from origami_rc_ros.msg import ReadoutOutput
    from origami_rc_ros.nodes.raw import RawPoseStamped, RawReadoutOutput
    raw = RawReadoutOutput(2)
    step, z, refused, closed = raw.read(raw.serialize((1, 2), 77, np.array([0.5, -1.5]), 0.0,
                                                      True, 4))
    assert (step, refused, closed) == (77, 4, True) and z.tolist() == [0.5, -1.5]
    assert raw.read(raw.serialize((1, 2), 78, np.zeros(2), 0.0, False, 0))[3] is False
    assert raw.read(RawReadoutOutput(3).serialize((1, 2), 7, np.zeros(3), 0.0, True, 0)) is None
    assert raw.read(serialize_message(ReadoutOutput(output=[1.0, 2.0], reference=[0.0, 0.0]))) \
        is None
    pose = RawPoseStamped('odom')
    (sec, ns), p = pose.read(pose.serialize((3, 4), (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8)))
    assert (sec, ns) == (3, 4) and p == (1.0, 2.0, 3.0, 0.0, 0.0, 0.6, 0.8)
    other = PoseStamped()
    other.header.frame_id = 'map'
    assert pose.read(serialize_message(other)) is None


def test_step_rows_grow_and_say_which_steps_are_in():
    """The readout keeps its training samples and targets as rows by step: a step past the
    capacity grows the array, and ``has`` says which steps arrived (outside: not)."""
    from origami_rc_ros.nodes.readout import StepRows
    rows = StepRows(3, 2)
    rows.put(0, [1.0, 2.0, 3.0])
    rows.put(5, np.array([4.0, 5.0, 6.0]))
    assert len(rows.rows) >= 6 and rows.rows[5].tolist() == [4.0, 5.0, 6.0]
    assert rows.rows[0].tolist() == [1.0, 2.0, 3.0]
    assert rows.has(np.array([-1, 0, 1, 5, 6, 100])).tolist() == [
        False, True, False, True, False, False]


def test_background_fit_is_the_in_process_fit():
    """The real-time readout's worker runs ``fit_weights``: the same weights as the lockstep
    path from the same random stream (the generator travels to the worker by value)."""
    import pickle
    from origami_rc_ros.nodes.readout import fit_weights
    from origami_rc_ros.reservoir.readout import fit_readout
    rng = np.random.default_rng(4)
    states, targets = rng.standard_normal((500, 6)), rng.standard_normal((500, 2))
    w, train_mse = fit_weights(states, targets, 1e-3, 0.0,
                               pickle.loads(pickle.dumps(np.random.default_rng(7))), 0, 2.0)
    want = fit_readout(states, targets, noise=1e-3, rng=np.random.default_rng(7))
    assert np.array_equal(w, want)
    fitted = want[0] + states @ want[1:]
    assert np.allclose(train_mse, 4.0 * np.mean((targets - fitted) ** 2, axis=0))


def test_teacher_batches_catch_up_after_the_task_node_was_kept_from_the_cores():
    """Real time: ten teacher signals per 5 ms tick; a tick that came late sends those of the
    ticks it missed, and a plant that overtook the signals gets at once everything up to its
    next command's, within TEACHER_BURST."""
    from origami_rc_ros.nodes.task import TEACHER_BATCH, TEACHER_BURST, teacher_batch
    assert teacher_batch(None, 0, -1) == TEACHER_BATCH
    assert teacher_batch(0.0049, 500, 100) == TEACHER_BATCH        # on time, well ahead
    assert teacher_batch(0.0051, 500, 100) == TEACHER_BATCH
    assert teacher_batch(0.2, 500, 100) == 40 * TEACHER_BATCH      # 200 ms late: 40 ticks
    assert teacher_batch(0.005, 3000, 3500) == 502                 # behind: up to step 3501
    assert teacher_batch(5.0, 0, 100) == TEACHER_BURST
    assert teacher_batch(0.005, 0, 9000) == TEACHER_BURST
