"""Rebuilding a complete bag from a killed or damaged one (like ``ros2 bag reindex``), with
an exact account of what could not be kept.

The MCAP file is walked record by record (``scan_mcap``).  A chunk is kept only if its CRC
matches its content (a chunk written without a CRC, as rosbags and rosbag2 write them, is
kept and counted as unverified); a chunk that does not match is dropped whole, and the
message index records written after it say how many messages of which topic it held.  A
record that cannot be parsed (a flipped length or opcode) or that the end of the file cuts
short is skipped up to the next chunk whose CRC matches.  Schemas and channels come from the
kept chunks and from the summary when its CRC matches.  The schemas, channels (with their
offered QoS) and kept messages are written into a new bag; the original is never modified.
"""

from __future__ import annotations

import io
import mmap
import shutil
import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Message, Schema, Statistics
from mcap.stream_reader import breakup_chunk, get_chunk_data_stream
from rosbags.rosbag2.metadata import parse_qos

from .errors import (BagDamagedError, BagError, BagExistsError, BagNotFoundError,
                     ForeignFileError)
from .reader import DATA_END, FOOTER, MCAP_MAGIC, crc_of, mcap_files, summary_crc
from .types import project_typestore
from .writer import BagWriter

__all__ = ['recover_bag', 'RecoveryReport', 'scan_mcap', 'McapScan']

OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_STATISTICS, OP_DATA_END = 0x06, 0x07, 0x0B, 0x0F
RECORD_HEAD = struct.Struct('<BQ')
# chunk: message_start_time, message_end_time, uncompressed_size, uncompressed_crc
CHUNK_HEAD = struct.Struct('<QQQI')


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """A chunk's records, decompressed by the mcap library (no CRC check here)."""
    stream, n = get_chunk_data_stream(Chunk(compression=compression, data=data,
                                            message_start_time=0, message_end_time=0,
                                            uncompressed_crc=0, uncompressed_size=size))
    return stream.read(n)


@dataclass
class ChunkRead:
    """A chunk record parsed at an offset: its claimed time span, its records if the content
    decompressed to the claimed size, and whether its CRC matched (None: written without)."""
    end: int
    start_ns: int
    end_ns: int
    records: list[Any] | None
    crc_ok: bool | None
    reason: str = ''


def _read_chunk(buf: Any, pos: int, end: int) -> ChunkRead | None:
    """The chunk record at ``pos``, or None if its framing is inconsistent (not a chunk, or a
    flipped length): the record length must equal the sizes inside it."""
    if pos + RECORD_HEAD.size + CHUNK_HEAD.size + 4 > end:
        return None
    op, length = RECORD_HEAD.unpack_from(buf, pos)
    rec_end = pos + RECORD_HEAD.size + length
    if op != OP_CHUNK or rec_end > end:
        return None
    t0, t1, usize, crc = CHUNK_HEAD.unpack_from(buf, pos + RECORD_HEAD.size)
    at = pos + RECORD_HEAD.size + CHUNK_HEAD.size
    (clen,) = struct.unpack_from('<I', buf, at)
    if clen > 16 or at + 4 + clen + 8 > end:
        return None
    try:
        compression = bytes(buf[at + 4:at + 4 + clen]).decode()
    except UnicodeDecodeError:
        return None
    (csize,) = struct.unpack_from('<Q', buf, at + 4 + clen)
    data_at = at + 4 + clen + 8
    if data_at + csize != rec_end or compression not in ('', 'zstd', 'lz4'):
        return None
    try:
        data = _decompress(compression, bytes(buf[data_at:rec_end]), usize)
    except Exception as exc:   # noqa: BLE001 - any decompressor failure is a damaged chunk
        return ChunkRead(rec_end, t0, t1, None, False, f'does not decompress ({exc})')
    if len(data) != usize:
        return ChunkRead(rec_end, t0, t1, None, False,
                         f'decompresses to {len(data)} bytes, not {usize}')
    crc_ok = None if crc == 0 else zlib.crc32(data) == crc
    if crc_ok is False:
        return ChunkRead(rec_end, t0, t1, None, False, 'CRC does not match its content')
    try:
        records = _records(data)
    except (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError) as exc:
        return ChunkRead(rec_end, t0, t1, None, False, f'records do not parse ({exc})')
    return ChunkRead(rec_end, t0, t1, records, crc_ok)


