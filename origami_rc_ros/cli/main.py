"""``origami-rc``: command line of origami_rc_ros.

Every subcommand prints its figures and, with ``--json PATH``, writes them machine-readable.
Bad input prints ``origami-rc: error: <field> ... allowed ...`` and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import __version__
from ..config import DT_RANGE, INTEGRATORS, DesignConfig, load_config
from ..errors import InvalidRun
from ..physics.errors import OrigamiError, ParameterError
from ..physics.geometry import CREASE_LENGTH, MAX_SIDE
from ..physics.model import BOUNDARY_PRESETS, DAMPING_MODELS, MATERIAL_LIMITS
from ..reservoir.registry import CYCLES, TASKS, get_task, task_names
from .args import (DURATION, SEED, Parser, check_run_memory, check_writable, integer,
                   progress_options, progress_reporter, real)

__all__ = ['main', 'build_parser']


# ----------------------------------------------------------------------------- shared options

def _design_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group('design (override the YAML file; defaults: paper Table 1)')
    g.add_argument('--config', metavar='YAML', help='design file (see config/base_design.yaml)')
    side = integer(2, MAX_SIDE)
    g.add_argument('--n', type=side, help=f'nodes along x, [2, {MAX_SIDE}]')
    g.add_argument('--m', type=side, help=f'nodes along y, [2, {MAX_SIDE}]')
    g.add_argument('--size', type=side, help='n = m = SIZE')
    length = real(*CREASE_LENGTH, unit='m')
    g.add_argument('--a', type=length, help='crease length a [m]')
    g.add_argument('--b', type=length, help='crease length b [m]')
    angle = real(0.0, 90.0, open_lo=True, open_hi=True, unit='deg')
    g.add_argument('--gamma', type=angle, dest='gamma_deg', help='sector angle [deg], (0, 90)')
    g.add_argument('--theta', type=angle, dest='theta_deg', help='fold angle [deg], (0, 90)')
    g.add_argument('--mass', type=real(0.0, MATERIAL_LIMITS['node_mass'], open_lo=True,
                                       unit='kg'), dest='node_mass', help='nodal mass [kg]')
    g.add_argument('--zeta', type=real(0.0, MATERIAL_LIMITS['zeta']), help='damping ratio')
    g.add_argument('--gravity', type=real(0.0, MATERIAL_LIMITS['gravity'], unit='m/s^2'),
                   help='gravity [m/s^2] along -z (0: none)')
    g.add_argument('--hinge-model', choices=('energy', 'paper'))
    g.add_argument('--damping', choices=DAMPING_MODELS,
                   help="'bar': per bar (Origami Simulator), 'node': the paper's v_avg form")
    g.add_argument('--boundary', dest='preset',
                   help=' | '.join(BOUNDARY_PRESETS))
    g.add_argument('--dt', type=real(*DT_RANGE, unit='s'), help='sample (control) period [s]')
    g.add_argument('--substeps', type=_substeps_arg,
                   help="DKD steps per sample: 'auto' (from omega_max) or an odd integer")


def _design(args: argparse.Namespace) -> DesignConfig:
    cfg = load_config(args.config)
    n = args.size if args.size is not None else args.n
    m = args.size if args.size is not None else args.m
    return cfg.with_overrides(
        geometry={'n': n, 'm': m, 'a': args.a, 'b': args.b, 'gamma_deg': args.gamma_deg,
                  'theta_deg': args.theta_deg},
        materials={'node_mass': args.node_mass, 'zeta': args.zeta, 'gravity': args.gravity,
                   'hinge_model': args.hinge_model, 'damping': getattr(args, 'damping', None)},
        boundary={'preset': args.preset},
        simulation={'dt': getattr(args, 'dt', None),
                    'integrator': getattr(args, 'integrator', None),
                    'substeps': getattr(args, 'substeps', None)})


def _substeps_arg(text: str) -> int | str:
    if text == 'auto':
        return text
    try:
        return int(text)
    except ValueError:
        raise ParameterError('--substeps', text, "'auto' or an odd integer >= 1") from None


def _model(cfg: DesignConfig, actuated: Sequence[int] = ()):
    from ..physics import build_model, build_sheet
    return build_model(build_sheet(cfg.geometry, cfg.imperfection), cfg.materials, cfg.boundary,
                       actuated=actuated)


def _write_json(path: str | None, payload: dict[str, Any]) -> None:
    if path:
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(payload, indent=2, default=_json_default) + '\n')
        print(f'wrote {out}')


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(type(obj).__name__)


# ----------------------------------------------------------------------------- geometry

def cmd_geometry(args: argparse.Namespace) -> dict[str, Any]:
    from ..physics import analytic_fold_angles, build_sheet
    from ..physics.geometry import CREASE

    cfg = _design(args)
    sheet = build_sheet(cfg.geometry, cfg.imperfection)
    n_creases = sheet.n_creases
    rest = sheet.rest_angles
    labels = sheet.crease_labels
    a_ids = [k for k, lbl in enumerate(labels) if lbl.startswith('a')]
    b_ids = [k for k, lbl in enumerate(labels) if lbl.startswith('b')]
    analytic = analytic_fold_angles(cfg.geometry)
    extent = sheet.nodes.max(axis=0) - sheet.nodes.min(axis=0)
    mv = sheet.mountain_valley

    def summary(ids: list[int]) -> dict[str, Any]:
        phi = rest[ids]
        return {'count': len(ids), 'valley': int(np.sum(mv[ids] == 1)),
                'mountain': int(np.sum(mv[ids] == -1)),
                'min_deg': float(np.degrees(phi.min())) if ids else None,
                'max_deg': float(np.degrees(phi.max())) if ids else None}

    result = {
        'design': cfg.to_dict()['geometry'],
        'imperfection': cfg.to_dict()['imperfection'],
        'nodes': sheet.n_nodes, 'triangles': len(sheet.triangles), 'bars': len(sheet.bars),
        'crease_bars': int(sheet.bar_is_crease.sum()),
        'diagonal_bars': int((~sheet.bar_is_crease).sum()),
        'hinges': len(sheet.hinges), 'creases_N': n_creases,
        'facet_hinges': int(np.sum(sheet.hinge_kind != CREASE)),
        'unit_cell_m': sheet.meta,
        'extent_m': {'x': float(extent[0]), 'y': float(extent[1]), 'z': float(extent[2])},
        'rest_angles': {'a_creases': summary(a_ids), 'b_creases': summary(b_ids),
                        'facet_hinges_deg': [float(np.degrees(rest[n_creases:].min())),
                                             float(np.degrees(rest[n_creases:].max()))]
                        if len(rest) > n_creases else None},
        'analytic_rigid_folding_deg': {'a_valley': math.degrees(analytic['a']),
                                       'a_mountain': 360 - math.degrees(analytic['a']),
                                       'b_valley': math.degrees(analytic['b']),
                                       'b_mountain': 360 - math.degrees(analytic['b'])},
    }
    d = result
    print(f"Miura-ori {cfg.geometry.n} x {cfg.geometry.m}: a = {cfg.geometry.a * 1e3:g} mm, "
          f"b = {cfg.geometry.b * 1e3:g} mm, gamma = {cfg.geometry.gamma_deg:g} deg, "
          f"theta = {cfg.geometry.theta_deg:g} deg")
    print(f"  nodes {d['nodes']}, triangles {d['triangles']}, bars {d['bars']} "
          f"({d['crease_bars']} crease + {d['diagonal_bars']} diagonal)")
    print(f"  hinges {d['hinges']}: creases N = {n_creases}, facet hinges {d['facet_hinges']}")
    cell = sheet.meta
    print(f"  unit cell H = {cell['H'] * 1e3:.3f} mm, S = {cell['S'] * 1e3:.3f} mm, "
          f"L = {cell['L'] * 1e3:.3f} mm, V = {cell['V'] * 1e3:.3f} mm")
    print(f"  extent x = {extent[0] * 1e3:.2f} mm, y = {extent[1] * 1e3:.2f} mm, "
          f"z = {extent[2] * 1e3:.2f} mm")
    for name, key in (('a creases', 'a_creases'), ('b creases', 'b_creases')):
        s = d['rest_angles'][key]
        if s['count']:
            print(f"  {name}: {s['count']} ({s['valley']} valley, {s['mountain']} mountain), "
                  f"rest angle {s['min_deg']:.3f} .. {s['max_deg']:.3f} deg")
    an = d['analytic_rigid_folding_deg']
    print(f"  analytic rigid folding: a {an['a_valley']:.3f} / {an['a_mountain']:.3f} deg, "
          f"b {an['b_valley']:.3f} / {an['b_mountain']:.3f} deg")
    return result


# ----------------------------------------------------------------------------- modes

def cmd_modes(args: argparse.Namespace) -> dict[str, Any]:
    from ..physics import modal_analysis, static_equilibrium

    cfg = _design(args)
    if args.free:
        cfg = cfg.with_overrides(boundary={'preset': 'free'})
    if args.k < 1:
        raise ParameterError('--k', args.k, 'an integer >= 1')
    model = _model(cfg)
    at = 'rest shape'
    x = model.sheet.nodes
    eq = None
    if args.at == 'equilibrium' and cfg.materials.gravity > 0 and model.supported:
        eq = static_equilibrium(model)
        x, at = eq.x, 'static equilibrium under gravity'
    modes = modal_analysis(model, x, free_free=args.free, k=args.k)
    print(f"{cfg.geometry.n} x {cfg.geometry.m} sheet, boundary "
          f"{'free-free' if args.free else cfg.boundary.preset}, node mass "
          f"{cfg.materials.node_mass * 1e3:g} g, around the {at}")
    if eq is not None:
        print(f"  equilibrium: max displacement {eq.max_displacement * 1e3:.3f} mm, "
              f"residual {eq.residual:.1e} N, stable {eq.stable}")
    print(f"  zero-frequency (rigid-body) modes: {modes.n_zero}")
    for i, f in enumerate(modes.frequencies_hz, 1):
        print(f"  mode {i:3d}: {f:12.5f} Hz")
    return {'design': cfg.to_dict(), 'free_free': bool(args.free), 'around': at,
            'frequencies_hz': modes.frequencies_hz, 'n_zero': modes.n_zero,
            'equilibrium': None if eq is None else {
                'max_displacement_m': eq.max_displacement, 'residual_N': eq.residual,
                'stable': eq.stable}}


# ----------------------------------------------------------------------------- simulate

def _parse_ids(text: str | None, field: str) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(tok) for tok in text.replace(' ', '').split(',') if tok]
    except ValueError:
        raise ParameterError(field, text, 'comma-separated crease ids') from None


def cmd_simulate(args: argparse.Namespace) -> dict[str, Any]:
    from ..physics import (FixedStepIntegrator, kinetic_energy, rest_state, simulate_adaptive,
                           static_equilibrium)
    from ..physics.kernels import potential_energy_numpy
    from ..signals import emulation_input, sine

    cfg = _design(args)
    sim = cfg.simulation
    base = _model(cfg)
    # every step keeps the fold angle and rate of every hinge
    check_run_memory('--duration', args.duration, sim.dt, 2 * len(base.sheet.hinges))
    n_creases = base.n_creases
    ids = _parse_ids(args.input_creases, '--input-creases')
    if args.input != 'none' and ids is None:
        if not 0 < args.input_fraction <= 1:
            raise ParameterError('--input-fraction', args.input_fraction, '(0, 1]')
        count = max(1, int(round(args.input_fraction * n_creases)))
        ids = sorted(np.random.default_rng(args.seed).choice(n_creases, count,
                                                             replace=False).tolist())
    ids = [] if args.input == 'none' else base.crease_ids(ids, '--input-creases').tolist()
    model = _model(cfg, actuated=ids)
    act = model.actuated
    # Rest angle of input creases: W tanh(u) + phi0 must stay inside (0, 2 pi).
    phi0 = model.sheet.rest_angles[act]
    if len(act) and (np.any(phi0 - abs(args.input_weight) <= 0)
                     or np.any(phi0 + abs(args.input_weight) >= 2 * np.pi)):
        limit = float(np.min(np.minimum(phi0, 2 * np.pi - phi0)))
        raise ParameterError('--input-weight', args.input_weight,
                             f'|W| < {limit:.4f} rad so that W tanh(u) + phi0 stays in (0, 2 pi)')

    def signal(t):
        if args.input == 'emulation':
            return emulation_input(t)
        if args.input == 'sine':
            return sine(t, args.amplitude, args.frequency)
        return np.zeros_like(np.asarray(t, dtype=float))

    def offsets_fn(t):
        return np.full(len(act), args.input_weight) * np.tanh(signal(t))

    state = rest_state(model)
    eq = None
    if args.start == 'equilibrium' and cfg.materials.gravity > 0 and model.supported:
        eq = static_equilibrium(model)
        state.x = eq.x.copy()
    x_start = state.x.copy()
    if args.perturb > 0:
        rng = np.random.default_rng(args.seed + 1)
        state.x += args.perturb * rng.standard_normal(state.x.shape) * model.free
    n_steps = int(round(args.duration / sim.dt))
    snapshot_every = max(1, n_steps // 200)
    t0 = time.perf_counter()
    e0 = kinetic_energy(model, state.v) + potential_energy_numpy(model, state.x) \
        if model.energy_consistent else float('nan')
    if sim.integrator == 'verlet':
        integ = FixedStepIntegrator(model, sim.dt, strain_limit=sim.strain_limit,
                                    wrap_margin=sim.wrap_margin, substeps=sim.substeps_for(model))
        mid = (np.arange(n_steps) + 0.5) * sim.dt
        offsets = np.tanh(signal(mid))[:, None] * np.full(len(act), args.input_weight)[None, :]
        traj = integ.run(state, n_steps, act, offsets, with_rates=True,
                         snapshot_every=snapshot_every)
    else:
        t_eval = (np.arange(n_steps) + 0.5) * sim.dt
        traj, res = simulate_adaptive(model, state, n_steps * sim.dt, t_eval=t_eval,
                                      actuated=act, offsets_fn=offsets_fn, rtol=sim.rtol,
                                      atol=sim.atol)
        state.x = traj.x[-1].copy()
        state.t = float(traj.t[-1])
        traj.x = traj.x[::snapshot_every]
        traj.x_t = traj.x_t[::snapshot_every]
    wall = time.perf_counter() - t0
    sim_time = n_steps * sim.dt
    dphi = traj.phi - model.sheet.rest_angles[traj.sensor_ids][None, :]
    disp = np.linalg.norm(state.x - model.sheet.nodes, axis=1)
    tail = traj.t >= traj.t[-1] - min(1.0, sim_time / 2)
    result = {
        'design': cfg.to_dict(), 'duration_s': sim_time, 'steps': n_steps, 'dt_s': sim.dt,
        'integrator': sim.integrator, 'start': args.start, 'perturb_m': args.perturb,
        'input': {'signal': args.input, 'creases': list(map(int, act)),
                  'weight_rad': args.input_weight},
        'wall_s': wall, 'real_time_factor': sim_time / wall,
        'equilibrium_max_displacement_m': None if eq is None else eq.max_displacement,
        'final_max_displacement_from_rest_m': float(disp.max()),
        'final_max_displacement_from_start_m':
            float(np.max(np.linalg.norm(state.x - x_start, axis=1))),
        'max_abs_fold_change_rad': float(np.max(np.abs(dphi))),
        'tail_fold_std_rad': float(np.max(np.std(traj.phi[tail], axis=0))),
        'energy_start_J': e0,
        'energy_end_J': (kinetic_energy(model, state.v) + potential_energy_numpy(model, state.x))
        if model.energy_consistent and sim.integrator == 'verlet' else None,
    }
    print(f"simulated {sim_time:g} s of the {cfg.geometry.n} x {cfg.geometry.m} sheet "
          f"({cfg.boundary.preset}, {sim.integrator}, dt = {sim.dt * 1e3:g} ms) in {wall:.2f} s "
          f"wall: {sim_time / wall:.1f}x real time")
    if eq is not None:
        print(f"  started from the static equilibrium under gravity (max sag "
              f"{eq.max_displacement * 1e3:.3f} mm)" + (f" perturbed by {args.perturb * 1e3:g} mm"
                                                        if args.perturb else ''))
    if len(act):
        print(f"  input '{args.input}' on {len(act)} creases with W = {args.input_weight:g} rad")
    print(f"  max |fold angle - rest| = {np.degrees(result['max_abs_fold_change_rad']):.3f} deg; "
          f"fold-angle std over the last {min(1.0, sim_time / 2):g} s = "
          f"{np.degrees(result['tail_fold_std_rad']):.4f} deg")
    print(f"  final max node displacement from rest shape {disp.max() * 1e3:.3f} mm")
    if result['energy_end_J'] is not None:
        print(f"  total energy {e0:.6e} J -> {result['energy_end_J']:.6e} J")
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    npz = out_dir / 'simulate.npz'
    np.savez(npz, t=traj.t, sensor_ids=traj.sensor_ids, phi=traj.phi,
             phi_rate=traj.phi_rate if traj.phi_rate is not None else np.zeros((0, 0)),
             snapshot_t=traj.x_t if traj.x_t is not None else np.zeros(0),
             snapshots=traj.x if traj.x is not None else np.zeros((0, 0, 3)),
             rest_nodes=model.sheet.nodes, triangles=model.sheet.triangles,
             rest_angles=model.sheet.rest_angles, input_creases=act)
    png = out_dir / 'simulate.png'
    _plot_simulation(png, traj, model, act, state.x)
    print(f'wrote {npz}\nwrote {png}')
    result['files'] = {'npz': str(npz), 'plot': str(png)}
    return result


def _plot_simulation(path: Path, traj, model, act: np.ndarray, x_end: np.ndarray) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    rest = model.sheet.rest_angles[traj.sensor_ids]
    show = list(act[:3]) + [k for k in np.linspace(0, len(traj.sensor_ids) - 1, 4).astype(int)
                            if k not in act][:4]
    for k in show:
        col = int(np.flatnonzero(traj.sensor_ids == k)[0])
        style = '-' if k in act else '--'
        ax.plot(traj.t, np.degrees(traj.phi[:, col] - rest[col]), style, lw=0.8,
                label=f"crease {k}{' (input)' if k in act else ''}")
    ax.set_xlabel('time [s]')
    ax.set_ylabel('fold angle - rest angle [deg]')
    ax.legend(fontsize=7, loc='upper right')
    ax.set_title('crease fold angles')
    ax3 = fig.add_subplot(1, 2, 2, projection='3d')
    tri = model.sheet.triangles
    for pos, colour, label in ((model.sheet.nodes, '0.7', 'rest shape'), (x_end, 'C0', 'final')):
        ax3.plot_trisurf(pos[:, 0] * 1e3, pos[:, 1] * 1e3, pos[:, 2] * 1e3, triangles=tri,
                         color=colour, alpha=0.5 if colour == '0.7' else 0.8, linewidth=0.2,
                         edgecolor='k')
    held = np.flatnonzero(np.any(model.free == 0.0, axis=1))
    ax3.scatter(*(model.sheet.nodes[held] * 1e3).T, c='r', s=6, label='supported nodes')
    ax3.set_xlabel('x [mm]')
    ax3.set_ylabel('y [mm]')
    ax3.set_zlabel('z [mm]')
    ax3.set_title('sheet: rest shape (grey) and final state (blue)')
    try:
        ax3.set_box_aspect(np.ptp(np.vstack([model.sheet.nodes, x_end]), axis=0) + 1e-9)
    except AttributeError:
        pass
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------- entry point

def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog='origami-rc', description=__doc__.splitlines()[0])
    parser.add_argument('--version', action='version', version=f'origami-rc {__version__}')
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser('geometry', help='counts, dimensions and rest angles of a design')
    _design_options(p)
    p.add_argument('--json', metavar='PATH')
    p.set_defaults(func=cmd_geometry)

    p = sub.add_parser('modes', help='lowest natural frequencies')
    _design_options(p)
    p.add_argument('--k', type=integer(1, 10000), default=10,
                   help='number of modes (default 10)')
    p.add_argument('--free', action='store_true', help='free-free (ignore the boundary condition)')
    p.add_argument('--at', choices=('rest', 'equilibrium'), default='equilibrium',
                   help='linearise around the rest shape or the gravity equilibrium (default)')
    p.add_argument('--json', metavar='PATH')
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser('simulate', help='simulate T seconds, print figures, write npz and a plot')
    _design_options(p)
    p.add_argument('--duration', type=DURATION, default=10.0, help='simulated time T [s]')
    p.add_argument('--integrator', choices=INTEGRATORS)
    p.add_argument('--start', choices=('equilibrium', 'rest-shape'), default='equilibrium',
                   help='start at rest in the gravity equilibrium (default) or the rest shape')
    p.add_argument('--perturb', type=real(0.0, 1.0, unit='m'), default=0.0,
                   help='random nodal displacement of the start state, std [m]')
    p.add_argument('--seed', type=SEED, default=0)
    p.add_argument('--input', choices=('none', 'emulation', 'sine'), default='none',
                   help="signal u(t) on input creases, actuated as W tanh(u) + phi0 "
                        "('emulation' = Table 2's u(t))")
    p.add_argument('--input-creases', metavar='IDS', help='comma-separated crease ids')
    p.add_argument('--input-fraction', type=real(0.0, 1.0, open_lo=True), default=0.15,
                   help='random input creases as a fraction of N when no ids are given')
    p.add_argument('--input-weight', type=real(-np.pi, np.pi, unit='rad'), default=0.5,
                   help='W [rad]')
    p.add_argument('--amplitude', type=real(-1e6, 1e6), default=1.0, help="'sine' amplitude")
    p.add_argument('--frequency', type=real(0.0, 1e4, unit='Hz'), default=1.0,
                   help="'sine' frequency [Hz]")
    p.add_argument('--out-dir', default='out/simulate')
    p.add_argument('--json', metavar='PATH')
    p.set_defaults(func=cmd_simulate)

    from .tasks_cmd import add_task_parsers
    add_task_parsers(sub, _design_options, lambda q: q.add_argument('--json', metavar='PATH'))

    from .sweep_cmd import add_sweep_parser
    add_sweep_parser(sub, _design_options, lambda q: q.add_argument('--json', metavar='PATH'))

    from .capacity_cmd import add_capacity_parser
    add_capacity_parser(sub, _design_options, lambda q: q.add_argument('--json', metavar='PATH'))

    from .crawl_cmd import add_crawl_parser
    add_crawl_parser(sub, lambda q: q.add_argument('--json', metavar='PATH'))

    from .bag_cmd import add_bag_parsers
    add_bag_parsers(sub, lambda q: q.add_argument('--json', metavar='PATH'))

    p = sub.add_parser('bringup', help='run a task over DDS: simulator, readout and task nodes '
                                       '(crawl: and the gait node)')
    p.add_argument('name', choices=task_names(bringup=True))
    p.add_argument('--config', metavar='YAML', default='', help='design file')
    p.add_argument('--quick', action='store_true', help='shorter training (a smoke run)')
    p.add_argument('--pattern', default='van_der_pol', choices=CYCLES,
                   help='failure_recovery, stability: the target cycle (default van_der_pol)')
    p.add_argument('--weights', metavar='NPZ', default='',
                   help='stability, crawl: trained readout (default: train over DDS first)')
    p.add_argument('--duration', type=DURATION, default=None,
                   help='stability: closed loop from total rest [s] (default 1000, --quick 200); '
                        'crawl: gait from rest (default 40, --quick 12)')
    p.add_argument('--turn', type=real(-1.0, 1.0), default=0.0,
                   help='crawl: turning input in [-1, 1] (> 0: left)')
    p.add_argument('--anchors', choices=('paper', 'grip'), default='paper',
                   help='crawl: the paper\'s kinematic anchors (default) or the viscous grip')
    p.add_argument('--friction', type=real(0.0, 2.0), default=0.0,
                   help='crawl: Coulomb friction coefficient of the ground (default 0)')
    p.add_argument('--sensor-set', choices=('all', 'feedback'), default='all',
                   help='failure_recovery: N_s = N or only the feedback creases')
    p.add_argument('--failure', type=real(0.0, 1e6, unit='s'), nargs=3,
                   metavar=('BEFORE', 'OUTAGE', 'AFTER'), default=None,
                   help='failure_recovery spans [s] (default 20 10 40)')
    p.add_argument('--out-dir', default=None)
    p.add_argument('--timeout', type=real(1.0, 1e7, unit='s'), default=1800.0,
                   help='wall seconds for the whole run')
    p.add_argument('--record', metavar='BAG', help='record every project topic into this MCAP bag')
    p.add_argument('--replay', metavar='BAG',
                   help='a player replays this bag in the simulator\'s place (lockstep); '
                   'crawl: a recorded crawl bag, with --weights of its readout')
    p.add_argument('--realtime', action='store_true',
                   help='the simulator stands in for a robot on the wall clock at 1 kHz (it does '
                   'not wait for the controller): deadline misses and latency are measured')
    p.add_argument('--real-time-factor', type=float, default=1.0, metavar='F',
                   help='--realtime: sim seconds per wall second (default 1; 0.5: the plant '
                   'at half speed, for a machine that cannot simulate it and run the '
                   'controller at 1 kHz)')
    p.add_argument('--write-config', metavar='YAML',
                   help='only write the three nodes\' parameter file and exit')
    p.add_argument('--json', metavar='PATH')
    progress_options(p)
    p.set_defaults(func=cmd_bringup)
    return parser


def cmd_bringup(args: argparse.Namespace) -> dict[str, Any]:
    from ..bringup import bringup, node_parameters, write_parameters
    overrides = {'sensors': 'actuated'} if args.sensor_set == 'feedback' else None
    if args.anchors != 'paper' or args.friction:
        if get_task(args.name, bringup=True).robot != 'crawler':
            raise ParameterError('--anchors' if args.anchors != 'paper' else '--friction',
                                 args.anchors if args.anchors != 'paper' else args.friction,
                                 'the defaults (paper, 0) except for the crawler')
        overrides = {**(overrides or {}), 'anchors': args.anchors, 'friction': args.friction}
    spans: dict[str, float] = {}
    if args.failure:
        spans.update(zip(('before', 'outage', 'after'), args.failure))
    if args.duration is not None:
        spans['duration'] = args.duration
    extra = {'pattern': args.pattern, 'weights_file': args.weights, 'spans': spans}
    if args.write_config:
        path = write_parameters(Path(args.write_config),
                                node_parameters(args.name, args.config, args.quick, overrides,
                                                turn=args.turn, **extra))
        print(f'wrote {path}')
        return {'parameters': str(path)}
    if args.duration is not None:        # the task node keeps every closed-loop output
        check_run_memory('--duration', args.duration, 1e-3, 16)
    out = Path(args.out_dir or f'out/bringup/{args.name}')
    invalid = None
    reporter = progress_reporter(args)     # where the simulator is, from its progress file
    try:
        result = bringup(args.name, out, args.config, args.quick, args.timeout, None, overrides,
                         record=args.record, replay=args.replay, turn=args.turn,
                         realtime=args.realtime, real_time_factor=args.real_time_factor,
                         progress=reporter, **extra)
    except InvalidRun as exc:        # scored, but not the run asked for: shown, then exit 4
        if not isinstance(exc.result, dict) or exc.result.get('task') != args.name:
            raise
        result, invalid = exc.result, exc
    finally:
        if reporter is not None:
            reporter.close()
    sc = result['score']
    if 'training_run' in result:
        tr = result['training_run']
        print(f"bringup {tr['task']} over DDS (training the readout): closed-loop MSE "
              f"{tr['score']['mse_combined']:.3e}"
              + (f' (paper {TASKS[tr["task"]].paper_mse:.1e})' if TASKS[tr['task']].paper_mse
                 else '')
              + f", {tr['wall_s']:.1f} s wall")
    if args.name == 'crawl':
        cr = result.get('crawler') or {}
        rt = sc.get('recovered_by_s')
        print(f"bringup crawl over DDS (domain {result['domain_id']})"
              + (f", replaying {args.replay}" if args.replay else '') + ": from total rest "
              f"{1e3 * cr.get('distance_m', float('nan')):.1f} mm forward and "
              f"{1e3 * cr.get('sideways_m', float('nan')):+.1f} mm sideways in "
              f"{sc['steps_scored'] / 1000:g} s ({cr.get('speed_mm_s', float('nan')):.2f} mm/s "
              f"after two cycles, {cr.get('displacement_per_cycle_mm', float('nan')):.2f} mm "
              f"per cycle), heading change "
              f"{cr.get('heading_change_deg', float('nan')):+.2f} deg, cost of transport "
              f"{cr.get('cost_of_transport', float('nan')):.2f}, MSE from rest "
              f"{cr.get('mse_from_rest', float('nan')):.2e}, on the gait cycle "
              + (f'from {rt:.0f} s on' if rt is not None else 'never')
              + f" (phase-aligned NMSE windows); {result['wall_s']:.1f} s wall; "
              f"exit codes {result['exit_codes']}")
    elif args.name in ('stability', 'failure_recovery'):
        rt = sc.get('recovery_time_s', sc.get('recovered_by_s'))
        what = (f"recovered {'by' if args.name == 'stability' else 'after'} {rt:.1f} s"
                if sc.get('recovered') else 'not recovered')
        if args.name == 'stability':
            what += f" ({'PASS' if sc.get('pass') else 'FAIL'})"
        print(f"bringup {args.name} ({args.pattern}) over DDS (domain {result['domain_id']}): "
              f"{what}, {sc['steps_scored']} closed-loop steps, {result['wall_s']:.1f} s wall; "
              f"exit codes {result['exit_codes']}")
    else:
        print(f"bringup {args.name} over DDS (domain {result['domain_id']}): closed-loop MSE "
              f"{sc['mse_combined']:.3e} (per output {', '.join(f'{x:.3e}' for x in sc['mse'])}) "
              f"over {sc['steps_scored']} steps, {result['wall_s']:.1f} s wall; "
              f"exit codes {result['exit_codes']}")
    for run in ([result['training_run']] if 'training_run' in result else []) + [result]:
        rt = (run.get('realtime') or {}).get('commands')
        if rt:
            from ..nodes.realtime import TimingSummary
            print(f"real time ({run['task']}): {TimingSummary(**rt).line()}")
    for key, f in result['files'].items():
        # the readout of a run with --weights was read, not written
        print(f"{'read' if key == 'readout' and args.weights else 'wrote'} {f}")
    if invalid is not None:
        raise invalid
    return result


def _check_outputs(args: argparse.Namespace) -> None:
    """Every path the command will write is writable, checked before it computes anything
    (at filing an unwritable --json or --out-dir failed only after the run)."""
    check_writable(getattr(args, 'json', None), '--json')
    check_writable(getattr(args, 'write_config', None), '--write-config')
    if getattr(args, 'out_dir', None):
        check_writable(args.out_dir, '--out-dir', directory=True)
    if getattr(args, 'record', None):          # a bag folder is created there
        check_writable(Path(args.record).resolve().parent, '--record', directory=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_outputs(args)
        result = args.func(args, _design(args)) if getattr(args, 'needs_design', False) \
            else args.func(args)
        _write_json(args.json, result)
    except InvalidRun as exc:    # the run ended, but not as asked: its result, marked
        if isinstance(exc.result, dict):
            _write_json(args.json, exc.result)
        print(f'origami-rc: error: {exc}', file=sys.stderr)
        return 4
    except OrigamiError as exc:
        print(f'origami-rc: error: {exc}', file=sys.stderr)
        return 2
    except MemoryError:          # a last resort: the sizes the CLI checks should not get here
        print('origami-rc: error: out of memory: a shorter run or a smaller design fits',
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into e.g. head
        sys.stdout = open(os.devnull, 'w')
    return 0


if __name__ == '__main__':
    sys.exit(main())
