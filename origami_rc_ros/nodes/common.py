"""Shared pieces of the ROS 2 nodes: topic names, QoS profiles, parameter helpers, main()."""

from __future__ import annotations

import faulthandler
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.type_support import check_is_valid_msg_type
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                        qos_profile_system_default)

from ..config import DT_RANGE
from ..dds import apply_isolation
from ..errors import InvalidRun
from ..physics.errors import OrigamiError, ParameterError

__all__ = ['TOPICS', 'QOS_LOCKSTEP', 'QOS_REALTIME', 'QOS_ROS2_CONTROL', 'QOS_STATUS',
           'QOS_CLOCK', 'QOS_MARKERS', 'declare',
           'crease_name', 'crease_id', 'run_node', 'spin_until_finished', 'ParameterError',
           'stamp', 'stamp_parts', 'wait_for_subscribers', 'start_when_matched', 'AckGate',
           'ACK_EVERY', 'declare_dt', 'write_json', 'SequencedReader',
           'ReaderWaitSet', 'reject_unknown_parameters']


def spin_until_finished(node: Node) -> None:
    """Runs the node's callbacks until it sets ``node.finished`` (its job is done: exit 0) or
    the context shuts down.  On rclpy's events executor: the default executor rebuilds its wait
    set in Python on every wake-up (docs/BENCHMARKS.md, "Executors").  spin_once in a loop,
    since EventsExecutor.spin() runs no timers in this rclpy (Jazzy wheels).  An exception
    from a callback ends the spin with it."""
    executor = node.loop_executor = EventsExecutor(context=node.context)   # run_node ends it
    executor.add_node(node)
    while rclpy.ok(context=node.context) and not getattr(node, 'finished', False):
        executor.spin_once(timeout_sec=0.1)


# Hardware-facing topics follow ros2_control: joint_state_broadcaster publishes `joint_states`,
# a forward_command_controller named crease_position_controller takes `~/commands`.
TOPICS = {
    'joint_states': 'joint_states',
    'commands': 'crease_position_controller/commands',
    'status': 'origami/simulator_status',
    'markers': 'origami/sheet_markers',
    'readout': 'origami/readout_output',
    'teacher': 'origami/teacher',
    'score': 'origami/task_score',
    'solve': 'origami/solve_readout',
    'anchor_commands': 'gait/anchor_commands',
    'crawler_state': 'gait/crawler_state',
    'body_pose': 'crawler/body_pose',
}

# Lockstep data: every sample, command and teacher signal matters, so reliable with a deep
# queue (a slow subscriber delays the loop instead of losing steps), and transient local: a
# message sent before discovery has matched the two ends (the first command, the teacher
# signals sent ahead) is still delivered when it does.
QOS_LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Real time (mode realtime): the plant does not wait, so a reader that falls behind (the
# readout while it solves, about 0.7 s for the Van der Pol fit) must find its samples still
# queued: 10 s of 1 kHz samples.  A sample lost all the same is counted and makes the run
# invalid (docs/NODES.md, "Real time").
QOS_REALTIME = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# ros2_control: joint_state_broadcaster's `joint_states` publisher and
# forward_command_controller's `~/commands` subscription use rclcpp::SystemDefaultsQoS, the
# RMW's defaults (docs/NODES.md, "Hardware").
QOS_ROS2_CONTROL = qos_profile_system_default
# Status: latched (transient local) so a late joiner sees the current state at once.
QOS_STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock: only the newest value is of use.
QOS_CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT)
# Visualisation at a low rate: best effort, newest only.
QOS_MARKERS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.BEST_EFFORT)


def stamp_parts(t: float) -> tuple[int, int]:
    """Sim time t [s] as a stamp's (sec, nanosec)."""
    sec = math.floor(t)
    return sec, int(round((t - sec) * 1e9)) % 1_000_000_000