def _next_good_chunk(buf: Any, start: int, end: int) -> int | None:
    """The offset of the next chunk after ``start`` whose framing holds and whose CRC matches
    (a resynchronisation point after bytes that do not parse)."""
    pos = start
    while True:
        pos = buf.find(bytes([OP_CHUNK]), pos, end)
        if pos < 0:
            return None
        chunk = _read_chunk(buf, pos, end)
        if chunk is not None and chunk.records is not None and chunk.crc_ok:
            return pos
        pos += 1


def _records(data: bytes) -> list[Any]:
    """The schema, channel and message records in ``data`` (records laid end to end, as in a
    chunk or the summary; others skipped)."""
    return breakup_chunk(Chunk(compression='', data=data, message_start_time=0,
                               message_end_time=0, uncompressed_crc=0,
                               uncompressed_size=len(data)))


def _parse(cls: type, buf: Any, pos: int, end: int) -> Any:
    """One record of type ``cls`` read from a standalone slice with its opcode and length."""
    records = _records(buf[pos:end])
    if len(records) != 1 or not isinstance(records[0], cls):
        raise BagDamagedError(f'not a {cls.__name__}')
    return records[0]


@dataclass
class McapScan:
    """What one MCAP file holds, read record by record."""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    dropped_chunks: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[dict[str, Any]] = field(default_factory=list)
    chunks_kept: int = 0
    chunks_unverified: int = 0
    data_crc: str = 'not reached'       # ok, mismatch, absent (written as 0), not reached
    summary: str = 'absent'             # ok, mismatch, damaged, absent
    closed: bool = False                # footer and closing magic in place
    expected: dict[int, int] | None = None   # messages per channel, from intact statistics


def _summary_definitions(buf: Any, size: int, scan: McapScan) -> None:
    """Schemas and channels from the summary, if the footer holds and its CRC matches."""
    if size < 8 + 8 + FOOTER.size or bytes(buf[size - 8:size]) != MCAP_MAGIC:
        return
    footer_at = size - 8 - FOOTER.size
    op, length, s_start, s_offsets, s_crc = FOOTER.unpack_from(buf, footer_at)
    if op != OP_FOOTER or length != 20:
        scan.summary = 'damaged'
        return
    scan.closed = True
    if s_start == 0:
        return
    if not 8 < s_start <= footer_at:
        scan.summary = 'damaged'
        return
    if s_crc and summary_crc(buf, footer_at, s_start) != s_crc:
        scan.summary = 'mismatch'
        return
    try:
        summary = buf[s_start:footer_at]
        at = 0
        while at + RECORD_HEAD.size <= len(summary):     # the statistics: counts per channel
            op, length = RECORD_HEAD.unpack_from(summary, at)
            if op == OP_STATISTICS:
                stats = Statistics.read(ReadDataStream(io.BytesIO(
                    summary[at + RECORD_HEAD.size:at + RECORD_HEAD.size + length])))
                scan.expected = dict(stats.channel_message_counts)
            at += RECORD_HEAD.size + length
        for rec in _records(summary):
            if isinstance(rec, Schema):
                scan.schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                scan.channels.setdefault(rec.id, rec)
    except (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError):
        scan.summary = 'damaged'
        return
    scan.summary = 'ok' if s_crc else 'ok (no CRC)'


def scan_mcap(f: Path) -> McapScan:
    """Every record of the file that checks out; an exact list of what does not."""
    scan = McapScan()
    size = f.stat().st_size
    with f.open('rb') as fh:
        if fh.read(8) != MCAP_MAGIC:
            raise ForeignFileError(f'{f} is not an MCAP file (it does not start with the MCAP '
                                   'magic)')
        if size <= 8:
            return scan
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            _walk_data(buf, size, scan)
            _summary_definitions(buf, size, scan)
    return scan


