"""Speed of the sub-stepped integrator against the previous one-step integrator (issue 11).

Runs the same 9x9 workload (base design, clamp_x_edges from its gravity equilibrium, 17
input creases driven by the emulation input, all 112 fold angles recorded every 1 ms) with
this tree's integrator (substeps 1, 3, 5; 'node' damping) and with the integrator of an older
commit checked out by ``git worktree`` (default: d501be0, the last one before sub-steps),
alternating the two in separate processes so that both see the same machine load.  Prints
and writes real-time factors and their ratio.

    python bench/bench_substeps.py --out docs/bench_substeps.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# one literal in two implicitly concatenated pieces, only to keep the source lines short
WORKER = (r'''
import json, sys, time
import numpy as np
from origami_rc_ros.physics import FixedStepIntegrator, build_model, build_sheet, '''
          r'''static_equilibrium
from origami_rc_ros.physics.integrate import rest_state
from origami_rc_ros.physics.model import BoundaryCondition, Materials
from origami_rc_ros.signals import emulation_input
opts = json.loads(sys.argv[1])
sheet = build_sheet()
act = sorted(np.random.default_rng(0).choice(112, 17, replace=False).tolist())
kw = {} if opts['damping'] == 'bar' else {'damping': opts['damping']}
model = build_model(sheet, Materials(**kw), BoundaryCondition('clamp_x_edges'), actuated=act)
x_eq = static_equilibrium(model).x
n = int(opts['seconds'] * 1000)
offsets = 0.5 * np.tanh(emulation_input((np.arange(n) + 0.5) * 1e-3))[:, None] * np.ones(len(act))
sub = {} if opts['substeps'] is None else {'substeps': opts['substeps']}
integ = FixedStepIntegrator(model, 1e-3, **sub)
s = rest_state(model); s.x = x_eq.copy()
integ.run(s, 200, act, offsets[:200])             # compile / warm up
rates = []
for _ in range(opts['repeats']):
    s = rest_state(model); s.x = x_eq.copy()
    t0 = time.perf_counter()
    integ.run(s, n, act, offsets)
    rates.append(opts['seconds'] / (time.perf_counter() - t0))
print(json.dumps(rates))
''')


def run(path: Path, opts: dict) -> list[float]:
    # the package sits at the root since 0.2.0, in origami_rc_ros/ of an older checkout before
    src = (path / 'origami_rc_ros' if (path / 'origami_rc_ros' / 'origami_rc_ros').is_dir()
           else path)
    env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS='1',
               NUMBA_NUM_THREADS='1')
    out = subprocess.run([sys.executable, '-c', WORKER, json.dumps(opts)], env=env, check=True,
                         capture_output=True, text=True, cwd=str(path))
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--old', default='d501be0', help='commit of the one-step integrator')
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--out', default='docs/bench_substeps.json')
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(dir=ROOT / 'out' if (ROOT / 'out').is_dir() else None) as tmp:
        old = Path(tmp) / 'old'
        subprocess.run(['git', 'worktree', 'add', '--detach', str(old), args.old], cwd=ROOT,
                       check=True, capture_output=True)
        try:
            variants = {'old (one step)': (old, None, 'bar'), 'new substeps=1': (ROOT, 1, 'bar'),
                        'new substeps=3': (ROOT, 3, 'bar'), 'new substeps=5': (ROOT, 5, 'bar'),
                        'new substeps=1 node damping': (ROOT, 1, 'node')}
            rates: dict[str, list[float]] = {k: [] for k in variants}
            for r in range(args.rounds):
                for name, (path, sub, damping) in variants.items():
                    rates[name] += run(path, {'seconds': args.seconds, 'repeats': 2,
                                              'substeps': sub, 'damping': damping})
                print(f'round {r + 1}: '
                      + ', '.join(f'{k} {max(v):.1f}x' for k, v in rates.items()),
                      flush=True)
        finally:
            subprocess.run(['git', 'worktree', 'remove', '--force', str(old)], cwd=ROOT,
                           capture_output=True)
    best = {k: max(v) for k, v in rates.items()}
    base = best['old (one step)']
    # each round runs every variant back to back: the ratio within a round sees one load
    old_rounds = [max(rates['old (one step)'][2 * r:2 * r + 2]) for r in range(args.rounds)]
    per_round = {k: [max(v[2 * r:2 * r + 2]) / old_rounds[r] for r in range(args.rounds)]
                 for k, v in rates.items()}
    payload = {'command': 'python bench/bench_substeps.py ' + ' '.join(argv or sys.argv[1:]),
               'workload': '9x9 base design, clamp_x_edges, 17 input creases, 112 sensors, '
                           f'{args.seconds:g} s per run, best of {2 * args.rounds}',
               'real_time_factor': rates, 'best': best,
               'ratio_to_old': {k: v / base for k, v in best.items()},
               'ratio_to_old_per_round': per_round,
               'median_ratio_per_round': {k: statistics.median(v) for k, v in per_round.items()}}
    Path(args.out).write_text(json.dumps(payload, indent=1))
    for k, v in best.items():
        print(f'{k:30s} {v:7.1f}x real time  ({v / base:.3f} of the old integrator; median '
              f'of the rounds {statistics.median(per_round[k]):.3f})')
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
