"""Issue 15, items 1 and 4: the paper's kinematic anchors, the default (``robot.PAPER_ANCHORS``:
each anchor holds its bottom row's centre node in the ground plane while the row is folded,
ramped in over 50 ms; trained as ``gait.ANCHOR_TRAINING['paper']``), over 8 layout seeds
and both wave directions; Coulomb friction on the ground for the nodes no anchor holds; the
variants (the whole row held, the vertical held, the smaller band, teacher noise and the
grip's input weight, also turning, other ramp times); turning; other noise seeds of layout
0; and the seeds and turning once more with friction (``--friction-study``, mu 0.05).  Each
row: the default training (100 s teacher forcing, 15 s washout, 10 s closed loop scored),
then 40 s from total rest.

    python bench/crawler_paper_anchors.py [--seeds 0 1 ...] [--out docs/crawler_paper_anchors.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from origami_rc_ros.crawler.gait import (CrawlerReservoir, GaitSettings,  # noqa: E402
                                         run_gait, train_gait)
from origami_rc_ros.crawler.robot import (PAPER_ANCHORS, CrawlerDesign,  # noqa: E402
                                          build_crawler)
from origami_rc_ros.physics.errors import SimulationDiverged  # noqa: E402

PAPER_MSE = 3.9e-4
ON_CYCLE = 0.05          # last-window phase-aligned NMSE below this: on the target cycle

VARIANTS = [('the whole bottom row held (x, y)', {'anchor_contact': 'row'}, {}),
            ('the centre node held in x, y and z', {'anchor_axes': 'xyz'}, {}),
            ('band 0.01 rad', {'anchor_band': 0.01}, {}),
            ('teacher noise 0.003', {}, {'teacher_noise': 0.003}),
            ('input weight 0.1 rad (the grip\'s)', {}, {'w_in': 0.1}),
            ('no ramp (held at once)', {'anchor_engage_time': 1e-3}, {}),
            ('ramp 0.02 s', {'anchor_engage_time': 0.02}, {}),
            ('ramp 0.1 s', {'anchor_engage_time': 0.1}, {})]


def crawl(label: str, seed: int = 0, design: dict | None = None, settings: dict | None = None,
          turns: tuple[float, ...] = (0.0,)) -> list[dict]:
    s = GaitSettings(seed=seed, **(settings or {}))         # the defaults: the paper's anchors
    d = CrawlerDesign(**(design or {}))
    model = build_crawler(d).model
    row = {'label': label, 'seed': seed, 'design': design or {}, 'settings': settings or {}}
    t0 = time.perf_counter()
    try:
        weights, metrics, _ = train_gait(CrawlerReservoir(s, d))
    except SimulationDiverged as exc:         # the closed loop drives the sheet apart
        return [{**row, 'diverged': str(exc)}]
    rows = []
    for turn in turns:
        r = {**row, 'turn': turn, 'closed_loop_mse': metrics['mse_combined']}
        try:
            g = run_gait(CrawlerReservoir(s, d), weights, 40.0, turn=turn, x_every=1)
        except SimulationDiverged as exc:
            rows.append({**r, 'diverged': str(exc)})
            continue
        m = g['metrics']
        stride = m['displacement_per_cycle_mm'] * 1e-3
        rows.append({**r, **{k: m[k] for k in (
            'distance_m', 'sideways_m', 'heading_change_deg', 'displacement_per_cycle_mm',
            'last_window_aligned_nmse', 'mse_from_rest', 'anchor_slip_m', 'cost_of_transport')},
            'slip_of_stride': m['anchor_slip_m'] / stride if stride > 0 else None,
            **folding(g['record'], model),
            'wall_s': time.perf_counter() - t0})
    return rows


def folding(rec: dict, model) -> dict:
    """How much the sheet folds over the second half of a run (the median over the creases of
    each crease's fold-angle range) and the largest bar strain of the run."""
    phi = rec['phi'][len(rec['phi']) // 2:]
    x = rec['x']
    bars = model.bar_nodes
    strain = max(float(np.abs(np.linalg.norm(x[k, bars[:, 0]] - x[k, bars[:, 1]], axis=1)
                              / model.bar_l0 - 1.0).max()) for k in range(0, len(x), 10))
    return {'fold_range_rad': float(np.median(np.ptp(phi, axis=0))), 'max_bar_strain': strain}


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if 'diverged' not in r]
    mses = [r['closed_loop_mse'] for r in ok]
    rest = [r['mse_from_rest'] for r in ok]
    return {'runs': len(rows), 'diverged': len(rows) - len(ok),
            'median_mse': statistics.median(mses) if mses else None,
            'mse_range': [min(mses), max(mses)] if mses else None,
            'median_mse_from_rest': statistics.median(rest) if rest else None,
            'at_or_below_paper': int(sum(m <= PAPER_MSE for m in mses)),
            'on_cycle_from_rest': int(sum(r['last_window_aligned_nmse'] < ON_CYCLE for r in ok)),
            'forward_over_5mm': int(sum(r['distance_m'] > 5e-3 for r in ok)),
            'forward_on_cycle': int(sum(r['distance_m'] > 5e-3
                                        and r['last_window_aligned_nmse'] < ON_CYCLE
                                        for r in ok)),
            'max_slip_of_stride': max((r['slip_of_stride'] for r in ok
                                       if r['distance_m'] > 5e-3), default=None)}


def best_of(a: dict, b: dict) -> dict:
    """Of a layout's two wave directions the one that crawls further forward on the cycle."""
    def good(r: dict) -> float:
        return (r['distance_m'] if 'diverged' not in r
                and r['last_window_aligned_nmse'] < ON_CYCLE else -1.0)
    return a if good(a) >= good(b) else b


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seeds', type=int, nargs='+', default=list(range(8)))
    ap.add_argument('--friction-study', type=float, default=0.05,
                    help='the Coulomb friction coefficient of the second study (seeds, turning)')
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    out: dict = {'command': 'python bench/crawler_paper_anchors.py ' + ' '.join(sys.argv[1:]),
                 'paper_anchors': PAPER_ANCHORS,
                 'training': {k: getattr(GaitSettings(), k) for k in ('teacher_noise', 'w_in')}}

    def show(rows: list[dict]) -> list[dict]:
        for r in rows:
            print(json.dumps(r), flush=True)
        return rows
    for reverse in (False, True):
        key = 'seeds_reverse_wave' if reverse else 'seeds'
        rows = [r for seed in args.seeds for r in show(crawl(
            'seed', seed, settings={'reverse_wave': True} if reverse else None))]
        out[key] = {'rows': rows, 'summary': summary(rows)}
        print(json.dumps(out[key]['summary']), flush=True)
    best = [best_of(a, b) for a, b in zip(out['seeds']['rows'], out['seeds_reverse_wave']['rows'])]
    out['seeds_best_direction'] = {'rows': best, 'summary': summary(best)}
    print(json.dumps(out['seeds_best_direction']['summary']), flush=True)
    out['friction'] = [r for mu in (0.02, 0.05, 0.1, 0.2)
                       for r in show(crawl(f'friction {mu:g}', design={'friction': mu}))]
    # the whole study (seeds, best direction, turning) once more on a ground with friction
    mu = args.friction_study
    study: dict = {'friction': mu}
    for reverse in (False, True):
        key = 'seeds_reverse_wave' if reverse else 'seeds'
        rows = [r for seed in args.seeds for r in show(crawl(
            f'seed, friction {mu:g}', seed, design={'friction': mu},
            settings={'reverse_wave': True} if reverse else None))]
        study[key] = {'rows': rows, 'summary': summary(rows)}
    study['seeds_best_direction'] = {'summary': summary(
        [best_of(a, b) for a, b in zip(study['seeds']['rows'],
                                        study['seeds_reverse_wave']['rows'])])}
    study['turning'] = show(crawl(f'turning, friction {mu:g}', design={'friction': mu},
                                  turns=(-0.9, 0.0, 0.9)))
    out['friction_study'] = study
    print(json.dumps({k: v['summary'] for k, v in study.items() if isinstance(v, dict)}),
          flush=True)
    out['variants'] = [r for label, d, s in VARIANTS for r in show(crawl(label, design=d,
                                                                        settings=s))]
    out['turning_input_weight_0.1'] = show(crawl('turning, input weight 0.1 rad',
                                                 settings={'w_in': 0.1}, turns=(-0.9, 0.9)))
    # layout seed 0 with other draws of the teacher and state noise (GaitSettings.noise_seed)
    out['noise_seeds'] = [r for ns in (1, 2, 3, 4, 5) for r in show(crawl(
        f'noise seed {ns}', settings={'noise_seed': ns}, turns=(0.0, 0.9, -0.9)))]
    out['turning'] = show(crawl('turning', turns=(-0.9, -0.45, 0.0, 0.25, 0.45, 0.7, 0.9)))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
