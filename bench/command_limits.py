"""How far a sudden command may move the commanded creases' rest angles before the sheet tears:
the measurement behind the simulator's ``max_command_deviation`` default (nodes/lockstep.py).

Every commanded crease of a readout layout (the default 9x9 design, layout seed 0: 34 input
and feedback creases) gets its rest angle moved by d at once, towards flat (valley creases
down, mountain creases up), away from flat, or with random signs; the sheet then runs 3 s.
A run "tears" when the engine stops it (a bar strained beyond the limit, a fold angle at 0 or
2 pi).

    python bench/command_limits.py --json docs/command_limits.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from origami_rc_ros.config import DesignConfig  # noqa: E402
from origami_rc_ros.errors import SimulationDiverged  # noqa: E402
from origami_rc_ros.physics.geometry import build_sheet  # noqa: E402
from origami_rc_ros.plants import make_plant  # noqa: E402
from origami_rc_ros.reservoir.layout import draw_layout  # noqa: E402


def run(d: float, mode: str, seconds: float, rng: np.random.Generator) -> dict:
    cfg = DesignConfig()
    sheet = build_sheet(cfg.geometry, cfg.imperfection)
    layout = draw_layout(sheet.rest_angles[:sheet.n_creases], n_outputs=2, feedback_fraction=0.3,
                         input_fraction=0.0, sensors='all', w_in=0.5, w_fb=0.5, seed=0)
    ids = layout.actuated_ids
    phi0 = sheet.rest_angles[ids]
    towards_flat = np.where(phi0 < np.pi, -1.0, 1.0)
    sign = {'towards_flat': towards_flat, 'away_from_flat': -towards_flat,
            'random': rng.choice([-1.0, 1.0], len(ids))}[mode]
    plant = make_plant('sheet', cfg, cfg.simulation.dt)
    plant.prepare(ids)
    plant.model.rest_angles[ids] = np.clip(phi0 + sign * d, 1e-6, 2 * np.pi - 1e-6)
    try:
        for _ in range(int(round(seconds / cfg.simulation.dt))):
            phi, _ = plant.step()
    except SimulationDiverged as exc:
        return {'deviation_rad': d, 'mode': mode, 'torn': True, 'cause': str(exc)}
    fold = phi[:sheet.n_creases]
    return {'deviation_rad': d, 'mode': mode, 'torn': False,
            'fold_range_rad': [float(fold.min()), float(fold.max())]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--deviations', type=float, nargs='+',
                   default=[0.3, 0.5, 0.6, 0.7, 0.8, 1.0, 1.2, 1.5])
    p.add_argument('--seconds', type=float, default=3.0)
    p.add_argument('--json', metavar='PATH')
    args = p.parse_args()
    rng = np.random.default_rng(0)
    rows = [run(d, mode, args.seconds, rng) for d in args.deviations
            for mode in ('towards_flat', 'away_from_flat', 'random')]
    for r in rows:
        print(f"d = {r['deviation_rad']:.2f} rad {r['mode']:15s} "
              + (f"torn: {r['cause']}" if r['torn'] else
                 f"held, fold angles {r['fold_range_rad'][0]:.3f} .. "
                 f"{r['fold_range_rad'][1]:.3f} rad"))
    if args.json:
        Path(args.json).write_text(json.dumps({'command': 'python bench/command_limits.py '
                                               f'--json {args.json}', 'seconds': args.seconds,
                                               'runs': rows}, indent=1) + '\n')


if __name__ == '__main__':
    main()
