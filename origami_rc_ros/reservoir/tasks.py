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
from .layout import draw_layout
from .loop import Reservoir
from .readout import Readout, combined_mse, fit_readout, mse
from .targets import PATTERNS, emulation_targets, limit_cycle_period, quadratic_limit_cycle

__all__ = ['TaskSettings', 'TaskResult', 'make_reservoir',
           'pattern_generation', 'emulation', 'stability', 'failure_recovery', 'modulation',
           'CycleTemplate', 'measured_period', 'component_periods', 'stability_windows',
           'recovery_time', 'PERIOD_TOLERANCE',
           'FAILURE_SPANS', 'stability_duration', 'ModulationInput', 'default_settings',
           'modulation_span', 'modulated_cycle_fit', 'MODULATION_SPAN', 'MODULATION_REST_LEAD',
           'EMULATION_OUTPUTS', 'time_lag_blocks']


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
# On the rollers support (issue 11) the layout seeds and noise pairs are chosen on validation
# closed loops inside the training run (quadratic: from t = 80 s; Lissajous and Van der Pol:
# the worst of the starts 70, 80 and 88 s; Lissajous: 30 s loops from 66 and 70 s, which see
# a period error), never on the scored window (bench/noise_grid.py; docs/noise_grid.json,
# docs/layout_validation.json, docs/noise_grid_lissajous_span30_wfb1*.json,
# docs/noise_grid_van_der_pol.json).
_DEFAULTS: dict[str, dict[str, Any]] = {
    'quadratic': {'teacher_noise': 3e-4, 'state_noise': 1e-6},
    'van_der_pol': {'seed': 17, 'teacher_noise': 1e-4, 'state_noise': 1e-7},
    # W_fb = 1.0 rad: with 0.5 rad even the best layout on the 30 s validation loops drifted
    # off the curve (9.1e-3 over 30 s) and from rest settled 6 % off its period
    'lissajous': {'feedback_scale': 2.0, 'w_fb': 1.0, 'seed': 11, 'teacher_noise': 1e-4,
                  'state_noise': 1e-7},
    'emulation': {'train': 100.0, 'washout': 50.0, 'fit': 45.0, 'feedback_fraction': 0.0,
                  'input_fraction': 0.15, 'teacher_noise': 0.0},
    'modulation': {'train': 500.0, 'washout': 15.0, 'fit': 400.0, 'input_fraction': 0.15},
}
# Only the feedback creases as sensors (N_s = N_a, paper Fig. 4(e) and Fig. 8): the base
# design's W_fb = 0.5 rad gives no Van der Pol cycle with any of 24 layouts, because a
# feedback crease's fold angle is then 99 % its own command (bench/actuated_sensors.py).  With
# W_fb = 1.0 rad the sheet's response carries enough of the rest; layout, teacher and state
# noise chosen on the validation loops (worst of the starts 70, 80 and 88 s) over 12 layout
# seeds (bench/noise_grid.py --sensors actuated --w-fb 1.0;
# docs/noise_grid_van_der_pol_actuated_wfb1.json).
_ACTUATED_SENSORS: dict[str, dict[str, Any]] = {
    'van_der_pol': {'w_fb': 1.0, 'seed': 8, 'teacher_noise': 1e-3, 'state_noise': 1e-7},
}
_QUICK: dict[str, dict[str, Any]] = {
    'emulation': {'train': 40.0, 'washout': 20.0, 'fit': 15.0},
    'modulation': {'train': 150.0, 'washout': 15.0, 'fit': 100.0},
}


def default_settings(task: str, quick: bool = False, sensors: Any = 'all') -> TaskSettings:
    """The settings a task runs with unless told otherwise (``quick``: shorter spans;
    ``sensors='actuated'``: the design chosen for N_s = N_a where the task has one)."""
    key = 'emulation' if task.startswith('emulation') else task
    if key not in _DEFAULTS:
        raise ParameterError('task', task, f'one of {sorted(_DEFAULTS)}')
    values = dict(_DEFAULTS[key])
    if isinstance(sensors, str) and sensors == 'actuated':
        values.update(_ACTUATED_SENSORS.get(key, {}))
    if not (isinstance(sensors, str) and sensors == 'all'):
        values['sensors'] = sensors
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


