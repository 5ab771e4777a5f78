"""Teacher noise x state noise for the pattern tasks, chosen on a held-out span (issue 11).

For every (teacher noise, state noise) pair, pattern, layout seed and noise seed the readout
is trained as the task does (teacher forcing for ``train`` s, fit over [washout, washout +
fit]).  The choice is made on **validation** closed loops that start from the teacher-forced
state at the ``--validate-at`` times (inside the training run, after the fit window, so
neither fitted nor scored) and run 10 s against the target there; with several starts the
worst one counts (a readout that fails from one phase of the cycle is not chosen).  The
task's own scored window (the first 10 s of closed loop after the training run) is computed
too and reported, but never used to choose.  Rows stream into JSONL; the summary ranks the
pairs by the median validation MSE (failures count as infinitely bad) per pattern, and the
layout seeds under the chosen pair.

    python bench/noise_grid.py --out docs/noise_grid.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from resumable import run_jobs     # bench/resumable.py (this script's folder)

PATTERNS = ('quadratic', 'van_der_pol', 'lissajous')


def run_one(pattern: str, teacher: float, state_noise: float, seed: int, noise_seed: int,
            validate_at: tuple[float, ...], boundary: str, validate_span: float = 10.0,
            sensors: str = 'all', feedback_scale: float | None = None,
            w_fb: float | None = None) -> dict:
    from dataclasses import replace

    from threadpoolctl import threadpool_limits

    from origami_rc_ros.config import DesignConfig
    from origami_rc_ros.physics.errors import OrigamiError
    from origami_rc_ros.reservoir.readout import combined_mse, fit_readout, mse
    from origami_rc_ros.reservoir.targets import PATTERNS as TARGETS
    from origami_rc_ros.reservoir.tasks import make_reservoir
    from origami_rc_ros.reservoir.registry import default_settings

    design = DesignConfig().with_overrides(boundary={'preset': boundary})
    s = replace(default_settings(pattern), teacher_noise=teacher, state_noise=state_noise,
                seed=seed, noise_seed=noise_seed, sensors=sensors)
    if feedback_scale is not None:
        s = replace(s, feedback_scale=feedback_scale)
    if w_fb is not None:
        s = replace(s, w_fb=w_fb)
    row = {'pattern': pattern, 'teacher_noise': teacher, 'state_noise': state_noise,
           'seed': seed, 'noise_seed': noise_seed, 'boundary': boundary,
           'validate_at': list(validate_at), 'validate_span': validate_span, 'sensors': sensors,
           'feedback_scale': feedback_scale, 'w_fb': w_fb}
    t0 = time.perf_counter()
    dt = s.dt
    n, m = int(round(s.train / dt)), int(round(s.closed_loop / dt))
    k_vals = sorted({int(round(v / dt)) for v in validate_at})
    mv = int(round(validate_span / dt))
    w0, w1 = int(round(s.washout / dt)), int(round((s.washout + s.fit) / dt))
    with threadpool_limits(1):
        try:
            if not (w1 <= k_vals[0] and k_vals[-1] <= n - mv):
                raise ValueError(f'--validate-at {validate_at} s: in [{w1 * dt}, '
                                 f'{(n - mv) * dt}] s')
            res = make_reservoir(design, s, n_outputs=2)
            t = (np.arange(n + m) + 0.5) * dt
            target = TARGETS[pattern](t)
            rng = np.random.default_rng(s.noise_seed)      # the task's own noise stream
            state = res.settled_state()
            z_feed = target[:n] / s.feedback_scale
            if s.teacher_noise > 0:
                z_feed = z_feed + s.teacher_noise * rng.standard_normal(z_feed.shape)
            parts, at_val, k0 = [], [], 0
            for k in k_vals + [n]:          # the training run, cut at the validation starts
                parts.append(res.teacher_forced(state, z_feed[k0:k], k - k0,
                                                z_before=z_feed[k0 - 1] if k0 else None))
                if k < n:
                    at_val.append(state.copy())
                k0 = k
            phi = np.vstack(parts)
            weights = fit_readout(phi[w0:w1], target[w0:w1] / s.feedback_scale,
                                  noise=s.state_noise, ridge=s.ridge, rng=rng)
            row['train_mse'] = combined_mse(mse(target[w0:w1] / s.feedback_scale,
                                                res.outputs(weights, phi[w0:w1])))
            loops = [(f'validation_mse_{k * dt:g}', st, res.output(weights, phi[k - 1]),
                      target[k:k + mv]) for k, st in zip(k_vals, at_val)]
            loops.append(('scored_mse', state, res.output(weights, phi[-1]), target[n:]))
            for name, st, z0, tgt in loops:
                try:
                    z, _ = res.closed_loop(st, weights, len(tgt), z_prev=z0)
                    row[name] = combined_mse(mse(tgt, z * s.feedback_scale))
                except OrigamiError as exc:
                    row[name] = None
                    row[name.replace('mse', 'error')] = str(exc)
            # the worst start: a readout that fails from one phase of the cycle is not chosen
            vals = [row[name] for name, *_ in loops[:-1]]
            row['validation_mse'] = None if None in vals else max(vals)
        except OrigamiError as exc:
            row.update(validation_mse=None, scored_mse=None, error=str(exc))
    row['wall_s'] = time.perf_counter() - t0
    return row


def row_job(r: dict) -> tuple:
    """The job tuple a stored row answers, so that a re-run reuses only rows made with the
    same settings.  Rows written before a setting was recorded had its default then: one
    validation start at 80 s unless the row names others (validation_mse_<start>), 10 s loops,
    every crease sensed, the task's feedback scale and feedback weight scale."""
    starts = r.get('validate_at') or sorted(
        float(k.rsplit('_', 1)[1]) for k in r if k.startswith('validation_mse_')) or [80.0]
    return (r['pattern'], r['teacher_noise'], r['state_noise'], r['seed'], r['noise_seed'],
            tuple(float(v) for v in starts), r['boundary'], r.get('validate_span', 10.0),
            r.get('sensors', 'all'), r.get('feedback_scale'), r.get('w_fb'))


