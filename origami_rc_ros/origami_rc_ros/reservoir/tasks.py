"""The computing tasks of the paper (section 3) as library functions.

Each task returns a :class:`TaskResult`: the measured errors, every setting used, the arrays
needed for the paper-style plots, and the trained readout.  Nothing here imports ROS.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ..config import DesignConfig
from ..physics.errors import ParameterError
from ..physics.geometry import build_sheet
from ..physics.model import build_model
from .layout import ReservoirLayout, draw_layout
from .loop import Reservoir
from .readout import Readout, combined_mse, fit_readout, mse
from .targets import PATTERNS, emulation_targets, limit_cycle_period, quadratic_limit_cycle

__all__ = ['TaskSettings', 'TaskResult', 'make_reservoir',
           'pattern_generation', 'emulation', 'stability', 'failure_recovery', 'modulation',
           'CycleTemplate', 'measured_period', 'stability_windows', 'recovery_time',
           'FAILURE_SPANS', 'stability_duration', 'ModulationInput', 'default_settings']


@dataclass(frozen=True)
class TaskSettings:
    """Spans in simulated seconds and training options (defaults: the paper's pattern task)."""

    train: float = 100.0            # teacher-forced run [s]
    washout: float = 15.0           # discarded at the start [s]
    fit: float = 51.0               # used to fit the readout, right after the washout [s]
    closed_loop: float = 10.0       # closed-loop run scored by the MSE [s] (M = closed_loop/dt)
    state_noise: float = 1e-5       # amplitude of the white noise added to the states [rad]
    teacher_noise: float = 0.003    # std of white noise added to the fed-back (scaled) teacher
    ridge: float = 0.0              # 0: pseudo-inverse (paper); > 0: ridge regression
    feedback_scale: float = 3.0     # feedback creases get W_fb tanh(z / feedback_scale)
    feedback_fraction: float = 0.3
    input_fraction: float = 0.0
    sensors: Any = 'all'            # 'all', 'actuated', a fraction or crease ids
    w_fb: float = 0.5               # rad, scale of the feedback weights
    w_in: float = 0.5               # rad, scale of the input weights
    seed: int = 0                   # crease layout and weights
    noise_seed: int = 1             # state and teacher noise
    dt: float = 1e-3

    def validate(self) -> None:
        for name in ('train', 'closed_loop', 'dt', 'feedback_scale'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ParameterError(f'settings.{name}', value, '> 0')
        for name in ('washout', 'fit', 'state_noise', 'teacher_noise', 'ridge'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ParameterError(f'settings.{name}', value, '>= 0')
        if self.washout >= self.train:
            raise ParameterError('settings.washout', self.washout,
                                 f'< the training run ({self.train} s)')
        if self.fit <= 0 or self.washout + self.fit > self.train + 1e-9:
            raise ParameterError('settings.fit', self.fit,
                                 f'(0, train - washout] = (0, {self.train - self.washout}] s')


# Per-task defaults.  Spans are the paper's; the reservoir options are explained in
# docs/RESERVOIR.md.  Crease-layout seeds: the paper took its base design as the best of 72
# random feedback distributions; the Lissajous seed and scale are the best of those tried.
# On the rollers support (issue 11) the layout seeds and the quadratic noise pair are chosen on a
# validation closed loop from t = 80 s of the training run, never on the scored window
# (bench/noise_grid.py; docs/noise_grid.json, docs/layout_validation.json).
_DEFAULTS: dict[str, dict[str, Any]] = {
    'quadratic': {'teacher_noise': 3e-4, 'state_noise': 1e-6},
    'van_der_pol': {'seed': 1, 'teacher_noise': 1e-3},
    'lissajous': {'feedback_scale': 2.0, 'seed': 1, 'teacher_noise': 1e-3},
    'emulation': {'train': 100.0, 'washout': 50.0, 'fit': 45.0, 'feedback_fraction': 0.0,
                  'input_fraction': 0.15, 'teacher_noise': 0.0},
    'modulation': {'train': 500.0, 'washout': 15.0, 'fit': 400.0, 'input_fraction': 0.15},
}
_QUICK: dict[str, dict[str, Any]] = {
    'emulation': {'train': 40.0, 'washout': 20.0, 'fit': 15.0},
    'modulation': {'train': 150.0, 'washout': 15.0, 'fit': 100.0},
}


def default_settings(task: str, quick: bool = False) -> TaskSettings:
    """The settings a task runs with unless told otherwise (``quick``: shorter spans)."""
    key = 'emulation' if task.startswith('emulation') else task
    if key not in _DEFAULTS:
        raise ParameterError('task', task, f'one of {sorted(_DEFAULTS)}')
    values = dict(_DEFAULTS[key])
    if quick:
        values.update(_QUICK.get(key, {'train': 50.0, 'washout': 10.0, 'fit': 30.0}))
    return TaskSettings(**values)


@dataclass
class TaskResult:
    name: str
    metrics: dict[str, Any]
    settings: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    readout: Readout | None = None
    wall_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        return {'task': self.name, 'metrics': self.metrics, 'settings': self.settings,
                'wall_s': self.wall_s}


def make_reservoir(design: DesignConfig, settings: TaskSettings, n_outputs: int) -> Reservoir:
    sheet = build_sheet(design.geometry, design.imperfection)
    layout = draw_layout(sheet.rest_angles[:sheet.n_creases], n_outputs=n_outputs,
                         feedback_fraction=settings.feedback_fraction,
                         input_fraction=settings.input_fraction, sensors=settings.sensors,
                         w_in=settings.w_in, w_fb=settings.w_fb, seed=settings.seed)
    model = build_model(sheet, design.materials, design.boundary, actuated=layout.actuated_ids)
    return Reservoir(model, layout, settings.dt, strain_limit=design.simulation.strain_limit,
                     wrap_margin=design.simulation.wrap_margin,
                     substeps=replace(design.simulation, dt=settings.dt).substeps_for(model))


def _steps(seconds: float, dt: float) -> int:
    return int(round(seconds / dt))


def _readout(res: Reservoir, weights: np.ndarray, design: DesignConfig, task: str,
             settings: TaskSettings, extra: dict | None = None) -> Readout:
    meta = {'settings': _jsonable(asdict(settings)), 'noise_seed': settings.noise_seed}
    meta.update(extra or {})
    return Readout(weights=weights, layout=res.layout.to_dict(), design=design.to_dict(),
                   task=task, meta=meta)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _train(res: Reservoir, z_target: np.ndarray, settings: TaskSettings, u=None):
    """Teacher forcing from the settled state; returns (W, state at the end, phi, targets)."""
    s = settings
    n = _steps(s.train, s.dt)
    rng = np.random.default_rng(s.noise_seed)
    state = res.settled_state()
    z_feed = z_target[:n] / s.feedback_scale
    if s.teacher_noise > 0:
        z_feed = z_feed + s.teacher_noise * rng.standard_normal(z_feed.shape)
    phi = res.teacher_forced(state, z_feed, n, u=None if u is None else u[:n])
    w0, w1 = _steps(s.washout, s.dt), _steps(s.washout + s.fit, s.dt)
    weights = fit_readout(phi[w0:w1], z_target[w0:w1] / s.feedback_scale, noise=s.state_noise,
                          ridge=s.ridge, rng=rng)
    return weights, state, phi


class CycleTemplate:
    """One period of a target limit cycle sampled every ``dt`` s, for phase-aligned errors."""

    def __init__(self, pattern: str, dt: float = 0.01) -> None:
        self.period = limit_cycle_period(pattern)
        self.dt = dt
        n = int(round(self.period / dt))
        self.values = PATTERNS[pattern](100.0 + np.arange(n) * dt)   # on the cycle after 100 s
        self.variance = float(np.sum(self.values.var(axis=0)))

    def aligned_nmse(self, output: np.ndarray) -> tuple[float, float]:
        """Smallest mean squared distance between ``output`` (sampled every dt) and the cycle
        over all phase shifts, divided by the cycle's variance.  Returns (nmse, shift [s])."""
        n = len(self.values)
        idx = (np.arange(n)[:, None] + np.arange(len(output))[None, :]) % n
        err = np.mean(np.sum((self.values[idx] - output[None, :, :]) ** 2, axis=2), axis=1)
        k = int(np.argmin(err))
        return float(err[k] / self.variance), k * self.dt


def measured_period(x: np.ndarray, dt: float) -> float | None:
    """Mean time between upward zero crossings of x (None if fewer than two)."""
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    return float(np.mean(np.diff(up)) * dt) if len(up) >= 2 else None



# failure test: closed loop before the failure, the failure, closed loop after it [s]
FAILURE_SPANS = (20.0, 10.0, 40.0)


def stability_duration(quick: bool = False) -> float:
    """Closed loop from total rest of the stability test [s] (paper: 1000 s)."""
    return 200.0 if quick else 1000.0


def stability_windows(z: np.ndarray, pattern: str, dt: float, every: float = 10.0,
                      threshold: float = 0.05,
                      pass_by: float = 100.0) -> tuple[list[dict[str, float]], float | None, bool]:
    """Scores a closed-loop run ``z`` (sampled every ``dt`` s from total rest) against the
    target cycle: every ``every`` s a two-period window, phase-aligned NMSE.  Returns the
    windows, the start of the first window from which on every window is below ``threshold``
    (None if the last one is not), and pass = that start is at most ``pass_by`` s."""
    tpl = CycleTemplate(pattern)
    zs = z[::_steps(tpl.dt, dt)]
    win = int(round(2 * tpl.period / tpl.dt))
    duration = len(z) * dt
    rows = []
    for start in np.arange(0.0, duration - 2 * tpl.period, every):
        k = int(round(start / tpl.dt))
        nmse, shift = tpl.aligned_nmse(zs[k:k + win])
        rows.append({'t_start': float(start), 'aligned_nmse': nmse, 'shift_s': shift})
    recovered = None
    for i in range(len(rows) - 1, -1, -1):
        if rows[i]['aligned_nmse'] >= threshold:
            break
        recovered = rows[i]['t_start']
    return rows, recovered, bool(recovered is not None and recovered <= pass_by)


def recovery_time(z: np.ndarray, pattern: str, dt: float, restored: float,
                  threshold: float = 0.05, every: float = 0.5) -> float | None:
    """Seconds from ``restored`` (time in ``z``, sampled every ``dt`` s, at which a failure
    ended) to the start of the first one-period window, tried every ``every`` s, whose
    phase-aligned NMSE is below ``threshold``; None if none is."""
    tpl = CycleTemplate(pattern)
    zs = z[::_steps(tpl.dt, dt)]
    win = int(round(tpl.period / tpl.dt))
    first = int(round(restored / tpl.dt))
    for k in range(first, len(zs) - win, int(round(every / tpl.dt))):
        if tpl.aligned_nmse(zs[k:k + win])[0] < threshold:
            return float(k * tpl.dt - restored)
    return None


# ----------------------------------------------------------------------------- tasks

def pattern_generation(pattern: str, design: DesignConfig | None = None,
                       settings: TaskSettings | None = None) -> TaskResult:
    """Train (teacher forcing) and run the closed loop; MSE over the first closed-loop span."""
    if pattern not in PATTERNS:
        raise ParameterError('pattern', pattern, f'one of {sorted(PATTERNS)}')
    design = design or DesignConfig()
    s = settings or default_settings(pattern)
    s.validate()
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=2)
    n, m = _steps(s.train, s.dt), _steps(s.closed_loop, s.dt)
    t = (np.arange(n + m) + 0.5) * s.dt
    target = PATTERNS[pattern](t)
    weights, state, phi = _train(res, target, s)
    fit_end = _steps(s.washout + s.fit, s.dt)
    test_out = (weights[0] + phi[fit_end:] @ weights[1:]) * s.feedback_scale
    z_cl, _ = res.closed_loop(state, weights, m, z_prev=res.output(weights, phi[-1]))
    z_cl = z_cl * s.feedback_scale
    per = mse(target[n:], z_cl)
    metrics = {
        'mse': per.tolist(), 'mse_combined': combined_mse(per), 'M': m,
        'teacher_forced_test_mse': mse(target[fit_end:n], test_out).tolist() if n > fit_end else None,
        'n_creases': res.model.n_creases, 'n_feedback': len(res.feedback_ids),
        'n_sensors': len(res.sensor_ids),
    }
    return TaskResult(
        name=f'pattern:{pattern}', metrics=metrics, settings=_jsonable(asdict(s)),
        arrays={'t_train': t[fit_end:n], 'target_train': target[fit_end:n], 'output_train': test_out,
                't_closed': t[n:], 'target_closed': target[n:], 'output_closed': z_cl},
        readout=_readout(res, weights, design, f'pattern:{pattern}', s, {'pattern': pattern}),
        wall_s=time.perf_counter() - t0)


def emulation(design: DesignConfig | None = None, settings: TaskSettings | None = None,
              sensors: Any = None) -> TaskResult:
    """Table 2: one input u(t), three readouts trained in parallel (2nd order, 10th order,
    Volterra).  100 s from rest, 50 s washout, 45 s fit, MSE over the last 5 s."""
    design = design or DesignConfig()
    s = settings or default_settings('emulation')
    if sensors is not None:
        s = replace(s, sensors=sensors)
    s.validate()
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=3)
    n = _steps(s.train, s.dt)
    u, z = emulation_targets(n, s.dt)
    state = res.settled_state()
    phi = res.teacher_forced(state, None, n, u=u)
    w0, w1 = _steps(s.washout, s.dt), _steps(s.washout + s.fit, s.dt)
    weights = fit_readout(phi[w0:w1], z[w0:w1], noise=s.state_noise, ridge=s.ridge,
                          rng=np.random.default_rng(s.noise_seed))
    out = res.outputs(weights, phi)
    per = mse(z[w1:], out[w1:])
    var = z[w1:].var(axis=0)
    t = (np.arange(n) + 0.5) * s.dt
    metrics = {'mse': per.tolist(), 'nmse': (per / var).tolist(), 'mse_combined': combined_mse(per),
               'outputs': ['2nd_order', '10th_order', 'volterra'], 'M': n - w1,
               'n_sensors': len(res.sensor_ids), 'n_inputs': len(res.input_ids)}
    return TaskResult(name='emulation', metrics=metrics, settings=_jsonable(asdict(s)),
                      arrays={'t': t[w1 - 5000:], 'u': u[w1 - 5000:], 'target': z[w1 - 5000:],
                              'output': out[w1 - 5000:]},
                      readout=_readout(res, weights, design, 'emulation', s),
                      wall_s=time.perf_counter() - t0)


def stability(pattern: str, design: DesignConfig | None = None,
              settings: TaskSettings | None = None, duration: float = 1000.0,
              every: float = 10.0, threshold: float = 0.05,
              readout: Readout | None = None) -> TaskResult:
    """Closed loop from total rest (settled sheet, z = 0) for ``duration`` s with the trained
    readout.  Every ``every`` s a two-period window is compared with the target cycle after the
    best phase shift.  Pass (recovers the pattern and stays on it): from some window starting
    within the first 100 s on, every window has a phase-aligned NMSE below ``threshold``.
    With ``readout`` (e.g. loaded from a file) its weights and training settings are used
    instead of training anew."""
    design = design or DesignConfig()
    t0 = time.perf_counter()
    if readout is None:
        base = pattern_generation(pattern, design, settings)
        readout, settings_used, training_mse = base.readout, base.settings, base.metrics['mse_combined']
    else:
        settings_used = readout.meta.get('settings') or _jsonable(asdict(settings or default_settings(pattern)))
        training_mse = None
    s = TaskSettings(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in settings_used.items()})
    res = make_reservoir(design, s, n_outputs=2)
    if readout.layout != res.layout.to_dict():
        raise ParameterError('weights.layout', 'made for another crease layout',
                             'weights trained with this design and layout seed')
    state = res.settled_state()
    m = _steps(duration, s.dt)
    z, _ = res.closed_loop(state, readout.weights, m, z_prev=np.zeros(2))
    z = z * s.feedback_scale
    rows, recovered, passed = stability_windows(z, pattern, s.dt, every, threshold)
    tail = z[m // 2:, 1]
    metrics = {'pattern': pattern, 'duration_s': duration, 'every_s': every,
               'threshold_nmse': threshold, 'pass': passed, 'recovered_by_s': recovered,
               'period_target_s': limit_cycle_period(pattern), 'period_measured_s': measured_period(tail, s.dt),
               'windows': rows, 'training_mse': training_mse}
    keep = slice(0, m, 10)
    t = (np.arange(m) + 0.5) * s.dt
    return TaskResult(name=f'stability:{pattern}', metrics=metrics, settings=settings_used,
                      arrays={'t': t[keep], 'output': z[keep]}, readout=readout,
                      wall_s=time.perf_counter() - t0)


def failure_recovery(design: DesignConfig | None = None, settings: TaskSettings | None = None,
                     sensors: Any = 'all', before: float = FAILURE_SPANS[0],
                     outage: float = FAILURE_SPANS[1], after: float = FAILURE_SPANS[2],
                     threshold: float = 0.05) -> TaskResult:
    """Van der Pol generation; all feedback and sensor signals are zero for ``outage`` s, then
    restored.  Time to recover: from the end of the outage to the start of the first one-period
    window (tried every 0.5 s) whose phase-aligned NMSE is below ``threshold``."""
    design = design or DesignConfig()
    s = replace(settings or default_settings('van_der_pol'), sensors=sensors)
    s.validate()
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=2)
    n = _steps(s.train, s.dt)
    m = _steps(before + outage + after, s.dt)
    # the target over the whole run, as pattern generation computes it (the limit-cycle
    # integration's steps depend on the span, so a shorter span differs in the last bits)
    target = PATTERNS['van_der_pol']((np.arange(n + m) + 0.5) * s.dt)[:n]
    weights, state, phi = _train(res, target, s)
    fail = np.zeros(m, dtype=bool)
    fail[_steps(before, s.dt):_steps(before + outage, s.dt)] = True
    z, _ = res.closed_loop(state, weights, m, z_prev=res.output(weights, phi[-1]), fail=fail)
    z = z * s.feedback_scale
    t = (np.arange(m) + 0.5) * s.dt
    recover = recovery_time(z, 'van_der_pol', s.dt, before + outage, threshold)
    metrics = {'sensors': sensors, 'n_sensors': len(res.sensor_ids), 'outage_s': outage,
               'recovery_time_s': recover, 'recovered': recover is not None,
               'threshold_nmse': threshold}
    keep = slice(0, m, 5)
    return TaskResult(name=f'failure_recovery:{sensors}', metrics=metrics,
                      settings=_jsonable(asdict(s)),
                      arrays={'t': t[keep], 'output': z[keep], 'fail': fail[keep]},
                      readout=_readout(res, weights, design, 'failure_recovery', s),
                      wall_s=time.perf_counter() - t0)


