#!/usr/bin/env python3
"""Benchmark of the bar-and-hinge dynamics engine (issue 2).

    python bench/bench_engine.py [--quick] [--repeats R] [--out docs/bench_engine.json]
    python bench/bench_engine.py --show docs/bench_engine.json     # re-print a result file

Pins itself to one CPU core and one thread, warms up (numba compile / on-disk cache), then
measures side by side in the same process, interleaved round-robin (every measurement is
repeated R times, one repeat of each in turn), and reports the median and the best (min
wall time) of the repeats:

* real-time factor (simulated s per wall s) of ``FixedStepIntegrator(model, 1e-3).run`` for
  7x7 and 9x9 sheets with no sensors, all creases as sensors without rates, and all creases
  with rates; the same on ``backend='numpy'`` (9x9, short run);
* the adaptive RK45 reference ``simulate_adaptive`` (real-time factor, force evaluations);
* force evaluations per second: compiled ``forces()`` called from Python, the compiled
  kernel ``kernels.element_forces`` called from a numba loop (also split into bars only and
  hinges only), and the numpy reference;
* the per-step API ``FixedStepIntegrator.step`` called from Python (bare, and as a control
  loop with ``set_actuation`` and a sensor read).

Every run starts from the rest state with an actuation signal on 15 % of the creases
(``0.3 tanh(0.2 sin(2 pi 2.11 t) sin(2 pi 3.73 t) sin(2 pi 4.33 t))`` at the step midpoints),
so the sheet really moves.
"""

from __future__ import annotations

import os
import sys

# -- one core, one thread: must happen before numpy / numba are imported.
for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'NUMBA_NUM_THREADS',
             'NUMEXPR_NUM_THREADS', 'VECLIB_MAXIMUM_THREADS'):
    os.environ[_var] = '1'
_CPU = min(os.sched_getaffinity(0))
os.sched_setaffinity(0, {_CPU})

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numba  # noqa: E402
import scipy  # noqa: E402
from numba import njit  # noqa: E402

from origami_rc_ros.physics import kernels  # noqa: E402
from origami_rc_ros.physics.geometry import MiuraDesign, build_sheet  # noqa: E402
from origami_rc_ros.physics.integrate import (FixedStepIntegrator, forces, rest_state,  # noqa: E402
                                              simulate_adaptive)
from origami_rc_ros.physics.model import BoundaryCondition, build_model  # noqa: E402

DT = 1e-3
SIZES = (7, 9)
ACTUATED_FRACTION = 0.15
TARGET_RTF = 100.0          # >= 100x real time, 9x9 fixed step, one core
SENSOR_MODES = {             # name -> (all creases as sensors?, with_rates)
    'none': (False, False),
    'phi': (True, False),
    'phi+rate': (True, True),
}


# ----------------------------------------------------------------------------- set-up

def signal(t):
    t = np.asarray(t, dtype=float)
    return 0.3 * np.tanh(0.2 * np.sin(2 * np.pi * 2.11 * t) * np.sin(2 * np.pi * 3.73 * t)
                         * np.sin(2 * np.pi * 4.33 * t))


class Case:
    """One sheet size: model (clamp_x_edges, the support the documented figures were measured
    on; Table 1 materials), actuated creases."""

    def __init__(self, n: int):
        self.n = n
        sheet = build_sheet(MiuraDesign(n, n))
        n_cr = sheet.n_creases
        rng = np.random.default_rng(0)
        self.act = np.sort(rng.choice(n_cr, int(round(ACTUATED_FRACTION * n_cr)), replace=False))
        # The actuated creases get the actuated-crease stiffness k_c^a (Table 1).
        self.model = build_model(sheet, boundary=BoundaryCondition('clamp_x_edges'),
                                 actuated=self.act)
        self.sensors = np.arange(n_cr)
        m = self.model
        self.sizes = {'nodes': int(m.n_nodes),
                      'free_nodes': int(np.any(m.free == 1.0, axis=1).sum()),
                      'bars': int(len(m.bar_l0)), 'hinges': int(len(m.hinge_k)),
                      'creases': int(n_cr), 'actuated': int(len(self.act))}
        self._offsets = {}
        # A moved (not rest) configuration for the force benchmarks.
        st = rest_state(m)
        FixedStepIntegrator(m, DT).run(st, 500, self.act, self.offsets(500))
        self.x_moved, self.v_moved = st.x.copy(), st.v.copy()

    def offsets(self, n_steps: int) -> np.ndarray:
        if n_steps not in self._offsets:
            s = signal((np.arange(n_steps) + 0.5) * DT)
            self._offsets[n_steps] = np.ascontiguousarray(
                np.repeat(s[:, None], len(self.act), axis=1))
        return self._offsets[n_steps]

    def offsets_fn(self, t: float) -> np.ndarray:
        return np.full(len(self.act), float(signal(t)))


