"""``player`` node: publishes a bag's topics back on DDS, so nodes run against a recording as
they run against the simulator (or a real sheet).

By default it replays what the simulator publishes and the bag holds (sensor crease angles,
/clock, status, markers, and the crawler's body pose).  ``lockstep: true`` takes the
simulator's place in the lockstep loop: sample k is published only once the k-th command has
arrived on crease_position_controller/commands, and for a crawler bag (one that holds
gait/anchor_commands) also the k-th anchor command of a gait node (a missing command for
``command_timeout`` s stops the node with exit 3); the player reports its own
SimulatorStatus (WAITING at step 0, RUNNING, DONE) instead of the recorded one, which would
tell the loop a state the replay is not in.  Otherwise messages go out at ``rate`` x their
recorded sim-time spacing (0: as fast as possible).  /clock is replayed from the bag, or
generated from the log times when the bag has none.
"""

from __future__ import annotations

import json
import time

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, Header

from origami_rc_ros.msg import AnchorState, SimulatorStatus

from ..bag import BagReader
from ..bag.errors import BagError
from ..physics.errors import OrigamiError, ParameterError
from .common import (AckGate, QOS_CLOCK, QOS_LOCKSTEP, QOS_STATUS, TOPICS, declare, run_node,
                     stamp, wait_for_subscribers, write_json, reject_unknown_parameters)
from .recorder import RECORDABLE, project_topic

__all__ = ['PlayerNode', 'main', 'from_bag_qos']

# what a simulator publishes (the sheet's or the crawler's); the default replays those in the bag
SIMULATOR_TOPICS = [TOPICS['joint_states'], '/clock', TOPICS['status'], TOPICS['markers'],
                    TOPICS['body_pose']]


def from_bag_qos(profiles) -> QoSProfile | None:
    """The first offered QoS profile of a bag topic as an rclpy profile (None if unknown):
    its reliability and durability; history keep-last with the recorded depth, or 1000 when
    the bag has none (DDS discovery does not carry it, so recordings say UNKNOWN/0)."""
    for q in profiles:
        try:
            reliability = ReliabilityPolicy(q.reliability.value)
            durability = DurabilityPolicy(q.durability.value)
        except ValueError:
            continue
        if reliability not in (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT) or \
                durability not in (DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL):
            continue
        depth = (q.depth if q.history.value == HistoryPolicy.KEEP_LAST.value and q.depth > 0
                 else 1000)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                          durability=durability)
    return None


def message_class(topic: str, msgtype: str):
    """The message class of a replayed topic: the project's own for that topic (the recorder's
    table), never a module the bag names.  Importing the bag's type name ran the code of an
    ``evilpkg/`` folder beside a bag whose type was ``evilpkg/msg/Foo`` (issue 14)."""
    known = RECORDABLE.get(topic)
    if known is None or known[0] != msgtype:
        raise ParameterError('bag', f'{topic} of type {msgtype}',
                             'the project topics with their types: '
                             + ', '.join(f'{t} ({v[0]})' for t, v in RECORDABLE.items()))
    return known[1]