def stamp(t: float) -> Time:
    """Sim time t [s] as a message stamp."""
    sec, nanosec = stamp_parts(t)
    return Time(sec=sec, nanosec=nanosec)


def write_json(path: str | Path, payload: Any, indent: int | None = None) -> None:
    """A result file as JSON, written whole and then renamed: a reader never sees half."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + '.tmp')
    tmp.write_text(json.dumps(payload, indent=indent) + '\n')
    tmp.replace(p)


def wait_for_subscribers(node: Node, pub, n: int, executor, timeout: float = 60.0) -> None:
    """Spins ``executor`` (the node's own loop executor) until ``pub`` has ``n`` matched
    subscriptions (discovery can take seconds): for nodes that run their own loop."""
    deadline = time.monotonic() + timeout
    while pub.get_subscription_count() < n and rclpy.ok():
        if time.monotonic() > deadline:
            raise OrigamiError(f'{node.get_name()}: {pub.get_subscription_count()} of {n} '
                               f'subscribers of {pub.topic_name} after {timeout:g} s')
        executor.spin_once(timeout_sec=0.05)


# a lockstep publisher waits for its readers' acknowledgements this often: half the history
ACK_EVERY = 500


class AckGate:
    """Publishes lockstep messages so that no reliable reader loses one.

    The lockstep topics keep the last 1000 messages (QOS_LOCKSTEP): a reader whose DDS
    threads fall further behind than that (a recorder starved of CPU by other work on the
    machine: measured, 99 readout outputs lost in a row) loses the oldest ones, since a
    keep-last writer overwrites them whether they are acknowledged or not.  So every
    ``every`` messages of a publisher, the gate waits until every matched reader has
    acknowledged them: a slow reader slows the loop instead of losing steps, and a reader in
    time costs nothing.  The wait is cut into 0.1 s slices, so a node that is asked to shut
    down is not held; a reader that does not answer within ``timeout`` s (a killed node,
    until its discovery lease runs out, or one that has not yet discovered the writer) is
    reported and passed over.  ``every = 0`` never waits (a free-running simulator keeps
    real time; a reader that cannot keep up with it loses messages)."""

    def __init__(self, node: Node, every: int = ACK_EVERY, timeout: float = 30.0) -> None:
        self.node = node
        self.every = every
        self.timeout = timeout
        self.counts: dict[int, int] = {}

    def publish(self, pub, msg) -> None:
        pub.publish(msg)
        n = self.counts.get(id(pub), 0) + 1
        self.counts[id(pub)] = n
        if self.every and n % self.every == 0 and not self.wait(pub):
            self.node.get_logger().warning(
                f'{pub.topic_name}: a reader has not acknowledged message {n} within '
                f'{self.timeout:g} s; going on (it may lose messages)')

    def wait(self, pub) -> bool:
        deadline = time.monotonic() + self.timeout
        while not pub.wait_for_all_acked(Duration(seconds=0.1)):
            if time.monotonic() > deadline or not self.node.context.ok():
                return False
        return True


class SequencedReader:
    """A subscription read by its owner, with each sample's DDS publication sequence number.

    rclpy's events executor calls no subscription callback that takes the message info (the
    Jazzy wheels fail with "null argument to internal routine"), and the sequence number is
    what tells the lockstep loop which command drives which step (nodes/lockstep.py).  So this
    reader is an rcl subscription of the node that no executor knows: the owner waits on it
    (:class:`ReaderWaitSet`) and takes its samples (``take``).  It is a subscription of the
    node in the ROS graph like any other."""

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile,
                 raw: bool = True) -> None:
        check_is_valid_msg_type(msg_type)       # imports the type support
        self.msg_type = msg_type
        self.raw = raw
        with node.handle:
            self.handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                              qos.get_c_qos_profile())

    def take(self) -> list[tuple[Any, int]]:
        """Every sample that has arrived, as (message or CDR bytes, publication sequence
        number), oldest first."""
        out = []
        while True:
            with self.handle:
                got = self.handle.take_message(self.msg_type, self.raw)
            if got is None:
                return out
            out.append((got[0], int(got[1]['publication_sequence_number'])))

    def destroy(self) -> None:
        self.handle.destroy_when_not_in_use()


class ReaderWaitSet:
    """An rcl wait set of a few SequencedReaders: ``wait`` returns once one of them has a
    sample or after the timeout."""

    def __init__(self, node: Node, readers: list[SequencedReader]) -> None:
        self.readers = readers
        self.handle = _rclpy.WaitSet(len(readers), 0, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout_sec: float) -> None:
        with self.handle:
            self.handle.clear_entities()
            for r in self.readers:
                with r.handle:
                    self.handle.add_subscription(r.handle)
            self.handle.wait(int(timeout_sec * 1e9))

    def destroy(self) -> None:
        self.handle.destroy_when_not_in_use()


def start_when_matched(node: Node, pub, n: int, start: Callable[[], None]) -> None:
    """Calls ``start`` once ``pub`` has ``n`` matched subscriptions, checked now and every
    20 ms: the callback-driven counterpart of wait_for_subscribers."""
    timer = None

    def check() -> None:
        if timer is not None and pub.get_subscription_count() >= n:
            node.destroy_timer(timer)
            start()
    timer = node.create_timer(0.02, check)
    check()


def crease_name(k: int) -> str:
    return f'crease_{int(k):03d}'


def crease_id(name: str) -> int:
    if not name.startswith('crease_') or not name[7:].isdigit():
        raise ParameterError('crease name', name, "'crease_NNN'")
    return int(name[7:])


def declare(node: Node, name: str, default: Any, description: str, *, read_only: bool = False,
            on_set: Callable[[Any], None] | None = None,
            float_range: tuple[float, float] | None = None,
            int_range: tuple[int, int] | None = None,
            choices: tuple[str, ...] | None = None,
            check: Callable[[Any], bool] | None = None, allowed: str = '') -> Any:
    """Declares a parameter with a descriptor and returns its validated value.

    Ranges go into the descriptor (so `ros2 param describe` shows them) and are checked here
    too, raising ParameterError naming the parameter and the allowed range.  A parameter is
    either ``read_only`` (fixed for the node's life: `ros2 param set` is refused) or takes
    effect when set: ``on_set(value)`` is called after the same check as at start-up, and a
    value that fails it is refused with the allowed range (nothing changes)."""
    if read_only == (on_set is not None):
        raise ValueError(f'parameter {name}: exactly one of read_only and on_set')
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if float_range is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                        to_value=float(float_range[1]), step=0.0)]
    if int_range is not None:
        desc.integer_range = [IntegerRange(from_value=int(int_range[0]),
                                           to_value=int(int_range[1]), step=1)]
    if choices:
        desc.additional_constraints = 'one of ' + ', '.join(choices)
    try:
        value = node.declare_parameter(name, default, desc).value
    except Exception as exc:   # rclpy raises several types for out-of-range / wrong type values
        raise ParameterError(name, 'given value',
                             f'{_allowed(float_range, int_range, choices, allowed)}'
                             f' ({exc.__class__.__name__}: {exc})') from None
    limits = (float_range, int_range, choices, check, allowed)
    if value is None and default is not None:   # `[]` in a params file arrives untyped
        raise ParameterError(name, 'an empty or unset value',
                             _allowed(float_range, int_range, choices, allowed))
    if not _valid(value, *limits[:4]):
        raise ParameterError(name, value, _allowed(float_range, int_range, choices, allowed))
    if on_set is not None:
        _live_parameters(node)[name] = (limits, on_set)
    return value




# parameters every rclpy node has (or that a launch file may give every node)
STANDARD_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def reject_unknown_parameters(node: Node) -> None:
    """A parameter given to the node (params file, -p) that it does not declare is an error
    naming it: rclpy ignores it silently, so a typo ran the defaults (issue 13)."""
    declared = set(node._parameters)
    unknown = sorted(n for n in node._parameter_overrides
                     if n not in declared and n not in STANDARD_PARAMETERS
                     and not n.startswith('qos_overrides.'))
    if unknown:
        raise ParameterError(unknown[0], node._parameter_overrides[unknown[0]].value,
                             f'a parameter of the {node.get_name()} node (`ros2 param list`); '
                             f'{len(unknown)} unknown: {", ".join(unknown[:5])}')


def declare_dt(node: Node, default: float) -> float:
    """The physics step and control period: in every node the one parameter ``dt``, with one
    meaning and range (bringup and the launch files give every node the same value; the
    default is the design file's ``simulation.dt`` where the node reads one, else the
    design default)."""
    return declare(node, 'dt', default, 'physics step and control period [s], the same in '
                   'every node', read_only=True, float_range=DT_RANGE)


def _valid(value, float_range, int_range, choices, check) -> bool:
    ok = True
    if float_range is not None:
        ok = isinstance(value, (int, float)) and float_range[0] <= value <= float_range[1]
    if int_range is not None:
        ok = isinstance(value, int) and int_range[0] <= value <= int_range[1]
    if choices is not None:
        ok = value in choices
    if check is not None:
        try:
            ok = ok and bool(check(value))
        except (TypeError, ValueError):       # e.g. an empty list given in YAML: no value
            ok = False
    return ok


def _live_parameters(node: Node) -> dict:
    """The node's writable parameters (name -> (limits, on_set)); the first call registers the
    one set-parameters callback that checks and applies them."""
    live = getattr(node, '_origami_live_parameters', None)
    if live is None:
        live = node._origami_live_parameters = {}

        def on_set_parameters(params) -> SetParametersResult:
            for p in params:
                if p.name in live:
                    float_range, int_range, choices, check, allowed = live[p.name][0]
                    if not _valid(p.value, float_range, int_range, choices, check):
                        return SetParametersResult(successful=False, reason=str(ParameterError(
                            p.name, p.value, _allowed(float_range, int_range, choices, allowed))))
            for p in params:
                if p.name in live:
                    live[p.name][1](p.value)
            return SetParametersResult(successful=True)

        node.add_on_set_parameters_callback(on_set_parameters)
    return live


def _allowed(float_range, int_range, choices, allowed) -> str:
    if allowed:
        return allowed
    if float_range is not None:
        return f'[{float_range[0]}, {float_range[1]}]'
    if int_range is not None:
        return f'[{int_range[0]}, {int_range[1]}]'
    if choices is not None:
        return 'one of ' + ', '.join(choices)
    return 'a valid value'


SHUTDOWN_TIMEOUT_S = 30.0


def run_node(factory: Callable[[], Node], spin: Callable[[Node], None] | None = None,
             args: list[str] | None = None, *, rclpy_signal_handlers: bool = True) -> int:
    """rclpy.init, build the node, spin (or run its own loop), shut down; exit codes:
    0 done, 2 bad parameter (logged), 3 simulation diverged or other origami error, 4 the run
    ended but is invalid (a lockstep command missed, refused or late; its score says so).
    ``rclpy_signal_handlers=False``: the caller handles SIGINT and SIGTERM itself (the
    recorder, which drains its queues before the context goes down)."""
    apply_isolation()            # DDS on the loopback interface only (origami_rc_ros.dds)
    try:
        rclpy.init(args=args, signal_handler_options=None if rclpy_signal_handlers
                   else SignalHandlerOptions.NO)
    except (_rclpy.RCLError, RuntimeError, ValueError) as exc:
        # a malformed --params-file or --ros-args: rcl's own message, in one line
        print(f'invalid arguments: {" ".join(str(exc).split())[:300]}', file=sys.stderr,
              flush=True)
        return 2
    node = None
    code = 0
    try:
        node = factory()
        if spin is None:
            spin_until_finished(node)
        else:
            spin(node)
    except ParameterError as exc:
        _log(node, f'invalid parameter: {exc}')
        code = 2
    except InvalidRun as exc:    # the result is written, marked invalid
        _log(node, str(exc))
        code = 4
    except OrigamiError as exc:
        _log(node, str(exc))
        code = 3
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:               # noqa: BLE001 - re-raised unless the context is down
        # Ctrl-C or SIGTERM mid-callback: what rclpy raises once the context is shut down
        # (RCLError or InvalidHandle between a check of the context and a publish; once in a
        # CI run of 2026-12-17 a pybind11 "Unable to convert call argument '0' to Python
        # object" from the events executor handing over a message) is the requested end
        try:
            alive = node is not None and context_stays_up(node)
        except KeyboardInterrupt:
            # rclpy's handler shut the context down before Python raised the Ctrl-C, which
            # then lands here (a simulator exited -2 with both tracebacks in a loaded test run)
            alive = False
        if node is None or alive:
            raise
    finally:
        # the teardown and the interpreter's exit must not hang the node (seen in CI: a
        # readout 60 s after SIGINT, task and gait nodes in destroy_node): past
        # SHUTDOWN_TIMEOUT_S every thread's traceback goes to stderr and the process exits 1.
        # gdb of a readout stuck so after SIGTERM beside two CPU hogs: Fast DDS 2.14 deleting
        # the participant (rmw destroy_participant -> DomainParticipant::set_listener) spins
        # in condition_variable::wait_until(time_point::max()), which returns at once in
        # libstdc++, re-taking the mutex a discovery callback in flight waits for (docs/NODES.md,
        # "Shutdown"); nothing on this side of rcl can end that loop but the watchdog
        faulthandler.dump_traceback_later(SHUTDOWN_TIMEOUT_S, exit=True)
        try:
            shut_down(node)
        except KeyboardInterrupt:     # that Ctrl-C landing in the teardown: finish it
            shut_down(node)
    return code


def context_stays_up(node: Node, grace_s: float = 1.0) -> bool:
    """Whether the node's context is still up ``grace_s`` s after an unexpected error: a
    SIGTERM's shutdown may still be under way when the error it caused is raised (a readout's
    take_message failed with pybind11's "Unable to convert call argument" while its context
    still said ok, in a loaded test run)."""
    end = time.monotonic() + grace_s
    while node.context.ok():
        if time.monotonic() > end:
            return True
        time.sleep(0.02)
    return False


def shut_down(node: Node | None) -> None:
    """The end of every node, also after Ctrl-C or a neighbour's death: the executor lets go
    of the node before the node is destroyed (an events executor that still held the node's
    entities while they were destroyed segfaulted, rclpy#1644), and nothing in the teardown
    of a context that is already shut down turns the exit into a traceback."""
    if node is not None:
        executor = getattr(node, 'loop_executor', None)
        if executor is not None:
            # node.executor too: the events executor's remove_node leaves it set, and
            # destroy_node would wake the executor that is shut down by then
            for step in (lambda: executor.remove_node(node),
                         lambda: setattr(node, 'executor', None), executor.shutdown):
                try:
                    step()
                except Exception:        # noqa: BLE001 - already gone with the context
                    pass
            node.loop_executor = executor = None
        try:
            node.destroy_node()
        except (_rclpy.RCLError, _rclpy.InvalidHandle, RuntimeError) as exc:
            if node.context.ok():
                raise
            print(f'{node.get_name()}: shut down ({exc.__class__.__name__} while '
                  'destroying the node on a closed context)', file=sys.stderr, flush=True)
    rclpy.try_shutdown()


def _log(node: Node | None, text: str) -> None:
    if node is not None:
        node.get_logger().error(text)
    print(text, file=sys.stderr, flush=True)

