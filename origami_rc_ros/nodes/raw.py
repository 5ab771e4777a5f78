"""Lockstep messages as pre-serialized CDR: the per-step publish writes the stamp and the
fixed-length float64 sequences into a template, and the per-step read takes them from the
received bytes, instead of building and converting a typed message each step.

Building a typed ``sensor_msgs/JointState`` of 112 creases and having rclpy serialize it cost
tens of microseconds per step on this machine, converting one back as much again (profile in
docs/BENCHMARKS.md); a lockstep step over DDS is about a millisecond.  The bytes are the
message rclpy would serialize (checked at construction by deserializing the template with
random values and comparing every field), so readers of the typed message, a recorder and
other MCAP tools see no difference.
"""

from __future__ import annotations

import struct
from functools import lru_cache
from typing import Any, Sequence

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from ..bag.types import project_typestore
from ..errors import MessageRefused, OrigamiError

__all__ = ['JointStateReader', 'RawLayout', 'RawMessage', 'RawPoseStamped', 'RawReadoutOutput',
           'clock_bytes', 'stamp_step']

_CDR_LE = b'\x00\x01'         # the encapsulation header of little-endian plain CDR


def _sentinels(count: int, salt: int) -> np.ndarray:
    """Doubles whose byte pattern occurs nowhere else in a template."""
    return 1.0e5 * (salt + 1) + np.random.default_rng(0x5EED + salt).random(count)


class RawLayout:
    """Where a message type's stamp and fixed-length float64 sequences sit in its CDR bytes,
    for one instance's values of everything else (names, frame_id, sequence lengths).

    ``fields``: attribute names of the float64 sequences (their lengths are those of
    ``msg``; empty ones are left out); ``stamp``: the message has ``header.stamp``;
    ``sample``: the bytes of ``msg`` as a writer sent them (the reference for ``matches``:
    CDR padding bytes are whatever the writer left there), default its serialization here."""

    def __init__(self, msg: Any, fields: Sequence[str], stamp: bool = True,
                 sample: bytes | None = None, bools: Sequence[str] = ()) -> None:
        self.msg_type = type(msg)
        self.lengths = {f: len(getattr(msg, f)) for f in fields if len(getattr(msg, f))}
        self.fields = tuple(self.lengths)
        probe = _copy(msg)
        for k, f in enumerate(self.fields):
            setattr(probe, f, _sentinels(self.lengths[f], k).tolist())
        if stamp:
            probe.header.stamp.sec, probe.header.stamp.nanosec = 0x5A5A1234, 0x3C3C5678
        data = _serialized(probe)
        if data[:2] != _CDR_LE:
            raise OrigamiError(f'{self.msg_type.__name__}: not little-endian CDR '
                               f'(header {data[:4].hex()})')
        self.size = len(data)
        self.offsets = {f: _find(data, _sentinels(self.lengths[f], k).astype('<f8').tobytes(),
                                 f) for k, f in enumerate(self.fields)}
        self.stamp_offset = _find(data, struct.pack('<iI', 0x5A5A1234, 0x3C3C5678),
                                  'header.stamp') if stamp else None
        # bool sequences (one byte each): where all-true and all-false serializations differ
        self.bool_lengths = {f: len(getattr(msg, f)) for f in bools if len(getattr(msg, f))}
        self.bool_offsets = {}
        for f, n in self.bool_lengths.items():
            setattr(probe, f, [True] * n)
            ones = _serialized(probe)
            setattr(probe, f, [False] * n)
            diff = np.flatnonzero(np.frombuffer(ones, np.uint8) != np.frombuffer(
                _serialized(probe), np.uint8))
            if len(diff) != n or diff[-1] - diff[0] != n - 1:
                raise OrigamiError(f'{self.msg_type.__name__}.{f}: not found once in the '
                                   'CDR template')
            self.bool_offsets[f] = int(diff[0])
        # everything but the stamp and the sequences' values: what must match on reading
        mask = np.ones(self.size, dtype=bool)
        for f, off in self.offsets.items():
            mask[off:off + 8 * self.lengths[f]] = False
        for f, off in self.bool_offsets.items():
            mask[off:off + self.bool_lengths[f]] = False
        if stamp:
            mask[self.stamp_offset:self.stamp_offset + 8] = False
        reference = _serialized(msg) if sample is None else sample
        if len(reference) != self.size:
            raise OrigamiError(f'{self.msg_type.__name__}: the sample has {len(reference)} '
                               f'bytes, the layout {self.size}')
        # the fixed bytes as a few contiguous runs (compared as bytes: a memcmp each)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
        self._fixed = [(int(a), int(b), bytes(reference[a:b]))
                       for a, b in zip(edges[::2], edges[1::2])]

    def matches(self, data: bytes) -> bool:
        """Whether ``data`` has this layout: same size, and the same bytes outside the stamp
        and the sequences' values (names, frame_id, lengths; the CDR padding bytes included,
        which a writer of ours always leaves as in the template)."""
        if len(data) != self.size:
            return False
        return all(data[a:b] == ref for a, b, ref in self._fixed)

    def read(self, data: bytes, field: str) -> np.ndarray:
        """The sequence ``field`` of ``data`` (a copy)."""
        return np.frombuffer(data, dtype='<f8', count=self.lengths[field],
                             offset=self.offsets[field]).astype(float)

    def read_bools(self, data: bytes, field: str) -> np.ndarray:
        """The bool sequence ``field`` of ``data``; MessageRefused for a byte other than 0
        or 1."""
        raw = np.frombuffer(data, dtype=np.uint8, count=self.bool_lengths[field],
                            offset=self.bool_offsets[field])
        if raw.max(initial=0) > 1:
            raise MessageRefused(f'{self.msg_type.__name__}.{field}: not a bool')
        return raw.astype(np.bool_)

    def read_stamp(self, data: bytes) -> float:
        sec, nanosec = struct.unpack_from('<iI', data, self.stamp_offset)
        return sec + nanosec * 1e-9


