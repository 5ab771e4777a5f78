"""Parametric studies of the paper (section 4): how the origami design sets the MSE.

Every study is a list of :class:`SweepCase` (one design, one task), run by :func:`run_case`
(on Dask workers by :func:`run_sweep`: an embedded LocalCluster or a scheduler's cluster)
and summarised per group by :func:`summarize`:

* ``feedback`` (paper "FB"): random feedback crease distributions (layout seeds) of the 9x9
  and of the 7x7 sheet;
* ``mass`` ("M"), ``stiffness`` ("K"), ``imperfection`` ("V"): the base design (layout seed
  of the task's defaults, or ``SweepOptions.base_layouts``, e.g. the feedback study's best)
  with random nodal masses in [1, 50] g (and in [1, 13] g, the base mean of 7 g), random
  passive crease stiffnesses in [0.005, 0.5] N/(m rad), or random vertex perturbations
  (Table 3, correlation length 4a; the amplitude chi is a list, Table 3's 0.4a among them);
* ``geometry``: a grid of crease length ratios a/b and sector angles gamma at fold angles
  theta = 50, 60, 70 deg (a fixed), the quadratic limit cycle only (paper Fig. 6);
* ``actuators``: feedback fractions 0.2 - 0.5 with N_s = N and N_s = N_a (paper Fig. 7).

A case *fails* (``failure``) when the simulation diverges (``diverged``), the sheet has no
static equilibrium near its rest shape (``no_equilibrium``), the design is invalid for the
reservoir (``invalid``: e.g. a perturbed crease too close to flat for the feedback weights),
or the closed loop is not on the target cycle at the end of the scored span (``off_cycle``:
phase-aligned NMSE of its last period >= ``FAIL_NMSE``).  Every case also records
``dt_omega_max``, the time step times the highest natural angular frequency of the sheet at
its rest shape: the explicit (Verlet) step is stable only below 2 (less with damping), so a
divergence with a large value is the integrator's, not the design's.  Group statistics (mean,
std, min, max of the MSE) are over the cases that did not fail, as the paper's bars; the
failures are counted by kind.  Nothing here imports ROS.
"""

from __future__ import annotations

import math
import time
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any, Callable, Iterable

import numpy as np
from threadpoolctl import threadpool_limits

from ..config import DesignConfig
from ..physics.analysis import omega_max
from ..physics.errors import EquilibriumError, OrigamiError, ParameterError, SimulationDiverged
from ..physics.geometry import Imperfection, build_sheet
from ..physics.model import build_model
from .cluster import Progress, map_streaming, open_client
from .tasks import pattern_generation
from .registry import TaskSettings, default_settings
from .scoring import CycleTemplate

__all__ = ['STUDIES', 'SweepCase', 'SweepOptions', 'study_cases', 'run_case', 'run_sweep',
           'summarize', 'case_key', 'FAIL_NMSE']

STUDIES = ('feedback', 'mass', 'stiffness', 'imperfection', 'geometry', 'actuators')
TASKS = ('quadratic', 'van_der_pol')
FAIL_NMSE = 0.05            # the stability criterion's threshold (docs/RESERVOIR.md)
# kg: Table 3's range, and one with the base design's mean mass (7 g), which separates the
# effect of a random distribution from that of a sheet 3.6 times heavier on average
MASS_RANGES = {'M 1-50 g': (0.001, 0.05), 'M 1-13 g': (0.001, 0.013)}
K_CREASE_RANGE = (0.005, 0.5)       # N/(m rad), Table 3
IMPERFECTION_LENGTH = 4.0           # x a, Table 3
# random designs per group in the paper (section 4); the imperfection levels are ours
PAPER_DESIGNS = {'feedback': 72, 'mass': 72, 'stiffness': 72, 'imperfection': 24,
                 'actuators': 24}


