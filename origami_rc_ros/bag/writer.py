"""Writing rosbag2 bags in MCAP storage from CDR bytes as received (through rosbags).

Bags use rosbag2 metadata version 8, which ``ros2 bag`` loads on Humble and Jazzy (version 9
changed the ``offered_qos_profiles`` format and does not load on Humble).  A bag killed before
``close()`` has no metadata.yaml and no MCAP summary; to keep such a bag readable up to the
last ``flush_period`` s, the open MCAP chunk is closed and flushed to disk at that period
(``origami-rc bag recover`` rebuilds the complete bag from what is on disk).
"""

from __future__ import annotations

import struct
import time
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Sequence

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys.base import Nodetype

from .errors import BagError, BagExistsError, BagWriteError
from .types import project_typestore

__all__ = ['BagWriter', 'BAG_VERSION', 'header_stamp_ns', 'LogTimes', 'stamped_first']

BAG_VERSION = 8

@lru_cache(maxsize=None)
def stamped_first(msgtype: str) -> bool:
    """Whether the type's CDR payload starts with a builtin_interfaces/Time (directly, or as
    the stamp of a leading std_msgs/Header): then its sim-time stamp is the message's log
    time.  From the type definitions, so every stamped type counts (a hand-kept list missed
    geometry_msgs/PoseStamped and CrawlerState, which were logged at the latest /clock)."""
    if msgtype in ('std_msgs/msg/Header', 'builtin_interfaces/msg/Time'):
        return True
    fields = project_typestore().fielddefs.get(msgtype)
    if not fields or not fields[1]:
        return False
    kind, name = fields[1][0][1][0], fields[1][0][1][1]
    return kind == Nodetype.NAME and name in ('std_msgs/msg/Header',
                                              'builtin_interfaces/msg/Time')


def header_stamp_ns(msgtype: str, data: bytes | memoryview) -> int | None:
    """The leading stamp of a CDR message [ns], or None if the type has none."""
    if len(data) < 12 or not stamped_first(msgtype):
        return None
    endian = '<' if data[1] == 1 else '>'       # CDR encapsulation: 0x0001 little endian
    sec, nsec = struct.unpack_from(endian + 'iI', data, 4)
    return sec * 1_000_000_000 + nsec


class LogTimes:
    """The log time of each recorded message [ns], in sim time.

    * a stamped message (its type starts with a Header or a Time): its stamp;
    * a lockstep command (``command_topic``, given with the control period ``dt``): the start
      of the step it drives, ``n dt`` for the n-th command (the readout publishes command n
      for step n; at filing commands were logged at the newest best-effort /clock, which lost
      messages: log times lagged by up to 96 ms and 6,353 pairs shared one);
    * anything else: the newest stamp seen on a stamped topic."""

    def __init__(self, command_topic: str | None = None, dt: float = 0.0) -> None:
        self.command_topic = command_topic if dt > 0 else None
        self.dt_ns = dt * 1e9
        self.commands = 0
        self.newest = 0

    def __call__(self, topic: str, msgtype: str, data: bytes | memoryview) -> int:
        stamp = header_stamp_ns(msgtype, data)
        if stamp is not None:
            self.newest = max(self.newest, stamp)
            return stamp
        if topic == self.command_topic:
            self.commands += 1
            return int(round((self.commands - 1) * self.dt_ns))
        return self.newest


class BagWriter:
    """A rosbag2 bag (MCAP storage) written from raw CDR messages; use as a context manager.

    ``add_topic`` registers a topic (type definitions from the project typestore, the offered
    QoS profiles as given); ``write`` appends one message at a log time in nanoseconds."""

    def __init__(self, path: str | Path, flush_period: float = 1.0) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagExistsError(f'bag path {self.path} exists: choose a new path (a recording '
                                 'never overwrites one)')
        if not flush_period > 0:
            raise BagError(f'flush_period = {flush_period} is invalid: allowed > 0 s')
        self.flush_period = float(flush_period)
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._typestore = project_typestore()
        self._connections: dict[str, Connection] = {}
        self._next_flush = 0.0
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def open(self) -> None:
        try:
            self._writer.open()
        except OSError as exc:            # e.g. a path under /proc, a read-only folder
            raise BagError(f'cannot create the bag {self.path}: {exc.strerror}') from None
        self._next_flush = time.monotonic() + self.flush_period

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> Connection:
        if topic in self._connections:
            raise BagError(f'topic {topic} is already in the bag')
        if msgtype not in self._typestore.fielddefs:
            raise BagError(f'message type {msgtype} of {topic} is unknown to the bag typestore')
        conn = self._writer.add_connection(topic, msgtype, typestore=self._typestore,
                                           offered_qos_profiles=list(qos))
        self._connections[topic] = conn
        self.counts[topic] = 0
        return conn

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        try:
            self._writer.write(self._connections[topic], int(log_time_ns), data)
            self.counts[topic] += 1
            now = time.monotonic()
            if now >= self._next_flush:
                self.flush()
                self._next_flush = now + self.flush_period
        except OSError as exc:            # a full disk: what was flushed stays readable
            raise BagWriteError(
                f'writing {self.path} failed after {sum(self.counts.values())} messages: '
                f'{exc.strerror}; the bag holds what was flushed before (at most '
                f'{self.flush_period:g} s is lost): `origami-rc bag recover {self.path}`') \
                from None

    def flush(self) -> None:
        """Closes the open MCAP chunk and pushes it to disk, so that a killed recorder loses
        at most what came after (rosbags 0.11 MCAP storage: ``close_chunk`` and ``bio``)."""
        storage = self._writer.storage
        if storage is None:
            return
        chunk = getattr(storage, 'chunk', None)
        if chunk is not None and chunk.bio.tell():
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        """Writes the MCAP summary and metadata.yaml; BagWriteError if the disk refuses them
        (the bag is then one that ``bag recover`` repairs)."""
        if self._writer.storage is not None:
            try:
                self._writer.close()
                self._rosbag2_file_name()
            except OSError as exc:
                self._writer.storage = None
                raise BagWriteError(f'closing {self.path} failed: {exc.strerror}; '
                                    f'`origami-rc bag recover {self.path}` repairs it') from None

    def _rosbag2_file_name(self) -> None:
        """rosbag2 names a bag's file ``<folder>_0.mcap``; rosbags writes ``<folder>.mcap``
        (``crawl.mcap.mcap`` for a bag folder ``crawl.mcap``).  Renamed once closed, and the
        two places of metadata.yaml that name it changed line by line (nothing else in it
        moves)."""
        old = f'{self.path.name}.mcap'
        new = f'{self.path.name}_0.mcap'
        (self.path / old).rename(self.path / new)
        meta = self.path / 'metadata.yaml'
        lines = meta.read_text().splitlines(keepends=True)
        for i, line in enumerate(lines):
            stripped = line.strip()
            if stripped in (f'path: {old}', f'- {old}'):
                lines[i] = line.replace(old, new)
        meta.write_text(''.join(lines))
