"""Reading the project's bags (rosbag2 folders or bare .mcap files) through rosbags AnyReader.

Missing, foreign and incomplete files raise the errors of ``errors.py`` with a message that
says what is wrong and what to do; they never surface as a traceback of the storage layer."""

from __future__ import annotations

import mmap
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Iterable, Iterator, NamedTuple

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag2.errors import ReaderError

from .errors import (BagDamagedError, BagError, BagIncompleteError, BagNotFoundError,
                     ForeignFileError)
from .types import project_typestore

__all__ = ['BagReader', 'TopicInfo', 'mcap_files', 'check_bag_path', 'check_crcs',
           'absolute_topic', 'TopicRef', 'crc_of', 'summary_crc']

MCAP_MAGIC = b'\x89MCAP0\r\n'


class TopicRef(NamedTuple):
    """The topic (fully qualified) and type of a message read from a bag."""
    topic: str
    msgtype: str


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    msgtype: str
    count: int
    offered_qos: list[Any]


# magic (8), header record (opcode 1 + length 8 + two empty strings 8), footer record
# (opcode 1 + length 8 + 20), magic (8)
MIN_CLOSED_MCAP = 8 + 17 + 29 + 8


# footer record: opcode, length (20), summary_start, summary_offset_start, summary_crc
FOOTER = struct.Struct('<BQQQI')
# data end record: opcode, length (4), data_section_crc
DATA_END = struct.Struct('<BQI')
CRC_BLOCK = 1 << 22


def absolute_topic(name: str) -> str:
    """A topic name as rosbag2 records it, fully qualified (a relative name of the project's
    nodes in the root namespace, as bags written before 2026-12-17 hold them)."""
    return name if name.startswith('/') else '/' + name


def crc_of(buf: Any, start: int, end: int, crc: int = 0) -> int:
    """CRC-32 of ``buf[start:end]`` (bytes or an mmap), read in blocks."""
    for at in range(start, end, CRC_BLOCK):
        crc = zlib.crc32(buf[at:min(end, at + CRC_BLOCK)], crc)
    return crc


def summary_crc(buf: Any, footer_at: int, summary_start: int) -> int:
    """The summary CRC as MCAP defines it: the summary section, then the footer record up to
    its CRC field (its opcode, length, summary_start and summary_offset_start)."""
    return zlib.crc32(buf[footer_at:footer_at + FOOTER.size - 4],
                      crc_of(buf, summary_start, footer_at))


def check_crcs(f: Path, bag: Path | None = None) -> None:
    """The footer, the summary CRC and the data-section CRC of a closed MCAP file (the
    latter covers every chunk: a flipped byte anywhere before the summary shows here; zero
    CRCs, as rosbags and rosbag2 write some of them, are not checked).  BagDamagedError
    naming the part that does not match."""
    size = f.stat().st_size
    footer_at = size - 8 - FOOTER.size
    recover = (f'; `origami-rc bag recover {bag or f}` keeps every chunk whose CRC checks '
               'out')
    with f.open('rb') as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        op, length, summary_start, offsets_start, s_crc = FOOTER.unpack_from(buf, footer_at)
        if op != 0x02 or length != 20 or not (summary_start == 0 or 8 < summary_start
                                               <= footer_at) or offsets_start > footer_at:
            raise BagDamagedError(f'{f}: the MCAP footer is damaged' + recover)
        if summary_start and s_crc and summary_crc(buf, footer_at, summary_start) != s_crc:
            raise BagDamagedError(f'{f}: the summary CRC does not match (the index at the '
                                  'end of the file was altered)' + recover)
        data_end_at = (summary_start or footer_at) - DATA_END.size
        if data_end_at < 8:
            raise BagDamagedError(f'{f}: the MCAP data end record is damaged' + recover)
        op, length, data_crc = DATA_END.unpack_from(buf, data_end_at)
        if op != 0x0F or length != 4:
            raise BagDamagedError(f'{f}: the MCAP data end record is damaged' + recover)
        if data_crc and crc_of(buf, 0, data_end_at) != data_crc:
            raise BagDamagedError(f'{f}: the data-section CRC does not match (messages, '
                                  'chunks or definitions were altered)' + recover)


def mcap_files(path: Path) -> list[Path]:
    return sorted(path.glob('*.mcap')) if path.is_dir() else [path]


