"""Measured difference between the energy-consistent and the paper's literal hinge force.

    python bench/compare_hinge_models.py [--out docs/hinge_models.json]

1. Same 10 s run (9x9 base design, default boundary, emulation input u(t) of Table 2 on 15%
   of the creases, W = 0.5 rad) with both models: fold-angle difference.
2. Static equilibrium under gravity with both models: position difference.
3. Energy balance with zeta = 0, no gravity, from a perturbed state: the energy model
   conserves energy to the integrator's error, the paper's force does not (it is not a
   gradient), which shows as drift that does not shrink with dt.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from origami_rc_ros.physics import (BoundaryCondition, FixedStepIntegrator, Materials,  # noqa: E402
                                    build_model, build_sheet, kinetic_energy, rest_state,
                                    static_equilibrium)
from origami_rc_ros.physics.kernels import potential_energy_numpy  # noqa: E402
from origami_rc_ros.signals import emulation_input  # noqa: E402


def run(hinge_model: str, act, t_end=10.0, dt=1e-3):
    model = build_model(build_sheet(), Materials(hinge_model=hinge_model), actuated=act)
    eq = static_equilibrium(model)
    state = rest_state(model)
    state.x = eq.x.copy()
    n = int(round(t_end / dt))
    mid = (np.arange(n) + 0.5) * dt
    offsets = 0.5 * np.tanh(emulation_input(mid))[:, None] * np.ones(len(act))[None, :]
    traj = FixedStepIntegrator(model, dt).run(state, n, act, offsets, with_rates=False)
    return eq, traj


def energy_drift(hinge_model: str, dt: float, t_end: float = 2.0) -> float:
    mat = Materials(hinge_model=hinge_model, zeta=0.0, gravity=0.0)
    model = build_model(build_sheet(), mat, BoundaryCondition('clamp_x_edges'))
    # Energy measured with the energy-model formula; rest angles shifted so hinges work.
    energy_model = build_model(build_sheet(), replace(mat, hinge_model='energy'),
                               BoundaryCondition('clamp_x_edges'))
    rng = np.random.default_rng(3)
    state = rest_state(model)
    state.x += 1e-4 * rng.standard_normal(state.x.shape) * model.free
    e0 = potential_energy_numpy(energy_model, state.x)
    FixedStepIntegrator(model, dt).run(state, int(round(t_end / dt)), sensors=[])
    e1 = kinetic_energy(model, state.v) + potential_energy_numpy(energy_model, state.x)
    return float(abs(e1 - e0) / e0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    n_creases = build_sheet().n_creases
    act = np.sort(np.random.default_rng(0).choice(n_creases, int(round(0.15 * n_creases)),
                                                  replace=False))
    eq_e, tr_e = run('energy', act)
    eq_p, tr_p = run('paper', act)
    dphi = np.abs(tr_e.phi - tr_p.phi)
    swing = np.max(np.ptp(tr_e.phi, axis=0))
    out = {
        'equilibrium_max_position_difference_m':
            float(np.max(np.linalg.norm(eq_e.x - eq_p.x, axis=1))),
        'equilibrium_max_sag_energy_m': eq_e.max_displacement,
        'run10s_max_fold_angle_difference_rad': float(dphi.max()),
        'run10s_rms_fold_angle_difference_rad': float(np.sqrt(np.mean(dphi ** 2))),
        'run10s_max_fold_angle_swing_rad': float(swing),
        'energy_drift_relative': {m: {str(dt): energy_drift(m, dt) for dt in (1e-3, 5e-4, 2.5e-4)}
                                  for m in ('energy', 'paper')},
        'command': 'python bench/compare_hinge_models.py',
    }
    print(json.dumps(out, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
