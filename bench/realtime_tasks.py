"""The whole task over DDS in lockstep and in real time, side by side (issue 17, item 1).

    python bench/realtime_tasks.py [--tasks van_der_pol crawl crawl@0.5] [--rounds 1]
        [--json docs/realtime_tasks.json]

Each round runs every task, one run after the other on the same machine: ``bringup TASK``
(lockstep: the simulator waits for every command) and ``bringup TASK --realtime`` (the
simulator stands in for a robot at 1 kHz on the wall clock; docs/NODES.md, "Real time");
``TASK@F`` only the real-time run at real-time factor F (``--real-time-factor``: 0.5 is the
plant at half speed, for a machine that cannot simulate it beside the controller at 1 kHz).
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
from origami_rc_ros.errors import InvalidRun, OrigamiError  # noqa: E402


def run(task: str, out: Path, realtime: bool, factor: float = 1.0) -> dict:
    t0 = time.monotonic()
    try:
        result = bringup(task, out, realtime=realtime, real_time_factor=factor,
                         timeout=3600.0)
    except InvalidRun as exc:            # scored but invalid: reported, not dropped
        result = exc.result if isinstance(getattr(exc, 'result', None), dict) else {
            'score': {'valid': False, 'invalid': [str(exc)]}}
    except OrigamiError as exc:          # no score (a diverged plant): reported, not dropped
        result = {'task': task, 'score': {'valid': False, 'invalid': [str(exc)[:2000]]}}
        for first in out.glob('*/*_score.json'):          # a training run that did finish
            stem = str(first)[:-len('_score.json')]
            timing = Path(stem + '_timing.json')
            result['training_run'] = {
                'task': first.parent.name, 'score': json.loads(first.read_text()),
                'realtime': json.loads(timing.read_text()) if timing.is_file() else None}
    row = {'task': task, 'mode': (f'realtime x{factor:g}' if realtime else 'lockstep'),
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
            # the gait from rest: the crawler's MSE counted from total rest (crawler.gait)
            mse = (fmt(e['mse_from_rest'], '.3e') + ' from rest'
                   if e.get('mse_from_rest') is not None else fmt(e['mse_combined'], '.3e'))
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
    ap.add_argument('--table', type=Path, default=None,
                    help='only print the table of this JSON (written by --json)')
    args = ap.parse_args()
    if args.table:
        print(table(json.loads(args.table.read_text())['rows']))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for spec in args.tasks:
                task, _, factor = spec.partition('@')
                modes = [(True, float(factor))] if factor else [(False, 1.0), (True, 1.0)]
                for realtime, f in modes:
                    out = Path(tmp) / f'{task}_{r}_{"rt" if realtime else "ls"}{f:g}'
                    row = run(task, out, realtime, f)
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
