"""``origami-rc sweep STUDY ...``: the paper's parametric studies (section 4) on Dask: an
embedded LocalCluster (default) or a running scheduler (``--scheduler tcp://host:port``).

Each study writes, in ``--out-dir``: ``STUDY.jsonl`` (one line per design, appended as each
finishes, so an interrupted sweep keeps what it has and ``--resume`` goes on from there),
``STUDY.json`` (options, every result, the group summary), ``STUDY.png`` (the paper-style
figure) and a Markdown table of the groups of every study in ``--out-dir`` in ``sweep.md``
(those of this run and those an earlier run left there).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..physics.errors import ParameterError
from .args import integer

__all__ = ['add_sweep_parser', 'cmd_sweep', 'best_layouts']


def add_sweep_parser(sub, design_options, json_option) -> None:
    from ..reservoir.sweep import STUDIES
    p = sub.add_parser('sweep', help='parametric studies of the paper (section 4): MSE against '
                                     'feedback layout, mass, stiffness, imperfection, geometry, '
                                     'actuator and sensor counts')
    p.add_argument('studies', nargs='+', metavar='STUDY',
                   help=f"one or more of {', '.join(STUDIES)}, or 'all'")
    p.add_argument('--designs', type=integer(1, 100000), default=None,
                   help='random designs per group (default: the paper\'s, 72 or 24)')
    p.add_argument('--grid', type=integer(1, 1000), default=10,
                   help='geometry: a/b and gamma values per fold angle (default 10: 100 designs)')
    p.add_argument('--tasks', nargs='+', default=None, metavar='TASK',
                   help='quadratic and/or van_der_pol (default both; geometry: quadratic)')
    p.add_argument('--quick', action='store_true',
                   help='shorter training (50 s, 10 s washout, 30 s fit) for a fast look')
    p.add_argument('--jobs', type=integer(1, 4096), default=None,
                   help='worker processes of the embedded Dask LocalCluster (default: one per '
                        'core)')
    p.add_argument('--scheduler', default=None, metavar='ADDRESS',
                   help='run on the Dask cluster of this scheduler (tcp://HOST:PORT, started '
                        "with 'dask scheduler' and 'dask worker') instead of a LocalCluster")
    p.add_argument('--base-layouts', default=None, metavar='FEEDBACK_JSON',
                   help="the feedback study's results (feedback.json of an earlier sweep): its "
                        'best layout per task becomes the base design of the mass, stiffness, '
                        'imperfection and geometry studies, as in the paper')
    p.add_argument('--resume', action='store_true',
                   help='keep the designs already in STUDY.jsonl and run only the others')
    p.add_argument('--out-dir', default='out/sweep')
    design_options(p)
    json_option(p)
    p.set_defaults(func=cmd_sweep, needs_design=True)


def cmd_sweep(args: argparse.Namespace, design) -> dict[str, Any]:
    from ..reservoir.cluster import open_client
    from ..reservoir.sweep import (STUDIES, SweepOptions, study_cases)
    studies = list(STUDIES) if args.studies == ['all'] else args.studies
    bad = [s for s in studies if s not in STUDIES]
    if bad:
        raise ParameterError('study', bad[0], f"one of {', '.join(STUDIES)} or 'all'")
    if args.jobs is not None and (not isinstance(args.jobs, int) or not 1 <= args.jobs <= 64):
        raise ParameterError('--jobs', args.jobs, 'an integer in [1, 64]')
    if args.jobs is not None and args.scheduler is not None:
        raise ParameterError('--jobs', args.jobs, "unset with --scheduler (the cluster's "
                             "workers are started with 'dask worker')")
    # --dt of the design options: time step and control period of every design
    kw: dict[str, Any] = {'designs': args.designs, 'grid': args.grid,
                          'dt': float(design.simulation.dt)}
    if args.base_layouts:
        kw['base_layouts'] = best_layouts(Path(args.base_layouts), design)
    if args.tasks:
        kw['tasks'] = tuple(args.tasks)
    opt = SweepOptions(**kw)
    plans = {s: study_cases(s, opt, design) for s in studies}   # every study checked first
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    engine = (f'Dask scheduler {args.scheduler}' if args.scheduler else
              f'Dask LocalCluster of {_workers(args.jobs or os.cpu_count() or 1)}')
    # one cluster for every study, reached before any log is touched (a bad or silent
    # scheduler stops the sweep with nothing lost)
    with open_client(args.scheduler, args.jobs) as client:
        summary = _run_studies(args, design, opt, plans, out, engine, client)
    (out / 'sweep.md').write_text(_markdown(_all_studies(out, summary)))
    return summary


def _run_studies(args, design, opt, plans, out: Path, engine: str, client) -> dict[str, Any]:
    from ..progress import format_eta
    from ..reservoir.cluster import Progress
    from ..reservoir.sweep import run_sweep, summarize
    from ..reservoir.sweep_plots import plot_study
    summary: dict[str, Any] = {}
    for study, cases in plans.items():
        t0 = time.perf_counter()
        log = out / f'{study}.jsonl'
        have = _resume(log, cases) if args.resume else {}
        todo = [c for c in cases if c.index not in have]
        if not args.resume:
            log.write_text('')
        print(f'sweep {study}: {len(cases)} designs ({len(have)} kept), on {engine}',
              file=sys.stderr, flush=True)
        with log.open('a') as f:
            def keep(i: int, res: dict[str, Any]) -> None:      # as each design finishes
                f.write(json.dumps(res) + '\n')
                f.flush()

            def progress(p: Progress) -> None:
                print(f'  {study}: {len(have) + p.done}/{len(cases)} designs, '
                      f'{p.rate * 3600:.0f}/h, ETA {format_eta(p.eta)}, '
                      f'{_workers(p.workers)} ({p.elapsed:.0f} s)', file=sys.stderr, flush=True)
            fresh = run_sweep(todo, quick=args.quick, on_result=keep, on_progress=progress,
                              client=client)
        by_index = {**have, **{r['index']: r for r in fresh}}
        results = [by_index[c.index] for c in cases]
        rows = summarize(results)
        plot = plot_study(study, results, rows, out / f'{study}.png')
        record = {'study': study, 'options': asdict(opt), 'quick': args.quick,
                  'engine': engine,
                  'design': design.to_dict(), 'wall_s': time.perf_counter() - t0,
                  'summary': rows, 'results': results}
        (out / f'{study}.json').write_text(json.dumps(record, indent=1) + '\n')
        summary[study] = {'summary': rows, 'files': {'json': str(out / f'{study}.json'),
                                                     'plot': str(plot)},
                          'wall_s': record['wall_s']}
        _print_rows(study, rows, record['wall_s'])
    return summary


def _workers(n: int) -> str:
    return f'{n} worker' if n == 1 else f'{n} workers'


def best_layouts(path: Path, design) -> tuple[tuple[str, int], ...]:
    """Per task, the layout seed of the best working design of the feedback study in
    ``path`` (an earlier sweep's feedback.json) at the base design's size."""
    field = '--base-layouts'
    group = f'FB {design.geometry.n}x{design.geometry.m}'
    try:
        rec = json.loads(path.read_text())
    except OSError as exc:
        raise ParameterError(field, str(path), f'a readable file ({exc.strerror})') from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ParameterError(field, str(path), "the feedback.json of 'origami-rc sweep "
                             "feedback'") from None
    if not isinstance(rec, dict) or rec.get('study') != 'feedback' \
            or not isinstance(rec.get('summary'), list):
        raise ParameterError(field, str(path), "the feedback.json of 'origami-rc sweep "
                             "feedback' (study 'feedback' with a summary)")
    out = []
    for row in rec['summary']:
        if isinstance(row, dict) and row.get('group') == group and row.get('best'):
            seed = row['best'].get('seed')
            if isinstance(seed, int) and not isinstance(seed, bool):
                out.append((row['task'], seed))
    if not out:
        raise ParameterError(field, str(path), f'a feedback study with a working {group} '
                             'design (the base design\'s size)')
    return tuple(out)


def _resume(log: Path, cases) -> dict[int, dict[str, Any]]:
    """Results already in the log that belong to these cases (same index and parameters)."""
    if not log.is_file():
        return {}
    want = {c.index: c for c in cases}
    have = {}
    try:
        lines = log.read_bytes().decode('utf-8').splitlines()
    except UnicodeDecodeError as exc:
        raise ParameterError('--resume', str(log), f'a sweep log of JSON lines (byte {exc.start}'
                             ' is not UTF-8)') from None
    for i, line in enumerate(lines):
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:       # the last line, cut short by an interruption
                continue
            r = None
        if not isinstance(r, dict) or not isinstance(r.get('index'), int):
            raise ParameterError('--resume', str(log), f'a sweep log written by origami-rc sweep '
                                 f'(line {i + 1} is not one of its results)')
        c = want.get(r.get('index'))
        if c is not None and r.get('task') == c.task and r.get('group') == c.group \
                and all(r.get(k) == v for k, v in c.params.items()):
            have[c.index] = r
    return have


def _fmt(x) -> str:
    return '-' if x is None else f'{x:.2e}'


def _print_rows(study: str, rows, wall: float) -> None:
    print(f'sweep {study} ({wall:.0f} s):')
    for r in rows:
        print(f"  {r['task']:12s} {r['group']:18s} n={r['n']:3d} failed={r['failed']:3d} "
              f"MSE mean {_fmt(r['mean'])} std {_fmt(r['std'])} min {_fmt(r['min'])} "
              f"max {_fmt(r['max'])}  {_failures(r)}")


def _failures(r) -> str:
    return ', '.join(f'{v} {k}' for k, v in r['failures'].items())


def _all_studies(out: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """This run's studies and those an earlier run wrote into ``out``, in STUDIES order."""
    from ..reservoir.sweep import STUDIES
    every = {}
    for study in STUDIES:
        if study in summary:
            every[study] = summary[study]
            continue
        try:
            rec = json.loads((out / f'{study}.json').read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue                  # none there, or not one of ours: not in the table
        if isinstance(rec, dict) and rec.get('study') == study \
                and isinstance(rec.get('summary'), list):
            every[study] = {'summary': rec['summary']}
    return every


def _markdown(summary: dict[str, Any]) -> str:
    lines = ['| study | task | group | designs | failed (why) | MSE mean | std | min | max |',
             '|---|---|---|---|---|---|---|---|---|']
    for study, s in summary.items():
        for r in s['summary']:
            why = f' ({_failures(r)})' if r['failed'] else ''
            lines.append(f"| {study} | {r['task']} | {r['group']} | {r['n']} | "
                         f"{r['failed']}{why} | "
                         f"{_fmt(r['mean'])} | {_fmt(r['std'])} | {_fmt(r['min'])} | "
                         f"{_fmt(r['max'])} |")
    return '\n'.join(lines) + '\n'