def _walk_data(buf: Any, size: int, scan: McapScan) -> None:
    """The data section, from the header to the data end record (or the damage the file
    ends in), each unparsable stretch skipped to the next chunk whose CRC matches."""
    pos = 8
    last_dropped: dict[str, Any] | None = None
    while pos < size:
        damaged = ''
        op, length = (RECORD_HEAD.unpack_from(buf, pos) if pos + RECORD_HEAD.size <= size
                      else (None, 0))
        rec_end = pos + RECORD_HEAD.size + length
        if op is None:
            damaged = 'the file ends inside a record'
        elif op == OP_FOOTER:
            return                      # the data end record is missing: nothing to check
        elif not 0x01 <= op <= 0x10:
            damaged = f'no record parses here (opcode {op:#04x})'
        elif rec_end > size:
            damaged = 'the file ends inside a record (or its length is damaged)'
        elif op == OP_CHUNK:
            chunk = _read_chunk(buf, pos, size)
            if chunk is None:
                damaged = ('a chunk whose framing is damaged (its record length and the sizes '
                           'inside it disagree)')
            elif chunk.records is None:
                last_dropped = {'offset': pos, 'bytes': chunk.end - pos, 'reason': chunk.reason,
                                'log_time_ns': [chunk.start_ns, chunk.end_ns],
                                'messages': Counter()}
                scan.dropped_chunks.append(last_dropped)
            else:
                last_dropped = None
                scan.chunks_kept += 1
                scan.chunks_unverified += chunk.crc_ok is None
                for rec in chunk.records:
                    _keep(scan, rec)
        elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            try:
                _keep(scan, _parse({OP_SCHEMA: Schema, OP_CHANNEL: Channel,
                                    OP_MESSAGE: Message}[op], buf, pos, rec_end))
            except (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError,
                    BagDamagedError):
                kind = ('schema', 'channel', 'message')[op - OP_SCHEMA]
                damaged = f'a {kind} record that does not parse'
        elif op == OP_MESSAGE_INDEX and last_dropped is not None:
            # the dropped chunk's index: channel id (u16), byte length (u32), 16 B per message
            if length >= 6:
                cid, n_bytes = struct.unpack_from('<HI', buf, pos + RECORD_HEAD.size)
                if n_bytes % 16 == 0 and 6 + n_bytes == length:
                    last_dropped['messages'][cid] += n_bytes // 16
        elif op == OP_DATA_END:
            if length != DATA_END.size - RECORD_HEAD.size:
                damaged = 'a data end record that does not parse'
            else:
                (expected,) = struct.unpack_from('<I', buf, pos + RECORD_HEAD.size)
                scan.data_crc = ('absent' if expected == 0 else
                                 'ok' if crc_of(buf, 0, pos) == expected else 'mismatch')
                return
        if damaged:
            nxt = _next_good_chunk(buf, pos + 1, size)
            scan.skipped.append({'offset': pos, 'bytes': (nxt or size) - pos, 'reason': damaged})
            if nxt is None:
                return
            pos, last_dropped = nxt, None
            continue
        pos = rec_end


def _keep(scan: McapScan, rec: Any) -> None:
    if isinstance(rec, Schema):
        scan.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        scan.channels[rec.id] = rec
    elif isinstance(rec, Message):
        scan.messages.append(rec)


class RecoveryReport(dict):
    """messages, topics, last_log_time_ns, complete (nothing was lost and the source was a
    closed file whose CRCs match), messages_lost (exact: from the summary's statistics when
    its CRC matches, else from the dropped chunks' message indexes; None where a skipped
    stretch leaves it unknown, as the cut end of a killed recording), output, files (per file:
    messages_lost per topic, and the parts below), and where: dropped_chunks (offset, bytes,
    reason, claimed log-time span, messages per topic from the message index, or None where
    the index was lost too), skipped (byte ranges that did not parse), messages_without_
    definition (per channel id), chunks_kept, chunks_unverified, data_crc, summary."""


