"""origami_rc_ros.msg and .srv: the rosidl-generated message and service types.

The types are built by the real rosidl pipeline (tools/build_interfaces.sh on the pip default,
colcon in a ROS 2 workspace). These tests import them, check the generated fields against the
.msg/.srv sources, round-trip them through CDR serialization, call the service in-process and
publish a ReadoutOutput from a child process over real DDS to a subscriber here.
"""
import math
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.serialization import deserialize_message, serialize_message

from origami_rc_ros.msg import (AnchorState, CrawlerState, ReadoutOutput, SimulatorStatus,
                                TaskScore, TeacherSignal)
from origami_rc_ros.srv import SolveReadout

# lark (used by rosidl when the type support is first imported) warns on Python 3.11
pytestmark = pytest.mark.filterwarnings('ignore:module .sre_:DeprecationWarning')

SRC = Path(__file__).resolve().parent.parent        # msg/ and srv/ at the root

EXPECTED_FIELDS = {
    ReadoutOutput: {'header': 'std_msgs/Header', 'step': 'uint64', 'output': 'sequence<double>',
                    'reference': 'sequence<double>', 'phase': 'double', 'closed_loop': 'boolean',
                    'refused_messages': 'uint64'},
    TaskScore: {'header': 'std_msgs/Header', 'task': 'string', 'mse': 'sequence<double>',
                'mse_combined': 'double', 'steps_scored': 'uint64', 'final': 'boolean',
                'recovered': 'boolean', 'recovery_time_s': 'double', 'valid': 'boolean',
                'invalid_reason': 'string'},
    TeacherSignal: {'header': 'std_msgs/Header', 'step': 'uint64', 'teacher': 'sequence<double>',
                    'input': 'sequence<double>', 'reference': 'sequence<double>',
                    'phase': 'uint8'},
    AnchorState: {'header': 'std_msgs/Header', 'segment': 'sequence<string>',
                  'anchored': 'sequence<boolean>', 'crease_angle': 'sequence<double>',
                  'grip_strength': 'sequence<double>'},
    CrawlerState: {'header': 'std_msgs/Header', 'step': 'uint64', 'x': 'double', 'y': 'double',
                   'heading': 'double', 'forward_velocity': 'double', 'distance': 'double',
                   'gait_phase': 'double', 'cycles': 'double', 'anchored': 'sequence<boolean>'},
    SimulatorStatus: {'header': 'std_msgs/Header', 'step': 'uint64', 'sim_time': 'double',
                      'state': 'uint8', 'missed_commands': 'uint64',
                      'refused_commands': 'uint64', 'late_commands': 'uint64',
                      'missing_command_policy': 'string', 'fault_active': 'boolean',
                      'message': 'string'},
    SolveReadout.Request: {'washout_s': 'double', 'fit_s': 'double', 'ridge': 'double',
                           'noise': 'double'},
    SolveReadout.Response: {'success': 'boolean', 'message': 'string',
                            'train_mse': 'sequence<double>', 'n_samples': 'uint32'},
}
EXPECTED_CONSTANTS = {
    TeacherSignal: {'WASHOUT': 0, 'TRAINING': 1, 'TEST': 2, 'CLOSED_LOOP': 3, 'DONE': 4},
    SimulatorStatus: {'RUNNING': 0, 'WAITING': 1, 'DIVERGED': 2, 'DONE': 3},
}

# .msg primitive type -> the type name get_fields_and_field_types() reports
_IDL = {'float64': 'double', 'float32': 'float', 'bool': 'boolean', 'string': 'string',
        'uint8': 'uint8', 'uint32': 'uint32', 'uint64': 'uint64', 'int32': 'int32',
        'int64': 'int64'}


def _parse(text):
    """Fields and constants of one .msg section: ({name: idl type}, {name: int value})."""
    fields, constants = {}, {}
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r'(\S+)\s+([A-Za-z_]\w*)\s*=\s*(\S+)', line)
        if m:
            constants[m.group(2)] = int(m.group(3))
            continue
        typ, name = line.split()
        seq = typ.endswith('[]')
        base = typ[:-2] if seq else typ
        idl = _IDL.get(base, base)
        fields[name] = f'sequence<{idl}>' if seq else idl
    return fields, constants


