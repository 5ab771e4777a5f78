"""``origami-rc task NAME`` and ``origami-rc reproduce``: the paper's computing tasks."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..physics.errors import ParameterError
from ..reservoir.registry import CYCLES, TASKS, task_names
from .args import (DURATION, SEED, check_run_memory, integer, progress_options,
                   progress_reporter, real)

__all__ = ['add_task_parsers']

def _settings(args: argparse.Namespace, task: str):
    from ..reservoir.registry import default_settings
    feedback_only = task == 'failure_recovery' and getattr(args, 'sensor_set', 'all') == 'feedback'
    base = default_settings(task, quick=getattr(args, 'quick', False),
                            sensors='actuated' if feedback_only else 'all',
                            pattern=getattr(args, 'pattern', None))
    over = {k: getattr(args, k) for k in ('train', 'washout', 'fit', 'closed_loop', 'state_noise',
                                          'teacher_noise', 'ridge', 'feedback_scale', 'w_fb',
                                          'w_in', 'seed', 'noise_seed', 'feedback_fraction',
                                          'input_fraction', 'latency_steps', 'control_period')
            if getattr(args, k, None) is not None}
    return replace(base, **over)


def run_named_task(task: str, args: argparse.Namespace, design, progress=None):
    """The task as the options ask; ``progress`` (progress.ProgressCallback, None: quiet)
    hears where each of its phases is."""
    from ..reservoir import tasks as T
    kind = TASKS[task].kind
    if kind == 'stability' and not args.pattern:
        raise ParameterError('--pattern', None, f'one of {", ".join(CYCLES)}')
    s = replace(_settings(args, task), dt=design.simulation.dt)   # --dt / the design file's dt
    # the runs keep every sampled crease angle (and teacher, output) per step: checked before
    # anything is computed (at filing --duration 1e9 died in a MemoryError traceback)
    span = s.train + s.closed_loop + (getattr(args, 'duration', None) or 0.0)
    check_run_memory('--train + --closed-loop + --duration', span, s.dt,
                     2 * design.geometry.n_creases + 8)
    if kind == 'pattern':
        return T.pattern_generation(task, design, s, progress=progress)
    seeds = getattr(args, 'seeds', None)
    if seeds is not None and not (isinstance(seeds, int) and seeds >= 1):
        raise ParameterError('--seeds', seeds, 'an integer >= 1')
    quick = getattr(args, 'quick', False)
    if kind == 'emulation':
        return T.emulation(design, s, seeds=seeds or 1, progress=progress)
    if kind == 'modulation':
        span = args.duration if getattr(args, 'duration', None) is not None \
            else TASKS[task].span('span', quick)
        return T.modulation(design, s, span=span, progress=progress)
    if kind == 'stability':
        duration = args.duration if args.duration is not None \
            else TASKS[task].span('duration', quick)
        readout = None
        if getattr(args, 'weights', None):
            from ..reservoir.readout import Readout
            readout = Readout.load(args.weights, design=design.to_dict())
            if readout.task != f'pattern:{args.pattern}':
                raise ParameterError('weights.task', readout.task, f"'pattern:{args.pattern}'")
            # the readout runs with the timing it was trained with: another one given here
            # would be ignored, so it is refused
            saved = readout.meta.get('settings') or {}
            for name, default in (('latency_steps', 0), ('control_period', 1)):
                given = getattr(args, name, None)
                if given is not None and given != saved.get(name, default):
                    raise ParameterError('--' + name.replace('_', '-'), given,
                                         f"the readout's own, {saved.get(name, default)}")
        return T.stability(args.pattern, design, s, duration=duration, readout=readout,
                           progress=progress)
    return T.failure_recovery(design, s, sensors=s.sensors,     # _settings chose them
                              pattern=getattr(args, 'pattern', None), progress=progress)


def _task_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group('reservoir and training (defaults: docs/RESERVOIR.md)')
    g.add_argument('--quick', action='store_true', help='shorter spans (a smoke run)')
    g.add_argument('--seed', type=SEED, help='crease layout and weights seed')
    g.add_argument('--noise-seed', type=SEED)
    g.add_argument('--train', type=DURATION, help='teacher-forced run [s]')
    g.add_argument('--washout', type=real(0.0, 1e6, unit='s'), help='[s]')
    g.add_argument('--fit', type=DURATION, help='span used for the readout [s]')
    g.add_argument('--closed-loop', type=DURATION, help='closed-loop span scored by the MSE [s]')
    g.add_argument('--state-noise', type=real(0.0, 1.0, unit='rad'))
    g.add_argument('--teacher-noise', type=real(0.0, 10.0))
    g.add_argument('--ridge', type=real(0.0, 1e9))
    g.add_argument('--feedback-scale', type=real(1e-6, 1e6))
    g.add_argument('--w-fb', type=real(0.0, 3.14, unit='rad'))
    g.add_argument('--w-in', type=real(0.0, 3.14, unit='rad'))
    g.add_argument('--feedback-fraction', type=real(0.0, 1.0))
    g.add_argument('--input-fraction', type=real(0.0, 1.0))
    g.add_argument('--seeds', type=integer(1, 1000), metavar='N',
                   help='emulation: also run N crease layouts and N noise seeds and report mean, '
                        'std, min and max of MSE and NMSE per target (Fig. 3(c) error bars)')
    g.add_argument('--out-dir', default=None)
    progress_options(p)


def _reported(task: str, args: argparse.Namespace, design, reporter, label: str):
    """run_named_task with its progress lines under ``label`` (``reporter`` None: none); a
    terminal's bar is cleared afterwards, before the results are printed."""
    from ..progress import prefixed
    try:
        return run_named_task(task, args, design, prefixed(reporter, label))
    finally:
        if reporter is not None:
            reporter.clear()