def medians(sel) -> dict:
    """Median validation and scored MSE of some rows (a failed run counts as infinitely bad)."""
    sel = list(sel)
    val = [r['validation_mse'] if r.get('validation_mse') is not None else np.inf for r in sel]
    sc = [r['scored_mse'] if r.get('scored_mse') is not None else np.inf for r in sel]
    return {'runs': len(sel), 'validation_median': float(np.median(val)),
            'scored_median': float(np.median(sc)), 'scored_min': float(np.min(sc)),
            'scored_max': float(np.max(sc))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--teacher', default='0.0003,0.001,0.003,0.01')
    ap.add_argument('--state', default='1e-6,1e-5,1e-4,1e-3')
    ap.add_argument('--patterns', default=','.join(PATTERNS))
    ap.add_argument('--layout-seeds', default='0,1,2')
    ap.add_argument('--noise-seeds', default='1,2')
    ap.add_argument('--validate-at', default='80',
                    help='validation closed-loop starts [s], comma-separated (the worst counts)')
    ap.add_argument('--validate-span', type=float, default=10.0,
                    help='length of each validation closed loop [s] (a longer one sees a slow '
                         'period error)')
    ap.add_argument('--sensors', default='all', choices=('all', 'actuated'),
                    help="sensor creases: all (N_s = N) or actuated (the feedback creases, "
                         "N_s = N_a)")
    ap.add_argument('--feedback-scale', type=float,
                    help="s of W_fb tanh(z / s) (default: the task's)")
    ap.add_argument('--w-fb', type=float,
                    help="scale of the feedback weights [rad] (default: the task's)")
    ap.add_argument('--boundary', default='rollers')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--rows', default='out/bench/noise_grid.jsonl')
    ap.add_argument('--out', default='docs/noise_grid.json')
    args = ap.parse_args(argv)
    starts = tuple(float(v) for v in args.validate_at.split(','))
    grid = [(p, float(tn), float(sn), int(ls), int(ns), starts, args.boundary, args.validate_span,
             args.sensors, args.feedback_scale, args.w_fb)
            for p, tn, sn, ls, ns in itertools.product(
                args.patterns.split(','), args.teacher.split(','), args.state.split(','),
                args.layout_seeds.split(','), args.noise_seeds.split(','))]
    rows = run_jobs(run_one, grid, lambda g: g, row_job, args.rows, args.workers,
                    lambda r: f"{r['pattern']} tn {r['teacher_noise']} sn {r['state_noise']} "
                              f"layout {r['seed']} noise {r['noise_seed']}: val "
                              f"{r.get('validation_mse')} scored {r.get('scored_mse')}")
    summary: dict = {}
    for p in args.patterns.split(','):
        table = []
        for tn, sn in itertools.product(map(float, args.teacher.split(',')),
                                        map(float, args.state.split(','))):
            table.append({'teacher_noise': tn, 'state_noise': sn,
                          **medians(r for r in rows
                                    if r['pattern'] == p and r['teacher_noise'] == tn
                                    and r['state_noise'] == sn)})
        table.sort(key=lambda e: e['validation_median'])
        c = table[0]
        # the layout seeds under the chosen pair, best validation first (the paper took its
        # base design as the best of 72 feedback distributions)
        layouts = []
        for ls in map(int, args.layout_seeds.split(',')):
            layouts.append({'layout_seed': ls, **medians(
                r for r in rows if r['pattern'] == p and r['seed'] == ls
                and r['teacher_noise'] == c['teacher_noise']
                and r['state_noise'] == c['state_noise'])})
        layouts.sort(key=lambda e: e['validation_median'])
        # the joint choice: (pair, layout seed) by the median validation over the noise seeds
        joint = []
        for tn, sn, ls in itertools.product(map(float, args.teacher.split(',')),
                                            map(float, args.state.split(',')),
                                            map(int, args.layout_seeds.split(','))):
            joint.append({'teacher_noise': tn, 'state_noise': sn, 'layout_seed': ls, **medians(
                r for r in rows if r['pattern'] == p and r['seed'] == ls
                and r['teacher_noise'] == tn and r['state_noise'] == sn)})
        joint.sort(key=lambda e: e['validation_median'])
        summary[p] = {'chosen': c, 'table': table, 'layouts': layouts, 'chosen_design': joint[0],
                      'designs': joint[:10]}
        j = joint[0]
        print(f"{p}: chosen design teacher {j['teacher_noise']} state {j['state_noise']} layout "
              f"{j['layout_seed']} (validation median {j['validation_median']:.3g}; scored median "
              f"{j['scored_median']:.3g}, max {j['scored_max']:.3g})")
        print(f"{p}: best layouts on validation " + ', '.join(
            f"{e['layout_seed']} ({e['validation_median']:.3g}; scored {e['scored_median']:.3g})"
            for e in layouts[:5]))
        print(f"{p}: chosen teacher {c['teacher_noise']} state {c['state_noise']} "
              f"(validation median {c['validation_median']:.3g}; "
              f"scored median {c['scored_median']:.3g})")
    payload = {'command': 'python bench/noise_grid.py ' + ' '.join(argv or sys.argv[1:]),
               'boundary': args.boundary, 'validate_at_s': list(starts),
               'layout_seeds': args.layout_seeds, 'noise_seeds': args.noise_seeds,
               'summary': summary, 'rows': rows}
    Path(args.out).write_text(json.dumps(payload, indent=1))
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    sys.exit(main())
