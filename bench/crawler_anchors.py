"""Issue 15, items 1 and 4: the crawler's anchors with today's controller (the defaults,
layout seed 0): kinematic anchors, Coulomb friction on the ground, a scan of the grip
strength and engage time, and spring anchors (``anchor_stiffness``: held where they engaged,
ramped in with the grip).  Each row: the default training, then 40 s from total rest.

    python bench/crawler_anchors.py [--out docs/crawler_anchors.json]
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
from origami_rc_ros.crawler.gait import ANCHOR_TRAINING  # noqa: E402
from origami_rc_ros.crawler.robot import GRIP_ANCHORS, CrawlerDesign  # noqa: E402
from origami_rc_ros.physics.errors import SimulationDiverged  # noqa: E402

# the whole bottom row held at once (docs/CRAWLER.md; the paper's anchors as they are now:
# bench/crawler_paper_anchors.py)
KINEMATIC = {'anchor_damping': 0.0, 'anchor_engage_time': 1e-3}
ROWS = ([KINEMATIC, {**KINEMATIC, 'friction': 0.2}, {'friction': 0.2}]
        + [{'anchor_damping': c} for c in (20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 1200.0,
                                           1500.0, 2000.0, 3000.0)]
        + [{'anchor_damping': 1000.0, 'anchor_engage_time': 0.05},
           {'anchor_damping': 1500.0, 'anchor_engage_time': 0.2}]
        + [{'anchor_stiffness': k} for k in (200.0, 1000.0, 5000.0)]
        + [{'anchor_stiffness': 1000.0, 'anchor_damping': 100.0}])


def row(design: dict) -> dict:
    # the viscous grip and its training (the default until 2026-12-18), as measured
    s = GaitSettings(**ANCHOR_TRAINING['grip'])
    d = CrawlerDesign(**{**GRIP_ANCHORS, **design})
    try:
        weights, metrics, _ = train_gait(CrawlerReservoir(s, d))
        g = run_gait(CrawlerReservoir(s, d), weights, 40.0, x_every=1)['metrics']
    except SimulationDiverged as exc:
        return {'design': design, 'diverged': str(exc)}
    stride = g['displacement_per_cycle_mm'] * 1e-3
    return {'design': design, 'closed_loop_mse': metrics['mse_combined'],
            'distance_m': g['distance_m'], 'stride_m': stride,
            'anchor_slip_m': g['anchor_slip_m'],
            'slip_of_stride': g['anchor_slip_m'] / stride if stride > 0 else None,
            'last_window_aligned_nmse': g['last_window_aligned_nmse'],
            'mse_from_rest': g['mse_from_rest']}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    rows = []
    for design in ROWS:
        rows.append(row(design))
        print(json.dumps(rows[-1]), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps({'command': 'python bench/crawler_anchors.py '
                                              + ' '.join(sys.argv[1:]), 'rows': rows},
                                             indent=2) + '\n')


if __name__ == '__main__':
    main()