def _source_sections(cls):
    if cls in (SolveReadout.Request, SolveReadout.Response):
        request, response = (SRC / 'srv' / 'SolveReadout.srv').read_text().split('\n---\n')
        return request if cls is SolveReadout.Request else response
    return (SRC / 'msg' / f'{cls.__name__}.msg').read_text()


def _sample(cls):
    """An instance with every field set to a non-default value."""
    if cls is ReadoutOutput:
        m = ReadoutOutput(step=12345, output=[0.25, -1.5], reference=[0.3, -1.4],
                          phase=math.nan, closed_loop=True)
    elif cls is TaskScore:
        m = TaskScore(task='van_der_pol', mse=[1.7e-4, 3.6e-4], mse_combined=2.7e-4,
                      steps_scored=200000, final=True, recovered=True, recovery_time_s=7.0)
    elif cls is TeacherSignal:
        m = TeacherSignal(step=7, teacher=[0.1, 0.2], input=[0.05], reference=[0.11, 0.19],
                          phase=TeacherSignal.TRAINING)
    elif cls is AnchorState:
        m = AnchorState(segment=['L_row0', 'L_row2'], anchored=[True, False],
                        crease_angle=[1.2, 4.9], grip_strength=[0.5, 1.5])
    elif cls is CrawlerState:
        m = CrawlerState(step=4000, x=0.001, y=0.035, heading=0.01, forward_velocity=9e-4,
                         distance=0.0353, gait_phase=-2.5, cycles=9.75, anchored=[True, False])
    elif cls is SimulatorStatus:
        m = SimulatorStatus(step=1000, sim_time=1.0, state=SimulatorStatus.DIVERGED,
                            missed_commands=3, missing_command_policy='hold', fault_active=True,
                            message='diverged at step 1000')
    elif cls is SolveReadout.Request:
        return SolveReadout.Request(washout_s=15.0, fit_s=51.0, ridge=1e-6, noise=1e-5)
    else:
        return SolveReadout.Response(success=True, message='ok', train_mse=[1e-6, 2e-6],
                                     n_samples=51000)
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 3, 500000000, 'sheet'
    return m


def _fields_equal(a, b):
    for name in a.get_fields_and_field_types():
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x):
            assert math.isnan(y), name
        elif isinstance(x, str) or not hasattr(x, '__len__'):
            assert x == y, name
        else:                              # float64[] is an array.array, other arrays lists
            assert list(x) == list(y), name


@pytest.mark.parametrize('cls', list(EXPECTED_FIELDS), ids=lambda c: c.__qualname__)
def test_generated_fields_match_spec_and_source(cls):
    fields = cls.get_fields_and_field_types()
    assert fields == EXPECTED_FIELDS[cls]
    src_fields, src_constants = _parse(_source_sections(cls))
    assert fields == src_fields
    assert src_constants == EXPECTED_CONSTANTS.get(cls, {})
    for name, value in src_constants.items():
        assert getattr(cls, name) == value


@pytest.mark.parametrize('cls', list(EXPECTED_FIELDS), ids=lambda c: c.__qualname__)
def test_serialization_round_trip(cls):
    msg = _sample(cls)
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    back = deserialize_message(data, cls)
    assert type(back) is cls
    _fields_equal(msg, back)
    default = cls()
    _fields_equal(default, deserialize_message(serialize_message(default), cls))


def test_defaults_and_validation():
    m = ReadoutOutput()
    assert m.step == 0 and list(m.output) == [] and list(m.reference) == []
    assert m.closed_loop is False
    # Jazzy checks field values only with ROS_PYTHON_CHECK_FIELDS=1 or check_fields=True
    with pytest.raises(AssertionError):
        TeacherSignal(check_fields=True, phase=256)           # uint8
    with pytest.raises(AssertionError):
        ReadoutOutput(check_fields=True, step=-1)              # uint64
    with pytest.raises(AssertionError):
        AnchorState(check_fields=True, anchored=[1.5])         # bool[]