@dataclass(frozen=True)
class SweepOptions:
    """How large a study is.  ``designs``: random designs per group (None: the paper's, 72
    for FB, M and K, 24 per feedback fraction, and 24 per imperfection amplitude); ``grid``:
    a/b and gamma values per fold angle (paper: 10 x 10)."""

    designs: int | None = None
    grid: int = 10
    tasks: tuple[str, ...] = TASKS
    chi: tuple[float, ...] = (0.05, 0.1, 0.2, 0.4)          # imperfection amplitude / a
    fractions: tuple[float, ...] = (0.2, 0.3, 0.4, 0.5)
    sizes: tuple[tuple[int, int], ...] = ((9, 9), (7, 7))
    a_over_b: tuple[float, float] = (1.0, 3.0)
    gamma_deg: tuple[float, float] = (35.0, 80.0)
    theta_deg: tuple[float, ...] = (50.0, 60.0, 70.0)
    dt: float = 1e-3                # s, time step and control period of every case (paper: 1 ms)
    # (task, layout seed): the base design's feedback layout in the studies that vary the base
    # design (mass, stiffness, imperfection, geometry), as the paper took its best FB layout;
    # a task not named keeps its default layout seed
    base_layouts: tuple[tuple[str, int], ...] = ()

    def validate(self) -> None:
        if self.designs is not None and (not isinstance(self.designs, int) or self.designs < 1):
            raise ParameterError('designs', self.designs, 'an integer >= 1')
        if not isinstance(self.grid, int) or self.grid < 1:
            raise ParameterError('grid', self.grid, 'an integer >= 1')
        bad = [t for t in self.tasks if t not in TASKS]
        if bad or not self.tasks:
            raise ParameterError('tasks', list(self.tasks), f'a non-empty subset of {TASKS}')
        if any(not 0 < c for c in self.chi):
            raise ParameterError('chi', list(self.chi), 'amplitudes > 0 (in units of a)')
        if any(not 0 < f < 1 for f in self.fractions):
            raise ParameterError('fractions', list(self.fractions), 'feedback fractions in (0, 1)')
        for name, lim in (('a_over_b', (0.0, math.inf)), ('gamma_deg', (0.0, 90.0))):
            lo, hi = getattr(self, name)
            if not lim[0] < lo <= hi < lim[1]:
                raise ParameterError(name, (lo, hi), f'low <= high inside ({lim[0]}, {lim[1]})')
        if any(not 0 < t < 90 for t in self.theta_deg):
            raise ParameterError('theta_deg', list(self.theta_deg), 'fold angles in (0, 90) deg')
        if not (isinstance(self.dt, float) and 1e-5 <= self.dt <= 1e-2):
            raise ParameterError('dt', self.dt, '[1e-5, 1e-2] s')
        names = [t for t, _ in self.base_layouts]
        for task, seed in self.base_layouts:
            if task not in TASKS or names.count(task) > 1:
                raise ParameterError('base_layouts', task, f'each of {TASKS} at most once')
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise ParameterError(f'base_layouts[{task}]', seed, 'a layout seed >= 0')


@dataclass(frozen=True)
class SweepCase:
    """One design and task of a study; ``group`` is what the paper's bars and curves group
    by (e.g. 'FB 9x9', 'M', 'N_s = N, 0.3N'), ``params`` what varies inside the study."""

    study: str
    group: str
    task: str
    index: int
    params: dict[str, Any]
    design: dict[str, Any]
    settings: dict[str, Any] = field(default_factory=dict)

    def config(self) -> DesignConfig:
        return DesignConfig.from_dict(self.design)

    def task_settings(self, quick: bool) -> TaskSettings:
        return replace(default_settings(self.task, quick=quick), **self.settings)


def _geometry_grid(opt: SweepOptions) -> Iterable[tuple[float, float, float]]:
    ratios = np.linspace(*opt.a_over_b, opt.grid)
    gammas = np.linspace(*opt.gamma_deg, opt.grid)
    for theta in opt.theta_deg:
        for g in gammas:
            for r in ratios:
                yield float(theta), float(g), float(r)


