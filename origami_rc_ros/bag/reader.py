"""Reading the project's bags (rosbag2 folders or bare .mcap files) through rosbags AnyReader.

Missing, foreign and incomplete files raise the errors of ``errors.py`` with a message that
says what is wrong and what to do; they never surface as a traceback of the storage layer."""

from __future__ import annotations

import struct

from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Iterable, Iterator

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection

from .errors import BagError, BagIncompleteError, BagNotFoundError, ForeignFileError
from .types import project_typestore

__all__ = ['BagReader', 'TopicInfo', 'mcap_files', 'check_bag_path']

MCAP_MAGIC = b'\x89MCAP0\r\n'


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    msgtype: str
    count: int
    offered_qos: list[Any]


# magic (8), header record (opcode 1 + length 8 + two empty strings 8), footer record
# (opcode 1 + length 8 + 20), magic (8)
MIN_CLOSED_MCAP = 8 + 17 + 29 + 8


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
        return [TopicInfo(c.topic, c.msgtype, c.msgcount,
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

    def raw(self, topics: Iterable[str] | None = None) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, log time [ns], CDR bytes) in log-time order."""
        wanted = None if topics is None else set(topics)
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        try:
            yield from self._reader.messages(connections=conns)
        except AnyReaderError as exc:
            raise BagError(f'{self.path}: {exc}') from None

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time [ns], decoded message) in log-time order."""
        for conn, t, data in self.raw(topics):
            yield conn.topic, t, self.decode(data, conn.msgtype)

    def decode(self, data: bytes, msgtype: str) -> Any:
        try:
            return self._reader.deserialize(data, msgtype)
        except AnyReaderError as exc:
            raise BagError(f'{self.path}: cannot decode a {msgtype}: {exc}') from None
