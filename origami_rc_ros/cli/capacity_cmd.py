"""``origami-rc capacity``: information processing capacity of the sheet (Dambre et al. 2012).

Drives the design's input creases with an i.i.d. input uniform in [-1, 1] (held ``--hold`` s per
sample), estimates the capacity of every product of Legendre polynomials of delayed inputs up
to ``--max-degree``, prints memory, per-degree and total capacity against N_s, and writes
``capacity.png`` (``--png``; and with ``--json`` every number) to ``--out-dir``.
``--plot A.json B.json`` only redraws earlier results side by side.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields
from pathlib import Path
from typing import Any

from ..physics.errors import ParameterError
from .args import SEED, integer, real

__all__ = ['add_capacity_parser', 'cmd_capacity']

# CLI option -> CapacitySettings field
_OPTIONS = ('hold', 'samples', 'washout', 'max_degree', 'patience', 'p_value', 'threshold_factor',
            'shuffles', 'state_noise', 'input_fraction', 'w_in', 'seed', 'input_seed',
            'noise_seed')


def add_capacity_parser(sub, design_options, json_option) -> None:
    from ..reservoir.capacity import CapacitySettings
    d = {f.name: f.default for f in fields(CapacitySettings)}
    p = sub.add_parser('capacity', help='information processing capacity (Dambre et al. 2012): '
                                        'memory and nonlinear capacities against N_s')
    g = p.add_argument_group('input and estimate (defaults: docs/RESERVOIR.md)')
    g.add_argument('--hold', type=real(1e-5, 100.0, unit='s'),
                   help=f"s each input sample is held (default {d['hold']}, "
                        'a whole number of time steps)')
    g.add_argument('--samples', type=integer(10, 10**7),
                   help=f"input samples evaluated (default {d['samples']})")
    g.add_argument('--washout', type=integer(0, 10**6),
                   help=f"input samples discarded first (default {d['washout']})")
    g.add_argument('--max-degree', type=integer(1, 20),
                   help=f"highest total degree (default {d['max_degree']})")
    g.add_argument('--max-delay', metavar='D1,D2,...',
                   help='oldest delay searched per degree (default '
                        '400,100,40,20,12,...; capped by the washout)')
    g.add_argument('--patience', type=integer(1, 1000),
                   help=f"zero layers in a row that end a degree (default {d['patience']})")
    g.add_argument('--p-value', type=real(0.0, 1.0, open_lo=True, open_hi=True),
                   help=f"chi^2 threshold probability (default {d['p_value']})")
    g.add_argument('--threshold-factor', type=real(0.0, 1e6),
                   help=f"times the chi^2 threshold (default {d['threshold_factor']})")
    g.add_argument('--shuffles', type=integer(0, 10**4),
                   help=f"shuffled targets for the empirical threshold (default {d['shuffles']})")
    g.add_argument('--no-bias-correction', action='store_true',
                   help='count the raw estimates above the threshold')
    g.add_argument('--state-noise', type=real(0.0, 1.0, unit='rad'),
                   help=f"uniform state noise amplitude [rad] (default {d['state_noise']})")
    g.add_argument('--input-fraction', type=real(0.0, 1.0, open_lo=True),
                   help=f"input creases as a fraction of N (default {d['input_fraction']})")
    g.add_argument('--w-in', type=real(0.0, 3.14, unit='rad'),
                   help=f"input weight scale [rad] (default {d['w_in']})")
    g.add_argument('--sensors', help="'all' (default), 'actuated' or a fraction of N")
    g.add_argument('--seed', type=SEED,
                   help='crease layout seed (default 0, the emulation task\'s)')
    g.add_argument('--input-seed', type=SEED,
                   help=f"input sequence seed (default {d['input_seed']})")
    g.add_argument('--noise-seed', type=SEED,
                   help=f"noise and shuffle seed (default {d['noise_seed']})")
    g.add_argument('--plot', nargs='+', metavar='JSON',
                   help='only plot these --json results of earlier runs side by side')
    g.add_argument('--labels', nargs='+', metavar='LABEL', help='with --plot: column titles')
    p.add_argument('--out-dir', default='out/capacity')
    p.add_argument('--png', default='capacity.png', help='file name of the figure in --out-dir')
    design_options(p)
    json_option(p)
    p.set_defaults(func=cmd_capacity, needs_design=True)


def _settings(args: argparse.Namespace):
    from ..reservoir.capacity import CapacitySettings
    over: dict[str, Any] = {k: getattr(args, k) for k in _OPTIONS if getattr(args, k) is not None}
    if args.max_delay is not None:
        try:
            over['max_delay'] = tuple(int(t) for t in args.max_delay.split(',') if t.strip())
        except ValueError:
            raise ParameterError('--max-delay', args.max_delay,
                                 'comma-separated integers >= 0 (one per degree)') from None
    if args.no_bias_correction:
        over['bias_correction'] = False
    if args.sensors is not None:
        try:
            over['sensors'] = float(args.sensors)
        except ValueError:
            over['sensors'] = args.sensors
    return CapacitySettings(**over)


def cmd_capacity(args: argparse.Namespace, design) -> dict[str, Any]:
    from ..reservoir.capacity import measure_capacity
    from ..reservoir.capacity_plots import plot_capacity
    out = Path(args.out_dir)
    if args.plot:
        summaries = []
        for f in args.plot:
            try:
                summaries.append(json.loads(Path(f).read_text()))
            except (OSError, ValueError) as exc:
                raise ParameterError('--plot', f, f'a JSON file written by origami-rc capacity '
                                     f'--json ({exc.__class__.__name__})') from None
            if not isinstance(summaries[-1], dict) or 'by_delay' not in summaries[-1]:
                raise ParameterError('--plot', f,
                                     'a JSON file written by origami-rc capacity --json')
        if args.labels and len(args.labels) != len(summaries):
            raise ParameterError('--labels', args.labels, f'one label per file ({len(summaries)})')
        png = plot_capacity(summaries, out / _png(args.png), labels=args.labels)
        print(f'wrote {png}')
        return {'plot': str(png), 'inputs': list(args.plot)}
    settings = _settings(args)
    try:
        settings.validate(float(design.simulation.dt))
    except ParameterError as exc:       # name the command-line option
        raise ParameterError('--' + exc.field.replace('_', '-'), exc.value, exc.allowed) from None
    result = measure_capacity(design, settings)
    summary = result.summary()
    png = plot_capacity([summary], out / _png(args.png))
    summary['files'] = {'plot': str(png)}
    _print(summary)
    print(f'wrote {png}')
    return summary


def _png(name: str) -> str:
    if not name.endswith('.png') or Path(name).name != name:
        raise ParameterError('--png', name, 'a file name ending in .png (no directory)')
    return name


def _print(s: dict[str, Any]) -> None:
    info, st, thr = s['info'], s['settings'], s['threshold']
    geo = info['design']['geometry']
    print(f"information processing capacity, {geo['n']} x {geo['m']} sheet, boundary "
          f"{info['boundary']}, gravity {info['gravity']:g}: {info['n_inputs']} input creases, "
          f"N_s = {s['n_states']} sensors (rank {s['rank']})")
    print(f"  i.i.d. input U(-1, 1) held {st['hold'] * 1e3:g} ms ({info['hold_steps']} steps), "
          f"{s['samples']} samples after {st['washout']} washout ({info['simulated_s']:g} s "
          f"simulated), state noise {st['state_noise']:g} rad")
    print(f"  threshold {thr['used']:.4f} (chi^2: {thr['chi2']:.4f}, max of {st['shuffles']} "
          f"shuffled targets: {thr['shuffled_max']:.4f}; their mean {thr['shuffled_mean']:.4f})")
    for d, v in s['per_degree'].items():
        more = ' (truncated at the max delay)' if s['truncated'][d] else ''
        print(f"  degree {d}: capacity {v:8.3f}  ({s['kept'][d]} of {s['evaluated'][d]} products "
              f"above the threshold, delays to {s['searched_delay'][d]}; unthresholded sum "
              f"{s['per_degree_raw_unthresholded'][d]:.3f}){more}")
    pcs = info.get('principal_components_above_noise', {})
    if pcs:
        print('  principal components of the clean states above uniform noise of amplitude '
              + ', '.join(f'{a}: {n}' for a, n in pcs.items()))
    mem = s['memory_per_delay']
    print('  memory capacity per delay: ' + ' '.join(f'{c:.2f}' for c in mem[:20])
          + (' ...' if len(mem) > 20 else ''))
    lin_frac = s['linear_fraction']
    print(f"  total {s['total']:.3f} of N_s = {s['n_states']} "
          f"({100 * s['total_over_n_states']:.1f} %): "
          f"linear {s['linear']:.3f}, nonlinear {s['nonlinear']:.3f}"
          + (f" (linear share {100 * lin_frac:.1f} %)" if lin_frac is not None else '')
          + f"  [{info['wall_s']:.1f} s wall]")