# ----------------------------------------------------------------------------- numba loops

@njit(cache=True)
def _njit_force_loop(n_calls, x, vd, damp, mass, gravity, bar_nodes, bar_l0, bar_ea, bar_mass,
                     zeta, hinge_nodes, hinge_k, rest_angles, energy_consistent, f, phi, rate,
                     with_rates):
    acc = 0.0
    for _ in range(n_calls):
        s, w = kernels.element_forces(x, vd, damp, mass, gravity, bar_nodes, bar_l0, bar_ea,
                                      bar_mass, zeta, hinge_nodes, hinge_k, rest_angles,
                                      energy_consistent, f, phi, rate, with_rates, rate[:0])
        acc += s + w + f[0, 0]
    return acc


_FASTMATH = {'nsz', 'arcp', 'contract', 'afn', 'reassoc'}   # as in kernels.py


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def _njit_atan2_loop(n_calls, s, c):
    acc = 0.0
    for _ in range(n_calls):
        for k in range(s.shape[0]):
            acc += math.atan2(s[k], c[k])
    return acc


if hasattr(kernels, 'fold_angle'):   # the kernels' own atan2 replacement, when present
    _fold_angle = kernels.fold_angle

    @njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
    def _njit_fold_angle_loop(n_calls, s, c):
        acc = 0.0
        for _ in range(n_calls):
            for k in range(s.shape[0]):
                acc += _fold_angle(s[k], c[k])
        return acc
else:
    _njit_fold_angle_loop = None


def njit_force_args(case: Case, part: str = 'all', with_rates: bool = False):
    m = case.model
    bars = m.bar_nodes if part in ('all', 'bars') else np.zeros((0, 2), dtype=np.int64)
    hinges = m.hinge_nodes if part in ('all', 'hinges') else np.zeros((0, 4), dtype=np.int64)
    nh = len(m.hinge_k)
    x = np.ascontiguousarray(case.x_moved)
    v = np.ascontiguousarray(case.v_moved)
    return (x, v, True, m.mass, m.gravity, bars, m.bar_l0, m.bar_ea, m.bar_mass,
            float(m.materials.zeta), hinges, m.hinge_k, m.rest_angles, m.energy_consistent,
            np.empty_like(x), np.empty(nh), np.empty(nh), with_rates)


# ----------------------------------------------------------------------------- measurements

class Measurement:
    """A callable ``fn() -> dict`` whose wall time is measured; ``work`` units per call
    (simulated seconds, force evaluations, steps) turn times into rates."""

    def __init__(self, key, group, label, fn, work, unit, extra=None):
        self.key, self.group, self.label = key, group, label
        self.fn, self.work, self.unit = fn, work, unit
        self.extra = extra or {}
        self.times: list[float] = []
        self.cpu_times: list[float] = []
        self.info: dict = {}

    def once(self) -> float:
        c0 = time.process_time()
        t0 = time.perf_counter()
        info = self.fn()
        el = time.perf_counter() - t0
        self.last_cpu = time.process_time() - c0
        if info:
            self.info.update(info)
        return el

    def summary(self) -> dict:
        med = statistics.median(self.times)
        best = min(self.times)
        out = {'group': self.group, 'label': self.label, 'unit': self.unit,
               'work_per_call': self.work,
               'repeats': len(self.times), 'wall_s': self.times, 'cpu_s': self.cpu_times,
               # < 1 when the process was preempted (another job on the pinned core)
               'cpu_over_wall_min': min(c / w for c, w in zip(self.cpu_times, self.times)),
               'wall_s_median': med, 'wall_s_min': best,
               'rate_median': self.work / med, 'rate_best': self.work / best}
        out.update(self.extra)
        out.update(self.info)
        return out


