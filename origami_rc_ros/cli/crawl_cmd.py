"""``origami-rc crawl``: train the crawler's reservoir and run the gait from rest, in process."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from .args import DURATION, SEED, check_run_memory, progress_options, progress_reporter, real

__all__ = ['add_crawl_parser', 'cmd_crawl']


def add_crawl_parser(sub, json_option) -> None:
    p = sub.add_parser('crawl', help='the earthworm-like crawler: train (100 s teacher forcing) '
                                     'and crawl from total rest, in process')
    p.add_argument('--duration', type=DURATION, default=40.0,
                   help='gait from rest [s] (default 40)')
    p.add_argument('--turn', type=real(-1.0, 1.0), default=0.0,
                   help='turning input in [-1, 1] (> 0: left), into the reservoir\'s input '
                        'creases (with --input-fraction 0: the two sides\' grip)')
    p.add_argument('--layout-seed', type=SEED, default=0, help='feedback crease draw (default 0)')
    p.add_argument('--mirrored', action=argparse.BooleanOptionalAction, default=True,
                   help='right strip the mirror image of the left, a mirror-symmetric robot '
                        '(default); --no-mirrored: a translated copy (the robot until '
                        '2026-12-17)')
    p.add_argument('--input-fraction', type=real(0.0, 1.0), default=0.5,
                   help='input creases for the turning input (default 0.5 of a strip\'s '
                        'non-feedback creases; 0: turning through the grips)')
    p.add_argument('--reverse-wave', action='store_true',
                   help='z2 drives the front feedback groups and z1 the back ones (the other '
                        'wave direction)')
    p.add_argument('--delay', type=real(0.0, 1.0), default=0.2,
                   help='the readout also reads the fold angles this many s ago (default '
                        '0.2; 0: the current ones only, docs/CRAWLER.md)')
    p.add_argument('--anchors', choices=('paper', 'grip'), default='paper',
                   help='paper: the paper\'s kinematic anchors, each holding its bottom '
                        'row\'s centre node fixed while the row is folded (default); grip: a '
                        'viscous grip of the bottom rows, with its training (docs/CRAWLER.md)')
    p.add_argument('--friction', type=real(0.0, 2.0), default=0.0,
                   help='Coulomb friction coefficient of the ground for the nodes no anchor '
                        'holds (default 0)')
    p.add_argument('--out-dir', default='out/crawl')
    progress_options(p)
    json_option(p)
    p.set_defaults(func=cmd_crawl)


def cmd_crawl(args: argparse.Namespace) -> dict[str, Any]:
    from ..crawler.gait import (GAIT_PERIOD, CrawlerReservoir, GaitSettings, run_gait,
                                train_gait, turn_grip)
    from ..crawler.plots import aligned_targets, plot_crawl
    from ..physics.errors import ParameterError
    from ..progress import prefixed
    from ..reservoir.registry import TASKS
    if not (np.isfinite(args.duration) and args.duration >= 3 * GAIT_PERIOD):
        raise ParameterError('--duration', args.duration, f'>= {3 * GAIT_PERIOD} s (three cycles)')
    turn_grip(np.array([0, 1]), args.turn)          # checked before the training
    t0 = time.perf_counter()
    from ..crawler.gait import ANCHOR_TRAINING
    from ..crawler.robot import crawler_design
    s = GaitSettings(seed=args.layout_seed, delay=args.delay, reverse_wave=args.reverse_wave,
                     input_fraction=args.input_fraction, **ANCHOR_TRAINING[args.anchors])
    s.validate()
    design = crawler_design(args.anchors, args.friction, mirrored=args.mirrored)
    res = CrawlerReservoir(s, design)
    # the gait keeps every node position per step (x_every=1), plus angles and outputs
    check_run_memory('--duration', args.duration, s.dt, 3 * res.crawler.model.sheet.n_nodes + 64)
    reporter = progress_reporter(args)
    try:
        weights, train, _ = train_gait(res, progress=prefixed(reporter, 'crawl training'))
        res = CrawlerReservoir(s, design)
        g = run_gait(res, weights, args.duration, turn=args.turn, x_every=1,
                     progress=prefixed(reporter, f'crawl (turn {args.turn:g})'))
        m, rec = g['metrics'], g['record']
        out = Path(args.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        t = (np.arange(len(rec['z'])) + 0.5) * s.dt
        target = aligned_targets(t, rec['z'])
        np.savez_compressed(out / 'crawl.npz', t=t, z=rec['z'], centroid=rec['centroid'],
                            anchored=rec['anchored'], grip=rec['grip'], phi=rec['phi'],
                            anchor_ref=res.anchor_ref, weights=weights)
        plot = plot_crawl(out / 'crawl.png', t, rec['z'], target, rec['centroid'],
                          rec['anchored'], rec['phi'], res.anchor_ref, res.crawler.crease_y(),
                          GAIT_PERIOD, title=f"crawl from rest: {1e3 * m['distance_m']:.1f} mm "
                                             f"in {args.duration:g} s, turn {args.turn:g}")
    finally:
        if reporter is not None:
            reporter.close()        # the bar (on a terminal) gone before the results
    result = {'design': design.to_dict(), 'settings': {'teacher_noise': s.teacher_noise},
              'training': train, 'gait': m, 'wall_s': time.perf_counter() - t0,
              'files': {'plot': str(plot), 'arrays': str(out / 'crawl.npz')}}
    (out / 'crawl.json').write_text(json.dumps(result, indent=2) + '\n')
    paper_mse = TASKS['crawl_training'].paper_mse
    stride = m['displacement_per_cycle_mm'] * 1e-3
    slip_share = (f" ({100 * m['anchor_slip_m'] / stride:.2g} % of the stride)" if stride > 0
                  else '')
    print(f"crawl ({args.anchors} anchors, friction {args.friction:g}): closed-loop MSE after "
          f"training {train['mse_combined']:.3e} (paper {paper_mse:.1e}), from rest "
          f"{m['mse_from_rest']:.2e}; "
          f"{1e3 * m['distance_m']:.1f} mm forward and {1e3 * m['sideways_m']:+.1f} mm "
          f"sideways in {args.duration:g} s ({m['displacement_per_cycle_mm']:.2f} mm per cycle, "
          f"{m['speed_mm_s']:.2f} mm/s after two cycles), heading change "
          f"{m['heading_change_deg']:+.2f} deg, cost of transport {m['cost_of_transport']:.2f} "
          f"({m['work_per_metre_J_m']:.2f} J of actuator work per m), engaged-anchor slip "
          f"{1e3 * m['anchor_slip_m']:.3g} mm{slip_share}; {result['wall_s']:.1f} s wall")
    for f in result['files'].values():
        print(f'wrote {f}')
    return result
