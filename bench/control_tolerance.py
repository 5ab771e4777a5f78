"""Control latency and control rate tolerance of the closed-loop pattern generation (issue 17).

A hardware controller sees the sensors late and updates the feedback creases slower than the
1 kHz simulation step.  Both are injected in the training and in the closed loop alike
(``TaskSettings.latency_steps`` L, ``control_period`` P; docs/RESERVOIR.md, "Control latency
and rate tolerance"): the command of step k comes from the output (teacher) of step
P floor(k / P) - 1 - L and is held in between updates.  Per pattern, layout seed and timing
the task is run as ``origami-rc task`` runs it (paper spans, the task's default settings
otherwise) and scored three ways:

* the paper's MSE over the first 10 s of closed loop after the training;
* on the cycle or not at the end of those 10 s (the sweeps' criterion: phase-aligned NMSE of
  the last period below 0.05, ``reservoir.sweep.FAIL_NMSE``);
* the stability scenario from total rest with the trained readout (``--from-rest`` s, the
  registry's quick span by default): pass, and the period of the generated cycle.

Layout seeds: the task's default and the ``--best`` best working 9x9 layouts of the
parametric feedback study (``--feedback-study``, by its MSE at L = 0, P = 1), so that a
spread over working designs is reported, not one lucky seed.  Rows stream into JSONL (a
re-run skips the rows it has); the summary per timing (median, min, max over the layouts,
how many stay on the cycle) is printed as a Markdown table and written with a figure.

    python bench/control_tolerance.py --jobs 1
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from resumable import run_jobs     # bench/resumable.py (this script's folder)

PATTERNS = ('van_der_pol', 'quadratic')


def run_one(pattern: str, seed: int, latency: int, period: int, from_rest: float) -> dict:
    from dataclasses import replace

    from threadpoolctl import threadpool_limits

    from origami_rc_ros.config import DesignConfig
    from origami_rc_ros.physics.errors import OrigamiError
    from origami_rc_ros.reservoir.registry import TASKS, default_settings
    from origami_rc_ros.reservoir.scoring import CycleTemplate
    from origami_rc_ros.reservoir.sweep import FAIL_NMSE
    from origami_rc_ros.reservoir.tasks import pattern_generation, stability

    s = replace(default_settings(pattern), seed=seed, latency_steps=latency,
                control_period=period)
    row = {'pattern': pattern, 'seed': seed, 'latency_steps': latency, 'control_period': period,
           'latency_ms': latency * s.dt * 1e3, 'control_rate_hz': 1.0 / (period * s.dt),
           'from_rest_s': from_rest, 'teacher_noise': s.teacher_noise,
           'state_noise': s.state_noise, 'noise_seed': s.noise_seed,
           'paper_mse': TASKS[pattern].paper_mse}
    t0 = time.perf_counter()
    with threadpool_limits(1):
        try:
            res = pattern_generation(pattern, DesignConfig(), s)
            z = res.arrays['output_closed']
            tpl = CycleTemplate(pattern)
            last = int(round(tpl.period / s.dt))
            finite = bool(np.all(np.isfinite(z)))
            # the sweeps' verdict: the last period of the scored span against the cycle
            nmse = (tpl.aligned_nmse(z[-last:][::int(round(tpl.dt / s.dt))])[0]
                    if finite else math.inf)
            row.update(mse=res.metrics['mse_combined'], mse_per_output=res.metrics['mse'],
                       cycle_nmse=nmse, on_cycle=bool(finite and nmse < FAIL_NMSE),
                       teacher_forced_test_mse=res.metrics['teacher_forced_test_mse'],
                       error=None)
            if from_rest > 0:
                st = stability(pattern, DesignConfig(), duration=from_rest,
                               readout=res.readout).metrics
                row.update(from_rest_pass=st['pass'],
                           from_rest_recovered_by_s=st['recovered_by_s'],
                           from_rest_period_s=st['period_measured_s'],
                           from_rest_period_rel_error=st['period_rel_error'],
                           period_target_s=st['period_target_s'])
        except OrigamiError as exc:        # a loop that diverges is a result, not a crash
            row.update(mse=None, on_cycle=False, cycle_nmse=None, from_rest_pass=False,
                       error=f'{type(exc).__name__}: {exc}'.splitlines()[0][:300])
    row['wall_s'] = time.perf_counter() - t0
    return row


def row_job(r: dict) -> tuple:
    return (r['pattern'], r['seed'], r['latency_steps'], r['control_period'], r['from_rest_s'])


def layout_seeds(pattern: str, study: Path, best: int) -> list[int]:
    """The task's default layout seed, then the ``best`` best working 9x9 layouts of the
    feedback study (by their closed-loop MSE at the default timing)."""
    from origami_rc_ros.reservoir.registry import default_settings
    seeds = [default_settings(pattern).seed]
    rows = [r for r in json.loads(study.read_text())['results']
            if r['task'] == pattern and r['group'] == 'FB 9x9' and not r['failed']]
    for r in sorted(rows, key=lambda r: r['mse_combined']):
        if len(seeds) > best:
            break
        if r['seed'] not in seeds:
            seeds.append(r['seed'])
    return seeds


def summarize(rows: list[dict], pattern: str, timings: list[tuple[int, int]]) -> list[dict]:
    """Per timing: median, min, max of the MSE over the layouts (a diverged loop counts as
    infinitely bad), and how many layouts stay on the cycle / pass from rest."""
    out = []
    for lat, per in timings:
        sel = [r for r in rows if r['pattern'] == pattern and r['latency_steps'] == lat
               and r['control_period'] == per]
        mse = [r['mse'] if r.get('mse') is not None else math.inf for r in sel]
        # the teacher-forced fit itself (Euclidean norm over the outputs, as the paper MSE)
        fit = [float(np.linalg.norm(r['teacher_forced_test_mse'])) for r in sel
               if r.get('teacher_forced_test_mse')]
        rel = [r['from_rest_period_rel_error'] for r in sel
               if r.get('from_rest_pass') and r.get('from_rest_period_rel_error') is not None]
        out.append({'latency_steps': lat, 'control_period': per,
                    'latency_ms': sel[0]['latency_ms'] if sel else None,
                    'control_rate_hz': sel[0]['control_rate_hz'] if sel else None,
                    'layouts': len(sel), 'median': float(np.median(mse)) if sel else None,
                    'min': float(np.min(mse)) if sel else None,
                    'max': float(np.max(mse)) if sel else None,
                    'on_cycle': sum(bool(r.get('on_cycle')) for r in sel),
                    'from_rest_pass': sum(bool(r.get('from_rest_pass')) for r in sel),
                    'diverged': sum(r.get('error') is not None for r in sel),
                    'period_rel_error_max': max(rel) if rel else None,
                    'teacher_forced_test_mse_median': float(np.median(fit)) if fit else None,
                    'seeds': [r['seed'] for r in sel]})
    return out


def _fmt(v: float | None) -> str:
    if v is None:
        return '-'
    return 'diverged' if not math.isfinite(v) else f'{v:.2e}'


def markdown(summary: dict) -> str:
    lines = []
    for pattern, entry in summary.items():
        lines += [f"{pattern} (layouts {', '.join(map(str, entry['layout_seeds']))}; paper MSE "
                  f"{entry['paper_mse']:.2e}):", '',
                  '| latency | control rate | MSE median | min | max | on the cycle after 10 s '
                  '| from rest: pass | period error (passing, max) | teacher-forced test MSE '
                  '(median) |',
                  '|---|---|---|---|---|---|---|---|---|']
        for e in entry['table']:
            pe = e['period_rel_error_max']
            lines.append(f"| {e['latency_ms']:g} ms | {e['control_rate_hz']:g} Hz | "
                         f"{_fmt(e['median'])} | {_fmt(e['min'])} | {_fmt(e['max'])} | "
                         f"{e['on_cycle']} of {e['layouts']} | "
                         f"{e['from_rest_pass']} of {e['layouts']} | "
                         f"{'-' if pe is None else f'{100 * pe:.3f} %'} | "
                         f"{_fmt(e['teacher_forced_test_mse_median'])} |")
        lines.append('')
    return '\n'.join(lines)


def plot(summary: dict, rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    patterns = list(summary)
    fig, axes = plt.subplots(len(patterns), 2, figsize=(10, 3.6 * len(patterns)), squeeze=False)
    for i, pattern in enumerate(patterns):
        entry = summary[pattern]
        for j, (key, label, fixed) in enumerate(
                (('latency_ms', 'injected latency [ms]', 'control_period'),
                 ('control_rate_hz', 'control rate [Hz] (zero-order hold)', 'latency_steps'))):
            ax = axes[i][j]
            table = [e for e in entry['table'] if e[fixed] == (1 if fixed == 'control_period'
                                                             else 0)]
            xs = [e[key] for e in table]
            for seed in entry['layout_seeds']:
                pts = []
                for e in table:
                    r = next((r for r in rows if r['pattern'] == pattern and r['seed'] == seed
                              and r['latency_steps'] == e['latency_steps']
                              and r['control_period'] == e['control_period']), None)
                    if r is not None and r.get('mse') is not None:
                        pts.append((e[key], r['mse'], r.get('on_cycle')))
                if pts:
                    ax.plot([p[0] for p in pts], [p[1] for p in pts], '-', color='0.75', lw=0.8)
                    on = [p for p in pts if p[2]]
                    off = [p for p in pts if not p[2]]
                    ax.plot([p[0] for p in on], [p[1] for p in on], 'o', color='0.6', ms=3)
                    ax.plot([p[0] for p in off], [p[1] for p in off], 'x', color='tab:red', ms=5)
            med = [e['median'] for e in table]
            ax.plot(xs, [m if math.isfinite(m) else np.nan for m in med], 'o-', color='tab:blue',
                    lw=2, label='median over layouts')
            ax.axhline(entry['paper_mse'], color='k', ls='--', lw=1, label='paper (Fig. 3)')
            ax.set_yscale('log')
            if key == 'latency_ms':
                ax.set_xscale('symlog', linthresh=1.0)
            else:
                ax.set_xscale('log')
                ax.invert_xaxis()
            ax.set_xticks(xs)
            ax.set_xticklabels([f'{x:g}' for x in xs])
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            lost = sum(e['diverged'] for e in table)
            if lost:
                ax.text(0.02, 0.95, f'{lost} diverged runs not shown', transform=ax.transAxes,
                        fontsize=8, va='top', color='tab:red')
            ax.set_xlabel(label)
            ax.set_ylabel('closed-loop MSE (first 10 s)')
            ax.set_title(f'{pattern}: {len(entry["layout_seeds"])} layouts (x: off the cycle)')
            ax.grid(True, which='both', alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--patterns', default=','.join(PATTERNS))
    ap.add_argument('--latencies', default='0,1,2,5,10,20',
                    help='injected latency L [steps of dt = 1 ms], at P = 1')
    ap.add_argument('--periods', default='1,2,4,10',
                    help='control period P [steps] (rate 1 / (P dt)), at L = 0')
    ap.add_argument('--layout-seeds', default=None,
                    help='comma-separated (default: the task\'s and the --best best of the '
                         'feedback study)')
    ap.add_argument('--feedback-study', default='docs/parametric/feedback.json')
    ap.add_argument('--best', type=int, default=5)
    ap.add_argument('--from-rest', type=float, default=200.0,
                    help='stability run from total rest with each trained readout [s] (0: none)')
    ap.add_argument('--jobs', type=int, default=1, help='Dask worker processes')
    ap.add_argument('--rows', default='out/bench/control_tolerance.jsonl')
    ap.add_argument('--out', default='docs/control_tolerance.json')
    ap.add_argument('--png', default='docs/control_tolerance.png')
    args = ap.parse_args(argv)
    patterns = args.patterns.split(',')
    timings = ([(int(v), 1) for v in args.latencies.split(',')]
               + [(0, int(v)) for v in args.periods.split(',') if int(v) != 1])
    seeds = {p: ([int(v) for v in args.layout_seeds.split(',')] if args.layout_seeds else
                 layout_seeds(p, Path(args.feedback_study), args.best)) for p in patterns}
    jobs = [(p, seed, lat, per, args.from_rest) for p in patterns for seed in seeds[p]
            for lat, per in timings]
    t0 = time.perf_counter()
    rows = run_jobs(run_one, jobs, lambda j: j, row_job, args.rows, args.jobs,
                    lambda r: f"{r['pattern']} layout {r['seed']} L {r['latency_steps']} "
                              f"P {r['control_period']}: MSE {r.get('mse')} on cycle "
                              f"{r.get('on_cycle')} from rest {r.get('from_rest_pass')}")
    from origami_rc_ros.reservoir.registry import TASKS, default_settings
    summary = {p: {'layout_seeds': seeds[p], 'paper_mse': TASKS[p].paper_mse,
                   'table': summarize(rows, p, timings)} for p in patterns}
    table = markdown(summary)
    print(table)
    payload = {'command': 'python bench/control_tolerance.py ' + ' '.join(
                   sys.argv[1:] if argv is None else argv),
               'dt_s': default_settings(patterns[0]).dt, 'wall_s': time.perf_counter() - t0,
               'design_wall_s': sum(r['wall_s'] for r in rows),
               'summary': summary, 'table_md': table, 'rows': rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(payload, indent=1))
    plot(summary, rows, Path(args.png))
    print(f'wrote {args.out} and {args.png}')
    return 0


if __name__ == '__main__':
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    sys.exit(main())
