"""Issue 15, items 2 and 4: the mirror-symmetric crawler (``CrawlerDesign(mirrored=True)``)
with a readout that also reads the fold angles ``delay`` s ago (``GaitSettings.delay``), over
layout seeds, both wave directions (``GaitSettings.reverse_wave``).

A mirror-symmetric robot folds both strips alike, so its 44 crease angles are 22 signals
twice and a readout of the current angles does not learn the gait (bench/crawler_mirror.py);
the delayed copy gives it the missing signals.  Each row: the default training (100 s
teacher forcing, 15 s washout, 10 s closed loop scored), then 40 s from total rest.

    python bench/crawler_delay.py [--seeds 0 1 ...] [--delays 0.05 0.1 0.2]
                                  [--reverse-delays 0.1 0.2] [--input-fraction 0.5]
                                  [--anchor-damping 1000]
                                  [--out docs/crawler_delay.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.crawler.gait import (ANCHOR_TRAINING, CrawlerReservoir,  # noqa: E402
                                         GaitSettings, run_gait, train_gait)
from origami_rc_ros.crawler.robot import GRIP_ANCHORS, CrawlerDesign  # noqa: E402
from origami_rc_ros.physics.errors import SimulationDiverged  # noqa: E402

PAPER_MSE = 3.9e-4


def crawl(seed: int, delay: float, reverse: bool, input_fraction: float,
          anchor_damping: float) -> dict:
    # measured with the viscous grip (the default until 2026-12-18) and its training
    s = GaitSettings(seed=seed, delay=delay, reverse_wave=reverse, input_fraction=input_fraction,
                     **ANCHOR_TRAINING['grip'])
    d = CrawlerDesign(**{**GRIP_ANCHORS, 'mirrored': True, 'anchor_damping': anchor_damping})
    row = {'seed': seed, 'delay_s': delay, 'reverse_wave': reverse,
           'input_fraction': input_fraction, 'anchor_damping': anchor_damping}
    try:
        weights, metrics, _ = train_gait(CrawlerReservoir(s, d))
        g = run_gait(CrawlerReservoir(s, d), weights, 40.0, x_every=1)['metrics']
    except SimulationDiverged as exc:         # a readout that drives the sheet apart
        return {**row, 'diverged': str(exc)}
    return {**row, 'closed_loop_mse': metrics['mse_combined'],
            **{k: g[k] for k in ('distance_m', 'sideways_m', 'heading_change_deg',
                                 'displacement_per_cycle_mm', 'last_window_aligned_nmse',
                                 'anchor_slip_m', 'cost_of_transport')}}


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if 'diverged' not in r]
    mses = [r['closed_loop_mse'] for r in ok]
    return {'runs': len(rows), 'diverged': len(rows) - len(ok),
            'median_mse': statistics.median(mses) if mses else None,
            'at_or_below_paper': sum(m <= PAPER_MSE for m in mses),
            'forward_over_5mm': sum(r['distance_m'] > 5e-3 for r in ok),
            'max_abs_sideways_m': max((abs(r['sideways_m']) for r in ok), default=None)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seeds', type=int, nargs='+', default=list(range(8)))
    ap.add_argument('--delays', type=float, nargs='+', default=[0.05, 0.1, 0.2])
    ap.add_argument('--reverse-delays', type=float, nargs='+', default=[0.1, 0.2],
                    help='the delays also run with the other wave direction')
    ap.add_argument('--input-fraction', type=float, default=0.0,
                    help='input creases (the turning input, 0 during the gait); 0: none, as '
                         'in docs/crawler_delay.json; 0.5: the default since 2026-12-17')
    ap.add_argument('--anchor-damping', type=float, default=20.0,
                    help='N s/m grip (20: as in docs/crawler_delay.json)')
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    rows = []
    variants = [(d, False) for d in args.delays] + [(d, True) for d in args.reverse_delays]
    for seed in args.seeds:
        for delay, reverse in variants:
            rows.append(crawl(seed, delay, reverse, args.input_fraction, args.anchor_damping))
            print(json.dumps(rows[-1], default=float), flush=True)
    table = {f'delay {d:g} s{", reversed wave" if r else ""}':
             summary([x for x in rows if x['delay_s'] == d and x['reverse_wave'] == r])
             for d, r in variants}
    # the designer's choice per layout: of the two wave directions, the one that crawls
    # farther forward from rest
    best = {}
    for delay in args.reverse_delays:
        best[delay] = []
        for seed in args.seeds:
            both = [x for x in rows if x['seed'] == seed and x['delay_s'] == delay
                    and 'diverged' not in x]
            if both:
                best[delay].append(max(both, key=lambda x: x['distance_m']))
        table[f'delay {delay:g} s, the forward wave direction per layout'] = \
            summary(best[delay])
    for k, v in table.items():
        print(k, json.dumps(v, default=float))
    if args.out:
        Path(args.out).write_text(json.dumps({'command': 'python bench/crawler_delay.py '
                                              + ' '.join(sys.argv[1:]), 'summary': table,
                                              'best_direction': {f'{k:g}': v for k, v in
                                                                 best.items()},
                                              'rows': rows},
                                             indent=2, default=float) + '\n')


if __name__ == '__main__':
    main()
