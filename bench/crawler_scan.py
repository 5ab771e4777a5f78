"""Crawler: the measurements of docs/CRAWLER.md's tables.

    python bench/crawler_scan.py [--out docs/crawler_scan.json]
    python bench/crawler_scan.py --grip-grid [--out docs/crawler_grip_grid.json]

Each row: the paper's training (100 s teacher forcing, 15 s washout) and the closed-loop MSE
over the next 10 s, then the gait from total rest for 40 s: forward displacement per cycle
after two cycles, heading change, slip of engaged anchors, and the phase-aligned NMSE of the
last window (< 0.05: on the target cycle).  Then the turning input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.crawler.gait import CrawlerReservoir, GaitSettings, run_gait, train_gait  # noqa: E402
from origami_rc_ros.crawler.gait import ANCHOR_TRAINING  # noqa: E402
from origami_rc_ros.crawler.robot import GRIP_ANCHORS, CrawlerDesign  # noqa: E402


def row(label: str, design: dict | None = None, settings: dict | None = None,
        turns=(0.0,)) -> dict:
    # the robot these scans were taken on (docs/CRAWLER.md "Measured"): a translated copy of
    # the strip, the readout of the current angles, turning through the grips, the viscous
    # grip and its training (kinematic rows: held at once, as measured)
    d = CrawlerDesign(**{**GRIP_ANCHORS, 'mirrored': False, **(design or {})})
    s = GaitSettings(**{**ANCHOR_TRAINING['grip'], 'delay': 0.0, 'input_fraction': 0.0,
                        **(settings or {})})
    w, m, _ = train_gait(CrawlerReservoir(s, d))
    out = {'row': label, 'design': design or {}, 'settings': settings or {},
           'closed_loop_mse': m['mse_combined'], 'train_mse': m['train_mse']}
    for turn in turns:
        g = run_gait(CrawlerReservoir(s, d), w, 40.0, turn=turn, x_every=1)['metrics']
        out[f'turn_{turn:g}'] = {k: g[k] for k in ('displacement_per_cycle_mm', 'speed_mm_s',
                                                    'heading_change_deg', 'anchor_slip_m',
                                                    'last_window_aligned_nmse')}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=None)
    ap.add_argument('--grip-grid', action='store_true',
                    help='anchor_damping x anchor_engage_time grid instead of the scan')
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.grip_grid:
        rows = [row(f'grip {c:g} N s/m, {tau:g} s',
                    design={'anchor_damping': c, 'anchor_engage_time': tau})
                for tau in (0.1, 0.2, 0.3) for c in (20.0, 50.0, 100.0, 200.0)]
        report(rows, 'python bench/crawler_scan.py --grip-grid', t0, args.out)
        return
    rows = [row('default', turns=(0.0, 0.5, -0.5, 0.9, -0.9))]
    rows += [row(f'layout seed {k}', settings={'seed': k}) for k in (1, 2, 3)]
    rows += [row('noise seed 2', settings={'noise_seed': 2})]
    rows += [row(f'anchor_damping {c:g}', design={'anchor_damping': c}) for c in (10.0, 50.0)]
    rows += [row('kinematic anchors', design={'anchor_damping': 0.0,
                                                      'anchor_engage_time': 1e-3})]
    rows += [row('anchor_engage_time 0.02', design={'anchor_engage_time': 0.02})]
    rows += [row('friction 0.2', design={'friction': 0.2}),
             row('friction 0.6', design={'friction': 0.6})]
    report(rows, 'python bench/crawler_scan.py', t0, args.out)


def report(rows: list[dict], command: str, t0: float, out: str | None) -> None:
    for r in rows:
        print(json.dumps(r), flush=True)
    if out:
        result = {'command': command, 'rows': rows, 'wall_s': time.perf_counter() - t0}
        Path(out).write_text(json.dumps(result, indent=2) + '\n')


if __name__ == '__main__':
    main()
