"""``gait`` node: the crawler's anchoring and its state (docs/CRAWLER.md, docs/NODES.md).

Subscribes to the crease angles (sensor_msgs/JointState, by name), the readout output and the
body pose (geometry_msgs/PoseStamped, odometry).  For every sample k it applies the anchoring
rule with hysteresis (crawler.dynamics.update_anchors: an anchor engages once its bottom row
folds more than ``anchor_band`` beyond the reference, the first sample, and releases once it
unfolds as far below it) and publishes AnchorState k + 1 on gait/anchor_commands, which the
simulator (or the robot's anchor driver) applies to step k + 1, in lockstep as the readout's
commands.  The turning input ``turn`` in [-1, 1] (may be changed while running) sets the grip
strength of the left anchors to 1 - turn and of the right ones to 1 + turn (> 0 turns left).
Every ``state_period`` s it publishes CrawlerState on gait/crawler_state: body position,
heading, forward velocity over the last gait period, distance, gait phase atan2(z1, z2).
With ``command_joints`` (the simulator's) it also reads the feedback commands and counts the
actuated creases' work step by step (crawler.state.ActuatorWorkMeter) for the run's cost of
transport, as run_gait does in process.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from origami_rc_ros.msg import (AnchorState, CrawlerState, ReadoutOutput, SimulatorStatus,
                                TaskScore)

from ..config import DesignConfig
from ..crawler.dynamics import update_anchors
from ..crawler.gait import GAIT_PERIOD, turn_grip
from ..crawler.robot import CrawlerDesign, build_crawler
from ..crawler.state import (ActuatorWorkMeter, BodyTracker, CrawlerStateSample, GaitPhase,
                             locomotion, steady_sample, transport_cost)
from ..errors import MessageRefused
from ..physics.errors import OrigamiError, ParameterError
from .common import (ACK_EVERY, AckGate, QOS_LOCKSTEP, QOS_REALTIME, QOS_STATUS, TOPICS,
                     crease_id, crease_name, declare, declare_dt, run_node, stamp_parts,
                     start_when_matched, write_json, reject_unknown_parameters)
from .raw import JointStateReader, RawLayout, RawMessage, RawPoseStamped, RawReadoutOutput

__all__ = ['GaitNode', 'main']

# samples a CrawlerState waits for its readout output: in lockstep the output of sample k
# is acknowledged (AckGate) before the readout sends command k + ACK_EVERY + 2, so before
# pose k + PHASE_WAIT comes (with a margin); a readout not yet trained sends none
PHASE_WAIT = 2 * ACK_EVERY + 2


class GaitNode(Node):
    def __init__(self) -> None:
        super().__init__('gait')
        self.declare_node_parameters()
        self.build()
        self.wire()

    def declare_node_parameters(self) -> None:
        """Every parameter, checked as at start-up."""
        self.dt = declare_dt(self, DesignConfig().simulation.dt)
        band = declare(self, 'anchor_band', CrawlerDesign().anchor_band,
                       'anchoring hysteresis: engage above +band, release below -band [rad]',
                       read_only=True, float_range=(1e-6, 1.0))
        self.turn_input = declare(
            self, 'turn', 0.0, 'turning input (> 0: left): grip 1 - turn left, 1 + turn right',
            on_set=lambda v: setattr(self, 'turn_input', float(v)), float_range=(-1.0, 1.0))
        self.state_period = declare(self, 'state_period', 0.01,
                                    'sim seconds between CrawlerState messages',
                                    read_only=True, float_range=(1e-3, 10.0))
        self.result_file = declare(self, 'result_file', '',
                                   'write the last crawler state here (.json) at the end',
                                   read_only=True)
        self.min_subscribers = declare(
            self, 'min_subscribers', 0, 'wait for this many anchor-command subscribers before '
            'the first command (e.g. simulator and a recorder)', read_only=True,
            int_range=(0, 1000))
        self.command_joints = [j for j in declare(
            self, 'command_joints', [''], 'the simulator\'s command order, to count the '
            'actuators\' work (cost of transport); empty: not counted', read_only=True) if j]
        self.realtime = declare(self, 'realtime', False, 'the plant runs on the wall clock '
                                '(simulator mode realtime, or hardware): no waiting for '
                                'acknowledgements; lost samples are counted, not waited for',
                                read_only=True)
        self.band = band
        reject_unknown_parameters(self)

    def build(self) -> None:
        """The crawler's anchors and rows, the body tracker, the run's bookkeeping."""
        # the commanded creases are the actuated ones: their stiffness is k_crease_actuated
        self.command_ids = np.array([crease_id(j) for j in self.command_joints], dtype=np.int64)
        design = CrawlerDesign(anchor_band=self.band)
        n_creases = build_crawler(design).model.n_creases
        if len(self.command_ids) and self.command_ids.max() >= n_creases:
            raise ParameterError('command_joints', self.command_joints,
                                 f'creases of the crawler (crease_000 .. '
                                 f'{crease_name(n_creases - 1)})')
        self.crawler = build_crawler(design, actuated=self.command_ids)
        self.names = list(self.crawler.anchor_names)
        self.n_creases = self.crawler.model.n_creases
        used = sorted({int(c) for c in self.crawler.anchor_creases.ravel() if c >= 0})
        self.needed = [crease_name(c) for c in used]
        self.states = JointStateReader(self.dt, self.match_names)   # nodes/raw.py
        self.work_meter: ActuatorWorkMeter | None = None
        if self.command_joints:
            m, ids = self.crawler.model, self.command_ids
            self.work_meter = ActuatorWorkMeter(m.hinge_k[ids] * m.bar_l0[m.hinge_bar[ids]],
                                                m.sheet.rest_angles[ids], steady_sample(
                                                    self.dt, GAIT_PERIOD))
        self.anchored = np.zeros(len(self.names), dtype=np.bool_)
        self.raw_output = RawReadoutOutput(2)
        self.raw_pose = RawPoseStamped('odom')
        self.command_layout: RawLayout | None = None     # the readout's, once seen
        n = len(self.names)
        self.raw_anchor = RawMessage(AnchorState(segment=self.names, anchored=[False] * n,
                                                 crease_angle=[0.0] * n,
                                                 grip_strength=[1.0] * n),
                                     ['crease_angle', 'grip_strength'], bools=['anchored'])
        self.ref: np.ndarray | None = None
        self.row_angles = np.full(len(self.names), math.nan)
        c = self.crawler.anchor_creases           # -1 padded: masked out of the row means
        self.row_creases, self.row_mask = np.maximum(c, 0), (c >= 0).astype(float)
        self.row_count = self.row_mask.sum(axis=1)
        self.tracker = BodyTracker(GAIT_PERIOD)
        # CrawlerState k carries the phase of readout output k: the states wait for their
        # output (it comes on another topic, after command k + 1), at most PHASE_WAIT samples
        self.phase = GaitPhase()
        self.phases: dict[int, tuple[float, float]] = {}     # state step -> (phase, cycles)
        self.pending_states: deque[CrawlerState] = deque()
        self.last_output_k = -1
        self.last_state_k = -1
        self.first: CrawlerStateSample | None = None
        self.last: CrawlerStateSample | None = None
        # the locomotion figures (crawler.state.locomotion, as in process): the pose at the
        # steady sample and the anchors' grip counts, over the whole run and after it
        self.k_steady = steady_sample(self.dt, GAIT_PERIOD)
        self.steady: CrawlerStateSample | None = None
        self.duty_all = np.zeros(len(self.names))
        self.duty_steady = np.zeros(len(self.names))
        self.duty_samples = [0, 0]
        self.state_steps = max(1, int(round(self.state_period / self.dt)))
        self.next_command = 0
        self.last_k = -1
        self.last_pose_k = -1
        self.final_step: int | None = None   # the last sample of the run (from the final score)
        self.started = False
        self.finished = False          # set when the run is done: the spin loop ends
        self.refused = 0               # messages refused
        self.armed = False

    def wire(self) -> None:
        """Publishers and subscriptions."""
        self.pub_anchor = self.create_publisher(AnchorState, TOPICS['anchor_commands'],
                                                QOS_LOCKSTEP)
        self.pub_state = self.create_publisher(CrawlerState, TOPICS['crawler_state'], QOS_LOCKSTEP)
        self.gate = AckGate(self, every=0 if self.realtime else ACK_EVERY)
        samples = QOS_REALTIME if self.realtime else QOS_LOCKSTEP
        self.create_subscription(JointState, TOPICS['joint_states'], self.on_state, samples,
                                 raw=True)
        # outputs, poses and commands come every step: read from their bytes (nodes/raw.py)
        self.create_subscription(ReadoutOutput, TOPICS['readout'], self.on_output, QOS_LOCKSTEP,
                                 raw=True)
        self.create_subscription(PoseStamped, TOPICS['body_pose'], self.on_pose, samples,
                                 raw=True)
        self.create_subscription(SimulatorStatus, TOPICS['status'], self.on_status, QOS_STATUS)
        self.create_subscription(TaskScore, TOPICS['score'], self.on_score, QOS_STATUS)
        if self.work_meter is not None:
            self.create_subscription(Float64MultiArray, TOPICS['commands'], self.on_command,
                                     QOS_LOCKSTEP, raw=True)
        self.get_logger().info(f'{len(self.names)} anchors, band {self.band} rad, turn '
                               f'{self.turn_input:+g}')

    # -- callbacks (thin)
    def on_status(self, msg: SimulatorStatus) -> None:
        if not self.armed and msg.state == SimulatorStatus.WAITING and msg.step == 0:
            self.armed = True
            start_when_matched(self, self.pub_anchor, self.min_subscribers, self.start)

    def start(self) -> None:
        self.started = True
        self.try_command()

    def on_score(self, msg: TaskScore) -> None:
        if msg.final and self.final_step is None:
            # the score is stamped at the end of the run, (last sample + 1) dt; the body pose
            # of the last sample can still be on its way (another topic, another publisher)
            end = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            self.final_step = int(round(end / self.dt)) - 1
            self.create_timer(10.0, self.on_pose_missing)
            self.maybe_finish()

    def maybe_finish(self) -> None:
        if self.finished or self.final_step is None or self.last_pose_k < self.final_step:
            return
        if self.work_meter is not None and self.work_meter.done <= self.final_step:
            return                           # a command still on its way (another topic)
        if 0 <= self.last_output_k < self.final_step and not self.realtime:
            return                           # an output still on its way (another topic)
        self.publish_states(flush=True)
        if self.result_file and self.last is not None:
            write_result(self.result_file, self.first, self.last, self.final_step + 1,
                         self.locomotion(),
                         self.refused)
        for pub in (self.pub_anchor, self.pub_state):
            pub.wait_for_all_acked(Duration(seconds=10))
        self.finished = True

    def locomotion(self) -> dict:
        """crawler.state.locomotion from the first, steady and last poses, as run_gait."""
        first, last = self.first, self.last
        long_run = self.steady is not None and self.final_step > self.k_steady
        steady = self.steady if long_run else first
        k0 = self.k_steady if long_run else 0
        duty, n = ((self.duty_steady, self.duty_samples[1]) if long_run
                   else (self.duty_all, self.duty_samples[0]))
        figures = locomotion((first.x, first.y, first.heading), (steady.x, steady.y),
                             (last.x, last.y, last.heading), (self.final_step - k0) * self.dt,
                             GAIT_PERIOD, (duty / max(n, 1)).tolist())
        if self.work_meter is not None:
            figures.update(transport_cost(*self.work_meter.work(self.final_step + 1), figures,
                                          float(self.crawler.model.mass.sum())))
        return figures

    def on_pose_missing(self) -> None:
        if not self.finished:
            counted = ('' if self.work_meter is None else
                       f', steps with command and sample: {self.work_meter.done}')
            raise OrigamiError(f'gait: the final score came, but the body pose, the command '
                               f'or the readout output of the last step {self.final_step} did '
                               f'not within 10 s (last pose: {self.last_pose_k}, last output: '
                               f'{self.last_output_k}{counted})')

    def on_state(self, data: bytes) -> None:
        try:
            k, position = self.states.read_next(data, self.last_k, allow_gaps=self.realtime)
        except MessageRefused as exc:
            self.refuse(str(exc))
            return
        if k > self.last_k + 1:          # real time: samples lost, the run is not the one asked
            self.refuse(f'joint_states: {k - self.last_k - 1} sample(s) lost before step {k}')
        phi = np.zeros(self.n_creases)
        phi[self.states.selected] = position      # the crease ids of this message's names
        if self.ref is None:                 # the robot at rest: the anchors' reference
            self.ref = phi.copy()
        update_anchors(phi, self.ref, self.crawler.anchor_creases, self.band, self.anchored)
        self.duty_all += self.anchored
        self.duty_samples[0] += 1
        if k >= self.k_steady:
            self.duty_steady += self.anchored
            self.duty_samples[1] += 1
        self.row_angles = (phi[self.row_creases] * self.row_mask).sum(axis=1) / self.row_count
        self.last_k = k
        if self.work_meter is not None:
            self.work_meter.sample(k, phi[self.command_ids])
        self.try_command()

    def on_command(self, data: bytes) -> None:
        layout = self.command_layout
        if layout is not None and layout.matches(data):
            values = layout.read(data, 'data')
        else:
            msg = deserialize_message(data, Float64MultiArray)
            values = np.asarray(msg.data, dtype=float)
            if layout is None and len(values):
                self.command_layout = RawLayout(msg, ['data'], stamp=False, sample=data)
        try:
            self.work_meter.command(values)
        except ParameterError as exc:
            self.refuse(f'command {self.work_meter.n_commands}: {exc}')
            return
        self.maybe_finish()

    def on_output(self, data: bytes) -> None:
        got = self.raw_output.read(data)
        if got is None:
            msg = deserialize_message(data, ReadoutOutput)
            k, z = int(msg.step), msg.output
        else:
            k, z = int(got[0]), got[1]
        if len(z) < 2 or k <= self.last_output_k:
            self.refuse(f'readout output for step {k}: {len(z)} output(s), the last step '
                        f'{self.last_output_k}')
            return
        phase = self.phase.update(float(z[0]), float(z[1]))
        self.last_output_k = k
        if k % self.state_steps == 0 and k > self.last_state_k:
            self.phases[k] = phase
        self.publish_states()
        self.maybe_finish()

    def on_pose(self, data: bytes) -> None:
        got = self.raw_pose.read(data)
        if got is None:
            msg = deserialize_message(data, PoseStamped)
            p, q = msg.pose.position, msg.pose.orientation
            sec_ns = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            pose = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        else:
            sec_ns, pose = got
        # the sample's step from its stamp (k + 1/2) dt
        k = int(round((sec_ns[0] + sec_ns[1] * 1e-9) / self.dt - 0.5))
        sample = self.tracker.update((k + 0.5) * self.dt, pose[0], pose[1],
                                     2 * math.atan2(pose[5], pose[6]))
        self.first = self.first or sample
        if k == self.k_steady:
            self.steady = sample
        self.last = sample
        self.last_pose_k = k
        if k % self.state_steps == 0:
            out = CrawlerState()
            out.header.stamp.sec, out.header.stamp.nanosec = sec_ns
            out.header.frame_id = 'odom'
            out.step = int(k)
            out.x, out.y, out.heading = sample.x, sample.y, sample.heading
            out.forward_velocity = sample.forward_velocity
            out.distance = sample.distance
            out.anchored = self.anchored.tolist()
            self.pending_states.append(out)
            self.publish_states()
        self.maybe_finish()

    def publish_states(self, flush: bool = False) -> None:
        """The waiting CrawlerStates, in order, each once its readout output is in (NaN phase
        when none came within PHASE_WAIT samples: a readout not yet trained, or at the end)."""
        while self.pending_states:
            out = self.pending_states[0]
            got = self.phases.pop(out.step, None)
            if got is None and not flush and self.last_output_k < out.step \
                    and self.last_pose_k < out.step + PHASE_WAIT:
                return                                   # its output may still come
            out.gait_phase, out.cycles = got if got is not None else (math.nan, math.nan)
            for k in [k for k in self.phases if k < out.step]:    # of poses that never came
                del self.phases[k]
            self.pending_states.popleft()
            self.last_state_k = out.step
            self.gate.publish(self.pub_state, out)

    # -- logic
    def refuse(self, why: str) -> None:
        """A message the gait cannot use: warned, counted (the result file's
        ``refused_messages``: bringup marks the run invalid), never the end of the node."""
        self.refused += 1
        self.get_logger().warn(f'refused message ({self.refused} so far): {why}',
                               throttle_duration_sec=1.0)

    def match_names(self, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """The positions in a message with these names that hold creases of the crawler, and
        their crease ids (JointStateReader keeps both per set of names)."""
        pos = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.needed if n not in pos]
        if missing:
            raise ParameterError('joint_states.name', missing[:5],
                                 'every crease next to an anchor')
        crease = [(i, crease_id(n)) for n, i in pos.items() if n.startswith('crease_')]
        crease = [(i, c) for i, c in crease if c < self.n_creases]
        return (np.array([c[0] for c in crease], dtype=np.int64),
                np.array([c[1] for c in crease], dtype=np.int64))

    def try_command(self) -> None:
        """Anchor command k + 1 once sample k is in (command 0 at the start)."""
        while self.started and (self.next_command == 0 or self.last_k >= self.next_command - 1):
            # stamped with the step it drives; from the CDR template (nodes/raw.py)
            self.gate.publish(self.pub_anchor, self.raw_anchor.serialize(
                stamp_parts(self.next_command * self.dt), anchored=self.anchored,
                crease_angle=self.row_angles,
                grip_strength=turn_grip(self.crawler.anchor_side, self.turn_input)))
            self.next_command += 1


def write_result(path: str, first: CrawlerStateSample, last: CrawlerStateSample,
                 steps: int, figures: dict, refused: int = 0) -> None:
    """The run's crawler figures as JSON (``figures``: crawler.state.locomotion)."""
    from dataclasses import asdict
    out = {'steps': steps, 'first': asdict(first), 'last': asdict(last), **figures,
           'refused_messages': refused}
    write_json(path, out, indent=2)


def main(args=None) -> int:
    return run_node(GaitNode, None, args)


if __name__ == '__main__':
    raise SystemExit(main())
