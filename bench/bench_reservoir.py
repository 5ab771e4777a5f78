"""Reservoir benchmarks (issue 3): one whole pattern-generation task and `reproduce --quick`.

    python bench/bench_reservoir.py [--repeats 3] [--out docs/bench_reservoir.json]

Pinned to one core.  Measures, on the 9x9 base design with the default settings:
* pattern_generation('van_der_pol'): settle, 100 s teacher forcing, readout fit (51 s of
  112 states), 10 s closed loop: wall time and its parts;
* the closed loop alone: steps per second (physics + readout every 1 ms step);
* `origami-rc reproduce --quick` end to end in a subprocess (on the same core).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

CPU = sorted(os.sched_getaffinity(0))[0]
os.sched_setaffinity(0, {CPU})
for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'NUMBA_NUM_THREADS'):
    os.environ[var] = '1'
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from origami_rc_ros.reservoir.tasks import _train, make_reservoir, pattern_generation  # noqa: E402
from origami_rc_ros.reservoir.registry import default_settings  # noqa: E402
from origami_rc_ros.config import DesignConfig  # noqa: E402
from origami_rc_ros.reservoir.targets import PATTERNS  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    pattern_generation('van_der_pol')          # warm-up: numba cache, imports
    whole, mses = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        r = pattern_generation('van_der_pol')
        whole.append(time.perf_counter() - t0)
        mses.append(r.metrics['mse_combined'])
    s = default_settings('van_der_pol')
    res = make_reservoir(DesignConfig(), s, 2)
    n = int(round(s.train / s.dt))
    target = PATTERNS['van_der_pol']((np.arange(n) + 0.5) * s.dt)
    t0 = time.perf_counter()
    weights, state, phi = _train(res, target, s)
    t_train = time.perf_counter() - t0
    steps = 20000
    loop = []
    for _ in range(args.repeats):
        st = state.copy()
        t0 = time.perf_counter()
        res.closed_loop(st, weights, steps, z_prev=weights[0] + phi[-1] @ weights[1:])
        loop.append(steps / (time.perf_counter() - t0))
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, '-m', 'origami_rc_ros.cli.main', 'reproduce', '--quick',
                           '--out-dir', str(ROOT / 'out' / 'bench-reproduce-quick')],
                          cwd=ROOT, capture_output=True, text=True)
    t_quick = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    out = {
        'command': 'python bench/bench_reservoir.py', 'cpu': CPU,
        'pattern_generation_van_der_pol_wall_s': {'median': float(np.median(whole)),
                                                  'min': float(np.min(whole)), 'all': whole},
        'pattern_generation_mse': mses,
        'training_100s_wall_s': t_train,
        'closed_loop_steps_per_s': {'median': float(np.median(loop)), 'all': loop},
        'reproduce_quick_wall_s': t_quick,
    }
    print(json.dumps(out, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
