"""``task`` node: teacher signals and inputs in sim time, the readout solve, and the score.

For a pattern-generation task it publishes TeacherSignal k + 1 when sample k arrives (the
teacher that drives step k + 1 is the target at t_k), calls SolveReadout at the end of the
training span, then scores the closed loop (paper MSE over ``closed_loop_s``) from the
ReadoutOutput messages and publishes a TaskScore; the final score ends the node (exit 0).
The score waits for a simulator status that covers the scored span: a run in which the
simulator missed, refused or got late commands (nodes/lockstep.py) is scored all the same but
marked invalid (TaskScore.valid, the JSON's ``valid`` and ``invalid``), and the node exits 4.
Targets, input and scoring are the task's entry in ``reservoir.registry.TASKS``, as in the
in-process tasks.

Real time (``realtime``): the node stays off the per-sample path.  It reads no samples; the
simulator's status (ten a second in real time) paces the teacher signals, LEAD_REALTIME steps
ahead, and triggers the solve as soon as the fit window is complete, so that the readout fits
in the background while teacher forcing goes on (nodes/readout.py).  Scored outputs that did
not feed back (a fit that outlasted the test span) make the run invalid.
"""

from __future__ import annotations

import json
import struct
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from origami_rc_ros.msg import ReadoutOutput, SimulatorStatus, TaskScore, TeacherSignal
from origami_rc_ros.srv import SolveReadout

from ..config import DesignConfig
from ..errors import InvalidRun
from ..physics.errors import OrigamiError, ParameterError
from ..reservoir.registry import CYCLES, TASKS, task_names
from .common import (ACK_EVERY, AckGate, QOS_LOCKSTEP, QOS_REALTIME, QOS_STATUS, TOPICS, declare,
                     declare_dt, run_node,
                     stamp, start_when_matched, write_json, reject_unknown_parameters)
from .lockstep import LockstepCounts, lockstep_problems
from .raw import RawReadoutOutput, stamp_step

__all__ = ['TaskNode', 'main', 'solve_steps', 'teacher_batch']


LEAD = 200   # teacher signals published ahead of the simulator (QoS depth is 1000)
# real time: ahead of the simulator's status (every 0.1 s) by 5 s of a 1 kHz plant (QoS depth
# is 10,000; the node runs at nice 19 and may wait seconds for a core), sent a few at a time
# every 5 ms: a burst of a hundred would hold a core for 6 ms, which the plant and the
# readout, on two cores, feel as missed deadlines
LEAD_REALTIME = 5000
TEACHER_BATCH = 10
TEACHER_PERIOD = 0.005
# a timer kept from the cores (a busy machine) sends, once it runs, what it would have sent
# meanwhile, up to this many: ten fixed per tick lost the lead and let the plant overtake the
# teacher (the readout's fit window then lacked its targets)
TEACHER_BURST = 1000


def teacher_batch(elapsed: float | None, next_signal: int, plant_step: int) -> int:
    """Real time: how many teacher signals the batch timer sends now, ``elapsed`` s after the
    last batch (None: the first): TEACHER_BATCH per TEACHER_PERIOD that went by, and at least
    enough that the signal of the plant's next command is out (the readout waits for it),
    at most TEACHER_BURST."""
    due = TEACHER_BATCH
    if elapsed is not None:
        due = max(due, int(elapsed / TEACHER_PERIOD) * TEACHER_BATCH)
    return min(max(due, plant_step + 2 - next_signal), TEACHER_BURST)