def cmd_task(args: argparse.Namespace, design) -> dict[str, Any]:
    from ..reservoir.plots import plot_task
    out = Path(args.out_dir or f'out/task/{args.name}')
    if args.seeds is not None and not args.name.startswith('emulation'):
        raise ParameterError('--seeds', args.seeds, 'only with the emulation tasks')
    if args.duration is not None and args.name not in ('stability', 'modulation'):
        raise ParameterError('--duration', args.duration, 'only with stability and modulation')
    label = args.name + (f':{args.pattern}' if args.pattern else '') + \
        (f':{args.sensor_set}' if args.name == 'failure_recovery' else '')
    reporter = progress_reporter(args)
    try:
        result = _reported(args.name, args, design, reporter, label)
        out.mkdir(parents=True, exist_ok=True)
        png = plot_task(result, out / f'{args.name}.png')
        files = {'plot': str(png)}
        if result.readout is not None:
            files['weights'] = str(result.readout.save(out / f'{args.name}_readout.npz'))
    finally:
        if reporter is not None:
            reporter.close()
    summary = result.summary()
    summary['files'] = files
    _print_result(result)
    for k, v in files.items():
        print(f'wrote {v}')
    return summary


def _fmt_period(p) -> str:
    return 'none' if p is None else f'{p:.3f} s'


def _modulation_note(m: dict) -> str:
    """The modulation figures in one line (closed loop over the span, from rest, first 10 s)."""
    w0, w1 = m['window_s']
    return (f"{w1 - w0:g} s window {w0:g}-{w1:g} s with {m['level_changes']} epsilon changes "
            f"({m['large_level_changes']} by > 0.1): "
            f"continued MSE {m['mse_modulated_combined']:.2e} "
            f"(phase-aligned {m['mse_modulated_aligned_combined']:.2e}), from rest "
            f"(phase-aligned, started {m['from_rest_start_s']:g} s) "
            f"{m['mse_from_rest_combined']:.2e}; "
            f"first {m['first_s']:g} s {m['mse_combined']:.2e}")