def fixed_step_measure(case: Case, mode: str, backend: str, t_sim: float) -> Measurement:
    n_steps = int(round(t_sim / DT))
    use_sensors, with_rates = SENSOR_MODES[mode]
    sensors = case.sensors if use_sensors else np.zeros(0, dtype=np.int64)
    integ = FixedStepIntegrator(case.model, DT, backend=backend)
    offsets = case.offsets(n_steps)
    model = case.model

    def fn():
        st = rest_state(model)
        tr = integ.run(st, n_steps, case.act, offsets, sensors=sensors, with_rates=with_rates)
        return {'max_displacement_m': float(np.abs(st.x - model.sheet.nodes).max()),
                'sensor_phi_range_max_rad': (float(np.ptp(tr.phi, axis=0).max())
                                             if tr.phi.size else None),
                # range over the second half only (after the gravity sag transient)
                'sensor_phi_range_late_rad': (float(np.ptp(tr.phi[n_steps // 2:], axis=0).max())
                                              if tr.phi.size else None)}

    return Measurement(f'fixed/{backend}/{case.n}x{case.n}/{mode}', f'fixed-{backend}',
                       f'{case.n}x{case.n} {mode}', fn, t_sim, 'x real time',
                       {'n': case.n, 'sensors': mode, 'backend': backend, 't_sim_s': t_sim,
                        'dt_s': DT, 'n_steps': n_steps})


def adaptive_measure(case: Case, t_sim: float) -> Measurement:
    n_eval = int(round(t_sim / DT))
    t_eval = (np.arange(n_eval) + 0.5) * DT
    model = case.model

    def fn():
        st = rest_state(model)
        _, res = simulate_adaptive(model, st, t_sim, t_eval=t_eval, actuated=case.act,
                                   offsets_fn=case.offsets_fn, rtol=1e-8, atol=1e-11)
        return {'nfev': int(res.nfev)}

    return Measurement(f'adaptive/{case.n}x{case.n}', 'adaptive', f'{case.n}x{case.n} RK45',
                       fn, t_sim, 'x real time',
                       {'n': case.n, 't_sim_s': t_sim, 'rtol': 1e-8, 'atol': 1e-11,
                        't_eval_points': n_eval})


def forces_python_measure(case: Case, n_calls: int) -> Measurement:
    m, x, v = case.model, case.x_moved, case.v_moved

    def fn():
        for _ in range(n_calls):
            forces(m, x, v)

    return Measurement(f'forces/python/{case.n}x{case.n}', 'forces',
                       f'{case.n}x{case.n} forces() from Python',
                       fn, n_calls, 'evals/s', {'n': case.n, 'kind': 'python-call'})


def forces_njit_measure(case: Case, n_calls: int, part: str = 'all',
                        with_rates: bool = False) -> Measurement:
    args = njit_force_args(case, part, with_rates)
    count = {'all': case.sizes['bars'] + case.sizes['hinges'], 'bars': case.sizes['bars'],
             'hinges': case.sizes['hinges']}[part]

    def fn():
        _njit_force_loop(n_calls, *args)

    suffix = '' if part == 'all' else f' ({part} only)'
    suffix += ' +rates' if with_rates else ''
    return Measurement(f'forces/njit/{case.n}x{case.n}/{part}' + ('/rates' if with_rates else ''),
                       'forces', f'{case.n}x{case.n} element_forces in numba{suffix}', fn, n_calls,
                       'evals/s', {'n': case.n, 'kind': 'njit-loop', 'part': part,
                                   'with_rates': with_rates, 'elements': count})


def forces_numpy_measure(case: Case, n_calls: int) -> Measurement:
    m, x, v = case.model, case.x_moved, case.v_moved

    def fn():
        for _ in range(n_calls):
            kernels.conservative_forces_numpy(m, x) + kernels.damping_forces_numpy(m, x, v)

    return Measurement(f'forces/numpy/{case.n}x{case.n}', 'forces',
                       f'{case.n}x{case.n} numpy reference',
                       fn, n_calls, 'evals/s', {'n': case.n, 'kind': 'numpy'})


def atan2_measure(n_hinges: int, n_calls: int, which: str = 'math.atan2') -> Measurement:
    rng = np.random.default_rng(1)
    s_, c_ = rng.uniform(-1, 1, n_hinges), rng.uniform(-1, 1, n_hinges)
    loop = _njit_atan2_loop if which == 'math.atan2' else _njit_fold_angle_loop

    def fn():
        loop(n_calls, s_, c_)

    return Measurement(f'micro/{which}/{n_hinges}', 'micro',
                       f'{which} in numba ({n_hinges} per pass)',
                       fn, n_calls * n_hinges, 'calls/s', {'kind': 'atan2', 'elements': 1})


def step_measure(case: Case, n_steps: int, control: bool) -> Measurement:
    model = case.model
    integ = FixedStepIntegrator(model, DT)
    offsets = case.offsets(n_steps)
    sensors = case.sensors
    act = case.act

    def fn():
        st = rest_state(model)
        if control:          # what a control loop does each period: command, step, read
            for k in range(n_steps):
                model.set_actuation(act, offsets[k])
                integ.step(st)
                integ.phi[sensors]
                integ.phi_rate[sensors]
        else:
            model.set_actuation(act, offsets[0])
            for _ in range(n_steps):
                integ.step(st)
        return {'max_displacement_m': float(np.abs(st.x - model.sheet.nodes).max())}

    name = 'control' if control else 'bare'
    label = (f'{case.n}x{case.n} set_actuation+step+read' if control
             else f'{case.n}x{case.n} step()')
    return Measurement(f'step/{case.n}x{case.n}/{name}', 'step', label, fn, n_steps, 'steps/s',
                       {'n': case.n, 'kind': name, 'steps_per_call': n_steps})


# ----------------------------------------------------------------------------- reporting

def git_state() -> dict:
    git = {}
    try:
        git['commit'] = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', 'HEAD'],
                                       capture_output=True, text=True,
                                       check=True).stdout.strip()
        out = subprocess.run(['git', '-C', str(ROOT), 'status', '--porcelain',
                              'origami_rc_ros/physics'],
                             capture_output=True, text=True, check=True).stdout
        git['dirty_physics'] = [line for line in out.split('\n') if line]
    except (OSError, subprocess.CalledProcessError):
        pass
    return git


GIT_AT_START = git_state()   # the physics code imported above is what gets measured


def machine_info() -> dict:
    cpu = 'unknown'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'cpu_model': cpu, 'pinned_cpu': _CPU, 'affinity': sorted(os.sched_getaffinity(0)),
            'os_cpu_count': os.cpu_count(), 'loadavg_at_end': os.getloadavg(),
            'platform': platform.platform(),
            'python': platform.python_version(), 'numpy': np.__version__,
            'numba': numba.__version__, 'scipy': scipy.__version__,
            'numba_threads': numba.config.NUMBA_NUM_THREADS,
            'date': datetime.datetime.now().astimezone().isoformat(timespec='seconds'),
            'command': ' '.join(['python'] + sys.argv), 'git': GIT_AT_START,
            'git_at_end': git_state()}


def fmt_rate(x: float) -> str:
    if x >= 100:
        return f'{x:,.0f}'
    if x >= 10:
        return f'{x:.1f}'
    return f'{x:.2f}'


def verdict(s: dict) -> str:
    if s['group'] not in ('fixed-numba', 'fixed-numpy', 'adaptive'):
        return ''
    ok = s['rate_median'] >= TARGET_RTF
    ref = '' if s['group'] == 'fixed-numba' else ' (reference)'
    return ('met' if ok else 'not met') + ref


def table_rows(summaries: list[dict]) -> list[list[str]]:
    rows = []
    for s in summaries:
        extra = ''
        if 'nfev' in s:
            extra = f"nfev {s['nfev']:,} ({s['nfev'] / s['wall_s_median']:,.0f} evals/s)"
        elif s.get('kind') == 'atan2':
            extra = f"{1e9 * s['wall_s_median'] / s['work_per_call']:.1f} ns/call"
        elif s.get('kind') == 'njit-loop':
            per = {'all': 'element', 'bars': 'bar', 'hinges': 'hinge'}[s['part']]
            extra = f"{1e9 * s['wall_s_median'] / s['work_per_call'] / s['elements']:.1f} ns/{per}"
        elif s['group'].startswith('fixed'):
            extra = f"{1e6 * s['wall_s_median'] / s['n_steps']:.1f} us/step"
        elif s['group'] == 'step' or s.get('kind') in ('python-call', 'numpy'):
            extra = f"{1e6 * s['wall_s_median'] / s['work_per_call']:.1f} us/call"
        rows.append([s['group'], s['label'], s['unit'], fmt_rate(s['rate_median']),
                     fmt_rate(s['rate_best']), verdict(s), extra])
    return rows


HEAD = ['group', 'configuration', 'unit', 'median', 'best', f'>= {TARGET_RTF:.0f}x RT', 'note']


def from_json(path: Path) -> list[list[str]]:
    """Table rows of a result file written by --out (for re-printing / docs)."""
    return table_rows(list(json.loads(Path(path).read_text())['results'].values()))


def print_table(rows):
    w = [max(len(str(r[i])) for r in rows + [HEAD]) for i in range(len(HEAD))]
    line = '  '.join(h.ljust(w[i]) for i, h in enumerate(HEAD))
    print(line)
    print('-' * len(line))
    last = None
    for r in rows:
        if last is not None and r[0] != last:
            print()
        last = r[0]
        print('  '.join((str(c).rjust(w[i]) if i in (3, 4) else str(c).ljust(w[i]))
                        for i, c in enumerate(r)))


def markdown_table(rows) -> str:
    out = ['| ' + ' | '.join(HEAD) + ' |',
           '|' + '|'.join(['---'] * 3 + ['---:'] * 2 + ['---'] * 2) + '|']
    for r in rows:
        out.append('| ' + ' | '.join(str(c) for c in r) + ' |')
    return '\n'.join(out)


# ----------------------------------------------------------------------------- main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--quick', action='store_true', help='short runs (smoke test)')
    ap.add_argument('--repeats', type=int, default=None,
                    help='repeats per measurement (5; 3 quick)')
    ap.add_argument('--out', type=Path, default=None, help='write the results as JSON here')
    ap.add_argument('--show', type=Path, default=None, metavar='JSON',
                    help='only print the table (and Markdown) of an earlier --out file')
    args = ap.parse_args(argv)
    if args.show:
        rows = from_json(args.show)
        print_table(rows)
        print()
        print(markdown_table(rows))
        return 0
    quick = args.quick
    repeats = args.repeats or (3 if quick else 5)
    t_fixed = 2.0 if quick else 5.0
    t_numpy = 0.05 if quick else 0.2
    t_adapt = 0.3 if quick else 1.0
    scale = 0.25 if quick else 1.0
    t_start = time.perf_counter()
    load_start = os.getloadavg()

    cases = {n: Case(n) for n in SIZES}
    meas: list[Measurement] = []
    for n in SIZES:
        for mode in SENSOR_MODES:
            meas.append(fixed_step_measure(cases[n], mode, 'numba', t_fixed))
    for mode in SENSOR_MODES:
        meas.append(fixed_step_measure(cases[9], mode, 'numpy', t_numpy))
    for n in SIZES:
        meas.append(adaptive_measure(cases[n], t_adapt))
    for n in SIZES:
        c = cases[n]
        meas.append(forces_python_measure(c, int(20000 * scale)))
        meas.append(forces_njit_measure(c, int(100000 * scale)))
        meas.append(forces_njit_measure(c, int(100000 * scale), with_rates=True))
        meas.append(forces_njit_measure(c, int(100000 * scale), part='bars'))
        meas.append(forces_njit_measure(c, int(100000 * scale), part='hinges'))
        meas.append(forces_numpy_measure(c, int(1000 * scale)))
    meas.append(atan2_measure(cases[9].sizes['hinges'], int(20000 * scale)))
    if _njit_fold_angle_loop is not None:
        meas.append(atan2_measure(cases[9].sizes['hinges'], int(20000 * scale),
                                  'kernels.fold_angle'))
    for n in SIZES:
        meas.append(step_measure(cases[n], int(10000 * scale), control=False))
        meas.append(step_measure(cases[n], int(10000 * scale), control=True))

    # Consistency check (compiled vs numpy forces at a moved configuration).
    check = {}
    for n, c in cases.items():
        f_c = forces(c.model, c.x_moved, c.v_moved)
        f_n = (kernels.conservative_forces_numpy(c.model, c.x_moved)
               + kernels.damping_forces_numpy(c.model, c.x_moved, c.v_moved))
        check[f'{n}x{n}'] = float(np.abs(f_c - f_n).max() / np.abs(f_n).max())

    t_warm = time.perf_counter()
    for m in meas:          # warm-up: numba compile / cache load, first-touch allocations
        m.once()
    t_warm = time.perf_counter() - t_warm
    print(f'# warm-up {t_warm:.1f} s; measuring {len(meas)} configurations x {repeats} repeats '
          f'(round-robin) on cpu {_CPU}', flush=True)
    for r in range(repeats):
        for m in meas:
            m.times.append(m.once())
            m.cpu_times.append(m.last_cpu)
        print(f'#   repeat {r + 1}/{repeats} done ({time.perf_counter() - t_start:.0f} s)',
              flush=True)

    summaries = [m.summary() for m in meas]
    cpu_frac = sum(sum(m.cpu_times) for m in meas) / sum(sum(m.times) for m in meas)
    rows = table_rows(summaries)
    info = machine_info()
    print()
    print(f"# {info['cpu_model']}, cpu {_CPU} pinned, python {info['python']}, "
          f"numpy {info['numpy']}, "
          f"numba {info['numba']}; median and best of {repeats}")
    print_table(rows)
    print()
    print(f'# process cpu time / wall time over the measurements: {cpu_frac:.3f} '
          f'(< ~0.98 means other jobs shared the core); load average start {load_start[0]:.2f}, '
          f'end {os.getloadavg()[0]:.2f}')
    print('# compiled vs numpy force max rel. difference:',
          ', '.join(f'{k} {v:.1e}' for k, v in check.items()))
    print()
    print('Markdown:')
    print(markdown_table(rows))
    total = time.perf_counter() - t_start
    print(f'\n# total {total:.1f} s')

    if args.out:
        result = {'machine': info, 'settings': {
            'quick': quick, 'repeats': repeats, 'dt_s': DT, 't_fixed_s': t_fixed,
            't_numpy_s': t_numpy, 't_adaptive_s': t_adapt, 'target_rtf': TARGET_RTF,
            'actuated_fraction': ACTUATED_FRACTION,
            'signal': '0.3*tanh(0.2*sin(2pi 2.11 t) sin(2pi 3.73 t) sin(2pi 4.33 t)) at (k+0.5)dt',
            'boundary': 'clamp_x_edges', 'materials': 'Table 1 defaults (Materials())'},
            'sizes': {f'{n}x{n}': dict(c.sizes, actuated_ids=c.act.tolist())
                      for n, c in cases.items()},
            'force_check_max_rel_diff': check, 'cpu_over_wall': cpu_frac,
            'loadavg_at_start': load_start, 'warmup_s': t_warm, 'total_s': total,
            'results': {m.key: s for m, s in zip(meas, summaries)},
            'markdown_table': markdown_table(rows)}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + '\n')
        print(f'# wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