class TaskNode(Node):
    def __init__(self) -> None:
        super().__init__('task')
        self.declare_node_parameters()
        self.build()
        self.wire()

    def declare_node_parameters(self) -> None:
        """Every parameter, checked as at start-up (spans against each other)."""
        self.task = declare(self, 'task', 'van_der_pol', 'the task (reservoir.registry)',
                            read_only=True, choices=task_names())
        self.spec = TASKS[self.task]
        self.pattern = self.spec.cycle(declare(
            self, 'pattern', 'van_der_pol', 'failure_recovery, stability: the target cycle',
            read_only=True, choices=CYCLES))
        self.fault = (declare(self, 'fault_start_s', 0.0, 'failure_recovery: failure start '
                              '(sim time, as the simulator\'s) [s]', read_only=True,
                              float_range=(0.0, 1e9)),
                      declare(self, 'fault_duration_s', 0.0,
                              'failure_recovery: failure length [s]', read_only=True,
                              float_range=(0.0, 1e9)))
        self.threshold = declare(self, 'threshold_nmse', 0.05,
                                 'on the cycle: phase-aligned NMSE below this', read_only=True,
                                 float_range=(1e-9, 10.0))
        self.every = declare(self, 'every_s', TASKS['stability'].span('every'),
                             'stability: window spacing [s]',
                             read_only=True, float_range=(0.01, 1e6))
        self.dt = declare_dt(self, DesignConfig().simulation.dt)
        train = declare(self, 'train_s', 100.0, 'teacher forcing [s]', read_only=True,
                        float_range=(1e-3, 1e6))
        self.washout = declare(self, 'washout_s', 15.0, 'washout [s]', read_only=True,
                               float_range=(0.0, 1e6))
        self.fit = declare(self, 'fit_s', 51.0, 'readout fit span [s]', read_only=True,
                           float_range=(1e-3, 1e6))
        self.closed = closed = declare(self, 'closed_loop_s', 10.0, 'scored closed loop [s]',
                                       read_only=True, float_range=(1e-3, 1e6))
        self.ridge = declare(self, 'ridge', 0.0, 'ridge regularisation (0: pinv)',
                             read_only=True, float_range=(0.0, 1e9))
        self.noise = declare(self, 'state_noise', 1e-5, 'state noise of the fit [rad]',
                             read_only=True, float_range=(0.0, 1.0))
        self.min_subscribers = declare(
            self, 'min_subscribers', 0, 'wait for this many teacher subscribers before the '
            'first teacher signal (e.g. readout and a recorder)', read_only=True,
            int_range=(0, 1000))
        self.realtime = declare(self, 'realtime', False, 'the plant runs on the wall clock '
                                '(simulator mode realtime, or hardware): no waiting for '
                                'acknowledgements; lost samples are counted, not waited for',
                                read_only=True)
        self.result_file = declare(self, 'result_file', '',
                                   'write targets and closed-loop outputs here (.npz) at the end',
                                   read_only=True)
        self.score_file = declare(self, 'score_file', '',
                                  'write the final score here (.json, complete or absent)',
                                  read_only=True)
        if not self.spec.trained:
            train = 0.0                   # trained weights: the closed loop starts at step 0
        elif self.washout + self.fit > train - self.dt + 1e-9:
            # pattern tasks: the fit window ends before the solve trigger (solve_steps);
            # emulation: at least one scored step after the fit
            raise ParameterError('fit_s', self.fit, f'washout_s + fit_s <= train_s - dt = '
                                 f'{train - self.dt:g}')
        if self.spec.kind == 'failure_recovery':
            if self.fault[1] <= 0:
                raise ParameterError('fault_duration_s', self.fault[1], '> 0 for failure_recovery')
            if not (train <= self.fault[0] and self.fault[0] + self.fault[1] <= train + closed):
                raise ParameterError('fault_start_s', self.fault[0],
                                     'a failure inside the closed loop '
                                     f'[{train}, {train + closed}) s')
        self.train = train
        reject_unknown_parameters(self)

    def build(self) -> None:
        """The task's signals (registry) over the run, and the run's bookkeeping."""
        self.n = int(round(self.train / self.dt))
        self.m = int(round(self.closed / self.dt))
        fit_end = int(round((self.washout + self.fit) / self.dt))
        self.solve_step, self.solve_trigger = solve_steps(self.spec.closed_loop, self.n,
                                                          fit_end)
        if self.realtime:        # solved in the background from the end of the fit window on
            self.solve_trigger = fit_end
        # the score covers [score_start, score_start + m)
        self.score_start = self.n
        self.target, self.input = self.spec.signals(self.n, self.m, self.dt, self.pattern)
        if not self.spec.closed_loop:    # open loop: scored over the test span of the run
            self.score_start = fit_end
            self.m = self.n - self.score_start
        self.outputs: dict[int, np.ndarray] = {}
        self.refused_messages = 0      # the readout's count, from its outputs
        self.refused_outputs = 0       # readout outputs this node refused
        self.open_outputs = 0          # scored closed-loop outputs that did not feed back
        self.refused_samples = 0       # sensor samples this node refused
        self.last_k = -1
        self.solving = False
        self.solved = False
        self.waiting_k: int | None = None
        self.sent0 = False
        self.done_timer = None
        self.outputs_seen = -1
        self.status: SimulatorStatus | None = None     # the newest simulator status
        self.status_timer = None
        self.finished = False          # set when the run is done: the spin loop ends
        self.next_signal = 0
        self.signal_target = -1        # real time: the last teacher signal to send by now
        self.plant_step = -1           # real time: the newest sample the status reported
        self.batch_sent_at: float | None = None

    def wire(self) -> None:
        """Publishers, subscriptions and the solve client."""
        self.pub_teacher = self.create_publisher(
            TeacherSignal, TOPICS['teacher'], QOS_REALTIME if self.realtime else QOS_LOCKSTEP)
        self.gate = AckGate(self, every=0 if self.realtime else ACK_EVERY)
        self.pub_score = self.create_publisher(TaskScore, TOPICS['score'], QOS_STATUS)
        if not self.realtime:
            # only the sample's step is needed: read from the raw bytes' stamp (nodes/raw.py)
            self.create_subscription(JointState, TOPICS['joint_states'], self.on_state,
                                     QOS_LOCKSTEP, raw=True)
        # one output every step: read from its bytes (nodes/raw.py), typed for another layout
        self.raw_output = RawReadoutOutput(self.spec.n_outputs)
        self.create_subscription(ReadoutOutput, TOPICS['readout'], self.on_output,
                                 QOS_REALTIME if self.realtime else QOS_LOCKSTEP, raw=True)
        self.create_subscription(SimulatorStatus, TOPICS['status'], self.on_status, QOS_STATUS)
        self.solver = self.create_client(SolveReadout, TOPICS['solve'])
        if self.realtime:
            self.create_timer(TEACHER_PERIOD, self.send_teacher_batch)

    # -- callbacks
    def on_status(self, msg: SimulatorStatus) -> None:
        self.status = msg
        if msg.state == SimulatorStatus.DONE and self.done_timer is None:
            # every sample has been sent: outputs still missing after 10 s will not come
            self.done_timer = self.create_timer(10.0, self.on_outputs_missing)
        if not self.sent0 and msg.state == SimulatorStatus.WAITING and msg.step == 0 \
                and self.spec.trained:
            self.sent0 = True
            start_when_matched(self, self.pub_teacher, self.min_subscribers,
                               lambda: self.publish_ahead(-1))
        if self.realtime and self.spec.trained and self.next_signal > 0:
            self.on_plant_step(int(msg.step))
        self.try_finish()

    def on_plant_step(self, k: int) -> None:
        """Real time: the simulator's status says it has published sample k."""
        self.plant_step = max(self.plant_step, k)
        if k >= self.solve_trigger and not self.solved and not self.solving:
            self.solving = True
            self.solve(self.solve_step)
        self.publish_ahead(k)

    def on_state(self, data: bytes) -> None:
        if not self.spec.trained:
            return                        # no teacher, no solve: the readout has its weights
        try:
            k = stamp_step(data, self.dt)
        except struct.error:              # too short to hold a header: not a JointState
            k = None
        if k is None or k != self.last_k + 1:     # garbage, a duplicate, a second publisher
            self.refused_samples += 1
            self.get_logger().warn(f'refused sample for step {k} after step {self.last_k} '
                                   f'({self.refused_samples} so far)', throttle_duration_sec=1.0)
            return
        self.last_k = k
        if k == self.solve_trigger and not self.solved and not self.solving:
            self.solving = True
            self.solve(self.solve_step)
        else:
            self.publish_ahead(k)

    def publish_ahead(self, k: int) -> None:
        """The teacher signals are known in advance: keep LEAD steps ahead of sample k, so the
        readout never waits for them; in lockstep the closed loop starts only after the
        solve."""
        if self.realtime:
            self.signal_target = min(k + 1 + LEAD_REALTIME, self.n + self.m - 1)
            if k < 0:                     # the start: the first batch now
                self.send_teacher_batch()
            return
        last = k + 1 + LEAD
        if not self.solved:
            # up to the sample that triggers the solve (solve_steps)
            last = min(last, self.solve_trigger)
        while self.next_signal <= last:
            self.publish_teacher(self.next_signal)
            self.next_signal += 1

    def send_teacher_batch(self) -> None:
        """Real time: the next teacher signals up to the target publish_ahead set, ten per
        TEACHER_PERIOD: as many more as the periods that went by since the last batch, and
        at once up to the plant's step if it has overtaken them (the readout waits for them)."""
        now = time.monotonic()
        due = teacher_batch(None if self.batch_sent_at is None else now - self.batch_sent_at,
                            self.next_signal, self.plant_step)
        self.batch_sent_at = now
        for _ in range(due):
            if self.next_signal > self.signal_target:
                return
            self.publish_teacher(self.next_signal)
            self.next_signal += 1

    def on_output(self, data: bytes) -> None:
        got = self.raw_output.read(data)
        if got is None:
            msg = deserialize_message(data, ReadoutOutput)
            got = (msg.step, np.array(msg.output, dtype=float), msg.refused_messages,
                   msg.closed_loop)
        k, output, refused, closed = int(got[0]), got[1], int(got[2]), bool(got[3])
        self.refused_messages = max(self.refused_messages, refused)
        if k in self.outputs or len(output) != self.spec.n_outputs:
            self.refused_outputs += 1
            self.get_logger().warn(f'refused readout output for step {k} '
                                   f'({self.refused_outputs} so far): '
                                   + ('a second one' if k in self.outputs else
                                      f'{len(output)} values, expected '
                                      f'{self.spec.n_outputs}'), throttle_duration_sec=1.0)
            return
        if self.score_start <= k < self.score_start + self.m:
            self.outputs[k] = output
            if self.spec.closed_loop and not closed:
                self.open_outputs += 1
            self.try_finish()

    def on_outputs_missing(self) -> None:
        if self.realtime and len(self.outputs) > self.outputs_seen:
            # real time: a readout that fell behind the plant is still working through its
            # samples; only one that stops sending is missing
            self.outputs_seen = len(self.outputs)
            return
        why = (' (real time: the readout fell behind the plant and stopped sending; the '
               "simulator's timing file shows the misses, and --real-time-factor below 1 gives "
               'a machine that cannot keep the rate the time)' if self.realtime else '')
        raise OrigamiError(f'task: the simulator is done but {self.m - len(self.outputs)} of '
                           f'{self.m} scored readout outputs never arrived{why}')

    # -- logic
    def try_finish(self) -> None:
        """Scores once every output is in and a simulator status covers the scored span (its
        counts of missed, refused and late commands decide whether the run is valid); a
        status that does not come within 10 s makes the run invalid, not the node hang."""
        if self.finished or len(self.outputs) < self.m:
            return
        if self.status is not None and self.status.step >= self.score_start + self.m:
            self.finish()
        elif self.status_timer is None:
            self.status_timer = self.create_timer(10.0, self.finish)

    def phase(self, j: int) -> int:
        if j >= self.n:
            return TeacherSignal.CLOSED_LOOP
        if j * self.dt < self.washout:
            return TeacherSignal.WASHOUT
        if j * self.dt < self.washout + self.fit:
            return TeacherSignal.TRAINING
        return TeacherSignal.TEST

    def publish_teacher(self, j: int) -> None:
        msg = TeacherSignal()
        msg.header.stamp = stamp((j + 0.5) * self.dt)
        msg.step = j
        msg.phase = self.phase(j)
        if 1 <= j <= min(self.n, len(self.target)):
            msg.teacher = self.target[j - 1].tolist()     # drives step j: the target at t_{j-1}
        if j < len(self.target):
            msg.reference = self.target[j].tolist()       # what output j is scored against
        if self.input is not None and j < len(self.input):
            msg.input = [float(self.input[j])]            # u(t_j), common to all input creases
        self.gate.publish(self.pub_teacher, msg)

    def solve(self, j: int) -> None:
        if not self.solver.wait_for_service(timeout_sec=10.0):
            raise OrigamiError('task: the SolveReadout service of the readout node is not '
                               'available after 10 s')
        req = SolveReadout.Request(washout_s=self.washout, fit_s=self.fit, ridge=self.ridge,
                                   noise=self.noise)
        future = self.solver.call_async(req)
        future.add_done_callback(lambda f: self.on_solved(f, j))

    def on_solved(self, future, j: int) -> None:
        res = future.result()
        if not res.success:
            raise OrigamiError('task: the readout node could not solve the readout: '
                               f'{res.message}')
        self.get_logger().info(f'readout solved: {res.message} (train MSE {list(res.train_mse)})')
        self.solved = True
        if not self.realtime:         # real time: the status paces the signals (on_plant_step)
            self.publish_ahead(j - 1)

    def finish(self) -> None:
        if self.finished:
            return
        if self.status_timer is not None:
            self.destroy_timer(self.status_timer)
        st = self.status
        problems = lockstep_problems(
            None if st is None else LockstepCounts(st.missed_commands, st.refused_commands,
                                                   st.late_commands),
            None if st is None else int(st.step), self.score_start + self.m)
        if self.refused_messages:
            problems.append(f'the readout refused {self.refused_messages} message(s) (sensor '
                            'samples or teacher signals it could not use or that were out of '
                            'sequence)')
        if self.refused_samples:
            problems.append(f'the task node refused {self.refused_samples} sensor sample(s) '
                            '(out of step order: a duplicate or a second publisher)')
        if self.open_outputs:
            problems.append(f'{self.open_outputs} scored readout output(s) did not feed back (in '
                            'real time: the fit outlasted the test span, and the closed loop '
                            'began late)')
        if self.refused_outputs:
            problems.append(f'{self.refused_outputs} readout output(s) refused (a second one '
                            'for a step, or of the wrong length)')
        steps = sorted(self.outputs)
        z = np.stack([self.outputs[k] for k in steps])
        # restored: the end of the failure, in seconds into the scored closed loop
        score = self.spec.score(
            self.target[self.score_start:self.score_start + self.m], z, self.dt,
            pattern=self.pattern, threshold=self.threshold, every=self.every,
            restored=self.fault[0] + self.fault[1] - self.n * self.dt)
        msg = TaskScore()
        msg.header.stamp = stamp((self.n + self.m) * self.dt)
        msg.task = self.task
        msg.mse = score['mse']
        msg.mse_combined = score['mse_combined']
        msg.steps_scored = len(steps)
        msg.final = True
        msg.recovered = bool(score.get('recovered', False))
        # failure: seconds after the restore; stability: the window it stays on the cycle from
        recovery = score.get('recovery_time_s', score.get('recovered_by_s'))
        msg.recovery_time_s = float(np.nan if recovery is None else recovery)
        msg.valid = not problems
        msg.invalid_reason = '; '.join(problems)
        self.pub_score.publish(msg)
        if self.result_file:
            span = slice(self.score_start, self.score_start + self.m)
            np.savez(self.result_file, t=(np.arange(self.n + self.m)[span] + 0.5) * self.dt,
                     target=self.target[span], output=z, mse=np.array(score['mse']))
        score = {'task': self.task, **score, 'steps_scored': len(steps), 'valid': not problems}
        if problems:
            score['invalid'] = problems
        if st is not None:
            score['lockstep'] = LockstepCounts(st.missed_commands, st.refused_commands,
                                               st.late_commands).to_dict()
        if self.spec.kind == 'failure_recovery':
            score['fault_s'] = list(self.fault)
        if self.score_file:
            write_json(self.score_file, score)
        print(json.dumps(score), flush=True)
        for pub in (self.pub_score, self.pub_teacher):   # delivered before the process ends
            pub.wait_for_all_acked(Duration(seconds=10))
        self.finished = True
        if problems:
            raise InvalidRun(f'task {self.task}', problems)


def solve_steps(closed_loop: bool, n_train: int, fit_end: int) -> tuple[int, int]:
    """(solve_step, trigger): the readout is solved before command ``solve_step``; the task
    calls SolveReadout when sample ``trigger`` arrives.

    The simulator publishes sample k to the readout and the task node at once, so when sample k
    reaches the task the readout may not have it yet: only the samples up to k - 1 are certain
    (command k, which produced sample k, followed sample k - 1 at the readout), and with them
    the teacher signals up to k.  The fit window [washout, fit_end) therefore needs
    ``trigger >= fit_end``.  Pattern tasks are solved before the first closed-loop command
    ``n_train`` and trigger on the sample before it (so their fit window ends a step before the
    training: ``washout_s + fit_s <= train_s - dt``); the open-loop emulation is solved right
    after its fit window, and the simulator runs up to that step before the solve."""
    if not closed_loop:
        return fit_end, fit_end
    return n_train, n_train - 1


def main(args=None) -> int:
    return run_node(TaskNode, None, args)


if __name__ == '__main__':
    raise SystemExit(main())
