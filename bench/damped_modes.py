"""Modal damping of the two damping forms (issue 11, docs/MODEL.md): frequencies, damping
ratios and decay times of the lowest modes of the linearised 9x9 base design at its gravity
equilibrium, per support and damping form (analysis.damped_modes).

    python bench/damped_modes.py --out docs/damped_modes.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from origami_rc_ros.physics import build_model, build_sheet
from origami_rc_ros.physics.analysis import damped_modes, static_equilibrium
from origami_rc_ros.physics.model import BoundaryCondition, Materials


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--supports', default='rollers,clamp_x_edges')
    ap.add_argument('--modes', type=int, default=6, help='lowest oscillating modes reported')
    ap.add_argument('--out', default='docs/damped_modes.json')
    args = ap.parse_args(argv)
    sheet = build_sheet()
    out = {'command': 'python bench/damped_modes.py ' + ' '.join(argv or sys.argv[1:]),
           'cases': []}
    for preset in args.supports.split(','):
        for damping in ('bar', 'node'):
            model = build_model(sheet, Materials(damping=damping), BoundaryCondition(preset))
            dm = damped_modes(model, static_equilibrium(model).x)
            keep = dm.frequencies_hz > 1e-3
            f, z, tau = (a[keep] for a in (dm.frequencies_hz, dm.damping_ratios, dm.decay_times_s))
            k = args.modes
            case = {'support': preset, 'damping': damping, 'frequencies_hz': f[:k].tolist(),
                    'damping_ratios': z[:k].tolist(), 'decay_times_ms': (1e3 * tau[:k]).tolist(),
                    'highest_hz': float(f[-1]), 'highest_damping_ratio': float(z[-1])}
            out['cases'].append(case)
            print(f"{preset:14s} {damping:4s} f {np.round(f[:k], 2)} zeta {np.round(z[:k], 3)} "
                  f"decay ms {np.round(1e3 * tau[:k], 1)} highest {f[-1]:.1f} Hz zeta {z[-1]:.3f}")
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
