"""Rebuilding a complete bag from one whose recorder was killed (like ``ros2 bag reindex``).

The MCAP file of a killed recording holds every chunk flushed before the kill but no summary,
footer or metadata.yaml.  The ``mcap`` stream reader walks it record by record up to the
first incomplete one; the schemas, channels (with their offered QoS) and messages found are
written into a new bag.  The original is never modified."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2.metadata import parse_qos

from .errors import BagError, BagExistsError, BagNotFoundError, ForeignFileError
from .reader import MCAP_MAGIC, mcap_files
from .types import project_typestore
from .writer import BagWriter

__all__ = ['recover_bag', 'RecoveryReport']


class RecoveryReport(dict):
    """messages, topics, last_log_time_ns, complete (the source ended cleanly), output."""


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
    store = project_typestore()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    added: dict[int, str] = {}
    n, last, complete = 0, 0, True
    with BagWriter(dst) as bag:
        for f in files:
            with f.open('rb') as fh:
                if fh.read(8) != MCAP_MAGIC:
                    raise ForeignFileError(f'{f} is not an MCAP file')
                fh.seek(0)
                try:
                    for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                        if isinstance(rec, Schema):
                            schemas[rec.id] = rec
                        elif isinstance(rec, Channel):
                            channels[rec.id] = rec
                        elif isinstance(rec, Message):
                            if rec.channel_id not in added:
                                ch = channels[rec.channel_id]
                                msgtype = schemas[ch.schema_id].name
                                if msgtype not in store.fielddefs:
                                    raise BagError(f'{f}: message type {msgtype} of {ch.topic} '
                                                   'is unknown to the bag typestore')
                                qos = parse_qos(ch.metadata.get('offered_qos_profiles', ''))
                                bag.add_topic(ch.topic, msgtype, qos)
                                added[rec.channel_id] = ch.topic
                            bag.write(added[rec.channel_id], rec.log_time, rec.data)
                            n += 1
                            last = max(last, rec.log_time)
                except (McapError, EOFError, struct.error, ValueError, KeyError):
                    complete = False   # the first record the kill cut short: stop there
    if n == 0:       # an empty "recovered" bag reported a duration of -9223372036.855 s
        shutil.rmtree(dst, ignore_errors=True)
        raise BagError(f'nothing to recover: {src} holds no complete message'
                       + ('' if complete else ' (it ends in an incomplete record)'))
    return RecoveryReport(messages=n, topics=sorted(set(added.values())), last_log_time_ns=last,
                          complete=complete, output=str(dst))