def _spread_lines(m: dict) -> list[str]:
    sp = m.get('seed_spread')
    if not sp:
        return []
    lines = []
    for key, what in (('by_layout', f"layout seeds {sp['layout_seeds'][0]}-"
                                    f"{sp['layout_seeds'][-1]} "
                                    f"(noise seed {sp['noise_seed']})"),
                      ('by_noise', f"noise seeds {sp['noise_seeds'][0]}-{sp['noise_seeds'][-1]} "
                                   f"(layout seed {sp['layout_seed']})")):
        for q in ('mse', 'nmse'):
            lines.append(f"  {what}: {q.upper()} " + '; '.join(
                f"{name} {v['mean']:.2e} +- {v['std']:.1e} [{v['min']:.2e}, {v['max']:.2e}]"
                for name, v in sp[key][q].items()))
    return lines


def _print_result(result) -> None:
    m = result.metrics
    line = f'{result.name}: '
    if 'mse_modulated' in m:
        line += _modulation_note(m)
    elif 'pass' in m:
        after = [r['aligned_nmse'] for r in m['windows'] if m['recovered_by_s'] is not None
                 and r['t_start'] >= m['recovered_by_s']]
        line += f"stability {'PASS' if m['pass'] else 'FAIL'} (on the cycle from " \
                f"{m['recovered_by_s']} s on, worst aligned NMSE from then " \
                f"{max(after or [float('nan')]):.2e}, period of the curve " \
                f"{_fmt_period(m['period_measured_s'])} vs {m['period_target_s']:.3f} s: " \
                f"{'matches' if m['period_matches'] else 'does not match'}; components " \
                f"{', '.join(_fmt_period(p) for p in m['period_components_s'])})"
    elif 'recovery_time_s' in m:
        line += f"recovery after a {m['outage_s']:g} s outage: " + (
            f"{m['recovery_time_s']:.1f} s" if m['recovered'] else 'not recovered')
    elif 'mse_combined' in m:
        line += (f"MSE {m['mse_combined']:.3e} "
                 f"(per output {', '.join(f'{x:.3e}' for x in m['mse'])})")
        if 'nmse' in m:
            line += f"; NMSE {', '.join(f'{x:.3e}' for x in m['nmse'])}"
    print(line + f'  [{result.wall_s:.1f} s wall]')
    for extra in _spread_lines(m):
        print(extra)


def cmd_reproduce(args: argparse.Namespace, design) -> dict[str, Any]:
    from ..reservoir.plots import plot_task
    out = Path(args.out_dir or ('out/reproduce-quick' if args.quick else 'out/reproduce'))
    out.mkdir(parents=True, exist_ok=True)
    plan = [('quadratic', {}), ('van_der_pol', {}), ('lissajous', {}), ('emulation', {}),
            ('emulation_input_sensors', {}), ('modulation', {}),
            ('stability', {'pattern': 'quadratic'}), ('stability', {'pattern': 'van_der_pol'}),
            ('stability', {'pattern': 'lissajous'}),
            ('failure_recovery', {'sensor_set': 'all'}),
            ('failure_recovery', {'sensor_set': 'feedback'})]
    rows = []
    t0 = time.perf_counter()
    reporter = progress_reporter(args)
    try:
        for i, (task, extra) in enumerate(plan):
            ns = argparse.Namespace(**{**vars(args), 'pattern': None, 'duration': None,
                                       'sensor_set': 'all', **extra})
            label = task + (f":{extra['pattern']}" if 'pattern' in extra else '') + \
                (f":{extra['sensor_set']}" if 'sensor_set' in extra else '')
            result = _reported(task, ns, design, reporter, f'[{i + 1}/{len(plan)}] {label}')
            plot_task(result, out / f"{label.replace(':', '_')}.png")
            _print_result(result)
            rows.append({'task': label, 'metrics': result.metrics, 'settings': result.settings,
                         'wall_s': result.wall_s, 'paper': TASKS[task].paper_mse})
        # The closed-loop MSE depends on the noise realisation: spread over noise seeds 1..5.
        spread = {}
        for pattern in task_names(kind='pattern', robot='sheet'):
            values = []
            for noise_seed in range(1, 6):
                ns = argparse.Namespace(**{**vars(args), 'pattern': None, 'duration': None,
                                           'sensor_set': 'all', 'noise_seed': noise_seed})
                values.append(_reported(pattern, ns, design, reporter,
                                        f'[spread] {pattern} noise seed {noise_seed}'
                                        ).metrics['mse_combined'])
            spread[pattern] = {'noise_seeds': list(range(1, 6)), 'mse': values,
                               'median': float(np.median(values)), 'min': float(np.min(values)),
                               'max': float(np.max(values))}
            print(f"{pattern}: MSE over noise seeds 1-5: median {spread[pattern]['median']:.2e}, "
                  f"min {spread[pattern]['min']:.2e}, max {spread[pattern]['max']:.2e}")
    finally:
        if reporter is not None:
            reporter.close()
    payload = {'quick': bool(args.quick), 'rows': rows, 'noise_seed_spread': spread,
               'wall_s': time.perf_counter() - t0,
               'command': 'origami-rc reproduce' + (' --quick' if args.quick else '')}
    (out / 'results.json').write_text(json.dumps(payload, indent=2, default=float) + '\n')
    (out / 'results.md').write_text(results_markdown(payload))
    print(f"wrote {out / 'results.md'} and {out / 'results.json'}")
    return payload


