"""Fixed-step DKD Verlet (dt = 1 ms and 0.5 ms) against the adaptive RK45 reference over 10 s.

    python bench/integrator_agreement.py [--size 9] [--duration 10]
        [--out docs/integrator_agreement.json]

Base design, default boundary (clamp_x_edges), from the static equilibrium under gravity,
emulation input u(t) of Table 2 on 15 % of the creases as phi0 + 0.5 tanh(u(t)).  The
fixed-step run holds the command of step k at u((k + 1/2) dt) and samples the fold angles at
the step midpoints; RK45 (rtol 1e-9, atol 1e-12) gets the continuous u(t) and is evaluated
at the same times.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from origami_rc_ros.physics import (BoundaryCondition, FixedStepIntegrator, MiuraDesign,  # noqa: E402
                                    build_model, build_sheet, rest_state, simulate_adaptive,
                                    static_equilibrium)
from origami_rc_ros.signals import emulation_input  # noqa: E402

WEIGHT = 0.5


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--size', type=int, default=9)
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    sheet = build_sheet(MiuraDesign(args.size, args.size))
    n_creases = sheet.n_creases
    act = np.sort(np.random.default_rng(0).choice(n_creases, int(round(0.15 * n_creases)),
                                                  replace=False))
    model = build_model(sheet, boundary=BoundaryCondition('clamp_x_edges'), actuated=act)
    x_eq = static_equilibrium(model).x
    results = {'size': args.size, 'duration_s': args.duration, 'input_creases': act.tolist()}
    ref_dt = 1e-3
    n_ref = int(round(args.duration / ref_dt))
    t_eval = (np.arange(n_ref) + 0.5) * ref_dt
    state = rest_state(model)
    state.x = x_eq.copy()
    t0 = time.perf_counter()
    ref, res = simulate_adaptive(model, state, args.duration, t_eval=t_eval, actuated=act,
                                 offsets_fn=lambda t: (WEIGHT * np.tanh(emulation_input(t))
                                                       * np.ones(len(act))),
                                 rtol=1e-9, atol=1e-12)
    results['rk45'] = {'wall_s': time.perf_counter() - t0, 'nfev': int(res.nfev), 'rtol': 1e-9,
                       'atol': 1e-12}
    swing = float(np.max(np.ptp(ref.phi, axis=0)))
    results['fold_angle_swing_rad'] = swing
    for dt in (1e-3, 5e-4, 2.5e-4):
        n = int(round(args.duration / dt))
        mid = (np.arange(n) + 0.5) * dt
        offsets = WEIGHT * np.tanh(emulation_input(mid))[:, None] * np.ones(len(act))[None, :]
        st = rest_state(model)
        st.x = x_eq.copy()
        t0 = time.perf_counter()
        traj = FixedStepIntegrator(model, dt).run(st, n, act, offsets, with_rates=False)
        wall = time.perf_counter() - t0
        # samples at the 1 ms grid's midpoints: (k + 1/2) * 1 ms = step index with the same
        # midpoint
        stride = int(round(ref_dt / dt))
        idx = np.arange(n_ref) * stride + (stride - 1) // 2
        phi = traj.phi[idx]
        if stride > 1:  # midpoint of the coarse interval lies between two fine midpoints
            phi = 0.5 * (traj.phi[idx] + traj.phi[idx + 1])
        err = np.abs(phi - ref.phi)
        results[f'verlet_dt_{dt:g}'] = {
            'wall_s': wall, 'max_abs_error_rad': float(err.max()),
            'rms_error_rad': float(np.sqrt(np.mean(err ** 2))),
            'max_abs_error_last_second_rad': float(err[t_eval >= args.duration - 1].max()),
        }
    print(json.dumps(results, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=2) + '\n')


if __name__ == '__main__':
    main()