class RawMessage:
    """One message type's template for publishing: ``serialize(stamp=(sec, nanosec),
    position=array, ...)`` writes the given parts into the template and returns the bytes."""

    def __init__(self, msg: Any, fields: Sequence[str], stamp: bool = True,
                 bools: Sequence[str] = ()) -> None:
        self.layout = RawLayout(msg, fields, stamp, bools=bools)
        template = _serialized(msg)             # the instance's own values everywhere else
        self.buf = bytearray(template)
        self.views = {f: np.frombuffer(self.buf, dtype='<f8', count=n,
                                       offset=self.layout.offsets[f])
                      for f, n in self.layout.lengths.items()}
        self.views.update({f: np.frombuffer(self.buf, dtype=np.uint8, count=n,
                                            offset=self.layout.bool_offsets[f])
                           for f, n in self.layout.bool_lengths.items()})
        self._check(msg)

    def serialize(self, stamp: tuple[int, int] | None = None, **values: np.ndarray) -> bytes:
        if stamp is not None:
            struct.pack_into('<iI', self.buf, self.layout.stamp_offset, *stamp)
        for f, v in values.items():
            if f in self.views:
                self.views[f][:] = v
            elif len(v):
                raise OrigamiError(f'{self.layout.msg_type.__name__}.{f}: {len(v)} values for '
                                   'an empty sequence of the template')
        return bytes(self.buf)

    def _check(self, msg: Any) -> None:
        """Random values through the template equal the typed message's round trip."""
        rng = np.random.default_rng(1)
        values = {f: rng.standard_normal(n) for f, n in self.layout.lengths.items()}
        values.update({f: rng.random(n) < 0.5 for f, n in self.layout.bool_lengths.items()})
        stamp = (123456, 987654321) if self.layout.stamp_offset is not None else None
        data = self.serialize(stamp, **values)
        back = deserialize_message(data, self.layout.msg_type)
        want = _copy(msg)
        for f, v in values.items():
            setattr(want, f, v.tolist())
        if stamp is not None:
            want.header.stamp.sec, want.header.stamp.nanosec = stamp
        if back != want:
            raise OrigamiError(f'{self.layout.msg_type.__name__}: the CDR template does not '
                               'round-trip')
        self.serialize(stamp and (0, 0), **{f: np.zeros(n)
                                            for f, n in self.layout.lengths.items()},
                       **{f: np.zeros(n, dtype=bool)
                          for f, n in self.layout.bool_lengths.items()})