class ModulationInput:
    """epsilon(t): random levels in [0.5, 2] held for ``hold`` s, joined by smooth 5 s ramps
    (constant before t = 0, for the targets' burn-in)."""

    def __init__(self, t_max: float, seed: int = 7, hold: float = 25.0) -> None:
        self.hold = float(hold)
        self.levels = np.random.default_rng(seed).uniform(0.5, 2.0, int(t_max // hold) + 3)

    def __call__(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, None)
        k = np.floor(t / self.hold).astype(int)
        frac = np.clip((t - k * self.hold - (self.hold - 5.0)) / 5.0, 0.0, 1.0)
        smooth = frac * frac * (3 - 2 * frac)
        return self.levels[k] + (self.levels[k + 1] - self.levels[k]) * smooth


def modulation(design: DesignConfig | None = None, settings: TaskSettings | None = None) -> TaskResult:
    """Quadratic limit cycle whose shape follows epsilon(t), fed to 15 % input creases (as
    W_in tanh(epsilon - 1)); 500 s of training, MSE over 10 s of closed loop."""
    design = design or DesignConfig()
    s = settings or default_settings('modulation')
    s.validate()
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=2)
    n, m = _steps(s.train, s.dt), _steps(s.closed_loop, s.dt)
    t = (np.arange(n + m) + 0.5) * s.dt
    eps_fn = ModulationInput(float(t[-1]))
    eps = eps_fn(t)
    target = quadratic_limit_cycle(t, epsilon=lambda tt: float(eps_fn(tt)))
    u = eps - 1.0
    weights, state, phi = _train(res, target, s, u=u)
    z_cl, _ = res.closed_loop(state, weights, m, z_prev=res.output(weights, phi[-1]), u=u[n:])
    z_cl = z_cl * s.feedback_scale
    per = mse(target[n:], z_cl)
    fit_end = _steps(s.washout + s.fit, s.dt)
    test_out = (weights[0] + phi[fit_end:] @ weights[1:]) * s.feedback_scale
    metrics = {'mse': per.tolist(), 'mse_combined': combined_mse(per), 'M': m,
               'teacher_forced_test_mse': mse(target[fit_end:n], test_out).tolist(),
               'epsilon_range': [float(eps.min()), float(eps.max())]}
    return TaskResult(name='modulation', metrics=metrics, settings=_jsonable(asdict(s)),
                      arrays={'t_train': t[fit_end:n], 'target_train': target[fit_end:n],
                              'output_train': test_out, 't_closed': t[n:],
                              'target_closed': target[n:], 'output_closed': z_cl,
                              'epsilon': eps[fit_end:]},
                      readout=_readout(res, weights, design, 'modulation', s),
                      wall_s=time.perf_counter() - t0)