def results_markdown(payload: dict) -> str:
    lines = [f"Results of `{payload['command']}` ({payload['wall_s']:.0f} s wall).", '',
             '| task | measured | paper | ratio | notes |', '|---|---|---|---|---|']
    for r in payload['rows']:
        m = r['metrics']
        paper = r['paper']
        if 'mse_modulated' in m:
            val = m['mse_modulated_combined']
            ratio = f'{val / paper:.2g}x' if paper else ''
            w0, w1 = m['window_s']
            lines.append(f"| {r['task']} ({w1 - w0:g} s, {m['level_changes']} epsilon changes) | "
                         f"MSE {val:.2e}; from rest {m['mse_from_rest_combined']:.2e} | "
                         f"{paper:.2e} | {ratio} | closed loop {w0:g}-{w1:g} s after the "
                         f"training, {m['large_level_changes']} of the changes by > 0.1; "
                         f"from rest: started {m['from_rest_start_s']:g} s, phase-aligned "
                         f"(continued loop phase-aligned "
                         f"{m['mse_modulated_aligned_combined']:.2e}); first {m['first_s']:g} s "
                         f"{m['mse_combined']:.2e} |")
        elif r['task'].startswith('emulation'):
            lines.append(f"| {r['task']} (N_s = {m['n_sensors']}) | MSE "
                         + ', '.join(f'{x:.2e}' for x in m['mse'])
                         + ' | not given as numbers | | NMSE '
                         + ', '.join(f'{x:.2e}' for x in m['nmse']) + ' (2nd, 10th, Volterra) |')
        elif 'pass' in m:
            rec = m['recovered_by_s']
            after = [w['aligned_nmse'] for w in m['windows']
                     if rec is not None and w['t_start'] >= rec]
            worst = max(after or [min(w['aligned_nmse'] for w in m['windows'])])
            per = m['period_measured_s']
            lines.append(f"| {r['task']} ({m['duration_s']:g} s from rest) | "
                         f"{'PASS' if m['pass'] else 'FAIL'} | passes | | "
                         + (f"on the cycle from {rec:g} s on, worst phase-aligned NMSE {worst:.2e}"
                            if rec is not None
                            else f"never on the cycle (best window NMSE {worst:.2e})")
                         + f" (threshold {m['threshold_nmse']}); period of the curve "
                         + (f"{per:.3f} s" if per else 'none')
                         + f" vs {m['period_target_s']:.3f} s"
                         + (f" ({'matches' if m['period_matches'] else 'does not match'}; "
                            f"components "
                            f"{', '.join(_fmt_period(p) for p in m['period_components_s'])})"
                            if 'period_matches' in m else '') + ' |')
        elif 'recovery_time_s' in m:
            rec = f"{m['recovery_time_s']:.1f} s" if m['recovered'] else 'not recovered'
            lines.append(f"| {r['task']} (N_s = {m['n_sensors']}) | recovery {rec} | "
                         f"'immediately' | | {m['outage_s']:g} s outage |")
        elif 'mse_combined' in m:
            val = m['mse_combined']
            ratio = f'{val / paper:.2g}x' if paper else ''
            lines.append(f"| {r['task']} | MSE {val:.2e} | {paper:.2e} | {ratio} | "
                         f"per output {', '.join(f'{x:.2e}' for x in m['mse'])} |")
    for r in payload['rows']:
        sp = r['metrics'].get('seed_spread')
        if not sp:
            continue
        lines += ['', f"{r['task']} over seeds (N_s = {r['metrics']['n_sensors']}): mean, std, "
                  'min, max of the NMSE (MSE in results.json)', '',
                  '| seeds | 2nd order | 10th order | Volterra |', '|---|---|---|---|']
        for key, what in (('by_layout',
                           f"layouts {sp['layout_seeds'][0]}-{sp['layout_seeds'][-1]}"),
                          ('by_noise', f"noise {sp['noise_seeds'][0]}-{sp['noise_seeds'][-1]}")):
            lines.append(f'| {what} | ' + ' | '.join(
                f"{v['mean']:.2e} +- {v['std']:.1e} [{v['min']:.2e}, {v['max']:.2e}]"
                for v in sp[key]['nmse'].values()) + ' |')
    spread = payload.get('noise_seed_spread', {})
    if spread:
        lines += ['', 'Closed-loop MSE over the noise seeds 1-5 (same layout, other state and '
                  'teacher noise):', '', '| pattern | median | min | max | paper |',
                  '|---|---|---|---|---|']
        for name, v in spread.items():
            lines.append(f"| {name} | {v['median']:.2e} | {v['min']:.2e} | {v['max']:.2e} | "
                         f"{TASKS[name].paper_mse:.2e} |")
    return '\n'.join(lines) + '\n'


