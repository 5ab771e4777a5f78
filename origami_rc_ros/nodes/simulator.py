"""``simulator`` node: owns the origami physics and /clock.

Publishes the sensor creases as sensor_msgs/JointState (name = crease_NNN, position = fold
angle [rad], velocity = rate [rad/s], stamped with the sample's sim time) after every step,
takes std_msgs/Float64MultiArray commands on crease_position_controller/commands (absolute
rest angles [rad] in the order of the read-only parameter ``command_joints``: the
forward_command_controller convention), publishes /clock, a latched SimulatorStatus and a
MarkerArray of the sheet at a low rate.

Lockstep (default): step k runs only once the command for step k has arrived.  Which command
that is, the DDS publication sequence number says (nodes/lockstep.py): the readout's k-th
sample after its first; duplicates, commands for other steps and a second publisher's are
refused and counted (SimulatorStatus.refused_commands, late_commands).  While a command source
(``command_sources``) is alive the simulator waits for it however long it takes; only once none
is (or the command was lost) does the ``missing_command_policy`` apply after
``command_timeout`` s: ``hold`` (keep the last command) or ``zero`` (no actuation: rest angles
back to phi0, as in the paper's failure test), counted as missed.  A run with a missed, refused
or late command is marked invalid by the task node.  The status goes out on every change and
once a second (ten times a second in ``realtime``, where it paces the task node).  ``free``:
steps on the wall clock at ``real_time_factor`` x real time from the start, with the newest
command (a sheet to watch or record).  ``realtime``: the stand-in for a robot (docs/NODES.md,
"Real time"): it waits at step 0 for the first command, then steps on the wall clock whatever
the controller does, with the newest command (zero-order hold), and measures every step's
deadline and the loop's latency (nodes/realtime.py; ``timing_file``).

Fault injection (the paper's failure test): for ``fault_duration_s`` s of sim time from
``fault_start_s`` on, commands are dropped (rest angles phi0: no actuation) and every sensor
crease reads 0, as a failed sheet would; lockstep still waits for each command, so the step
count of the run is unchanged.  SimulatorStatus.fault_active reports it.

``robot: crawler``: the earthworm-like crawler of docs/CRAWLER.md (two 3x9 strips on the
ground) instead of the sheet; it settles on the ground for 1 s before step 0.  Step k then
also waits for the k-th AnchorState on gait/anchor_commands (the gait node's decision: which
anchors are engaged, and their grip strength), applied as the feedback commands are; a
missing one is held (``hold``) or releases every anchor (``zero``).  The body pose (centroid
and heading after step k, stamped with sample k's time) goes out on crawler/body_pose.  The
crawler publishes no crease rates (JointState.velocity empty).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.experimental import EventsExecutor
from geometry_msgs.msg import Point, PoseStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from origami_rc_ros.msg import AnchorState, SimulatorStatus

from ..config import load_config
from ..errors import MessageRefused
from ..physics.errors import ParameterError, SimulationDiverged
from ..crawler.robot import ANCHORS
from ..plants import PLANTS, make_plant
from .common import (ACK_EVERY, AckGate, QOS_CLOCK, QOS_LOCKSTEP, QOS_MARKERS, QOS_REALTIME,
                     QOS_STATUS, TOPICS,
                     ReaderWaitSet, SequencedReader, crease_id, crease_name, declare, declare_dt,
                     run_node, stamp, stamp_parts, wait_for_subscribers, write_json,
                     reject_unknown_parameters)
from .lockstep import MAX_COMMAND_DEVIATION, CommandSequence, check_command
from .raw import RawLayout, RawMessage, RawPoseStamped, clock_bytes
from .realtime import DeadlineMeter

__all__ = ['SimulatorNode', 'main', 'check_command', 'check_anchor_command', 'fault_window']


def check_anchor_command(msg: AnchorState, names: tuple[str, ...]) -> str | None:
    """Why an anchor command is rejected, or None (pure: tested without ROS)."""
    if list(msg.segment) != list(names):
        return f'anchor command segments {list(msg.segment)[:3]}..., expected {list(names)}'
    if len(msg.anchored) != len(names):
        return f'anchor command has {len(msg.anchored)} anchored values, expected {len(names)}'
    g = np.asarray(msg.grip_strength, dtype=float)
    if g.size not in (0, len(names)):
        return f'anchor command has {g.size} grip strengths, expected 0 or {len(names)}'
    return check_grip(g)


def check_grip(g: np.ndarray) -> str | None:
    if g.size and not (np.all(np.isfinite(g)) and np.all((g >= 0) & (g <= 2))):
        return 'anchor grip strength outside [0, 2]'
    return None


STATE_NAMES = {SimulatorStatus.WAITING: 'waiting', SimulatorStatus.RUNNING: 'running',
               SimulatorStatus.DIVERGED: 'diverged', SimulatorStatus.DONE: 'done'}


def fault_window(start_s: float, duration_s: float, dt: float) -> tuple[int, int]:
    """Steps [first, end) of an injected failure (empty when duration_s is 0)."""
    first = int(round(start_s / dt))
    return (first, first + int(round(duration_s / dt))) if duration_s > 0 else (0, 0)


class SimulatorNode(Node):
    def __init__(self) -> None:
        super().__init__('simulator')
        self.declare_node_parameters()
        self.build()
        self.wire()

    def declare_node_parameters(self) -> None:
        """Every parameter, checked as at start-up; the plant's crease pattern (the sensor
        and command creases are checked against it)."""
        design_file = declare(self, 'design_file', '',
                              'design YAML (empty: the paper base design)', read_only=True)
        self.robot = declare(self, 'robot', 'sheet', 'sheet (the design file\'s) or crawler '
                             '(docs/CRAWLER.md)', read_only=True, choices=PLANTS)
        if self.robot == 'crawler' and design_file:
            raise ParameterError('design_file', design_file, "'' with robot = crawler")
        self.anchors = declare(self, 'anchors', 'paper', 'crawler: paper (kinematic anchors) or '
                               'grip (a viscous grip of the bottom rows), docs/CRAWLER.md',
                               read_only=True, choices=tuple(ANCHORS))
        self.friction = declare(self, 'friction', 0.0, 'crawler: Coulomb friction coefficient '
                                'of the ground', read_only=True, float_range=(0.0, 2.0))
        if self.robot != 'crawler' and (self.anchors != 'paper' or self.friction):
            raise ParameterError('anchors' if self.anchors != 'paper' else 'friction',
                                 self.anchors if self.anchors != 'paper' else self.friction,
                                 'the defaults (paper, 0.0) with robot = sheet')
        cfg = load_config(design_file or None)
        self.dt = declare_dt(self, cfg.simulation.dt)
        self.mode = declare(self, 'mode', 'lockstep', 'lockstep | free | realtime',
                            read_only=True, choices=('lockstep', 'free', 'realtime'))
        self.rtf = declare(self, 'real_time_factor', 1.0, 'free, realtime: sim seconds per wall '
                           'second', read_only=True, float_range=(1e-3, 1000.0))
        self.progress_file = declare(self, 'progress_file', '', 'write the step, sim time and '
                                     'state here (.json) once a second (a supervisor\'s '
                                     'progress line)', read_only=True)
        self.timing_file = declare(self, 'timing_file', '', 'realtime: write the deadline and '
                                   'latency summary here (.json) at the end', read_only=True)
        names = declare(self, 'timing_phase_names', ['run'], 'realtime: the timing summary\'s '
                        'phases', read_only=True)
        firsts = declare(self, 'timing_phase_steps', [0], 'realtime: the first step of each '
                         'timing phase (from 0, ascending)', read_only=True,
                         check=lambda v: list(v)[:1] == [0] and all(
                             int(a) < int(b) for a, b in zip(v, list(v)[1:])))
        if len(names) != len(firsts):
            raise ParameterError('timing_phase_steps', list(firsts),
                                 f'{len(names)} first steps, one per timing_phase_names entry')
        self.timing_phases = [(str(n), int(k)) for n, k in zip(names, firsts)]
        self.timeout = declare(self, 'command_timeout', 1.0,
                               'lockstep: wall seconds to wait for a command',
                               on_set=lambda v: setattr(self, 'timeout', v),
                               float_range=(1e-4, 60.0))
        self.start_timeout = declare(
            self, 'start_timeout', 120.0, 'lockstep: wall seconds to wait for the first command '
            '(the readout\'s imports, compilation and discovery on a loaded machine)',
            read_only=True, float_range=(1e-4, 3600.0))
        self.command_sources = [s for s in declare(
            self, 'command_sources', ['readout', 'gait'], 'lockstep: nodes whose command '
            'publishers, while matched, are waited for beyond command_timeout (a busy readout '
            'is slow, not gone); [\'\']: never', read_only=True) if s]
        self.policy = declare(self, 'missing_command_policy', 'hold',
                              'hold: keep the last command; zero: rest angles back to phi0',
                              on_set=self.set_policy, choices=('hold', 'zero'))
        self.max_deviation = declare(
            self, 'max_command_deviation', MAX_COMMAND_DEVIATION, 'largest move of a '
            'commanded rest angle from its design value [rad]; a command beyond it is refused',
            read_only=True, float_range=(0.0, np.pi))
        self.max_steps = declare(self, 'max_steps', 0, 'stop after this many steps (0: never)',
                                 read_only=True, int_range=(0, 2**62))
        self.min_subscribers = declare(
            self, 'min_subscribers', 0, 'wait for this many joint_states subscribers before '
            'step 0 (e.g. a recorder, so that it misses nothing)', read_only=True,
            int_range=(0, 1000))
        self.status_linger = declare(
            self, 'status_linger', 10.0, 'after a divergence: wall seconds the node waits for a '
            'status reader to receive it before exiting',
            on_set=lambda v: setattr(self, 'status_linger', v), float_range=(0.0, 600.0))
        self.marker_period = declare(self, 'marker_period', 0.1,
                                     'sim seconds between markers (0: off)',
                                     on_set=lambda v: setattr(self, 'marker_period', v),
                                     float_range=(0.0, 1e6))
        fault_start = declare(self, 'fault_start_s', 0.0,
                              'sim time at which the sensor and actuator failure starts [s]',
                              read_only=True, float_range=(0.0, 1e9))
        fault_duration = declare(self, 'fault_duration_s', 0.0,
                                 'length of the failure [s] (0: no failure)', read_only=True,
                                 float_range=(0.0, 1e9))
        self.fault_steps = fault_window(fault_start, fault_duration, self.dt)
        self.plant = make_plant(self.robot, cfg, self.dt, self.anchors, self.friction)
        n = self.plant.sheet.n_creases
        sensors = declare(self, 'sensor_creases', [crease_name(k) for k in range(n)],
                          'published crease names (crease_NNN)', read_only=True,
                          check=lambda v: len(v) > 0, allowed='a non-empty list of crease names')
        joints = declare(self, 'command_joints', [''],
                         'actuated creases, in command order (forward_command_controller joints)',
                         read_only=True)
        joints = [j for j in joints if j]
        self.sensor_ids = np.array([crease_id(s) for s in sensors], dtype=np.int64)
        self.command_ids = np.array([crease_id(j) for j in joints], dtype=np.int64)
        for name, ids in (('sensor_creases', self.sensor_ids),
                          ('command_joints', self.command_ids)):
            if ids.size and (ids.min() < 0 or ids.max() >= n or len(set(ids)) != len(ids)):
                raise ParameterError(name, [crease_name(k) for k in ids],
                                     f'distinct creases crease_000 .. {crease_name(n - 1)}')
        reject_unknown_parameters(self)

    def build(self) -> None:
        """The plant at rest, and the run's bookkeeping."""
        self.plant.prepare(self.command_ids)
        self.model, self.state = self.plant.model, self.plant.state
        self.anchor_names = self.plant.anchor_names
        self.sensor_names = [crease_name(k) for k in self.sensor_ids]
        # the samples go out as pre-serialized CDR (nodes/raw.py): only stamp and values change
        n_s = len(self.sensor_ids)
        self.raw_states = RawMessage(JointState(name=self.sensor_names, position=[0.0] * n_s,
                                                velocity=[0.0] * n_s if self.plant.has_rates
                                                else []), ['position', 'velocity'])
        self.zeros = np.zeros(n_s)
        self.command_layout: RawLayout | None = None   # the command writer's, once seen
        self.anchor_layout: RawLayout | None = None    # the gait node's, once seen
        self.raw_pose = RawPoseStamped('odom')
        self.phi0 = self.plant.sheet.rest_angles[self.command_ids].copy()
        self.pending: deque = deque()
        self.pending_anchors: deque = deque()
        self.sequence = CommandSequence()          # which command drives which step
        self.anchor_sequence = CommandSequence()   # the anchor commands' (by their stamp)
        self.missed = 0
        self.rejected = 0
        self.status_wall = 0.0         # wall time of the last status
        self.progress_wall = -1.0      # and of the last progress file
        self.spin_wall = 0.0           # and of the last turn of the executor (lockstep)
        # realtime: which command (its step index) drives the plant, and the deadlines
        self.realtime = self.mode == 'realtime'
        self.seq0: int | None = None
        self.newest = -1                # index of the newest command taken (realtime)
        self.newest_anchor = -1
        # per-step arrays, used in realtime only (lockstep and free keep one slot)
        capacity = max(self.max_steps, 1) if self.realtime else 1
        self.meter = DeadlineMeter(self.dt / self.rtf, capacity)
        self.anchor_meter = DeadlineMeter(self.dt / self.rtf, capacity)
        self.last_warning: dict[str, float] = {}
        self.status_state = SimulatorStatus.WAITING
        self.status_message = ''
        self.fault_active = False

    def wire(self) -> None:
        """Publishers, subscriptions and the free-running timer; the first status."""
        qos_samples = QOS_REALTIME if self.realtime else QOS_LOCKSTEP
        self.pub_states = self.create_publisher(JointState, TOPICS['joint_states'], qos_samples)
        self.gate = AckGate(self, every=ACK_EVERY if self.mode == 'lockstep' else 0)
        self.pub_clock = self.create_publisher(Clock, '/clock', QOS_CLOCK)
        self.pub_status = self.create_publisher(SimulatorStatus, TOPICS['status'], QOS_STATUS)
        self.pub_markers = self.create_publisher(MarkerArray, TOPICS['markers'], QOS_MARKERS)
        # commands are read with their DDS sequence numbers (common.SequencedReader)
        self.command_reader = SequencedReader(self, Float64MultiArray, TOPICS['commands'],
                                              QOS_LOCKSTEP)
        readers = [self.command_reader]
        self.pub_pose = None
        self.anchor_reader = None
        if self.anchor_names:
            self.pub_pose = self.create_publisher(PoseStamped, TOPICS['body_pose'], qos_samples)
            self.anchor_reader = SequencedReader(self, AnchorState, TOPICS['anchor_commands'],
                                                 QOS_LOCKSTEP)
            readers.append(self.anchor_reader)
        self.command_wait = ReaderWaitSet(self, readers)
        self.publish_status()
        self.get_logger().info(
            f'{self.plant.description}, {len(self.sensor_ids)} sensor creases, '
            f'{len(self.command_ids)} commanded creases, dt = {self.dt} s, {self.mode} mode, '
            f'missing commands: {self.policy}')

    # -- commands
    def take_commands(self) -> None:
        """Every command (and anchor command) that has arrived, checked and queued."""
        for data, seq in self.command_reader.take():
            self.on_command(data, seq)
        if self.anchor_reader is not None:
            for data, _ in self.anchor_reader.take():
                self.on_anchor_bytes(data)

    def on_command(self, data: bytes, seq: int) -> None:
        values = self.read_command(data)
        why = check_command(values, len(self.command_ids), self.phi0, self.max_deviation)
        if why is None and self.mode == 'lockstep':
            why = self.sequence.offer(seq, self.state.step + len(self.pending))
            if why is not None:
                why = self.sequence_refusal(why, seq - self.sequence.seq0, TOPICS['commands'])
        if why is None and self.realtime:
            # one command per sample: the writer's sample seq0 + k is the command for step k
            self.seq0 = seq if self.seq0 is None else self.seq0
            k = seq - self.seq0
            if k <= self.newest:
                why = f'command for step {k} after the one for step {self.newest}'
            else:
                self.newest = k
                self.meter.command_arrived(k, time.monotonic())
        if why is not None:
            self.refuse(why)
            return
        self.pending.append(values)

    def sequence_refusal(self, why: str, k: int, topic: str) -> str:
        """The warning for a command out of sequence: the step it was for, and who publishes
        on the topic (a second publisher is the usual cause)."""
        pubs = sorted(i.node_name for i in self.get_publishers_info_by_topic(topic))
        return (f'{why} command for step {k} while waiting for step {self.state.step} '
                f'(publishers on {topic}: {", ".join(pubs) or "none"})')

    def refuse(self, why: str) -> None:
        self.rejected += 1
        kind = why.split(' ')[1] if ' ' in why else why   # throttle each kind on its own
        now = time.monotonic()
        if now - self.last_warning.get(kind, -1e9) >= 1.0:
            self.last_warning[kind] = now
            self.get_logger().warn(f'refused command ({self.rejected} so far): {why}')

    def read_command(self, data: bytes) -> np.ndarray:
        """The command's rest angles: through the writer's CDR layout once one valid
        command has shown it (nodes/raw.py), else through the typed message."""
        layout = self.command_layout
        if layout is not None and layout.matches(data):
            return layout.read(data, 'data')
        msg = deserialize_message(data, Float64MultiArray)
        values = np.array(msg.data, dtype=float)
        if layout is None and len(values) and check_command(
                values, len(self.command_ids), self.phi0, self.max_deviation) is None:
            self.command_layout = RawLayout(msg, ['data'], stamp=False, sample=data)
        return values

    def on_anchor_bytes(self, data: bytes) -> None:
        """An anchor command: through the gait node's CDR layout once one valid command has
        shown it (nodes/raw.py), else through the typed message."""
        layout = self.anchor_layout
        if layout is not None and layout.matches(data):
            try:
                anchored = layout.read_bools(data, 'anchored')
            except MessageRefused as exc:
                self.refuse(str(exc))
                return
            grip = layout.read(data, 'grip_strength')
            self.on_anchor_command(layout.read_stamp(data), anchored, grip, check_grip(grip))
            return
        try:
            msg = deserialize_message(data, AnchorState)
        except Exception as exc:      # noqa: BLE001 - whatever the bytes were, they are refused
            self.refuse(f'anchor command undecodable ({exc.__class__.__name__})')
            return
        why = check_anchor_command(msg, self.anchor_names)
        n = len(self.anchor_names)
        if why is None and layout is None and len(msg.grip_strength) == n \
                and len(msg.crease_angle) == n:
            self.anchor_layout = RawLayout(msg, ['crease_angle', 'grip_strength'],
                                           sample=data, bools=['anchored'])
        g = np.asarray(msg.grip_strength, dtype=float)
        self.on_anchor_command(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                               np.array(msg.anchored, dtype=np.bool_), g, why)

    def on_anchor_command(self, t: float, anchored: np.ndarray, g: np.ndarray,
                          why: str | None) -> None:
        if why is None and self.mode == 'lockstep':
            # the gait node stamps an anchor command with the time of the step it drives
            k = int(round(t / self.dt))
            why = self.anchor_sequence.offer(k, self.state.step + len(self.pending_anchors))
            if why is not None:
                why = 'anchor ' + self.sequence_refusal(why, k - self.anchor_sequence.seq0,
                                                        TOPICS['anchor_commands'])
        if why is not None:
            self.refuse(why)
            return
        if self.realtime:
            k = int(round(t / self.dt))
            if k <= self.newest_anchor:
                self.refuse(f'anchor command for step {k} after the one for step '
                            f'{self.newest_anchor}')
                return
            self.newest_anchor = k
            self.anchor_meter.command_arrived(k, time.monotonic())
        self.pending_anchors.append((anchored, g if g.size else np.ones(len(self.anchor_names))))

    def ready(self) -> bool:
        """Everything step k waits for has arrived (lockstep)."""
        return bool(self.pending) and (not self.anchor_names or bool(self.pending_anchors))

    def apply_anchor_command(self) -> None:
        if self.pending_anchors:
            self.plant.set_anchors(*self.pending_anchors.popleft())
            return
        self.missed += 1
        self.anchor_sequence.miss(self.state.step)
        if self.policy == 'zero':
            self.plant.release_anchors()
        self.get_logger().warn(f'no anchor command for step {self.state.step}: {self.policy}',
                               throttle_duration_sec=1.0)
        self.publish_status()

    # -- stepping
    def update_fault(self) -> bool:
        """Whether the next step is inside the injected failure (reported on change)."""
        fault = self.fault_steps[0] <= self.state.step < self.fault_steps[1]
        if fault != self.fault_active:
            self.fault_active = fault
            self.get_logger().info(f'step {self.state.step}: sensor and actuator failure '
                                   + ('starts' if fault else 'ends'))
            self.publish_status()
        if fault:
            if self.pending:                    # dropped: the failed sheet does not actuate
                self.pending.popleft()
            self.model.rest_angles[self.command_ids] = self.phi0
        return fault

    def apply_next_command(self, have_command: bool) -> None:
        if self.update_fault():
            return
        if have_command:
            self.model.rest_angles[self.command_ids] = self.pending.popleft()
            return
        self.missed += 1
        self.sequence.miss(self.state.step)
        if self.policy == 'zero':
            self.model.rest_angles[self.command_ids] = self.phi0
        self.get_logger().warn(f'no command for step {self.state.step}: {self.policy} '
                               f'({self.missed} missed)', throttle_duration_sec=1.0)
        self.publish_status()

    def step_and_publish(self) -> None:
        try:
            phi, rate = self.plant.step()
        except SimulationDiverged as exc:
            self.status_state = SimulatorStatus.DIVERGED
            self.status_message = str(exc)
            self.publish_status()
            self.hold_status()
            raise
        k = self.state.step - 1
        t_sample = (k + 0.5) * self.dt
        if self.fault_active:             # failed sensors read 0
            data = self.raw_states.serialize(stamp_parts(t_sample), position=self.zeros,
                                             velocity=self.zeros if rate is not None else ())
        else:
            data = self.raw_states.serialize(
                stamp_parts(t_sample), position=phi[self.sensor_ids],
                velocity=rate[self.sensor_ids] if rate is not None else ())
        self.gate.publish(self.pub_states, data)
        if self.realtime:
            now = time.monotonic()
            self.meter.sample_published(k, now)
            self.anchor_meter.sample_published(k, now)
        if self.pub_pose is not None:
            self.gate.publish(self.pub_pose, self.body_pose(t_sample))
        self.pub_clock.publish(clock_bytes(*stamp_parts(self.state.t)))
        if self.marker_period > 0 and k % max(1, int(round(self.marker_period / self.dt))) == 0 \
                and self.pub_markers.get_subscription_count() > 0:
            # built only for a reader (RViz, a recorder): several ms a time in Python
            self.pub_markers.publish(self.markers())

    def run_lockstep(self) -> None:
        # one executor for the whole run: rclpy.spin_once(node) adds the node to the global
        # executor and removes it again on every call, which rebuilds the wait set each time
        # and halved the lockstep rate (docs/BENCHMARKS.md, "Executors")
        self.loop_executor = EventsExecutor(context=self.context)
        self.loop_executor.add_node(self)
        wait_for_subscribers(self, self.pub_states, self.min_subscribers,
                             self.loop_executor)
        self.status_state = SimulatorStatus.WAITING
        self.publish_status()
        while rclpy.ok() and (self.max_steps == 0 or self.state.step < self.max_steps):
            if time.monotonic() - self.status_wall >= 1.0:
                self.publish_status()
            self.take_commands()
            self.wait_for_command()
            if not rclpy.ok():      # Ctrl-C while waiting: the events executor just returns
                break
            self.apply_next_command(bool(self.pending))
            if self.anchor_names:
                self.apply_anchor_command()
            if self.status_state != SimulatorStatus.RUNNING:
                self.status_state = SimulatorStatus.RUNNING
                self.publish_status()
            self.step_and_publish()
        self.finish()

    def wait_for_command(self) -> None:
        """Spins until step k's command (and anchor command) is in.  Past the timeout (the
        first command: start_timeout) the missing-command policy applies only once no command
        source is alive: a readout still solving on a busy machine is waited for, since a held
        command would silently change the run."""
        k = self.state.step
        limit = self.start_timeout if k == 0 else self.timeout
        start = time.monotonic()
        ahead = self.ahead_count()
        while True:
            now = time.monotonic()
            if now - self.spin_wall >= 0.05:      # the executor's other work: parameters
                self.spin_wall = now
                self.loop_executor.spin_once(timeout_sec=0.0)
            if self.ready() or not rclpy.ok():
                return
            waited = now - start
            if waited >= limit:
                alive = self.live_sources()
                # a command for a later step came instead: this step's was lost
                if not alive or self.ahead_count() > ahead:
                    return
                self.get_logger().warn(f'step {k}: no command for {waited:.0f} s; waiting for '
                                       f'{", ".join(alive)} (alive)', throttle_duration_sec=10.0)
            self.command_wait.wait(min(0.05, limit - waited) if waited < limit else 0.05)
            self.take_commands()

    def ahead_count(self) -> int:
        return self.sequence.refused['ahead'] + self.anchor_sequence.refused['ahead']

    def live_sources(self) -> list[str]:
        """The command sources whose publishers are matched on a topic step k still waits for
        (DDS drops a killed process after its lease, about 20 s with Fast DDS)."""
        topics = [] if self.pending else [TOPICS['commands']]
        if self.anchor_names and not self.pending_anchors:
            topics.append(TOPICS['anchor_commands'])
        return sorted({i.node_name for t in topics for i in self.get_publishers_info_by_topic(t)
                       if i.node_name in self.command_sources})

    def run_free(self) -> None:
        """free / realtime: step k at t0 + k dt / real_time_factor on the wall clock, with the
        newest command; realtime first waits at step 0 for the controller's first command
        (and anchor command) and keeps every step's deadline (nodes/realtime.py)."""
        self.loop_executor = EventsExecutor(context=self.context)
        self.loop_executor.add_node(self)
        wait_for_subscribers(self, self.pub_states, self.min_subscribers, self.loop_executor)
        self.status_state = SimulatorStatus.WAITING
        self.publish_status()
        if self.realtime:
            self.take_commands()
            self.wait_for_command()     # step 0: the loop starts with the controller
        period = self.dt / self.rtf
        # real time: the status paces the task node's teacher signals (nodes/task.py)
        status_period = 0.1 if self.realtime else 1.0
        t0 = time.monotonic()
        while rclpy.ok() and (self.max_steps == 0 or self.state.step < self.max_steps):
            k = self.state.step
            slot = t0 + k * period
            while True:                 # commands are taken as they come, until the slot
                now = time.monotonic()
                if now - self.spin_wall >= 0.05:      # parameters, as in lockstep
                    self.spin_wall = now
                    self.loop_executor.spin_once(timeout_sec=0.0)
                if now - self.status_wall >= status_period:
                    self.publish_status()
                if now >= slot or not rclpy.ok():
                    break
                self.command_wait.wait(min(slot - now, 0.05))
                self.take_commands()
            if not rclpy.ok():
                break
            self.take_commands()        # also when behind the clock: no wait came before
            now = time.monotonic()
            self.free_step(k, now - slot, now)
        if self.realtime and self.max_steps:
            self.drain_last_commands()
        self.finish()

    def drain_last_commands(self, limit_s: float = 2.0) -> None:
        """Real time: the commands of the last steps still on their way when the plant's clock
        ran out are taken (for at most ``limit_s``), so that the timing counts them as late
        and never applied, not as never sent (a controller a few ms behind at the end)."""
        last = self.max_steps - 1
        end = time.monotonic() + limit_s
        while rclpy.ok() and time.monotonic() < end and (
                self.newest < last or (self.anchor_names and self.newest_anchor < last)):
            self.command_wait.wait(0.01)
            self.take_commands()

    def free_step(self, k: int, lateness: float, now: float) -> None:
        """One step on the newest command and anchor command (zero-order hold)."""
        while len(self.pending) > 1:
            self.pending.popleft()
        while len(self.pending_anchors) > 1:
            self.pending_anchors.popleft()
        if not self.update_fault() and self.pending:
            self.model.rest_angles[self.command_ids] = self.pending.popleft()
        if self.anchor_names and self.pending_anchors:
            self.plant.set_anchors(*self.pending_anchors.popleft())
        if self.realtime:
            self.meter.step_started(k, self.newest, lateness, now)
            self.anchor_meter.step_started(k, self.newest_anchor, lateness, now)
        if self.status_state != SimulatorStatus.RUNNING:
            self.status_state = SimulatorStatus.RUNNING
            self.publish_status()
        self.step_and_publish()

    def timing(self) -> dict:
        """The real-time run's deadlines and latencies (nodes/realtime.py)."""
        out = {'mode': self.mode, 'real_time_factor': self.rtf, 'dt': self.dt,
               'commands': self.meter.summary().to_dict()}
        bounds = [k for _, k in self.timing_phases[1:]] + [self.meter.steps]
        out['phases'] = [{'phase': name, 'first_step': first,
                          **self.meter.summary(first, end).to_dict()}
                         for (name, first), end in zip(self.timing_phases, bounds)]
        out['misses_per_s'] = self.meter.misses_per_second()
        if self.anchor_names:
            out['anchor_commands'] = self.anchor_meter.summary().to_dict()
        return out

    def finish(self) -> None:
        self.status_state = SimulatorStatus.DONE
        if self.realtime:
            timing = self.timing()
            self.get_logger().info('real time: ' + self.meter.summary().line())
            if self.timing_file:
                write_json(self.timing_file, timing, indent=1)
        if rclpy.ok():          # after SIGINT the context is already shut down
            self.publish_status()
            # the last samples must reach every reader before the process (and its DDS
            # writer) goes away
            pubs = [self.pub_states, self.pub_status]
            if self.pub_pose is not None:
                pubs.append(self.pub_pose)
            for pub in pubs:
                if not pub.wait_for_all_acked(Duration(seconds=10)):
                    self.get_logger().warn(f'{pub.topic_name}: not every reader acknowledged '
                                           'the last messages within 10 s')

    def hold_status(self) -> None:
        """The last status outlives a quick death: up to status_linger s for a status reader
        (a monitor still in discovery) to be matched and to acknowledge it."""
        deadline = time.monotonic() + self.status_linger
        while self.pub_status.get_subscription_count() == 0 and time.monotonic() < deadline \
                and rclpy.ok():
            time.sleep(0.05)        # discovery runs in DDS threads: no spinning (a callback)
        left = deadline - time.monotonic()
        if left > 0 and rclpy.ok():
            self.pub_status.wait_for_all_acked(Duration(seconds=left))

    # -- messages
    def set_policy(self, policy: str) -> None:
        """missing_command_policy set while running: applies from the next missed command on,
        and the status (latched) says so at once."""
        self.policy = policy
        self.publish_status()

    def publish_status(self) -> None:
        self.status_wall = time.monotonic()
        msg = SimulatorStatus()
        msg.header.stamp = stamp(self.state.t)
        msg.step = int(self.state.step)
        msg.sim_time = float(self.state.t)
        msg.state = int(self.status_state)
        msg.missed_commands = int(self.missed)
        msg.refused_commands = int(self.rejected)
        msg.late_commands = int(self.sequence.late + self.anchor_sequence.late)
        msg.missing_command_policy = self.policy
        msg.fault_active = bool(self.fault_active)
        msg.message = self.status_message
        self.pub_status.publish(msg)
        if self.progress_file and self.status_wall - self.progress_wall >= 0.5:
            self.progress_wall = self.status_wall
            write_json(self.progress_file, {'step': msg.step, 'sim_time': msg.sim_time,
                                            'max_steps': self.max_steps,
                                            'state': STATE_NAMES.get(msg.state, str(msg.state)),
                                            'mode': self.mode})

    def body_pose(self, t_sample: float) -> bytes:
        """The body centroid and heading as PoseStamped (frame odom), from its CDR template."""
        c, h = self.plant.body_pose()
        return self.raw_pose.serialize(stamp_parts(t_sample), (c[0], c[1], c[2]),
                                       (0.0, 0.0, float(np.sin(h / 2)),
                                        float(np.cos(h / 2))))

    def markers(self) -> MarkerArray:
        sheet, x = self.model.sheet, self.state.x
        m = Marker()
        m.header.frame_id = 'origami'
        m.header.stamp = stamp(self.state.t)
        m.ns, m.id, m.type, m.action = 'sheet', 0, Marker.TRIANGLE_LIST, Marker.ADD
        m.scale.x = m.scale.y = m.scale.z = 1.0
        m.pose.orientation.w = 1.0
        m.color = ColorRGBA(r=0.3, g=0.55, b=0.9, a=0.9)
        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                    for tri in sheet.triangles for p in x[tri]]
        return MarkerArray(markers=[m])

    def destroy_node(self) -> None:
        for r in (getattr(self, 'command_wait', None), getattr(self, 'command_reader', None),
                  getattr(self, 'anchor_reader', None)):
            if r is not None:
                r.destroy()
        super().destroy_node()


def main(args=None) -> int:
    def spin(node: SimulatorNode) -> None:
        node.run_lockstep() if node.mode == 'lockstep' else node.run_free()

    return run_node(SimulatorNode, spin, args)


if __name__ == '__main__':
    raise SystemExit(main())
