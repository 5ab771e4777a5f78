"""The whole task over DDS in lockstep and in real time, side by side (issue 17, item 1).

    python bench/realtime_tasks.py [--tasks van_der_pol crawl] [--rounds 1]
        [--json docs/realtime_tasks.json]

Each round runs every task twice, one after the other on the same machine: ``bringup TASK``
(lockstep: the simulator waits for every command) and ``bringup TASK --realtime`` (the
simulator stands in for a robot at 1 kHz on the wall clock; docs/NODES.md, "Real time").
It reports the closed-loop MSE of both (for ``crawl``: of the training run and of the gait
from total rest, with the distance crawled), the wall time, and for the real-time run the
deadline misses, their longest run and the latency per phase (teacher forcing while the fit
window fills, teacher forcing while the readout fits in the background, the closed loop; the
crawler's gait from rest is one phase).  Measured numbers only: the table in
docs/BENCHMARKS.md ("Real time with the whole task") comes from this script's JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.bringup import bringup  # noqa: E402
from origami_rc_ros.errors import InvalidRun  # noqa: E402


def run(task: str, out: Path, realtime: bool) -> dict:
    t0 = time.monotonic()
    try:
        result = bringup(task, out, realtime=realtime, timeout=1800.0)
    except InvalidRun as exc:            # scored but invalid: reported, not dropped
        result = exc.result if isinstance(getattr(exc, 'result', None), dict) else {
            'score': {'valid': False, 'invalid': [str(exc)]}}
    row = {'task': task, 'mode': 'realtime' if realtime else 'lockstep',
           'wall_s': time.monotonic() - t0}
    runs = [('training', result.get('training_run')), ('run', result)]
    for name, r in runs:
        if r is None:
            continue
        score = r.get('score', {})
        entry = {'task': r.get('task'), 'mse_combined': score.get('mse_combined'),
                 'mse': score.get('mse'), 'valid': score.get('valid'),
                 'invalid': score.get('invalid', [])}
        if r.get('crawler'):
            entry['distance_m'] = r['crawler'].get('distance_m')
            entry['sideways_m'] = r['crawler'].get('sideways_m')
            entry['mse_from_rest'] = r['crawler'].get('mse_from_rest')
        if realtime and r.get('realtime'):
            entry['timing'] = r['realtime']
        row[name] = entry
    return row


def fmt(x, spec: str = '.3g') -> str:
    return '-' if x is None else format(x, spec)


def table(rows: list[dict]) -> str:
    lines = ['| task | mode | run | closed-loop MSE | valid | deadline misses (longest run) | '
             'latency p50 / p99 | wall |', '|---|---|---|---|---|---|---|---|']
    for row in rows:
        for name in ('training', 'run'):
            e = row.get(name)
            if e is None:
                continue
            c = (e.get('timing') or {}).get('commands')
            miss = (f"{c['deadline_misses']:,} ({100 * c['miss_fraction']:.2f} %, "
                    f"{c['longest_miss_run']})" if c else '-')
            lat = (f"{c['latency_p50_ms']:.2f} / {c['latency_p99_ms']:.2f} ms" if c else '-')
            mse = fmt(e['mse_combined'], '.3e')
            if e.get('distance_m') is not None:
                mse += f" ({1e3 * e['distance_m']:.1f} mm)"
            lines.append(f"| {row['task']} | {row['mode']} | {e['task']} | {mse} | "
                         f"{e['valid']} | {miss} | {lat} | "
                         f"{row['wall_s']:.0f} s |" if name == 'run' else
                         f"| {row['task']} | {row['mode']} | {e['task']} | {mse} | "
                         f"{e['valid']} | {miss} | {lat} | |")
    return '\n'.join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--tasks', nargs='+', default=['van_der_pol', 'crawl'])
    ap.add_argument('--rounds', type=int, default=1)
    ap.add_argument('--json', type=Path, default=None)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for task in args.tasks:
                for realtime in (False, True):
                    out = Path(tmp) / f'{task}_{r}_{"rt" if realtime else "ls"}'
                    row = run(task, out, realtime)
                    row['round'] = r + 1
                    rows.append(row)
                    print(json.dumps({k: v for k, v in row.items() if k != 'timing'},
                                     default=str)[:400], flush=True)
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps({'command': 'python bench/realtime_tasks.py '
                                         + ' '.join(sys.argv[1:]), 'rows': rows}, indent=1))
        print(f'wrote {args.json}')


if __name__ == '__main__':
    main()