class PlayerNode(Node):
    def __init__(self) -> None:
        super().__init__('player')
        self.declare_node_parameters()
        self.build()
        self.wire()

    def declare_node_parameters(self) -> None:
        """Every parameter, checked as at start-up, the replayed topics against the bag's."""
        self.path = path = declare(self, 'bag', '', 'bag to replay', read_only=True, check=bool,
                       allowed='an existing bag')
        self.rate = declare(self, 'rate', 1.0, 'sim seconds per wall second (0: unpaced)',
                            read_only=True, float_range=(0.0, 1000.0))
        self.lockstep = declare(self, 'lockstep', False,
                                'publish sample k only after the k-th command', read_only=True)
        self.timeout = declare(self, 'command_timeout', 10.0, 'lockstep: wall s to wait',
                               read_only=True, float_range=(1e-3, 600.0))
        self.min_subscribers = declare(
            self, 'min_subscribers', 0, 'wait for this many joint_states subscribers first',
            read_only=True, int_range=(0, 1000))
        self.progress_file = declare(self, 'progress_file', '', 'write the sample, sim time '
                                     'and state here (.json) twice a second, as the '
                                     'simulator does (a supervisor\'s progress line)',
                                     read_only=True)
        wanted = declare(self, 'topics', list(SIMULATOR_TOPICS), 'topics to replay',
                         read_only=True, check=lambda v: len(v) > 0, allowed='a non-empty list')
        wanted = [project_topic(t) for t in wanted]
        try:
            self.reader = BagReader(path).__enter__()
        except BagError as exc:
            raise ParameterError('bag', path, str(exc)) from None
        # a bag holds fully qualified names (rosbag2's): a topic is looked up as this node
        # resolves it, so a player in the recorder's namespace finds the recorded topics
        in_bag = {t.topic: t for t in self.reader.topics()}
        self.bag_names = {t: self.resolve_topic_name(t) for t in wanted}
        infos = {t: in_bag[self.bag_names[t]] for t in wanted if self.bag_names[t] in in_bag}
        if list(wanted) == SIMULATOR_TOPICS:       # the default: those the bag holds
            wanted = [t for t in wanted if t in infos or t == '/clock']
            if TOPICS['joint_states'] not in wanted:
                raise ParameterError('bag', path, f'a bag with '
                                     f'{self.bag_names[TOPICS["joint_states"]]} '
                                     f'(this one holds {sorted(in_bag)})')
        missing = [self.bag_names[t] for t in wanted if t not in infos and t != '/clock']
        if missing:
            raise ParameterError('topics', missing, f'topics of the bag: {sorted(in_bag)}')
        self.topics = [t for t in wanted if t in infos
                       and not (self.lockstep and t == TOPICS['status'])]
        for t in self.topics:                 # refused before anything is created
            message_class(t, infos[t].msgtype)
        self.infos = infos
        self.in_bag = in_bag
        reject_unknown_parameters(self)

    def build(self) -> None:
        """The run's bookkeeping (a recorded crawler run also waits for anchor commands)."""
        self.make_clock = '/clock' not in self.topics
        self.commands = 0
        # a recorded crawler run: the loop also waits for the gait node's anchor commands
        recorded_gait = self.resolve_topic_name(TOPICS['anchor_commands']) in self.in_bag
        self.anchor_commands = (0 if self.lockstep and recorded_gait
                                else None)
        self.samples = 0
        self.published = 0
        self.progress_wall = -1.0

    def wire(self) -> None:
        """A publisher per replayed topic with the QoS the bag offered; in lockstep the
        command subscriptions and the status."""
        infos = self.infos
        self.pubs = {}
        for t in self.topics:
            qos = from_bag_qos(infos[t].offered_qos) or QOS_LOCKSTEP
            self.pubs[t] = self.create_publisher(message_class(t, infos[t].msgtype), t, qos)
        self.gate = AckGate(self)
        self.pub_clock = (self.create_publisher(Clock, '/clock', QOS_CLOCK) if self.make_clock
                          else None)
        if self.lockstep:
            self.create_subscription(Float64MultiArray, TOPICS['commands'], self.on_command,
                                     QOS_LOCKSTEP)
            if self.anchor_commands is not None:
                self.create_subscription(AnchorState, TOPICS['anchor_commands'],
                                         self.on_anchor_command, QOS_LOCKSTEP)
            self.pub_status = self.create_publisher(SimulatorStatus, TOPICS['status'], QOS_STATUS)
        waits = 'commands and anchor commands' if self.anchor_commands is not None else 'commands'
        self.get_logger().info(f'replaying {len(self.topics)} topics of {self.path} '
                               + (f'in lockstep on {waits}' if self.lockstep
                                  else f'at rate {self.rate:g}'))

    def on_command(self, msg: Float64MultiArray) -> None:
        self.commands += 1

    def on_anchor_command(self, msg: AnchorState) -> None:
        self.anchor_commands += 1

    def answered(self) -> bool:
        """Every command the next sample depends on has arrived."""
        return self.commands > self.samples and (self.anchor_commands is None
                                                 or self.anchor_commands > self.samples)

    def publish_status(self, state: int, step: int, t: float = 0.0) -> None:
        self.pub_status.publish(SimulatorStatus(header=Header(stamp=stamp(t)), step=step,
                                                sim_time=t, state=state))

    def write_progress(self, t: float, state: str, force: bool = False) -> None:
        """The progress file (the simulator's keys): samples replayed, the sim time."""
        now = time.monotonic()
        if self.progress_file and (force or now - self.progress_wall >= 0.5):
            self.progress_wall = now
            write_json(self.progress_file, {'step': self.samples, 'sim_time': t,
                                            'state': state, 'mode': 'replay'})

    def wait_for_command(self) -> None:
        deadline = time.monotonic() + self.timeout
        while not self.answered() and rclpy.ok():
            if time.monotonic() > deadline:
                what = 'command' if self.commands <= self.samples else 'anchor command'
                raise OrigamiError(f'player: no {what} for sample {self.samples} within '
                                   f'{self.timeout:g} s')
            self.loop_executor.spin_once(timeout_sec=0.01)

    def play(self) -> None:
        # one events executor for the run (as the simulator's lockstep loop: rclpy.spin_once
        # rebuilds the global executor's wait set on every call)
        self.loop_executor = EventsExecutor(context=self.context)
        self.loop_executor.add_node(self)
        if TOPICS['joint_states'] in self.pubs:
            wait_for_subscribers(self, self.pubs[TOPICS['joint_states']], self.min_subscribers,
                                 self.loop_executor)
        if self.lockstep:
            self.publish_status(SimulatorStatus.WAITING, 0)
        t0_bag = None
        t0_wall = time.monotonic()
        last_clock = -1
        last_t = 0
        topic_of = {self.bag_names[t]: t for t in self.topics}
        for ref, t_ns, data in self.reader.raw(topic_of):
            topic = topic_of[ref.topic]
            if t0_bag is None:
                t0_bag = t_ns
            if self.lockstep and topic == TOPICS['joint_states']:
                self.wait_for_command()
                if self.samples == 0:
                    self.publish_status(SimulatorStatus.RUNNING, 0)
                self.samples += 1
            elif not self.lockstep and self.rate > 0:
                due = t0_wall + (t_ns - t0_bag) * 1e-9 / self.rate
                while (now := time.monotonic()) < due:
                    self.loop_executor.spin_once(timeout_sec=min(0.01, due - now))
            if not rclpy.ok():      # Ctrl-C while waiting: the events executor just returns
                return
            self.gate.publish(self.pubs[topic], data)   # the recorded CDR bytes, unchanged
            last_t = t_ns
            self.published += 1
            if topic == TOPICS['joint_states']:
                self.write_progress(t_ns * 1e-9, 'running')
            if self.make_clock and t_ns > last_clock:
                self.pub_clock.publish(Clock(clock=stamp(t_ns * 1e-9)))
                last_clock = t_ns
        if self.lockstep and self.samples:      # the loop's answer to the last sample
            deadline = time.monotonic() + min(self.timeout, 5.0)
            while not self.answered() and time.monotonic() < deadline and rclpy.ok():
                self.loop_executor.spin_once(timeout_sec=0.01)
        if not rclpy.ok():
            return
        self.write_progress(last_t * 1e-9, 'done', force=True)
        if self.lockstep:
            self.publish_status(SimulatorStatus.DONE, self.samples, last_t * 1e-9)
            self.pubs[TOPICS['status']] = self.pub_status
        for pub in self.pubs.values():          # reliable data reaches every reader first
            self.gate.wait(pub)                 # (a shutdown request cuts the wait short)
        print(json.dumps({'published': self.published, 'samples': self.samples,
                          'commands': self.commands,
                          **({} if self.anchor_commands is None
                             else {'anchor_commands': self.anchor_commands})}), flush=True)

    def destroy_node(self) -> None:
        if getattr(self, 'reader', None) is not None:
            self.reader.__exit__(None, None, None)
            self.reader = None
        super().destroy_node()


def main(args=None) -> int:
    return run_node(PlayerNode, lambda node: node.play(), args)


if __name__ == '__main__':
    raise SystemExit(main())
