"""Writing rosbag2 bags in MCAP storage from CDR bytes as received.

rosbags keeps the bag: the type store (message definitions and RIHS01 type hashes), the
connections and metadata.yaml in rosbag2 version 8, which ``ros2 bag`` loads on Humble and
Jazzy (version 9 changed the ``offered_qos_profiles`` format and does not load on Humble).
The MCAP file itself is written by the ``mcap`` library (``McapStorage``): rosbags' own MCAP
writer puts no CRC anywhere and cannot compress chunks, so a flipped byte went unnoticed.
Here every chunk, the data section and the summary carry a CRC, chunks are zstd-compressed,
and each channel carries ``offered_qos_profiles`` and ``topic_type_hash`` as rosbag2 writes
them; the file is named ``<folder>_0.mcap`` as rosbag2 names it.

A bag killed before ``close()`` has no metadata.yaml and no MCAP summary; to keep such a bag
readable up to the last ``flush_period`` s, the open MCAP chunk is closed and flushed to disk
at that period (``origami-rc bag recover`` rebuilds the complete bag from what is on disk).
"""

from __future__ import annotations

import struct
import time
from functools import lru_cache, partial
from importlib.metadata import version
from pathlib import Path
from types import TracebackType
from typing import Sequence

from mcap.writer import CompressionType
from mcap.writer import Writer as McapLibraryWriter
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.typesys.base import Nodetype

from .errors import BagError, BagExistsError, BagWriteError
from .types import project_typestore

__all__ = ['BagWriter', 'BAG_VERSION', 'CHUNK_COMPRESSIONS', 'McapStorage', 'header_stamp_ns',
           'LogTimes', 'stamped_first']

BAG_VERSION = 8

# chunk compression name -> the mcap library's; 'zstd' is the default (bench/bench_recording.py)
CHUNK_COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                      'none': CompressionType.NONE}
# rosbag2's MCAP chunk size (the mcap C++ library's default, 768 KiB)
CHUNK_SIZE = 768 * 1024
LIBRARY = f'origami_rc_ros (mcap-python {version("mcap")}, rosbags {version("rosbags")})'


class McapStorage:
    """rosbags' storage-writer protocol on the mcap library's writer (CRCs, compression).

    rosbags calls ``add_msgtype`` and ``add_connection`` with its connections (the schema text
    and RIHS01 hash from the type store), ``write`` per message and ``close`` with the
    serialized metadata, which goes into the MCAP metadata record ``rosbag2`` (key
    ``serialized_metadata``) as rosbag2 writes it."""

    def __init__(self, path: Path, compression: CompressionMode, *,
                 chunk_compression: str = 'zstd', chunk_size: int = CHUNK_SIZE) -> None:
        _ = compression           # rosbags' message/file compression: not used, always NONE
        self.path = path / f'{path.name}_0.mcap'
        self._file = self.path.open('xb')
        self._mcap = McapLibraryWriter(self._file, chunk_size=chunk_size,
                                       compression=CHUNK_COMPRESSIONS[chunk_compression],
                                       enable_crcs=True, enable_data_crcs=True)
        self._mcap.start(profile='ros2', library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}

    def add_msgtype(self, connection: Connection) -> None:
        encoding = ('ros2msg' if connection.msgdef.format == MessageDefinitionFormat.MSG
                    else 'ros2idl')
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            connection.msgtype, encoding, connection.msgdef.data.encode())

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        ext = connection.ext
        assert isinstance(ext, ConnectionExtRosbag2)
        self._channels[connection.id] = self._mcap.register_channel(
            connection.topic, ext.serialization_format, self._schemas[connection.msgtype],
            {'offered_qos_profiles': offered_qos_profiles,
             'topic_type_hash': connection.digest})

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self._mcap.add_message(self._channels[connection.id], log_time=timestamp,
                               data=bytes(data), publish_time=timestamp)

    def flush(self) -> None:
        """The open chunk closed and pushed to the file (what a SIGKILL cannot take)."""
        self._mcap.flush()

    def close(self, version: int, metadata: str) -> None:
        _ = version
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': metadata})
        self._mcap.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class _Rosbag2Writer(Writer):
    """rosbags' rosbag2 writer with the MCAP storage above."""

    def __init__(self, path: Path, chunk_compression: str) -> None:
        super().__init__(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.STORAGE_PLUGINS = {StoragePlugin.MCAP: partial(   # type: ignore[misc]
            McapStorage, chunk_compression=chunk_compression)}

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

    def __init__(self, path: str | Path, flush_period: float = 1.0,
                 compression: str = 'zstd') -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagExistsError(f'bag path {self.path} exists: choose a new path (a recording '
                                 'never overwrites one)')
        if not flush_period > 0:
            raise BagError(f'flush_period = {flush_period} is invalid: allowed > 0 s')
        if compression not in CHUNK_COMPRESSIONS:
            raise BagError(f'compression = {compression!r} is invalid: allowed '
                           + ', '.join(CHUNK_COMPRESSIONS))
        self.flush_period = float(flush_period)
        self._writer = _Rosbag2Writer(self.path, compression)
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
        """Closes the open MCAP chunk and pushes it to the file, so that a killed recorder
        loses at most what came after."""
        if self._writer.storage is not None:
            self._writer.storage.flush()

    def close(self) -> None:
        """Writes the MCAP summary and metadata.yaml; BagWriteError if the disk refuses them
        (the bag is then one that ``bag recover`` repairs)."""
        if self._writer.storage is not None:
            try:
                self._writer.close()
            except OSError as exc:
                self._writer.storage = None
                raise BagWriteError(f'closing {self.path} failed: {exc.strerror}; '
                                    f'`origami-rc bag recover {self.path}` repairs it') from None