def study_cases(study: str, options: SweepOptions | None = None,
                base: DesignConfig | None = None) -> list[SweepCase]:
    """The cases of one study (see the module docstring), for every task of ``options``."""
    opt = options or SweepOptions()
    opt.validate()
    if study not in STUDIES:
        raise ParameterError('study', study, f'one of {STUDIES}')
    base = base or DesignConfig()
    tasks = ('quadratic',) if study == 'geometry' else opt.tasks
    designs = opt.designs or PAPER_DESIGNS.get(study, 1)
    a = base.geometry.a
    cases: list[SweepCase] = []

    base_seed = dict(opt.base_layouts)

    def add(group: str, task: str, params: dict, design: DesignConfig, **settings) -> None:
        design = design.with_overrides(simulation={'dt': opt.dt})
        if study not in ('feedback', 'actuators') and task in base_seed:
            settings['seed'] = base_seed[task]
            params = {**params, 'layout_seed': base_seed[task]}
        cases.append(SweepCase(study, group, task, len(cases), params, design.to_dict(),
                               {**settings, 'dt': opt.dt}))

    for task in tasks:
        if study == 'feedback':
            for n, m in opt.sizes:
                design = base.with_overrides(geometry={'n': n, 'm': m})
                for seed in range(designs):
                    add(f'FB {n}x{m}', task, {'seed': seed, 'n': n, 'm': m}, design, seed=seed)
        elif study in ('mass', 'stiffness'):
            key, ranges = (('node_mass_range', MASS_RANGES) if study == 'mass'
                           else ('k_crease_range', {'K': K_CREASE_RANGE}))
            for label, rng in ranges.items():
                for seed in range(designs):
                    design = base.with_overrides(materials={key: list(rng),
                                                            'variation_seed': seed})
                    add(label, task, {'variation_seed': seed}, design)
        elif study == 'imperfection':
            for chi in opt.chi:
                for seed in range(designs):
                    design = replace(base, imperfection=Imperfection(
                        chi=chi * a, length=IMPERFECTION_LENGTH * a, seed=seed))
                    add(f'V chi={chi:g}a', task, {'chi_a': chi, 'seed': seed}, design)
        elif study == 'geometry':
            for theta, gamma, ratio in _geometry_grid(opt):
                design = base.with_overrides(geometry={'b': a / ratio, 'gamma_deg': gamma,
                                                       'theta_deg': theta})
                add(f'theta={theta:g}', task, {'theta_deg': theta, 'gamma_deg': gamma,
                                               'a_over_b': ratio}, design)
        else:   # actuators
            for frac in opt.fractions:
                for sensors, label in (('all', 'N_s = N'), ('actuated', 'N_s = N_a')):
                    for seed in range(designs):
                        add(f'{label}, {frac:g}N', task,
                            {'feedback_fraction': frac, 'sensors': sensors, 'seed': seed},
                            base, feedback_fraction=frac, sensors=sensors, seed=seed)
    return cases


def run_case(case: SweepCase, quick: bool = False) -> dict[str, Any]:
    """Runs one case; never raises for a design that fails (the failure is the result)."""
    with threadpool_limits(1):      # one BLAS thread: workers on every core do not fight
        return _run_case(case, quick)