def _fixed_runs(reference: bytes, variable: list[tuple[int, int]]) -> list[tuple[int, int, bytes]]:
    """The bytes of ``reference`` outside the (offset, length) parts, as contiguous runs."""
    mask = np.ones(len(reference), dtype=bool)
    for at, n in variable:
        mask[at:at + n] = False
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b), bytes(reference[a:b])) for a, b in zip(edges[::2], edges[1::2])]


def clock_bytes(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock as CDR: the encapsulation header and builtin_interfaces/Time (a
    typed Clock cost the simulator about 20 us a step)."""
    return struct.pack('<4siI', _CDR_LE + b'\x00\x00', sec, nanosec)


class RawReadoutOutput:
    """origami_rc_ros/ReadoutOutput of ``n_outputs`` outputs as a CDR template: the stamp,
    step, outputs, phase, closed_loop and refused_messages are written into it (the typed
    message cost the readout about 30 us a step).  Checked at construction against the typed
    message's serialization, as RawMessage."""

    def __init__(self, n_outputs: int) -> None:
        from origami_rc_ros.msg import ReadoutOutput
        self.msg_type = ReadoutOutput
        probe = ReadoutOutput(output=[0.0] * n_outputs, step=0x1D2C3B4A59687766,
                              phase=-1.234567890123e-77, refused_messages=0x0A1B2C3D4E5F6172,
                              closed_loop=True)
        self.template = RawMessage(probe, ['output'])
        data = bytes(self.template.buf)
        self.step_at = _find(data, struct.pack('<Q', probe.step), 'step')
        self.phase_at = _find(data, struct.pack('<d', probe.phase), 'phase')
        self.refused_at = _find(data, struct.pack('<Q', probe.refused_messages),
                                'refused_messages')
        probe.closed_loop = False
        other = _serialized(probe)
        diff = [i for i in range(len(data)) if data[i] != other[i]]
        if len(other) != len(data) or len(diff) != 1:
            raise OrigamiError('ReadoutOutput: closed_loop not found once in the CDR template')
        self.closed_at = diff[0]
        rng = np.random.default_rng(2)      # the template against the typed message
        for closed in (True, False):
            want = ReadoutOutput(step=12345, output=rng.standard_normal(n_outputs).tolist(),
                                 phase=0.25, closed_loop=closed, refused_messages=3)
            want.header.stamp.sec, want.header.stamp.nanosec = 17, 4242
            got = deserialize_message(self.serialize((17, 4242), 12345, np.array(want.output),
                                                     0.25, closed, 3), ReadoutOutput)
            if got != want:
                raise OrigamiError('ReadoutOutput: the CDR template does not round-trip')

        lay = self.template.layout
        self.n_outputs = n_outputs
        self.size = len(data)
        self.fixed = _fixed_runs(data, [(lay.stamp_offset, 8), (lay.offsets['output'],
                                                               8 * n_outputs),
                                        (self.step_at, 8), (self.phase_at, 8),
                                        (self.refused_at, 8), (self.closed_at, 1)])

    def read(self, data: bytes) -> tuple[int, np.ndarray, int, bool] | None:
        """(step, outputs, refused_messages, closed_loop) of a message in this template's
        layout (a readout of ours with as many outputs), None for any other: read it typed."""
        if len(data) != self.size or not all(data[a:b] == ref for a, b, ref in self.fixed):
            return None
        lay = self.template.layout
        return (struct.unpack_from('<Q', data, self.step_at)[0],
                np.frombuffer(data, '<f8', self.n_outputs, lay.offsets['output']).astype(float),
                struct.unpack_from('<Q', data, self.refused_at)[0], data[self.closed_at] != 0)

    def serialize(self, stamp: tuple[int, int], step: int, output: np.ndarray, phase: float,
                  closed_loop: bool, refused_messages: int) -> bytes:
        buf = self.template.buf
        struct.pack_into('<iI', buf, self.template.layout.stamp_offset, *stamp)
        self.template.views['output'][:] = output
        struct.pack_into('<Q', buf, self.step_at, step)
        struct.pack_into('<d', buf, self.phase_at, phase)
        struct.pack_into('<Q', buf, self.refused_at, refused_messages)
        buf[self.closed_at] = 1 if closed_loop else 0
        return bytes(buf)


class RawPoseStamped:
    """geometry_msgs/PoseStamped of one frame as a CDR template: the stamp, position and
    orientation are written into it (the crawler's body pose goes out every step)."""

    _PARTS = ('position.x', 'position.y', 'position.z', 'orientation.x', 'orientation.y',
              'orientation.z', 'orientation.w')

    def __init__(self, frame_id: str) -> None:
        from geometry_msgs.msg import PoseStamped
        probe = PoseStamped()
        probe.header.frame_id = frame_id
        probe.header.stamp.sec, probe.header.stamp.nanosec = 0x5A5A1234, 0x3C3C5678
        marks = _sentinels(len(self._PARTS), 9)
        for part, v in zip(self._PARTS, marks):
            head, attr = part.split('.')
            setattr(getattr(probe.pose, head), attr, float(v))
        data = _serialized(probe)
        self.stamp_at = _find(data, struct.pack('<iI', 0x5A5A1234, 0x3C3C5678), 'header.stamp')
        self.at = [_find(data, struct.pack('<d', v), part) for part, v in zip(self._PARTS, marks)]
        self.buf = bytearray(data)
        self.size = len(data)
        self.fixed = _fixed_runs(data, [(self.stamp_at, 8)] + [(at, 8) for at in self.at])
        got = deserialize_message(self.serialize((7, 8), (1.0, -2.0, 3.5),
                                                 (0.0, 0.0, 0.6, 0.8)), PoseStamped)
        want = PoseStamped()
        want.header.frame_id = frame_id
        want.header.stamp.sec, want.header.stamp.nanosec = 7, 8
        want.pose.position.x, want.pose.position.y, want.pose.position.z = 1.0, -2.0, 3.5
        want.pose.orientation.z, want.pose.orientation.w = 0.6, 0.8
        want.pose.orientation.x = want.pose.orientation.y = 0.0
        if got != want:
            raise OrigamiError('PoseStamped: the CDR template does not round-trip')

    def read(self, data: bytes) -> tuple[tuple[int, int], tuple[float, ...]] | None:
        """((sec, nanosec), (x, y, z, qx, qy, qz, qw)) of a pose in this template's layout
        (the same frame), None for any other: read it typed."""
        if len(data) != self.size or not all(data[a:b] == ref for a, b, ref in self.fixed):
            return None
        return (struct.unpack_from('<iI', data, self.stamp_at),
                tuple(struct.unpack_from('<d', data, at)[0] for at in self.at))

    def serialize(self, stamp: tuple[int, int], position: Sequence[float],
                  orientation: Sequence[float]) -> bytes:
        struct.pack_into('<iI', self.buf, self.stamp_at, *stamp)
        for at, v in zip(self.at, (*position, *orientation)):
            struct.pack_into('<d', self.buf, at, v)
        return bytes(self.buf)


def stamp_step(data: bytes, dt: float) -> int:
    """Step k of a stamped message's raw bytes, from its stamp t = (k + 1/2) dt.  The header
    is a message's first field, so its stamp is at bytes 4-12 of any CDR writer's message."""
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return int(round((sec + nanosec * 1e-9) / dt - 0.5))


class JointStateReader:
    """The sample step and positions of raw JointState bytes: from the writer's layout when
    the bytes have it (our simulator's template, or a bag of it replayed), else through the
    typed message (any other writer).  ``match_names(names)`` maps a message's names to the
    indices of the wanted creases (and refuses names it cannot use), or (indices, extra) where
    the caller needs more per set of names (``extra`` of the message read last is in
    ``selected``); it runs on the first message and on every message whose names differ from
    the layout's."""

    def __init__(self, dt: float, match_names) -> None:
        from sensor_msgs.msg import JointState
        self.msg_type = JointState
        self.dt = dt
        self.match_names = match_names
        self.layout: RawLayout | None = None
        self.names: list[str] | None = None   # of the last message read by name
        self.index: np.ndarray | None = None       # for the names of the last typed read
        self.layout_index: np.ndarray | None = None   # for the layout's names
        self.extra = self.layout_extra = self.selected = None   # match_names' extras
        self.fast = 0                     # messages read through the layout
        self.typed = 0                    # and through the typed message

    def read(self, data: bytes) -> tuple[int, np.ndarray]:
        """(step, the wanted creases' positions in match_names' order); MessageRefused for a
        message that cannot be used (undecodable, names match_names refuses, positions
        missing or not finite): the caller counts it and goes on."""
        if self.layout is not None and self.layout.matches(data):
            self.fast += 1
            position = self.layout.read(data, 'position')[self.layout_index]
            self.selected = self.layout_extra
        else:
            position = self.read_typed(data)
            self.selected = self.extra
        if not np.all(np.isfinite(position)):
            raise MessageRefused('joint_states: a position is NaN or Inf')
        return stamp_step(data, self.dt), position

    def read_next(self, data: bytes, last_k: int,
                  allow_gaps: bool = False) -> tuple[int, np.ndarray]:
        """``read``, and MessageRefused unless the sample is the one after step ``last_k``
        (a duplicate, one out of order, a second publisher's).  ``allow_gaps`` (real time:
        samples a reader fell too far behind for are gone): any later sample; the caller
        counts the ones lost."""
        k, position = self.read(data)
        if k != last_k + 1 and not (allow_gaps and k > last_k):
            raise MessageRefused(f'joint_states: sample for step {k} after step {last_k} (a '
                                 'duplicate or a second publisher)')
        return k, position

    def read_typed(self, data: bytes) -> np.ndarray:
        try:
            msg = deserialize_message(data, self.msg_type)
        except Exception as exc:      # noqa: BLE001 - whatever the bytes were, they are refused
            raise MessageRefused(f'joint_states: undecodable ({exc.__class__.__name__})') \
                from None
        self.typed += 1
        names = list(msg.name)
        position = np.asarray(msg.position, dtype=float)
        if len(position) != len(names):
            raise MessageRefused(f'joint_states: {len(position)} positions for {len(names)} '
                                 'names')
        if names != self.names:
            try:
                matched = self.match_names(names)
            except OrigamiError as exc:
                raise MessageRefused(f'joint_states: {exc}') from None
            index, extra = matched if isinstance(matched, tuple) else (matched, None)
            self.index, self.extra, self.names = index, extra, names
        if self.layout is None and len(position):
            # the fast path reads by this writer's names, whatever other writers send later
            self.layout = RawLayout(msg, ['position', 'velocity'], sample=data)
            self.layout_index, self.layout_extra = self.index, self.extra
        return position[self.index]


def _copy(msg: Any) -> Any:
    return deserialize_message(serialize_message(msg), type(msg))


@lru_cache(maxsize=1)
def _typestore():
    return project_typestore()


def _serialized(msg: Any) -> bytes:
    """The message's CDR, exactly as long as the message, with zero padding.  rclpy's
    serialize_message is not: for some types (sensor_msgs/JointState: 4 bytes with
    velocities, 8 without) it returns bytes of its buffer past the message's end, which a raw
    publish would send and a strict CDR reader (rosbags: "CDR message size mismatch")
    refuses, and its padding bytes are whatever the buffer held.  So the message is read
    back by rosbags at the length where rosbags' serializer ends, and rosbags' bytes are
    used (deterministic padding: the same run writes the same bag)."""
    data = serialize_message(msg)
    cls = type(msg)
    typename = f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'
    store = _typestore()
    for cut in range(16):
        head = data[:len(data) - cut]
        try:
            parsed = store.deserialize_cdr(head, typename)
        except Exception:       # noqa: BLE001 - too long or too short: try the next length
            continue
        again = bytes(store.serialize_cdr(parsed, typename))
        if len(again) == len(head):
            return again
    raise OrigamiError(f'{typename}: could not find the end of its CDR serialization')


def _find(data: bytes, pattern: bytes, what: str) -> int:
    at = data.find(pattern)
    if at < 0 or data.find(pattern, at + 1) >= 0:
        raise OrigamiError(f'CDR template: {what} not found once')
    return at
