"""Issue 15, item 2 (straight crawling): does a feedback layout mirrored across the body axis
remove the sideways travel?

``build_crawler`` makes the right strip a translated copy of the left, and
``CrawlerReservoir._layout`` puts the same crease ids on both strips, so the robot has no
left-right mirror symmetry.  ``mirror`` replaces each right-strip feedback crease by the
x-mirror (column n - 1 - i) of its left-strip twin; ``left_sensors`` reads only the left
strip's 22 creases into the readout; ``robot_independent`` is the mirrored robot with each
strip's own random draw of feedback creases; ``robot`` builds the right strip as the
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
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.crawler.gait import (CrawlerReservoir, GaitSettings, run_gait,  # noqa: E402
                                         train_gait)
from origami_rc_ros.crawler import gait  # noqa: E402
from origami_rc_ros.crawler.robot import GRIP_ANCHORS, CrawlerDesign  # noqa: E402
from origami_rc_ros.physics.errors import SimulationDiverged  # noqa: E402

TRANSLATED = CrawlerReservoir._layout
COST = gait.cost_of_transport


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


def independent_layout(c, s):
    """Each strip its own draw of feedback creases: the left strip's from the layout seed, the
    right strip's from seed + 1000."""
    ids, groups, weights = TRANSLATED(c, s)
    ids2, groups2, weights2 = TRANSLATED(c, replace(s, seed=s.seed + 1000))
    left, right = ids < c.strip_creases, ids2 >= c.strip_creases
    return (np.concatenate([ids[left], ids2[right]]),
            np.concatenate([groups[left], groups2[right]]),
            np.concatenate([weights[left], weights2[right]]))


class LeftSensors(CrawlerReservoir):
    """The readout reads the left strip's creases only (22 of 44 fold angles)."""

    def __init__(self, settings, design=None) -> None:
        super().__init__(settings, design)
        self.sensor_ids = np.arange(self.crawler.strip_creases, dtype=np.int64)
        self.layout_arrays = self.layout_arrays._replace(sensor_ids=self.sensor_ids)


LAYOUTS = {  # name: (feedback layout, mirrored robot, reservoir class)
    'translated': (TRANSLATED, False, CrawlerReservoir),
    'mirrored': (mirrored_layout, False, CrawlerReservoir),
    'robot': (TRANSLATED, True, CrawlerReservoir),
    'left_sensors': (TRANSLATED, False, LeftSensors),
    'robot_independent': (independent_layout, True, CrawlerReservoir),
}


def crawl(layout: str, seed: int) -> dict:
    make_layout, mirrored, reservoir = LAYOUTS[layout]
    CrawlerReservoir._layout = staticmethod(make_layout)
    # the readout of the angles; the viscous grip and its training (the default until 12-18)
    s = GaitSettings(seed=seed, delay=0.0, input_fraction=0.0, **gait.ANCHOR_TRAINING['grip'])
    d = CrawlerDesign(mirrored=mirrored, **GRIP_ANCHORS)
    # the actuator work needs every feedback crease's fold angle, which left_sensors lacks
    gait.cost_of_transport = (lambda *a: {}) if reservoir is LeftSensors else COST
    try:
        weights, metrics, _ = train_gait(reservoir(s, d))
        g = run_gait(reservoir(s, d), weights, 40.0)['metrics']
    except SimulationDiverged as exc:         # a readout that drives the sheet apart
        return {'layout': layout, 'seed': seed, 'diverged': str(exc)}
    return {'layout': layout, 'seed': seed, 'closed_loop_mse': metrics['mse_combined'],
            **{k: g[k] for k in ('distance_m', 'sideways_m', 'off_axis_deg',
                                 'heading_change_deg', 'last_window_aligned_nmse')}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    ap.add_argument('--layouts', nargs='+', default=['translated', 'mirrored', 'robot'],
                    choices=list(LAYOUTS))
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
