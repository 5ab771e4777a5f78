"""Bench: the cost and size of recording, with and without MCAP chunk compression.

Two measurements, each side by side in one run (this machine is noisy):

* ``writer``: the messages of a recorded bag (``--bag``, default the demo's crawler bag) are
  written again through ``BagWriter`` with zstd, lz4 and no chunk compression, and through
  rosbags' own MCAP writer (what the project used before: no CRCs, no compression), in
  interleaved rounds; CPU and wall time per message, file size, and the time to read each
  file back through ``BagReader`` (which checks every CRC).
* ``loop``: the lockstep loop over DDS (simulator and readout, 9x9 sheet) with a recorder of
  every topic writing zstd or uncompressed chunks, interleaved (bench_lockstep.measure): the
  loop's steps/s with each.

    python bench/bench_recording.py [--bag out/demo/crawl.mcap] [--json docs/bench_recording.json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'bench'))

from origami_rc_ros.bag import BagReader, BagWriter  # noqa: E402
from origami_rc_ros.bag.types import project_typestore  # noqa: E402


def load_messages(bag: Path, limit: int) -> tuple[list, list]:
    """The bag's topics (name, type, QoS) and up to ``limit`` (topic, log time, bytes)."""
    msgs = []
    with BagReader(bag) as reader:
        topics = [(t.topic, t.msgtype, t.offered_qos) for t in reader.topics()]
        for ref, t, data in reader.raw():
            msgs.append((ref.topic, t, bytes(data)))
            if len(msgs) >= limit:
                break
    return topics, msgs


def write_project(path: Path, topics, msgs, compression: str) -> None:
    with BagWriter(path, flush_period=1.0, compression=compression) as bag:
        for name, msgtype, qos in topics:
            bag.add_topic(name, msgtype, qos)
        for topic, t, data in msgs:
            bag.write(topic, t, data)


def write_rosbags(path: Path, topics, msgs) -> None:
    """rosbags' own rosbag2 MCAP writer (the project's writer until 2026-12-17)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    store = project_typestore()
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as bag:
        conns = {name: bag.add_connection(name, msgtype, typestore=store,
                                          offered_qos_profiles=qos)
                 for name, msgtype, qos in topics}
        for topic, t, data in msgs:
            bag.write(conns[topic], t, data)


def read_all(path: Path) -> int:
    with BagReader(path) as reader:
        return sum(1 for _ in reader.raw())


def bench_writer(args, tmp: Path) -> dict:
    topics, msgs = load_messages(Path(args.bag), args.messages)
    payload = sum(len(m[2]) for m in msgs)
    variants = ['zstd', 'lz4', 'none', 'rosbags']
    rows: dict[str, list[dict]] = {v: [] for v in variants}
    for r in range(args.rounds):
        for v in variants:
            path = tmp / f'{v}_{r}'
            c0, w0 = time.process_time(), time.perf_counter()
            if v == 'rosbags':
                write_rosbags(path, topics, msgs)
            else:
                write_project(path, topics, msgs, v)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            size = sum(f.stat().st_size for f in path.glob('*.mcap'))
            r0 = time.perf_counter()
            n = read_all(path)
            read = time.perf_counter() - r0
            assert n == len(msgs), (v, n, len(msgs))
            rows[v].append({'cpu_s': cpu, 'wall_s': wall, 'read_s': read, 'bytes': size})
            print(json.dumps({'variant': v, 'round': r, **rows[v][-1]}), flush=True)
            shutil.rmtree(path)

    def med(v: str, k: str) -> float:
        return float(np.median([x[k] for x in rows[v]]))
    out = {'source_bag': str(args.bag), 'messages': len(msgs), 'payload_bytes': payload,
           'rounds': args.rounds}
    for v in variants:
        out[v] = {'cpu_us_per_message': 1e6 * med(v, 'cpu_s') / len(msgs),
                  'wall_us_per_message': 1e6 * med(v, 'wall_s') / len(msgs),
                  'read_us_per_message': 1e6 * med(v, 'read_s') / len(msgs),
                  'bytes': int(med(v, 'bytes')),
                  'size_ratio_none_over_this': med('none', 'bytes') / med(v, 'bytes'),
                  'cpu_ratio_over_none': med(v, 'cpu_s') / med('none', 'cpu_s')}
    return out


def bench_loop(args, tmp: Path) -> dict:
    from bench_lockstep import loop_parameters, measure
    pfile, _ = loop_parameters(tmp)
    runs = []
    for r in range(args.rounds):
        for c in ('zstd', 'none'):
            bag_dir = tmp / f'loop_{c}_{r}'
            bag_dir.mkdir()
            res = measure(tmp, pfile, args.seconds, 'recording', len(runs), bag_dir,
                          compression=c)
            res['compression'] = c
            res['bag_bytes'] = sum(f.stat().st_size for f in bag_dir.rglob('*.mcap'))
            runs.append(res)
            print(json.dumps(res), flush=True)
            shutil.rmtree(bag_dir)

    def med(c: str, k: str) -> float:
        return float(np.median([x[k] for x in runs if x['compression'] == c]))
    return {'seconds_per_run': args.seconds, 'runs': runs,
            'zstd_steps_per_s': med('zstd', 'steps_per_s'),
            'none_steps_per_s': med('none', 'steps_per_s'),
            'rate_ratio_zstd_over_none': med('zstd', 'steps_per_s') / med('none', 'steps_per_s'),
            'bytes_per_recorded_message_zstd': med('zstd', 'bag_bytes')
            / med('zstd', 'recorded_messages'),
            'bytes_per_recorded_message_none': med('none', 'bag_bytes')
            / med('none', 'recorded_messages')}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--bag', default=str(ROOT / 'out' / 'demo' / 'crawl.mcap'),
                    help='source of the messages for the writer bench (any project bag)')
    ap.add_argument('--messages', type=int, default=200_000)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=15.0, help='loop bench: s per run')
    ap.add_argument('--only', choices=('writer', 'loop'))
    ap.add_argument('--json', default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_recording_'))
    out = {'command': 'python ' + ' '.join(['bench/bench_recording.py'] + sys.argv[1:])}
    try:
        if args.only in (None, 'writer'):
            out['writer'] = bench_writer(args, tmp)
        if args.only in (None, 'loop'):
            out['loop'] = bench_loop(args, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps({k: ({kk: vv for kk, vv in v.items() if kk != 'runs'}
                          if isinstance(v, dict) else v) for k, v in out.items()}, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