def add_task_parsers(sub, design_options, json_option) -> None:
    p = sub.add_parser('task', help="run one of the paper's computing tasks")
    p.add_argument('name', choices=task_names(robot='sheet'))
    p.add_argument('--pattern', choices=CYCLES,
                   help='the target cycle of stability (required) and failure_recovery '
                        '(default van_der_pol)')
    p.add_argument('--sensor-set', choices=('all', 'feedback'), default='all',
                   help='failure_recovery: N_s = N or only the feedback creases')
    p.add_argument('--duration', type=DURATION,
                   help='stability: closed loop from rest [s]; modulation: closed-loop span '
                        'scored after the training [s] (default 125, --quick 100)')
    p.add_argument('--weights', metavar='NPZ',
                   help='stability: use this trained readout (from `task PATTERN`) instead of '
                        'training')
    g = p.add_argument_group('control timing, in training and closed loop alike (docs/'
                             'RESERVOIR.md, "Control latency and rate tolerance")')
    g.add_argument('--latency-steps', type=integer(0, 10**6), metavar='L',
                   help='the feedback of step k comes from the output of step k - 1 - L '
                        '(default 0)')
    g.add_argument('--control-period', type=integer(1, 10**6), metavar='P',
                   help='the feedback command is updated every P steps and held in between '
                        '(default 1)')
    design_options(p)
    _task_options(p)
    json_option(p)
    p.set_defaults(func=cmd_task, needs_design=True)

    p = sub.add_parser('reproduce', help='run every task and write a results table')
    design_options(p)
    _task_options(p)
    json_option(p)
    p.set_defaults(func=cmd_reproduce, needs_design=True)