def recover_bag(path: str | Path, out: str | Path | None = None) -> RecoveryReport:
    src = Path(path)
    if not src.exists():
        raise BagNotFoundError(f'bag {src} does not exist')
    files = mcap_files(src)
    if not files:
        raise ForeignFileError(f'{src} holds no .mcap file')
    dst = Path(out) if out is not None else src.with_name(src.name + '.recovered')
    if dst.exists():
        raise BagExistsError(f'output {dst} exists: choose a new path')
    scans = [scan_mcap(f) for f in files]
    store = project_typestore()
    for f, scan in zip(files, scans):
        for ch in scan.channels.values():
            schema = scan.schemas.get(ch.schema_id)
            if schema is not None and schema.name not in store.fielddefs:
                raise BagError(f'{f}: message type {schema.name} of {ch.topic} is unknown to '
                               'the bag typestore')
    n, last = 0, 0
    topics: set[str] = set()
    orphans: Counter = Counter()
    report_files = []
    with BagWriter(dst) as bag:
        for f, scan in zip(files, scans):
            kept: Counter = Counter()
            for msg in scan.messages:
                ch = scan.channels.get(msg.channel_id)
                schema = scan.schemas.get(ch.schema_id) if ch is not None else None
                if schema is None:
                    orphans[msg.channel_id] += 1
                    continue
                if not bag.has_topic(ch.topic):
                    qos = parse_qos(ch.metadata.get('offered_qos_profiles', ''))
                    bag.add_topic(ch.topic, schema.name, qos)
                bag.write(ch.topic, msg.log_time, msg.data)
                kept[msg.channel_id] += 1
                topics.add(ch.topic)
                n += 1
                last = max(last, msg.log_time)
            dropped = []
            for d in scan.dropped_chunks:
                per_topic = {(scan.channels[c].topic if c in scan.channels else f'channel {c}'):
                             k for c, k in sorted(d['messages'].items())}
                dropped.append({**d, 'messages': per_topic or None})
            name = {c: ch.topic for c, ch in scan.channels.items()}
            if scan.expected is not None:    # exact: the statistics of an intact summary
                lost_here: dict[str, int] | None = {
                    name.get(c, f'channel {c}'): k - kept[c]
                    for c, k in sorted(scan.expected.items()) if k != kept[c]}
            elif not scan.skipped and all(d['messages'] for d in dropped):
                lost_here = Counter()        # exact: every dropped chunk's message index
                for d in dropped:
                    lost_here.update(d['messages'])
                lost_here = dict(lost_here)
            else:
                lost_here = None             # a skipped stretch of unknown content
            report_files.append({'file': str(f), 'messages_lost': lost_here,
                                 'dropped_chunks': dropped,
                                 'skipped': scan.skipped, 'chunks_kept': scan.chunks_kept,
                                 'chunks_unverified': scan.chunks_unverified,
                                 'data_crc': scan.data_crc, 'summary': scan.summary,
                                 'closed': scan.closed})
    if n == 0:       # an empty "recovered" bag reported a duration of -9223372036.855 s
        shutil.rmtree(dst, ignore_errors=True)
        lost = [d for r in report_files for d in r['dropped_chunks'] + r['skipped']]
        raise BagError(f'nothing to recover: {src} holds no complete message whose CRC checks '
                       'out' + (f' ({len(lost)} damaged part(s))' if lost else ''))
    dropped = [d for r in report_files for d in r['dropped_chunks']]
    skipped = [s for r in report_files for s in r['skipped']]
    per_file = [r['messages_lost'] for r in report_files]
    lost = (None if any(x is None for x in per_file) else
            sum(sum(x.values()) for x in per_file))
    complete = (lost == 0 and all(r['closed'] and r['data_crc'] in ('ok', 'absent')
                                  and r['summary'] in ('ok', 'ok (no CRC)', 'absent')
                                  for r in report_files))
    return RecoveryReport(
        messages=n, topics=sorted(topics), last_log_time_ns=last, complete=complete,
        messages_lost=lost, output=str(dst), files=report_files,
        dropped_chunks=dropped, skipped=skipped,
        messages_without_definition={f'channel {c}': k for c, k in sorted(orphans.items())})
