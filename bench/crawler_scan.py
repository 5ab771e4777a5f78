"""Crawler (issue 6, in progress): the measurements of docs/CRAWLER.md's status tables.

    python bench/crawler_scan.py [--out docs/crawler_scan.json]

For each ground damping: the drift of the settled, unactuated robot over 24 s; the closed-loop
MSE after the paper's training (100 s, 15 s washout, 10 s scored) with the anchors off and on;
the teacher-forced forward displacement over the 100 s training; the gait from total rest.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'origami_rc_ros'))

import numpy as np  # noqa: E402

from origami_rc_ros.crawler.gait import CrawlerReservoir, GaitSettings, run_gait, train_gait  # noqa: E402
from origami_rc_ros.crawler.robot import CrawlerDesign  # noqa: E402


def row(ground_damping: float, friction: float = 0.6) -> dict:
    d = CrawlerDesign(ground_damping=ground_damping, friction=friction)
    s = GaitSettings()
    rest = CrawlerReservoir(GaitSettings(settle=0.5), d)
    rest.settle()
    c = rest.run(24000)['centroid']
    out = {'ground_damping': ground_damping, 'friction': friction,
           'unactuated_drift_mm': float(1e3 * np.abs(c[-1] - c[0]).max())}
    for anchors in (False, True):
        res = CrawlerReservoir(s, d)
        w, m, arr = train_gait(res, anchors=anchors)
        key = 'anchors' if anchors else 'no_anchors'
        out[f'closed_loop_mse_{key}'] = m['mse_combined']
        out[f'train_mse_{key}'] = m['train_mse']
        if anchors:
            ct = arr['centroid_train']
            out['teacher_forced_dy_mm'] = float(1e3 * (ct[-1, 1] - ct[0, 1]))
            g = run_gait(CrawlerReservoir(s, d), w, 40.0)['metrics']
            out['gait_from_rest_mm_per_cycle'] = g['displacement_per_cycle_mm']
            out['gait_anchor_duty'] = g['anchor_duty']
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = [row(2.0), row(2.0, friction=0.0), row(3.0), row(4.0), row(6.0)]
    for r in rows:
        print(json.dumps(r), flush=True)
    result = {'command': 'python bench/crawler_scan.py', 'rows': rows,
              'wall_s': time.perf_counter() - t0}
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + '\n')


if __name__ == '__main__':
    main()
