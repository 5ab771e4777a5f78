"""``recorder`` node: writes the project's topics (or a subset) into a rosbag2 bag (MCAP).

Subscriptions are raw (``raw=True``): the CDR bytes are written as received, under the topic's
fully qualified name, with the message definitions of the project typestore, each topic's
offered QoS profiles (asked from its publishers when the first message arrives) and sim-time
log times (``bag.writer.LogTimes``), in zstd-compressed chunks with CRCs.  SIGINT or SIGTERM
close the bag completely; after SIGKILL everything but the last ``flush_period_s`` stays on
disk (``origami-rc bag recover``).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from functools import partial

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from origami_rc_ros.msg import (AnchorState, CrawlerState, ReadoutOutput, SimulatorStatus,
                                TaskScore, TeacherSignal)

from ..bag import BagWriter
from ..bag.writer import CHUNK_COMPRESSIONS, LogTimes
from ..config import DesignConfig
from ..bag.errors import BagError, BagWriteError
from ..physics.errors import ParameterError
from .common import (QOS_CLOCK, QOS_LOCKSTEP, QOS_MARKERS, QOS_STATUS, TOPICS, declare,
                     declare_dt, run_node, reject_unknown_parameters)

__all__ = ['RecorderNode', 'RECORDABLE', 'main', 'project_topic', 'to_bag_qos']

RECORDER_QUEUE = 100_000

# topic -> (bag type name, message class, QoS the project's publishers offer)
RECORDABLE = {
    TOPICS['joint_states']: ('sensor_msgs/msg/JointState', JointState, QOS_LOCKSTEP),
    TOPICS['commands']: ('std_msgs/msg/Float64MultiArray', Float64MultiArray, QOS_LOCKSTEP),
    '/clock': ('rosgraph_msgs/msg/Clock', Clock, QOS_CLOCK),
    TOPICS['status']: ('origami_rc_ros/msg/SimulatorStatus', SimulatorStatus, QOS_STATUS),
    TOPICS['markers']: ('visualization_msgs/msg/MarkerArray', MarkerArray, QOS_MARKERS),
    TOPICS['teacher']: ('origami_rc_ros/msg/TeacherSignal', TeacherSignal, QOS_LOCKSTEP),
    TOPICS['readout']: ('origami_rc_ros/msg/ReadoutOutput', ReadoutOutput, QOS_LOCKSTEP),
    TOPICS['score']: ('origami_rc_ros/msg/TaskScore', TaskScore, QOS_STATUS),
    TOPICS['anchor_commands']: ('origami_rc_ros/msg/AnchorState', AnchorState, QOS_LOCKSTEP),
    TOPICS['crawler_state']: ('origami_rc_ros/msg/CrawlerState', CrawlerState, QOS_LOCKSTEP),
    TOPICS['body_pose']: ('geometry_msgs/msg/PoseStamped', PoseStamped, QOS_LOCKSTEP),
}


def project_topic(name: str) -> str:
    """The recorder's name of a project topic given either way: relative, as the nodes use
    it (``joint_states``), or fully qualified in the root namespace, as ``bag info`` shows it
    (``/joint_states``)."""
    if name not in RECORDABLE and name.startswith('/') and name[1:] in RECORDABLE:
        return name[1:]
    return name


def _time(d) -> QosTime:
    return QosTime(int(d.nanoseconds // 1_000_000_000), int(d.nanoseconds % 1_000_000_000))


def to_bag_qos(q: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbag2 metadata records it (DDS discovery does not carry
    history and depth: publishers' profiles come as UNKNOWN/0, as ros2 bag records them)."""
    return Qos(history=QosHistory(int(q.history)), depth=int(q.depth),
               reliability=QosReliability(int(q.reliability)),
               durability=QosDurability(int(q.durability)), deadline=_time(q.deadline),
               lifespan=_time(q.lifespan), liveliness=QosLiveliness(int(q.liveliness)),
               liveliness_lease_duration=_time(q.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__('recorder')
        self.declare_node_parameters()
        self.build()
        self.wire()

    def declare_node_parameters(self) -> None:
        """Every parameter, checked as at start-up."""
        self.path = declare(self, 'path', '', 'bag folder to create (must not exist)',
                            read_only=True, check=bool, allowed='a path that does not exist yet')
        topics = declare(self, 'topics', list(RECORDABLE), 'topics to record',
                         read_only=True,
                         check=lambda v: len(v) > 0 and all(project_topic(t) in RECORDABLE
                                                            for t in v),
                         allowed='a non-empty subset of ' + ', '.join(RECORDABLE)
                         + ' (each also with a leading /, as a bag names them)')
        self.topics = [project_topic(t) for t in topics]
        self.dt = declare_dt(self, DesignConfig().simulation.dt)
        self.lockstep = declare(self, 'lockstep', False, 'the run is lockstep: the n-th command '
                                'is logged at the start of step n (n dt)', read_only=True)
        self.flush_period = declare(self, 'flush_period_s', 1.0,
                                    'wall seconds between flushes to disk (the most a SIGKILL '
                                    'loses)', read_only=True, float_range=(0.01, 60.0))
        self.compression = declare(self, 'compression', 'zstd',
                                   'MCAP chunk compression (bench/bench_recording.py)',
                                   read_only=True, choices=tuple(CHUNK_COMPRESSIONS))
        reject_unknown_parameters(self)

    def build(self) -> None:
        """The bag, opened (refused as a bad path if it cannot be created)."""
        try:
            self.bag = BagWriter(self.path, flush_period=self.flush_period,
                                 compression=self.compression)
            self.bag.open()
        except BagError as exc:
            raise ParameterError('path', self.path, str(exc)) from None
        self.log_time = LogTimes(TOPICS['commands'], self.dt if self.lockstep else 0.0)
        self.received = 0
        self.failed: BagError | None = None     # a write the disk refused: recording ends

    def wire(self) -> None:
        """One raw subscription per recorded topic, with its publisher's QoS."""
        topics, path = self.topics, self.path
        # recorded fully qualified, as rosbag2 records (`ros2 bag play --topics /joint_states`,
        # remaps and QoS overrides are keyed by these names)
        self.bag_names = {t: self.resolve_topic_name(t) for t in topics}
        for topic in topics:
            msgtype, cls, qos = RECORDABLE[topic]
            # the publisher's reliability and durability, a deep reader queue: bursts wait
            # in the queue instead of being overwritten
            sub_qos = QoSProfile(history=qos.history, depth=RECORDER_QUEUE,
                                 reliability=qos.reliability, durability=qos.durability)
            self.create_subscription(cls, topic, partial(self.on_message, topic, msgtype),
                                     sub_qos, raw=True)
        self.get_logger().info(f'recording {len(topics)} topics to {path}')
        print(f'recording {path}', flush=True)

    # -- callbacks (thin)
    def on_message(self, topic: str, msgtype: str, data: bytes) -> None:
        if self.failed is not None:
            return
        try:
            self.record(topic, msgtype, data)
        except BagWriteError as exc:       # a full disk: stop, keep what is on disk
            self.failed = exc
            self.get_logger().error(str(exc))

    def record(self, topic: str, msgtype: str, data: bytes) -> None:
        name = self.bag_names[topic]
        if not self.bag.has_topic(name):
            self.bag.add_topic(name, msgtype, self.offered_qos(topic))
        self.bag.write(name, self.log_time(topic, msgtype, data), data)
        self.received += 1

    def offered_qos(self, topic: str) -> list[Qos]:
        infos = self.get_publishers_info_by_topic(topic)
        return [to_bag_qos(i.qos_profile) for i in infos] or [to_bag_qos(RECORDABLE[topic][2])]

    def destroy_node(self) -> None:
        if getattr(self, 'bag', None) is not None:
            counts = ', '.join(f'{t} {n}' for t, n in self.bag.counts.items())
            try:
                self.bag.close()
                print(f'closed {self.bag.path}: {counts}', flush=True)
            except BagWriteError as exc:
                self.get_logger().error(str(exc))
                print(f'not closed {self.bag.path}: {exc}', flush=True)
            self.bag = None
        super().destroy_node()


RECORDER_NICE = 10


def lower_priority() -> None:
    """The recorder yields CPU to the control loop (nice 10) but is never starved of it: the
    lockstep publishers wait for its acknowledgements (AckGate), so a recorder that got no CPU
    at all (SCHED_IDLE while other work kept both cores busy) stalled the loop for the gate's
    timeout every 500 messages and then lost messages.  Set before rclpy starts the DDS
    threads, which inherit it (Linux applies nice per thread)."""
    try:
        os.nice(RECORDER_NICE)
    except OSError:
        pass


def record_until(stop: threading.Event):
    """The recorder's spin: the events executor (rclpy's fast one) until SIGINT or SIGTERM,
    then what is still queued (until 0.3 s pass without a message, at most 30 s) before the
    bag is closed."""
    def spin(node: RecorderNode) -> None:
        executor = node.loop_executor = EventsExecutor()      # run_node ends it
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok() and node.failed is None:
            executor.spin_once(timeout_sec=0.1)
        if node.failed is not None:       # exit 3 with the cause (the bag is recoverable)
            raise node.failed
        quiet_since, last = time.monotonic(), node.received
        deadline = time.monotonic() + 30.0
        while time.monotonic() - quiet_since < 0.3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if node.received != last:
                quiet_since, last = time.monotonic(), node.received
    return spin


def main(args=None) -> int:
    """Records until SIGINT or SIGTERM, which only end the loop (no rclpy signal handler: the
    context must stay up to drain the queues).  Exit codes as run_node: 0, 2 bad parameter, 3
    a write the disk refused (the bag keeps what was flushed: `origami-rc bag recover`)."""
    lower_priority()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return run_node(RecorderNode, record_until(stop), args, rclpy_signal_handlers=False)


if __name__ == '__main__':
    raise SystemExit(main())
