"""Issue 15, item 2 (straight crawling): does a feedback layout mirrored across the body axis
remove the sideways travel?

``build_crawler`` makes the right strip a translated copy of the left, and
``CrawlerReservoir._layout`` puts the same crease ids on both strips, so the robot has no
left-right mirror symmetry.  ``mirror`` replaces each right-strip feedback crease by the
x-mirror (column n - 1 - i) of its left-strip twin; ``robot`` builds the right strip as the
geometric mirror image of the left (``CrawlerDesign(mirrored=True)``: with the default
layout's crease ids the whole robot and its layout are then mirror-symmetric).  Everything
else is the default.  Trains the readout and crawls 40 s from rest for each layout seed,
printing one JSON line each:

    python bench/crawler_mirror.py [--seeds 0 1] [--layouts translated mirrored robot]
                                   [--out docs/crawler_mirror.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.crawler.gait import (CrawlerReservoir, GaitSettings, run_gait,  # noqa: E402
                                         train_gait)
from origami_rc_ros.crawler.robot import CrawlerDesign  # noqa: E402

TRANSLATED = CrawlerReservoir._layout


def mirrored_layout(c, s):
    """The default layout with each right-strip crease replaced by its x-mirror."""
    ids, groups, weights = TRANSLATED(c, s)
    n, nc = c.design.strip.n, c.strip_creases
    bars = c.model.sheet.bars[c.model.hinge_bar[:nc]]
    rows, cols = bars // n, bars % n

    def key(i_cols, j_rows):
        return tuple(sorted(zip(i_cols.tolist(), j_rows.tolist())))
    index = {key(cols[k], rows[k]): k for k in range(nc)}
    out = ids.copy()
    for a, k in enumerate(ids):
        if k >= nc:
            out[a] = index[key(n - 1 - cols[k - nc], rows[k - nc])] + nc
    return out, groups, weights


def crawl(layout: str, seed: int) -> dict:
    CrawlerReservoir._layout = staticmethod(mirrored_layout if layout == 'mirrored'
                                            else TRANSLATED)
    s = GaitSettings(seed=seed)
    d = CrawlerDesign(mirrored=layout == 'robot')
    weights, metrics, _ = train_gait(CrawlerReservoir(s, d))
    g = run_gait(CrawlerReservoir(s, d), weights, 40.0)['metrics']
    return {'layout': layout, 'seed': seed, 'closed_loop_mse': metrics['mse_combined'],
            **{k: g[k] for k in ('distance_m', 'sideways_m', 'off_axis_deg',
                                 'heading_change_deg', 'last_window_aligned_nmse')}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    ap.add_argument('--layouts', nargs='+', default=['translated', 'mirrored', 'robot'],
                    choices=['translated', 'mirrored', 'robot'])
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    rows = []
    for seed in args.seeds:
        for layout in args.layouts:
            rows.append(crawl(layout, seed))
            print(json.dumps(rows[-1]), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps({'command': 'python bench/crawler_mirror.py '
                                              + ' '.join(sys.argv[1:]), 'rows': rows},
                                             indent=2, default=float) + '\n')


if __name__ == '__main__':
    main()