def _run_case(case: SweepCase, quick: bool) -> dict[str, Any]:
    t0 = time.perf_counter()
    out: dict[str, Any] = {'study': case.study, 'group': case.group, 'task': case.task,
                           'index': case.index, **case.params}
    design = case.config()
    try:
        model = build_model(build_sheet(design.geometry, design.imperfection), design.materials,
                            design.boundary)
        out['dt_omega_max'] = omega_max(model) * design.simulation.dt
    except OrigamiError:
        out['dt_omega_max'] = None
    try:
        result = pattern_generation(case.task, design, case.task_settings(quick))
    except OrigamiError as exc:      # the design fails; why is the result
        kind = ('diverged' if isinstance(exc, SimulationDiverged) else
                'no_equilibrium' if isinstance(exc, EquilibriumError) else 'invalid')
        out.update(mse=None, mse_combined=None, cycle_nmse=None, failed=True, failure=kind,
                   error=f'{type(exc).__name__}: {exc}'.splitlines()[0][:300])
    else:
        z = result.arrays['output_closed']
        tpl = CycleTemplate(case.task)
        period = int(round(tpl.period / result.settings['dt']))
        step = int(round(tpl.dt / result.settings['dt']))
        finite = bool(np.all(np.isfinite(z)))
        nmse = (tpl.aligned_nmse(z[-period:][::step])[0] if finite and len(z) >= period
                else math.inf)
        mse_c = result.metrics['mse_combined']
        off = bool(not finite or not math.isfinite(mse_c) or nmse >= FAIL_NMSE)
        out.update(mse=result.metrics['mse'], mse_combined=mse_c, cycle_nmse=nmse,
                   failed=off, failure='off_cycle' if off else None,
                   error=None, n_sensors=result.metrics['n_sensors'],
                   n_feedback=result.metrics['n_feedback'], n_creases=result.metrics['n_creases'])
    out['wall_s'] = time.perf_counter() - t0
    return out


def case_key(case: SweepCase) -> str:
    """The case's task name on the cluster (what the Dask dashboard shows)."""
    return f'sweep-{case.study}-{case.task}-{case.index}'


def run_sweep(cases: list[SweepCase], quick: bool = False, workers: int | None = None,
              scheduler: str | None = None,
              on_result: Callable[[int, dict[str, Any]], None] | None = None,
              on_progress: Callable[[Progress], None] | None = None,
              client: Any = None) -> list[dict[str, Any]]:
    """Runs the cases on Dask (:mod:`.cluster`): on ``client`` if given (a caller running
    several studies opens one with :func:`~.cluster.open_client`), else on an embedded
    LocalCluster of ``workers`` processes (default one per core) or the cluster of
    ``scheduler`` (``tcp://host:port``).  Returns the results in the order of ``cases``; each
    is also handed to ``on_result(i, result)`` as soon as it is in (in the order they
    finish), and ``on_progress`` gets a :class:`~.cluster.Progress` at least every 5 s.  The
    results are those of :func:`run_case` in this process, bit for bit."""
    if not cases:
        return []
    with open_client(scheduler, workers) if client is None else nullcontext(client) as c:
        return map_streaming(c, partial(run_case, quick=quick), cases,
                             [case_key(x) for x in cases], on_result, on_progress)


def summarize(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (task, group): count, failures, and mean / std / min / max of the combined MSE over
    the cases that did not fail, with the best case's parameters."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:                              # in the order the groups first appear
        groups.setdefault((r['task'], r['group']), []).append(r)
    rows = []
    for (task, group), rs in groups.items():
        ok = [r for r in rs if not r['failed']]
        v = np.array([r['mse_combined'] for r in ok], dtype=float)
        best = min(ok, key=lambda r: r['mse_combined']) if ok else None
        kinds = [r['failure'] for r in rs if r['failed']]
        rows.append({'task': task, 'group': group, 'n': len(rs), 'failed': len(rs) - len(ok),
                     'failures': {k: kinds.count(k) for k in dict.fromkeys(kinds)},
                     'mean': float(v.mean()) if len(v) else None,
                     'std': float(v.std()) if len(v) else None,
                     'min': float(v.min()) if len(v) else None,
                     'max': float(v.max()) if len(v) else None,
                     'best': {k: best[k] for k in best if k not in (
                         'study', 'group', 'task', 'mse', 'error', 'wall_s', 'failure',
                         'failed')} if best else None})
    return rows