def measured_period(x: np.ndarray, dt: float, min_corr: float = 0.8) -> float | None:
    """Period of a whole (multi-component) signal ``x`` (n,) or (n, d) sampled every ``dt`` s:
    the lag T at which the curve repeats itself, the first maximum above ``min_corr`` (after
    the first drop below it) of the normalised square-difference function of the centred
    signal summed over its components,
    ``r(T) = 2 sum_t x(t).x(t + T) / sum_t (|x(t)|^2 + |x(t + T)|^2)`` over the overlap
    (1 exactly where x(t + T) = x(t)), refined by a parabola through the samples at the peak.

    Unlike the zero crossings of one component this is the lowest common period: for the
    Lissajous curve x1 = cos(t / 2), x2 = sin(t), r(2 pi) = 0 and r(4 pi) = 1, while a
    single-frequency oscillation repeats after one of its periods.  None if x is constant
    or does not repeat within half its length."""
    x = np.asarray(x, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    n = len(x)
    xc = x - x.mean(axis=0)
    sq = np.sum(xc * xc, axis=1)
    power = float(sq.sum())
    if n < 8 or power <= 1e-24 * float(np.sum(x * x)):
        return None
    half = n // 2 + 1
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(xc, nfft, axis=0)
    acf = np.fft.irfft(np.sum(spec.real ** 2 + spec.imag ** 2, axis=1), nfft)[:half]
    csum = np.concatenate([[0.0], np.cumsum(sq)])
    lags = np.arange(half)
    energy = (csum[n - lags] - csum[0]) + (csum[n] - csum[lags])   # x(t)^2 + x(t+T)^2
    r = 2.0 * acf / np.maximum(energy, 1e-300)
    low = np.flatnonzero(r < min_corr)
    if len(low) == 0:
        return None
    above = np.flatnonzero(r[low[0]:] >= min_corr)
    if len(above) == 0:
        return None
    first = low[0] + above[0]
    drop = np.flatnonzero(r[first:] < min_corr)
    last = first + (drop[0] if len(drop) else len(r) - first)
    k = first + int(np.argmax(r[first:last]))
    if k + 1 >= len(r):
        return float(k * dt)
    a, b, c = r[k - 1], r[k], r[k + 1]
    denom = a - 2 * b + c
    shift = 0.5 * (a - c) / denom if denom < 0 else 0.0
    return float((k + shift) * dt)


def component_periods(x: np.ndarray, dt: float) -> list[float | None]:
    """Mean time between upward zero crossings of each (centred) component of x (n, d); None
    where fewer than two.  The Lissajous curve's components have 12.57 s and 6.28 s."""
    x = np.asarray(x, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    out: list[float | None] = []
    for col in (x - x.mean(axis=0)).T:
        up = np.flatnonzero((col[:-1] < 0) & (col[1:] >= 0))
        out.append(float(np.mean(np.diff(up)) * dt) if len(up) >= 2 else None)
    return out


# the measured period of a closed loop "matches" the target's within this relative error
PERIOD_TOLERANCE = 0.02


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
        'teacher_forced_test_mse': (mse(target[fit_end:n], test_out).tolist() if n > fit_end
                                    else None),
        'n_creases': res.model.n_creases, 'n_feedback': len(res.feedback_ids),
        'n_sensors': len(res.sensor_ids),
    }
    return TaskResult(
        name=f'pattern:{pattern}', metrics=metrics, settings=_jsonable(asdict(s)),
        arrays={'t_train': t[fit_end:n], 'target_train': target[fit_end:n],
                'output_train': test_out,
                't_closed': t[n:], 'target_closed': target[n:], 'output_closed': z_cl},
        readout=_readout(res, weights, design, f'pattern:{pattern}', s, {'pattern': pattern}),
        wall_s=time.perf_counter() - t0)


EMULATION_OUTPUTS = ('2nd_order', '10th_order', 'volterra')


def _emulation_fit(phi: np.ndarray, z: np.ndarray, s: TaskSettings, noise_seed: int):
    """Readout fitted over the fit span with the given noise seed, scored over the rest:
    (weights, outputs, MSE, NMSE = MSE / variance of the target over the scored span)."""
    w0, w1 = _steps(s.washout, s.dt), _steps(s.washout + s.fit, s.dt)
    weights = fit_readout(phi[w0:w1], z[w0:w1], noise=s.state_noise, ridge=s.ridge,
                          rng=np.random.default_rng(noise_seed))
    out = Reservoir.outputs(weights, phi)
    per = mse(z[w1:], out[w1:])
    return weights, out, per, per / z[w1:].var(axis=0)


def _emulation_states(design: DesignConfig, s: TaskSettings, u: np.ndarray):
    res = make_reservoir(design, s, n_outputs=3)
    return res, res.teacher_forced(res.settled_state(), None, len(u), u=u)


def _spread(values: list) -> dict[str, Any]:
    """mean, std, min, max per target of rows of per-target values."""
    a = np.asarray(values, dtype=float)
    return {name: {'mean': float(a[:, j].mean()), 'std': float(a[:, j].std()),
                   'min': float(a[:, j].min()), 'max': float(a[:, j].max()),
                   'values': a[:, j].tolist()} for j, name in enumerate(EMULATION_OUTPUTS)}


def emulation(design: DesignConfig | None = None, settings: TaskSettings | None = None,
              sensors: Any = None, seeds: int = 1) -> TaskResult:
    """Table 2: one input u(t), three readouts trained in parallel (2nd order, 10th order,
    Volterra).  100 s from rest, 50 s washout, 45 s fit, MSE over the last 5 s.

    ``seeds`` > 1 (the error bars of the paper's Fig. 3(c)): also runs the crease layouts
    ``seed .. seed + seeds - 1`` (input creases and weights; noise seed fixed) and the noise
    seeds ``noise_seed .. noise_seed + seeds - 1`` (state noise of the fit; layout fixed, so
    the sheet is simulated once), and reports per target the mean, std (population), min
    and max of MSE and NMSE over each set in ``metrics['seed_spread']``."""
    design = design or DesignConfig()
    s = settings or default_settings('emulation')
    if sensors is not None:
        s = replace(s, sensors=sensors)
    s.validate()
    if not (isinstance(seeds, int) and seeds >= 1):
        raise ParameterError('seeds', seeds, 'an integer >= 1')
    t0 = time.perf_counter()
    n = _steps(s.train, s.dt)
    u, z = emulation_targets(n, s.dt)
    res, phi = _emulation_states(design, s, u)
    weights, out, per, nmse = _emulation_fit(phi, z, s, s.noise_seed)
    w1 = _steps(s.washout + s.fit, s.dt)
    t = (np.arange(n) + 0.5) * s.dt
    metrics = {'mse': per.tolist(), 'nmse': nmse.tolist(), 'mse_combined': combined_mse(per),
               'outputs': list(EMULATION_OUTPUTS), 'M': n - w1,
               'n_sensors': len(res.sensor_ids), 'n_inputs': len(res.input_ids),
               'target_std': z[w1:].std(axis=0).tolist(),
               'target_mean': z[w1:].mean(axis=0).tolist()}
    if seeds > 1:
        by_noise = [(per, nmse)] + [_emulation_fit(phi, z, s, s.noise_seed + k)[2:]
                                    for k in range(1, seeds)]
        by_layout = [(per, nmse)]
        for k in range(1, seeds):
            sk = replace(s, seed=s.seed + k)
            by_layout.append(_emulation_fit(_emulation_states(design, sk, u)[1], z, sk,
                                            s.noise_seed)[2:])
        metrics['seed_spread'] = {
            'layout_seeds': [s.seed + k for k in range(seeds)], 'noise_seed': s.noise_seed,
            'noise_seeds': [s.noise_seed + k for k in range(seeds)], 'layout_seed': s.seed,
            'by_layout': {'mse': _spread([r[0] for r in by_layout]),
                          'nmse': _spread([r[1] for r in by_layout])},
            'by_noise': {'mse': _spread([r[0] for r in by_noise]),
                         'nmse': _spread([r[1] for r in by_noise])}}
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
        readout, settings_used, training_mse = (base.readout, base.settings,
                                                base.metrics['mse_combined'])
    else:
        settings_used = (readout.meta.get('settings')
                         or _jsonable(asdict(settings or default_settings(pattern))))
        training_mse = None
    s = TaskSettings(**{k: (tuple(v) if isinstance(v, list) else v)
                        for k, v in settings_used.items()})
    res = make_reservoir(design, s, n_outputs=2)
    if readout.layout != res.layout.to_dict():
        raise ParameterError('weights.layout', 'made for another crease layout',
                             'weights trained with this design and layout seed')
    state = res.settled_state()
    m = _steps(duration, s.dt)
    z, _ = res.closed_loop(state, readout.weights, m, z_prev=np.zeros(2))
    z = z * s.feedback_scale
    rows, recovered, passed = stability_windows(z, pattern, s.dt, every, threshold)
    tail = z[m // 2:]                       # both components: the period of the whole curve
    period_target = limit_cycle_period(pattern)
    period = measured_period(tail, s.dt)
    rel = None if period is None else abs(period - period_target) / period_target
    metrics = {'pattern': pattern, 'duration_s': duration, 'every_s': every,
               'threshold_nmse': threshold, 'pass': passed, 'recovered_by_s': recovered,
               'period_target_s': period_target, 'period_measured_s': period,
               'period_rel_error': rel,
               'period_matches': bool(rel is not None and rel <= PERIOD_TOLERANCE),
               'period_components_s': component_periods(tail, s.dt),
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
    s = replace(settings or default_settings('van_der_pol', sensors=sensors), sensors=sensors)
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
    (constant before t = 0, for the targets' burn-in).  Level k holds on [k hold, (k + 1) hold
    - 5 s] and ramps to level k + 1 over the last 5 s of its block.  The levels do not depend
    on ``t_max`` beyond their number (a longer run sees the same epsilon(t))."""

    ramp = 5.0

    def __init__(self, t_max: float, seed: int = 7, hold: float = 25.0) -> None:
        self.hold = float(hold)
        self.levels = np.random.default_rng(seed).uniform(0.5, 2.0, int(t_max // hold) + 3)

    def __call__(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, None)
        k = np.floor(t / self.hold).astype(int)
        frac = np.clip((t - k * self.hold - (self.hold - self.ramp)) / self.ramp, 0.0, 1.0)
        smooth = frac * frac * (3 - 2 * frac)
        return self.levels[k] + (self.levels[k + 1] - self.levels[k]) * smooth

    def changes(self, start: float, end: float) -> list[dict[str, float]]:
        """The level changes whose whole ramp lies in [start, end] [s]: ramp start and end,
        level before and after."""
        out = []
        for k in range(max(int(start // self.hold) - 1, 0), int(end // self.hold) + 1):
            a, b = (k + 1) * self.hold - self.ramp, (k + 1) * self.hold
            if a >= start - 1e-9 and b <= end + 1e-9 and k + 1 < len(self.levels):
                out.append({'t_start_s': a, 't_end_s': b, 'from': float(self.levels[k]),
                            'to': float(self.levels[k + 1])})
        return out


# The modulation closed loop is scored over this span [s] after the training (several epsilon
# changes: 125 s after 500 s of training holds five, three of them by more than 0.1; the quick
# run's 100 s after 150 s holds four, three by more than 0.1), and a second closed loop is
# started from total rest MODULATION_REST_LEAD s before the same window.
MODULATION_SPAN = {'full': 125.0, 'quick': 100.0}
MODULATION_REST_LEAD = 20.0
# a level change of epsilon counts as "large" from this size on
LARGE_EPSILON_CHANGE = 0.1


def modulation_span(quick: bool = False) -> float:
    """Closed-loop span scored by the modulation task [s]."""
    return MODULATION_SPAN['quick' if quick else 'full']


def modulated_cycle_fit(z: np.ndarray, epsilon, t0: float, dt: float, start: int = 0,
                        settle: float = 20.0, stride: int = 10, n_phases: int = 64,
                        levels: int = 3, radius: float = 1.0) -> tuple[np.ndarray, float]:
    """The solution of the modulated quadratic limit-cycle ODE (epsilon(t) a vectorised
    function) that the output ``z`` (m, 2), sampled at t0 + i dt, is closest to.  On the
    attractor the solutions differ only in phase: they are started ``settle`` s before t0 on a
    circle of ``radius`` around the unstable origin at angle theta (every phase occurs), and
    theta is chosen to minimise the mean squared error over the samples [start, m) (a grid
    of ``n_phases`` angles, refined ``levels`` times around the best; RK4 with the step
    ``stride`` dt, cubic Hermite in between).  Returns (that solution at the m sample times,
    theta)."""
    from scipy.interpolate import CubicHermiteSpline
    from .targets import quadratic_family, quadratic_field
    z = np.asarray(z, dtype=float)
    m = len(z)
    h = stride * dt
    lead = int(np.ceil(settle / h - 1e-9))           # coarse steps before t0
    n_nodes = lead + (m - 1) // stride + 2            # the last node at or after the last sample
    tf = t0 - lead * h
    first = -(-start // stride)                       # first node at a sample index >= start
    zc = z[first * stride::stride]
    rows = slice(lead + first, lead + first + len(zc))

    def family(thetas):
        x0 = radius * np.column_stack([np.cos(thetas), np.sin(thetas)])
        return quadratic_family(x0, tf, h, n_nodes - 1, epsilon)

    lo, hi, best = 0.0, 2 * np.pi, 0.0
    for level in range(levels + 1):
        thetas = np.linspace(lo, hi, n_phases, endpoint=level > 0)
        err = np.mean(np.sum((family(thetas)[rows] - zc[:, None, :]) ** 2, axis=2), axis=0)
        k = int(np.argmin(err))
        step = thetas[1] - thetas[0]
        best = float(thetas[k])
        lo, hi = best - step, best + step
    coarse = family(np.array([best]))[lead:, 0, :]
    tc = t0 + h * np.arange(len(coarse))
    eps_c = (np.asarray(epsilon(tc), dtype=float).reshape(-1) if callable(epsilon)
             else np.full(len(tc), float(epsilon)))
    deriv = np.column_stack(quadratic_field(coarse[:, 0].copy(), coarse[:, 1].copy(), eps_c))
    return (CubicHermiteSpline(tc, coarse, deriv, axis=0)(t0 + dt * np.arange(m)),
            best % (2 * np.pi))


def time_lag_blocks(z: np.ndarray, target: np.ndarray, dt: float, t0: float = 0.0,
                    block: float = 12.5, max_lag: float = 1.5) -> list[dict[str, float]]:
    """Per block of ``block`` s of a closed-loop output ``z`` against its ``target`` (both
    (m, 2), sampled every dt from t0): the time by which the output lags the target (the
    shift in [-max_lag, max_lag] s with the least MSE, on a 10 dt grid then to dt), the MSE
    and the MSE after that shift.  The lag growing from block to block is a phase drift (a
    period slightly off); the MSE after the shift is the error of the shape and size."""
    z, target = np.asarray(z, dtype=float), np.asarray(target, dtype=float)
    nb, ml = _steps(block, dt), _steps(max_lag, dt)
    rows = []
    for a in range(0, len(z) - nb + 1, nb):
        seg = z[a:a + nb]

        def err(lag):                      # output at t compared with the target at t - lag
            lo, hi = max(a - lag, 0), min(a - lag + nb, len(target))
            return float(np.mean(np.sum((seg[lo - (a - lag):hi - (a - lag)] - target[lo:hi]) ** 2,
                                        axis=1)))

        coarse = min(range(-ml, ml + 1, 10), key=err)
        lag = min(range(coarse - 10, coarse + 11), key=err)
        rows.append({'t_start_s': round(t0 + a * dt, 9), 'lag_s': round(lag * dt, 9),
                     'mse': err(0), 'mse_at_lag': err(lag)})
    return rows


def modulation(design: DesignConfig | None = None, settings: TaskSettings | None = None,
               span: float | None = None, rest_lead: float = MODULATION_REST_LEAD) -> TaskResult:
    """Quadratic limit cycle whose shape follows epsilon(t), fed to 15 % input creases (as
    W_in tanh(epsilon - 1)); 500 s of training.  Two closed loops, each scored over the
    ``span`` s after the training (default ``modulation_span()``; several epsilon changes):

    * the trained loop continued from the end of the training (the paper's Fig. 5(b)); its
      MSE over the whole span, and over the first ``settings.closed_loop`` s (the earlier
      10 s figure, in ``mse``/``mse_combined``/``M`` as the ROS task node scores it);
    * from total rest (settled sheet, z = 0) started ``rest_lead`` s before the window (the
      paper's Fig. 5(c)).  Its phase is its own, so it is scored against the solution of the
      modulated target ODE with the best-fitting phase (``modulated_cycle_fit``); the same
      phase-aligned MSE of the continued loop is reported beside it."""
    design = design or DesignConfig()
    s = settings or default_settings('modulation')
    s.validate()
    span = modulation_span() if span is None else span
    if not (isinstance(span, (int, float)) and np.isfinite(span) and span > 0):
        raise ParameterError('span', span, '> 0')
    if not (isinstance(rest_lead, (int, float)) and np.isfinite(rest_lead) and rest_lead >= 0):
        raise ParameterError('rest_lead', rest_lead, '>= 0')
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=2)
    n, m = _steps(s.train, s.dt), _steps(s.closed_loop, s.dt)
    ms = _steps(span, s.dt)
    mc = max(m, ms)                                  # closed-loop steps after the training
    lead = _steps(min(rest_lead, s.train), s.dt)
    t = (np.arange(n + mc) + 0.5) * s.dt
    eps_fn = ModulationInput(float(t[-1]))
    eps = eps_fn(t)
    # the target up to the end of the first closed_loop s exactly as before (and as the ROS
    # task node computes it: bit-identical), then continued from its last state
    target = quadratic_limit_cycle(t[:n + m], epsilon=lambda tt: float(eps_fn(tt)))
    if mc > m:
        more = quadratic_limit_cycle(t[n + m:], epsilon=lambda tt: float(eps_fn(tt)),
                                     burn_in=float(t[n + m] - t[n + m - 1]), x0=target[-1])
        target = np.vstack([target, more])
    u = eps - 1.0
    weights, state, phi = _train(res, target, s, u=u)
    z_cl, _ = res.closed_loop(state, weights, mc, z_prev=res.output(weights, phi[-1]), u=u[n:])
    z_cl = z_cl * s.feedback_scale
    first = mse(target[n:n + m], z_cl[:m])
    per = mse(target[n:n + ms], z_cl[:ms])
    # from total rest, lead s before the window, the same epsilon(t)
    z_rest, _ = res.closed_loop(res.settled_state(), weights, lead + ms, z_prev=np.zeros(2),
                                u=u[n - lead:n + ms])
    z_rest = z_rest * s.feedback_scale
    t_rest = t[n - lead:n + ms]
    fit_rest, theta_rest = modulated_cycle_fit(z_rest, eps_fn, float(t_rest[0]), s.dt, start=lead)
    per_rest = mse(fit_rest[lead:], z_rest[lead:])
    fit_cl, _ = modulated_cycle_fit(z_cl[:ms], eps_fn, float(t[n]), s.dt)
    per_aligned = mse(fit_cl, z_cl[:ms])
    window = [n * s.dt, (n + ms) * s.dt]
    lags = time_lag_blocks(z_cl[:ms], target[n:n + ms], s.dt, t0=window[0])
    changes = eps_fn.changes(*window)
    fit_end = _steps(s.washout + s.fit, s.dt)
    test_out = (weights[0] + phi[fit_end:] @ weights[1:]) * s.feedback_scale
    metrics = {'mse': first.tolist(), 'mse_combined': combined_mse(first), 'M': m,
               'first_s': m * s.dt,
               'mse_modulated': per.tolist(), 'mse_modulated_combined': combined_mse(per),
               'M_modulated': ms, 'window_s': window,
               'mse_modulated_aligned': per_aligned.tolist(),
               'mse_modulated_aligned_combined': combined_mse(per_aligned),
               'lag_blocks': lags,
               'lag_end_s': lags[-1]['lag_s'] if lags else None,
               'mse_time_aligned_max': max((r['mse_at_lag'] for r in lags), default=None),
               'mse_from_rest': per_rest.tolist(),
               'mse_from_rest_combined': combined_mse(per_rest),
               'from_rest_start_s': (n - lead) * s.dt, 'from_rest_theta': theta_rest,
               'level_changes': len(changes),
               'large_level_changes': sum(abs(c['to'] - c['from']) > LARGE_EPSILON_CHANGE
                                          for c in changes),
               'epsilon_changes': changes,
               'teacher_forced_test_mse': mse(target[fit_end:n], test_out).tolist(),
               'epsilon_range': [float(eps.min()), float(eps.max())],
               'epsilon_range_window': [float(eps[n:n + ms].min()), float(eps[n:n + ms].max())]}
    return TaskResult(name='modulation', metrics=metrics, settings=_jsonable(asdict(s)),
                      arrays={'t_train': t[fit_end:n], 'target_train': target[fit_end:n],
                              'output_train': test_out, 't_closed': t[n:n + mc],
                              'target_closed': target[n:n + mc], 'output_closed': z_cl,
                              'epsilon': eps[fit_end:n + mc], 't_rest': t_rest,
                              'output_rest': z_rest, 'target_rest': fit_rest},
                      readout=_readout(res, weights, design, 'modulation', s),
                      wall_s=time.perf_counter() - t0)