def test_installed_definitions_are_the_sources():
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        share = Path(get_package_share_directory('origami_rc_ros'))
    except (PackageNotFoundError, OSError):   # OSError: AMENT_PREFIX_PATH not set
        share = Path(sys.prefix) / 'share' / 'origami_rc_ros'
    assert share.is_dir(), f'{share} missing: run tools/build_interfaces.sh'
    assert sorted(SRC.glob('msg/*.msg')) and sorted(SRC.glob('srv/*.srv'))
    for src in sorted(SRC.glob('msg/*.msg')) + sorted(SRC.glob('srv/*.srv')):
        installed = share / src.parent.name / src.name
        assert installed.read_text() == src.read_text(), \
            f'{installed} differs from {src}: rebuild with tools/build_interfaces.sh'


@pytest.fixture
def ros_env(monkeypatch):
    """An isolated DDS domain for this test process and its children."""
    from origami_rc_ros.dds import isolated_env
    monkeypatch.delenv('ROS_STATIC_PEERS', raising=False)
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    env = isolated_env({**os.environ, 'ROS_DOMAIN_ID': str(100 + os.getpid() % 100)})
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return env


def test_service_call_in_process(ros_env):
    rclpy.init()
    try:
        node = rclpy.create_node('test_solve_readout')

        def solve(request, response):
            response.success = request.fit_s > 0
            response.message = f'fit {request.fit_s} s'
            response.train_mse = [request.ridge, request.noise]
            response.n_samples = int(request.fit_s * 1000)
            return response

        node.create_service(SolveReadout, 'solve_readout', solve)
        client = node.create_client(SolveReadout, 'solve_readout')
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SolveReadout.Request(washout_s=15.0, fit_s=51.0,
                                                        ridge=1e-6, noise=1e-5))
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        res = future.result()
        assert res is not None and res.success and res.n_samples == 51000
        assert list(res.train_mse) == [1e-6, 1e-5] and res.message == 'fit 51.0 s'
    finally:
        rclpy.try_shutdown()


PUBLISHER = textwrap.dedent('''
    import sys, time
    import rclpy
    from origami_rc_ros.msg import ReadoutOutput
    rclpy.init()
    try:
        node = rclpy.create_node('test_readout_publisher')
        pub = node.create_publisher(ReadoutOutput, 'readout_output', 10)
        msg = ReadoutOutput(step=0, output=[0.25, -1.5], reference=[], phase=1.25,
                            closed_loop=True)
        msg.header.frame_id = 'sheet'
        t_end = time.monotonic() + float(sys.argv[1])
        while rclpy.ok() and time.monotonic() < t_end:   # SIGTERM/SIGINT shut rclpy down
            msg.step += 1
            try:
                pub.publish(msg)
            except Exception:
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()
''')


def test_readout_output_over_dds_from_child_process(ros_env):
    env = dict(os.environ, **ros_env)
    child = subprocess.Popen([sys.executable, '-c', PUBLISHER, '40'], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    received = []
    try:
        rclpy.init()
        try:
            node = rclpy.create_node('test_readout_subscriber')
            node.create_subscription(ReadoutOutput, 'readout_output', received.append, 10)
            deadline = time.monotonic() + 20.0
            while not received and time.monotonic() < deadline and child.poll() is None:
                rclpy.spin_once(node, timeout_sec=0.1)
        finally:
            rclpy.try_shutdown()
    finally:
        if child.poll() is None:
            child.terminate()
        try:
            out = child.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            child.kill()
            out = child.communicate()[0]
    assert received, ('no ReadoutOutput within 20 s; publisher output:\n'
                      f'{out.decode(errors="replace")}')
    msg = received[0]
    assert isinstance(msg, ReadoutOutput)
    assert msg.step >= 1 and list(msg.output) == [0.25, -1.5] and list(msg.reference) == []
    assert msg.phase == 1.25 and msg.closed_loop is True and msg.header.frame_id == 'sheet'
