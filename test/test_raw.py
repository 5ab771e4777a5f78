"""Pre-serialized CDR of the lockstep messages (nodes/raw.py): the bytes are the typed
message's, a reader takes the fast path only on the writer's exact layout, and anything else
goes through the typed message.  rclpy's serialization only: no DDS, no context."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from origami_rc_ros.bag.types import project_typestore
from origami_rc_ros.errors import MessageRefused, OrigamiError, ParameterError
from origami_rc_ros.nodes.common import stamp, stamp_parts
from origami_rc_ros.nodes.raw import JointStateReader, RawLayout, RawMessage, stamp_step


def _joint_state(n: int, velocity: bool) -> JointState:
    return JointState(name=[f'crease_{k:03d}' for k in range(n)], position=[0.0] * n,
                      velocity=[0.0] * n if velocity else [])


@pytest.mark.parametrize('n, velocity', [(112, True), (40, False), (1, True)])
def test_template_bytes_are_the_typed_message(n, velocity):
    raw = RawMessage(_joint_state(n, velocity), ['position', 'velocity'])
    rng = np.random.default_rng(n)
    for t in (0.0005, 12.3455, 99999.9995):
        p, v = rng.standard_normal(n), rng.standard_normal(n)
        data = raw.serialize(stamp_parts(t), position=p, velocity=v if velocity else ())
        back = deserialize_message(data, JointState)
        assert back.header.stamp == stamp(t)
        assert list(back.name) == [f'crease_{k:03d}' for k in range(n)]
        assert np.array_equal(np.asarray(back.position), p)            # every bit
        assert np.array_equal(np.asarray(back.velocity), v if velocity else np.zeros(0))
        typed = JointState(name=back.name, position=p.tolist(),
                           velocity=v.tolist() if velocity else [])
        typed.header.stamp = stamp(t)
        assert deserialize_message(serialize_message(typed), JointState) == back
        assert stamp_step(data, 1e-3) == int(round(t / 1e-3 - 0.5))
        # a strict reader (rosbags) takes the bytes as they are: no bytes past the message
        parsed = project_typestore().deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        assert np.array_equal(parsed.position, p)
    if not velocity:             # values for a sequence the template has empty: refused
        with pytest.raises(OrigamiError, match='empty sequence'):
            raw.serialize(position=np.zeros(n), velocity=np.zeros(3))


def test_command_template_and_layout_read_back():
    n = 34
    msg = Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(
        label='creases', size=n, stride=n)]), data=[0.0] * n)
    raw = RawMessage(msg, ['data'], stamp=False)
    values = np.linspace(0.5, 5.5, n)
    data = raw.serialize(data=values)
    assert np.array_equal(np.asarray(deserialize_message(data, Float64MultiArray).data), values)
    layout = RawLayout(deserialize_message(data, Float64MultiArray), ['data'], stamp=False,
                       sample=data)
    assert layout.matches(data) and np.array_equal(layout.read(data, 'data'), values)
    assert layout.matches(raw.serialize(data=values[::-1]))       # other values: same layout
    assert not layout.matches(data[:-8])                         # another length
    other = Float64MultiArray(data=values.tolist())              # no dim: another layout
    assert not layout.matches(serialize_message(other))


def test_reader_takes_the_fast_path_only_on_the_writers_layout():
    n = 12
    raw = RawMessage(_joint_state(n, True), ['position', 'velocity'])
    wanted = [f'crease_{k:03d}' for k in (3, 0, 7)]
    calls = []

    def match(names):
        calls.append(list(names))
        pos = {name: i for i, name in enumerate(names)}
        missing = [w for w in wanted if w not in pos]
        if missing:
            raise ParameterError('joint_states.name', missing, 'the sensor creases')
        return np.array([pos[w] for w in wanted])

    reader = JointStateReader(1e-3, match)
    p = np.arange(n, dtype=float) + 0.25
    for k in range(5):
        step, phi = reader.read(raw.serialize(stamp_parts((k + 0.5) * 1e-3), position=p + k,
                                              velocity=p))
        assert step == k and np.array_equal(phi, (p + k)[[3, 0, 7]])
    assert (reader.typed, reader.fast) == (1, 4) and len(calls) == 1
    # a typed writer with the names in another order: read by name, not by position
    names = [f'crease_{k:03d}' for k in range(n)][::-1]
    msg = JointState(name=names, position=(p[::-1]).tolist())
    msg.header.stamp = stamp(5.5e-3)
    step, phi = reader.read(serialize_message(msg))
    assert step == 5 and np.array_equal(phi, p[[3, 0, 7]]) and len(calls) == 2
    # names without the sensor creases: refused with the field, not misread (the caller
    # counts it and goes on: at filing such a message made readout and gait exit 2)
    bad = JointState(name=['a', 'b', 'c'], position=[1.0, 2.0, 3.0])
    with pytest.raises(MessageRefused, match='joint_states.name'):
        reader.read(serialize_message(bad))
    # fewer positions than names: a clear refusal, not an IndexError
    short = JointState(name=[f'crease_{k:03d}' for k in range(n)], position=[1.0] * 5)
    with pytest.raises(MessageRefused, match='5 positions for 12 names'):
        reader.read(serialize_message(short))
    # non-finite positions, on the fast path too, and bytes that are no JointState
    with pytest.raises(MessageRefused, match='NaN or Inf'):
        reader.read(raw.serialize(stamp_parts(0.0105), position=p * np.nan, velocity=p))
    with pytest.raises(MessageRefused, match='undecodable'):
        reader.read(b'\x00\x01\x00\x00' + bytes(range(40)))
    step, phi = reader.read(raw.serialize(stamp_parts(0.0115), position=p, velocity=p))
    assert step == 11 and np.array_equal(phi, p[[3, 0, 7]])          # and it goes on


def test_reader_keeps_the_callers_extra_per_set_of_names_and_reads_in_step_order():
    """The gait node maps positions to crease ids: those of the message read last (the
    writer's on the fast path), even after a message with other names came between."""
    n = 6
    raw = RawMessage(_joint_state(n, False), ['position', 'velocity'])

    def match(names):
        index = np.arange(len(names))
        return index, np.array([int(name[7:]) for name in names])

    reader = JointStateReader(1e-3, match)
    p = np.arange(n, dtype=float)
    reader.read_next(raw.serialize(stamp_parts(0.5e-3), position=p, velocity=()), -1)
    assert np.array_equal(reader.selected, np.arange(n))
    other = JointState(name=[f'crease_{k:03d}' for k in range(n)][::-1], position=p.tolist())
    other.header.stamp = stamp(1.5e-3)
    reader.read_next(serialize_message(other), 0)
    assert np.array_equal(reader.selected, np.arange(n)[::-1])
    k, phi = reader.read_next(raw.serialize(stamp_parts(2.5e-3), position=p, velocity=()), 1)
    assert k == 2 and reader.fast == 1 and np.array_equal(reader.selected, np.arange(n))
    with pytest.raises(MessageRefused, match='step 2 after step 2'):
        reader.read_next(raw.serialize(stamp_parts(2.5e-3), position=p, velocity=()), 2)
