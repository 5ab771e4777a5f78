"""How much of a feedback crease's fold angle is its own command (issue 11, N_s = N_a).

Teacher-forces the default Van der Pol design (all creases sensed) over the training run and,
over the fit window, regresses each feedback crease's fold angle on the rest angle it was
commanded in the same step (linear, with an offset).  R^2 near 1 means the crease angle
mostly repeats its command: as a sensor it carries little else of the sheet's state.  The
passive creases are regressed the same way on the command of the nearest feedback crease
(by crease midpoint), for comparison.

    python bench/actuated_sensors.py --out docs/actuated_sensors.json
    python bench/actuated_sensors.py --design feedback \
        --out docs/actuated_sensors_feedback_design.json
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np


def r2(y: np.ndarray, x: np.ndarray) -> float:
    a = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = y - a @ coef
    return float(1.0 - res.var() / y.var()) if y.var() > 0 else float('nan')


def main(argv=None) -> int:
    from origami_rc_ros.config import DesignConfig
    from origami_rc_ros.reservoir.targets import PATTERNS
    from origami_rc_ros.reservoir.tasks import make_reservoir
    from origami_rc_ros.reservoir.registry import default_settings

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--pattern', default='van_der_pol')
    ap.add_argument('--design', choices=('all', 'feedback'), default='all',
                    help="the task's default design for N_s = N (all) or the one chosen for "
                         "N_s = N_a (feedback: W_fb 1.0 rad, its own layout); every crease is "
                         "sensed here either way")
    ap.add_argument('--out', default='docs/actuated_sensors.json')
    args = ap.parse_args(argv)
    design = 'actuated' if args.design == 'feedback' else 'all'
    s = replace(default_settings(args.pattern, sensors=design), sensors='all')
    res = make_reservoir(DesignConfig(), s, n_outputs=2)
    dt = s.dt
    n = int(round(s.train / dt))
    w0, w1 = int(round(s.washout / dt)), int(round((s.washout + s.fit) / dt))
    target = PATTERNS[args.pattern]((np.arange(n) + 0.5) * dt)
    z = target / s.feedback_scale
    phi = res.teacher_forced(res.settled_state(), z, n)               # (n, N) all creases
    # step k is driven by the teacher of step k - 1, as in Reservoir.teacher_forced
    z_prev = np.vstack([np.zeros((1, z.shape[1])), z[:-1]])
    cmd = res.feedback_commands(z_prev)                                # (n, N_a)
    sensors = list(res.sensor_ids)
    fb = list(res.feedback_ids)
    sheet = res.model.sheet
    # crease c is hinge c (the creases come first); its axis is the nodes p, q of the hinge
    mid = np.array([sheet.nodes[list(h[:2])].mean(axis=0) for h in sheet.hinges[:sheet.n_creases]])
    own = [r2(phi[w0:w1, sensors.index(c)], cmd[w0:w1, i]) for i, c in enumerate(fb)]
    passive = []
    for c in sensors:
        if c in fb:
            continue
        near = int(np.argmin(np.linalg.norm(mid[fb] - mid[c], axis=1)))
        passive.append(r2(phi[w0:w1, sensors.index(c)], cmd[w0:w1, near]))
    out = {'command': 'python bench/actuated_sensors.py ' + ' '.join(argv or sys.argv[1:]),
           'pattern': args.pattern, 'design': args.design, 'layout_seed': s.seed, 'w_fb': s.w_fb,
           'fit_window_s': [s.washout, s.washout + s.fit],
           'feedback_creases': len(fb),
           'r2_own_command': {'median': float(np.median(own)), 'min': float(np.min(own)),
                              'max': float(np.max(own))},
           'passive_creases': len(passive),
           'r2_nearest_feedback_command': {'median': float(np.median(passive)),
                                           'min': float(np.min(passive)),
                                           'max': float(np.max(passive))},
           'per_feedback_crease': dict(zip(map(int, fb), own))}
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != 'per_feedback_crease'}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