def check_bag_path(path: str | Path) -> Path:
    """The bag's path after checking that it exists, is MCAP and was closed; else a clear error."""
    p = Path(path)
    if not p.exists():
        raise BagNotFoundError(f'bag {p} does not exist')
    files = mcap_files(p)
    if p.is_dir() and not files:
        if (p / 'metadata.yaml').exists():
            raise ForeignFileError(f'bag {p} has no MCAP file (only MCAP storage is supported)')
        raise ForeignFileError(f'{p} is a folder but not a rosbag2 bag '
                               '(no metadata.yaml, no .mcap)')
    for f in files:
        with f.open('rb') as fh:
            head = fh.read(8)
            size = f.stat().st_size
            tail = b''
            if size >= 8:
                fh.seek(size - 8)
                tail = fh.read(8)
        if head != MCAP_MAGIC:
            raise ForeignFileError(f'{f} is not an MCAP file (starts with {head[:8]!r})')
        if size < MIN_CLOSED_MCAP:     # the magic alone passed as a closed file (issue 14)
            raise BagIncompleteError(
                f'{f} holds {size} bytes, too few for a closed MCAP file (header, footer and '
                f'magic need {MIN_CLOSED_MCAP}); `origami-rc bag recover {p}` rebuilds what '
                'it can')
        if tail != MCAP_MAGIC:
            raise BagIncompleteError(
                f'{f} was not closed (recorder killed?): no MCAP summary; '
                f'`origami-rc bag recover {p}` rebuilds a complete bag from what was written')
        check_crcs(f, p)
    if p.is_dir() and not (p / 'metadata.yaml').exists():
        raise BagIncompleteError(f'bag {p} has no metadata.yaml (recorder killed?); '
                                 f'`origami-rc bag recover {p}` rebuilds it')
    return p


class BagReader:
    """A closed bag, opened as a context manager: topics, counts, time span, messages."""

    def __init__(self, path: str | Path) -> None:
        self.path = check_bag_path(path)
        # AnyReader takes any path ending in .bag for a ROS 1 bag: open such a folder's file
        source = mcap_files(self.path)[0] if self.path.suffix == '.bag' else self.path
        try:
            self._reader = AnyReader([source], default_typestore=project_typestore())
        except (AnyReaderError, OSError) as exc:
            raise ForeignFileError(f'{self.path} cannot be read as a bag: {exc}') from None

    def __enter__(self) -> BagReader:
        try:
            self._reader.open()
        except (AnyReaderError, OSError, ValueError, KeyError, TypeError, IndexError,
                struct.error, EOFError) as exc:   # a damaged file: one message, no traceback
            raise BagError(f'{self.path} cannot be opened as a bag: '
                           f'{exc.__class__.__name__}: {exc}') from None
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._reader.close()

    @property
    def connections(self) -> list[Connection]:
        return list(self._reader.connections)

    def topics(self) -> list[TopicInfo]:
        """The bag's topics, fully qualified (as rosbag2 records them)."""
        return [TopicInfo(absolute_topic(c.topic), c.msgtype, c.msgcount,
                          list(getattr(c.ext, 'offered_qos_profiles', []) or []))
                for c in self._reader.connections]

    @property
    def start_ns(self) -> int:
        return self._reader.start_time

    @property
    def end_ns(self) -> int:
        return self._reader.end_time

    @property
    def message_count(self) -> int:
        return self._reader.message_count

    def raw(self, topics: Iterable[str] | None = None) -> Iterator[tuple[TopicRef, int, bytes]]:
        """(topic and type, log time [ns], CDR bytes) in log-time order; topics named fully
        qualified or relative to the root namespace.  A chunk whose CRC does not match is a
        BagDamagedError (rosbags checks every chunk it reads)."""
        wanted = None if topics is None else {absolute_topic(t) for t in topics}
        refs = {id(c): TopicRef(absolute_topic(c.topic), c.msgtype)
                for c in self._reader.connections}
        conns = [c for c in self._reader.connections
                 if wanted is None or refs[id(c)].topic in wanted]
        if not conns:
            return
        try:
            for conn, t, data in self._reader.messages(connections=conns):
                yield refs[id(conn)], t, data
        except (AnyReaderError, ReaderError) as exc:
            raise BagDamagedError(f'{self.path}: {exc}; `origami-rc bag recover {self.path}` '
                                  'keeps every chunk whose CRC checks out') from None

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time [ns], decoded message) in log-time order."""
        for conn, t, data in self.raw(topics):
            yield conn.topic, t, self.decode(data, conn.msgtype)

    def decode(self, data: bytes, msgtype: str) -> Any:
        try:
            return self._reader.deserialize(data, msgtype)
        except AnyReaderError as exc:
            raise BagError(f'{self.path}: cannot decode a {msgtype}: {exc}') from None
