"""Issue 15, item 3: the crawler's path for several turning inputs through the reservoir's
input creases (the defaults: one trained readout, then 40 s from total rest per input).
Writes the top view of the body centroid's paths and a JSON of the figures:

    python bench/crawler_turning.py [--turns -0.9 -0.45 0 0.45 0.9] [--duration 40]
        [--anchors paper|grip] [--out docs/crawler_turning.json] [--png docs/crawler_turning.png]

``--anchors grip``: the viscous grip and its training (the default until 2026-12-18;
docs/crawler_turning_grip.json).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.crawler.gait import (ANCHOR_TRAINING, CrawlerReservoir,  # noqa: E402
                                         GaitSettings, run_gait, train_gait)
from origami_rc_ros.crawler.robot import crawler_design  # noqa: E402

KEYS = ('heading_change_deg', 'distance_m', 'sideways_m', 'displacement_per_cycle_mm',
        'last_window_aligned_nmse', 'mse_from_rest', 'anchor_slip_m', 'cost_of_transport')


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--turns', type=float, nargs='+', default=[-0.9, -0.45, 0.0, 0.45, 0.9])
    ap.add_argument('--duration', type=float, default=40.0)
    ap.add_argument('--anchors', choices=('paper', 'grip'), default='paper')
    ap.add_argument('--out', default=None)
    ap.add_argument('--png', default=None)
    args = ap.parse_args()
    s = GaitSettings(**ANCHOR_TRAINING[args.anchors])
    d = crawler_design(args.anchors)
    weights, training, _ = train_gait(CrawlerReservoir(s, d))
    rows, paths = [], {}
    for u in args.turns:
        g = run_gait(CrawlerReservoir(s, d), weights, args.duration, turn=u, x_every=1)
        rows.append({'turn': u, **{k: g['metrics'][k] for k in KEYS}})
        paths[u] = g['record']['centroid'][:, :2] - g['record']['centroid'][0, :2]
        print(json.dumps(rows[-1]), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps({
            'command': 'python bench/crawler_turning.py ' + ' '.join(sys.argv[1:]),
            'anchors': args.anchors,
            'closed_loop_mse_after_training': training['mse_combined'], 'rows': rows},
            indent=2) + '\n')
    if args.png:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5, 6))
        for u, p in paths.items():
            ax.plot(1e3 * p[:, 0], 1e3 * p[:, 1], label=f'u = {u:+g}')
        ax.set_xlabel('x [mm] (across the body at the start)')
        ax.set_ylabel('y [mm] (along the body at the start)')
        ax.set_aspect('equal')
        ax.set_title(f'centroid from total rest, {args.duration:g} s ({args.anchors} anchors)')
        ax.legend(loc='best', fontsize=8)
        fig.tight_layout()
        fig.savefig(args.png, dpi=120)
        print(f'wrote {args.png}')


if __name__ == '__main__':
    main()
