"""Why the 2nd-order emulation target has a larger NMSE than the 10th-order one: a measurement.

    python bench/emulation_orders.py [--seeds 0,1,2,3,4] [--out docs/emulation_orders.json]

Base design, the emulation task's spans (100 s from rest, 50 s washout, 45 s fit, scored
over the last 5 s), its input u(t) on 15 % input creases, N_s = N.  For each crease layout
seed the sheet is run once and readouts are fitted (as the task does, state noise 1e-5) to

* the three targets of Table 2 (the task's NMSE), and the same targets centred;
* pure signals of the input: u(k), u(k)^2, u(k)^3, u(k-9) u(k) (each centred), i.e. how well
  the sheet's states represent the first, second and third power of its input;
* the parts of each target: its best approximation by a linear filter of u (least squares on
  u(k - d), d = 0, 2, ..., 300 ms over the fit span) and the rest, which a linear reservoir
  could not give.

Also per target, independent of the sheet: R^2 with u(k)^3 (z1) and u(k-9) u(k) (z2), the
NMSE of ideal Volterra models in u (linear; + products u(k-a) u(k-b), a, b = 0..200 ms in
10 ms steps; + cubes u(k-a)^3), and the share of the variance above 10 Hz.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from origami_rc_ros.config import DesignConfig  # noqa: E402
from origami_rc_ros.reservoir.readout import fit_readout, mse  # noqa: E402
from origami_rc_ros.reservoir.targets import emulation_targets  # noqa: E402
from origami_rc_ros.reservoir.tasks import make_reservoir  # noqa: E402
from origami_rc_ros.reservoir.registry import default_settings  # noqa: E402

NAMES = ('2nd_order', '10th_order', 'volterra')


def _delayed(x: np.ndarray, d: int) -> np.ndarray:
    return np.concatenate([np.zeros(d), x[:len(x) - d]])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seeds', default='0,1,2,3,4', help='crease layout seeds')
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    seeds = [int(v) for v in args.seeds.split(',')]
    s0 = default_settings('emulation')
    dt = s0.dt
    n = int(round(s0.train / dt))
    w0, w1 = int(round(s0.washout / dt)), int(round((s0.washout + s0.fit) / dt))
    u, z = emulation_targets(n, dt)

    def nmse(features, y, noise=0.0, rng_seed=1):
        y = y.reshape(len(y), -1)
        w = fit_readout(features[w0:w1], y[w0:w1], noise=noise,
                        rng=np.random.default_rng(rng_seed))
        return (mse(y[w1:], w[0] + features[w1:] @ w[1:]) / y[w1:].var(axis=0)).tolist()

    # ---------------------------------------------------------------- targets alone
    lin = np.column_stack([_delayed(u, d) for d in range(0, 301, 2)])
    dq = list(range(0, 201, 10))
    quad = np.column_stack([lin] + [_delayed(u, a) * _delayed(u, b)
                                    for i, a in enumerate(dq) for b in dq[i:]])
    cub = np.column_stack([quad] + [_delayed(u, a) ** 3 for a in dq])
    linear_part = []
    for j in range(3):
        w = fit_readout(lin[w0:w1], z[w0:w1, j], noise=0.0)
        linear_part.append(w[0, 0] + lin @ w[1:, 0])
    linear_part = np.column_stack(linear_part)
    rest = z - linear_part

    def r2(a, b):
        return float(np.corrcoef(a[w0:], b[w0:])[0, 1] ** 2)

    def high_share(y, f_hz=10.0):
        y = y[w0:] - y[w0:].mean()
        p = np.abs(np.fft.rfft(y)) ** 2
        f = np.fft.rfftfreq(len(y), dt)
        return float(p[f > f_hz].sum() / p.sum())

    uu9 = _delayed(u, 9) * u
    targets = {
        'mean': z[w1:].mean(axis=0).tolist(), 'std': z[w1:].std(axis=0).tolist(),
        'std_over_mean': (z[w1:].std(axis=0) / z[w1:].mean(axis=0)).tolist(),
        'r2_z1_with_u3': r2(u ** 3, z[:, 0]), 'r2_z1_with_u': r2(u, z[:, 0]),
        'r2_z2_with_u9u': r2(uu9, z[:, 1]), 'r2_z2_with_u2': r2(u ** 2, z[:, 1]),
        'share_of_variance_linear_in_u': (linear_part[w0:].var(axis=0)
                                          / z[w0:].var(axis=0)).tolist(),
        'share_of_variance_rest': (rest[w0:].var(axis=0) / z[w0:].var(axis=0)).tolist(),
        'nmse_volterra_model_linear': nmse(lin, z),
        'nmse_volterra_model_quadratic': nmse(quad, z),
        'nmse_volterra_model_cubic': nmse(cub, z),
        'share_of_variance_above_10hz': [high_share(z[:, j]) for j in range(3)],
    }
    print(json.dumps({'targets': targets}, indent=1))

    # ---------------------------------------------------------------- the sheet
    pure = {'u': u, 'u^2': u ** 2, 'u^3': u ** 3, 'u(k-9)u(k)': uu9}
    per_seed = []
    for seed in seeds:
        t0 = time.perf_counter()
        s = replace(s0, seed=seed)
        res = make_reservoir(DesignConfig(), s, n_outputs=3)
        phi = res.teacher_forced(res.settled_state(), None, n, u=u)
        row = {'seed': seed,
               'nmse_targets': nmse(phi, z, s.state_noise, s.noise_seed),
               'nmse_targets_centred': nmse(phi, z - z[w0:w1].mean(axis=0), s.state_noise,
                                            s.noise_seed),
               'nmse_pure': {k: nmse(phi, v, s.state_noise, s.noise_seed)[0]
                             for k, v in pure.items()},
               'nmse_linear_part': nmse(phi, linear_part, s.state_noise, s.noise_seed),
               'nmse_rest': nmse(phi, rest, s.state_noise, s.noise_seed),
               'wall_s': time.perf_counter() - t0}
        per_seed.append(row)
        print(json.dumps(row))

    def stats(key, sub=None):
        vals = np.array([r[key] if sub is None else r[key][sub] for r in per_seed], dtype=float)
        return {'mean': vals.mean(axis=0).tolist(), 'min': vals.min(axis=0).tolist(),
                'max': vals.max(axis=0).tolist()}

    summary = {k: stats(k) for k in ('nmse_targets', 'nmse_targets_centred', 'nmse_linear_part',
                                     'nmse_rest')}
    summary['nmse_pure'] = {k: stats('nmse_pure', k) for k in pure}
    payload = {'command': 'python bench/emulation_orders.py --seeds ' + args.seeds,
               'outputs': list(NAMES), 'targets': targets, 'sheet_by_layout_seed': per_seed,
               'sheet_summary': summary}
    print(json.dumps(summary, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(payload, indent=1) + '\n')
        print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
