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
from ..progress import ProgressCallback, run_chunked
from .layout import draw_layout
from .loop import Reservoir
from .readout import Readout, combined_mse, fit_readout, mse
from .registry import TASKS, TaskSettings, default_settings
from .scoring import component_periods, measured_period, PERIOD_TOLERANCE
from .targets import ModulationInput, limit_cycle_period

__all__ = ['TaskResult', 'make_reservoir', 'teacher_forced', 'closed_loop',
           'pattern_generation', 'emulation', 'stability', 'failure_recovery', 'modulation',
           'modulated_cycle_fit', 'EMULATION_OUTPUTS', 'time_lag_blocks']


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
                     substeps=replace(design.simulation, dt=settings.dt).substeps_for(model),
                     latency_steps=settings.latency_steps,
                     control_period=settings.control_period)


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


def _continued(res: Reservoir, weights: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """What a closed loop that continues the teacher-forced run feeds back before its own
    first output: the readout of the last training states (the one before the first step;
    with latency or hold the last ``lookback``, as the closed loop would have had them)."""
    if res.lookback == 1:
        return res.output(weights, phi[-1])
    return res.outputs(weights, phi[-res.lookback:])


def teacher_forced(res: Reservoir, state, z_teacher: np.ndarray | None, n_steps: int,
                   u: np.ndarray | None = None, z_before: np.ndarray | None = None,
                   progress: ProgressCallback | None = None, phase: str = 'teacher forcing',
                   chunk_steps: int | None = None) -> np.ndarray:
    """``res.teacher_forced`` in pieces (progress.run_chunked), each continuing from the one
    before (its last teacher as ``z_before``): bit for bit the run in one.  With neither
    ``progress`` nor ``chunk_steps`` it is the run in one."""
    lb = res.lookback

    def piece(a: int, b: int) -> np.ndarray:
        # the last lookback teachers before the piece (with latency or hold more than one)
        if a == 0 or z_teacher is None:
            zb = z_before
        elif lb == 1:
            zb = z_teacher[a - 1]
        else:
            first = (np.zeros((1, z_teacher.shape[1])) if z_before is None
                     else np.asarray(z_before, dtype=float).reshape(-1, z_teacher.shape[1]))
            zb = np.vstack([first, z_teacher[:a]])[-lb:] if a < lb else z_teacher[a - lb:a]
        return res.teacher_forced(state, None if z_teacher is None else z_teacher[a:b], b - a,
                                  u=None if u is None else u[a:b], z_before=zb)
    if any(a is not None and np.shape(a)[:1] != (n_steps,) for a in (z_teacher, u)):
        # not a run to split: the run in one refuses it with the shapes as given
        return res.teacher_forced(state, z_teacher, n_steps, u=u, z_before=z_before)
    pieces = run_chunked(piece, n_steps, res.dt, progress, phase, chunk_steps)
    return pieces[0] if len(pieces) == 1 else np.vstack(pieces)


def closed_loop(res: Reservoir, state, weights: np.ndarray, n_steps: int,
                z_prev: np.ndarray | None = None, u: np.ndarray | None = None,
                fail: np.ndarray | None = None, progress: ProgressCallback | None = None,
                phase: str = 'closed loop', chunk_steps: int | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """``res.closed_loop`` in pieces (progress.run_chunked), each driven by the last output of
    the one before (``z_prev``): bit for bit the run in one.  With neither ``progress`` nor
    ``chunk_steps`` it is the run in one."""
    zp = [z_prev]
    lb = res.lookback

    def piece(a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        z, phi = res.closed_loop(state, weights, b - a, z_prev=zp[0],
                                 u=None if u is None else u[a:b],
                                 fail=None if fail is None else fail[a:b])
        if len(z):
            # the next piece's history: the last lookback outputs (more than one with latency
            # or hold), the earlier history standing in for a piece shorter than that
            if lb == 1:
                zp[0] = z[-1]
            else:
                before = (np.zeros((1, z.shape[1])) if zp[0] is None
                          else np.asarray(zp[0], dtype=float).reshape(-1, z.shape[1]))
                zp[0] = np.vstack([before, z])[-lb:]
        return z, phi
    if any(a is not None and np.shape(a)[:1] != (n_steps,) for a in (u, fail)):
        # not a run to split: the run in one refuses it with the shapes as given
        return res.closed_loop(state, weights, n_steps, z_prev=z_prev, u=u, fail=fail)
    pieces = run_chunked(piece, n_steps, res.dt, progress, phase, chunk_steps)
    if len(pieces) == 1:
        return pieces[0]
    return np.vstack([p[0] for p in pieces]), np.vstack([p[1] for p in pieces])


def _train(res: Reservoir, z_target: np.ndarray, settings: TaskSettings, u=None,
           progress: ProgressCallback | None = None):
    """Teacher forcing from the settled state; returns (W, state at the end, phi, targets)."""
    s = settings
    n = _steps(s.train, s.dt)
    rng = np.random.default_rng(s.noise_seed)
    state = res.settled_state()
    z_feed = z_target[:n] / s.feedback_scale
    if s.teacher_noise > 0:
        z_feed = z_feed + s.teacher_noise * rng.standard_normal(z_feed.shape)
    phi = teacher_forced(res, state, z_feed, n, u=None if u is None else u[:n],
                         progress=progress)
    w0, w1 = _steps(s.washout, s.dt), _steps(s.washout + s.fit, s.dt)
    weights = fit_readout(phi[w0:w1], z_target[w0:w1] / s.feedback_scale, noise=s.state_noise,
                          ridge=s.ridge, rng=rng)
    return weights, state, phi


# ----------------------------------------------------------------------------- tasks

def pattern_generation(pattern: str, design: DesignConfig | None = None,
                       settings: TaskSettings | None = None,
                       progress: ProgressCallback | None = None) -> TaskResult:
    """Train (teacher forcing) and run the closed loop; MSE over the first closed-loop span.
    ``progress`` (progress.ProgressCallback, default None: quiet) hears where each phase is."""
    task = TASKS[pattern] if pattern in TASKS and TASKS[pattern].kind == 'pattern' else None
    if task is None or task.robot != 'sheet':
        raise ParameterError('pattern', pattern, "one of 'quadratic', 'van_der_pol', "
                             "'lissajous'")
    design = design or DesignConfig()
    s = settings or default_settings(pattern)
    s.validate()
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=task.n_outputs)
    n, m = _steps(s.train, s.dt), _steps(s.closed_loop, s.dt)
    t = (np.arange(n + m) + 0.5) * s.dt
    target = task.signals(n, m, s.dt, pattern).target
    weights, state, phi = _train(res, target, s, progress=progress)
    fit_end = _steps(s.washout + s.fit, s.dt)
    test_out = (weights[0] + phi[fit_end:] @ weights[1:]) * s.feedback_scale
    z_cl, _ = closed_loop(res, state, weights, m, z_prev=_continued(res, weights, phi),
                          progress=progress)
    z_cl = z_cl * s.feedback_scale
    metrics = {
        **task.score(target[n:], z_cl, s.dt),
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
    score = TASKS['emulation'].score(z[w1:], out[w1:], s.dt)
    return weights, out, np.array(score['mse']), np.array(score['nmse'])


def _emulation_states(design: DesignConfig, s: TaskSettings, u: np.ndarray,
                      progress: ProgressCallback | None = None, phase: str = 'teacher forcing'):
    res = make_reservoir(design, s, n_outputs=3)
    return res, teacher_forced(res, res.settled_state(), None, len(u), u=u, progress=progress,
                               phase=phase)


def _spread(values: list) -> dict[str, Any]:
    """mean, std, min, max per target of rows of per-target values."""
    a = np.asarray(values, dtype=float)
    return {name: {'mean': float(a[:, j].mean()), 'std': float(a[:, j].std()),
                   'min': float(a[:, j].min()), 'max': float(a[:, j].max()),
                   'values': a[:, j].tolist()} for j, name in enumerate(EMULATION_OUTPUTS)}


def emulation(design: DesignConfig | None = None, settings: TaskSettings | None = None,
              sensors: Any = None, seeds: int = 1,
              progress: ProgressCallback | None = None) -> TaskResult:
    """Table 2: one input u(t), three readouts trained in parallel (2nd order, 10th order,
    Volterra).  100 s from rest, 50 s washout, 45 s fit, MSE over the last 5 s.

    ``seeds`` > 1 (the error bars of the paper's Fig. 3(c)): also runs the crease layouts
    ``seed .. seed + seeds - 1`` (input creases and weights; noise seed fixed) and the noise
    seeds ``noise_seed .. noise_seed + seeds - 1`` (state noise of the fit; layout fixed, so
    the sheet is simulated once), and reports per target the mean, std (population), min
    and max of MSE and NMSE over each set in ``metrics['seed_spread']``.  ``progress``
    (progress.ProgressCallback, default None: quiet) hears where each run is."""
    design = design or DesignConfig()
    s = settings or default_settings('emulation')
    if sensors is not None:
        s = replace(s, sensors=sensors)
    s.validate()
    if not (isinstance(seeds, int) and seeds >= 1):
        raise ParameterError('seeds', seeds, 'an integer >= 1')
    t0 = time.perf_counter()
    n = _steps(s.train, s.dt)
    z, u = TASKS['emulation'].signals(n, 0, s.dt)
    res, phi = _emulation_states(design, s, u, progress)
    weights, out, per, nmse = _emulation_fit(phi, z, s, s.noise_seed)
    w1 = _steps(s.washout + s.fit, s.dt)
    t = (np.arange(n) + 0.5) * s.dt
    metrics = {**TASKS['emulation'].score(z[w1:], out[w1:], s.dt),
               'outputs': list(EMULATION_OUTPUTS),
               'n_sensors': len(res.sensor_ids), 'n_inputs': len(res.input_ids),
               'target_std': z[w1:].std(axis=0).tolist(),
               'target_mean': z[w1:].mean(axis=0).tolist()}
    if seeds > 1:
        by_noise = [(per, nmse)] + [_emulation_fit(phi, z, s, s.noise_seed + k)[2:]
                                    for k in range(1, seeds)]
        by_layout = [(per, nmse)]
        for k in range(1, seeds):
            sk = replace(s, seed=s.seed + k)
            states = _emulation_states(design, sk, u, progress,
                                       f'teacher forcing, layout seed {sk.seed}')[1]
            by_layout.append(_emulation_fit(states, z, sk, s.noise_seed)[2:])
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
              settings: TaskSettings | None = None, duration: float | None = None,
              every: float | None = None, threshold: float = 0.05,
              readout: Readout | None = None,
              progress: ProgressCallback | None = None) -> TaskResult:
    """Closed loop from total rest (settled sheet, z = 0) for ``duration`` s (default: the
    registry's, the paper's 1000 s) with the trained readout.  Every ``every`` s (default 10 s)
    a two-period window is compared with the target cycle after the best phase shift.  Pass
    (recovers the pattern and stays on it): from some window starting within the first 100 s
    on, every window has a phase-aligned NMSE below ``threshold``.  With ``readout`` (e.g.
    loaded from a file) its weights and training settings are used
instead of training anew.
    ``progress`` (progress.ProgressCallback, default None: quiet) hears where each phase is."""
    task = TASKS['stability']
    pattern = task.cycle(pattern)
    duration = task.span('duration') if duration is None else duration
    every = task.span('every') if every is None else every
    design = design or DesignConfig()
    t0 = time.perf_counter()
    if readout is None:
        base = pattern_generation(pattern, design, settings, progress=progress)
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
    z, _ = closed_loop(res, state, readout.weights, m, z_prev=np.zeros(2), progress=progress,
                       phase='closed loop from rest')
    z = z * s.feedback_scale
    # scored as the task node scores it: the MSE against the target from t = 0 (a phase of
    # its own, so only the windows' verdict says whether it is on the cycle)
    score = task.score(task.signals(0, m, s.dt, pattern).target, z, s.dt, pattern=pattern,
                       threshold=threshold, every=every)
    tail = z[m // 2:]                       # both components: the period of the whole curve
    period_target = limit_cycle_period(pattern)
    period = measured_period(tail, s.dt)
    rel = None if period is None else abs(period - period_target) / period_target
    metrics = {**score, 'duration_s': duration,
               'period_target_s': period_target, 'period_measured_s': period,
               'period_rel_error': rel,
               'period_matches': bool(rel is not None and rel <= PERIOD_TOLERANCE),
               'period_components_s': component_periods(tail, s.dt),
               'training_mse': training_mse}
    keep = slice(0, m, 10)
    t = (np.arange(m) + 0.5) * s.dt
    return TaskResult(name=f'stability:{pattern}', metrics=metrics, settings=settings_used,
                      arrays={'t': t[keep], 'output': z[keep]}, readout=readout,
                      wall_s=time.perf_counter() - t0)


def failure_recovery(design: DesignConfig | None = None, settings: TaskSettings | None = None,
                     sensors: Any = 'all', before: float | None = None,
                     outage: float | None = None, after: float | None = None,
                     threshold: float = 0.05, pattern: str | None = None,
                     progress: ProgressCallback | None = None) -> TaskResult:
    """Pattern generation (default Van der Pol); all feedback and sensor signals are zero for
    ``outage`` s, then restored.  Time to recover: from the end of the outage to the start of
    the first one-period window (tried every 0.5 s) whose phase-aligned NMSE is below
    ``threshold``.  Spans default to the registry's (20 s, 10 s, 40 s).  ``progress``
    (progress.ProgressCallback, default None: quiet) hears where each phase is."""
    task = TASKS['failure_recovery']
    pattern = task.cycle(pattern)
    before, outage, after = (task.span(k) if v is None else v for k, v in
                             (('before', before), ('outage', outage), ('after', after)))
    design = design or DesignConfig()
    s = replace(settings or default_settings('failure_recovery', sensors=sensors,
                                             pattern=pattern), sensors=sensors)
    s.validate()
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=task.n_outputs)
    n = _steps(s.train, s.dt)
    m = _steps(before + outage + after, s.dt)
    # the target over the whole run, as the task node computes it (the limit-cycle
    # integration's steps depend on the span, so a shorter span differs in the last bits)
    target = task.signals(n, m, s.dt, pattern).target
    weights, state, phi = _train(res, target[:n], s, progress=progress)
    fail = np.zeros(m, dtype=bool)
    fail[_steps(before, s.dt):_steps(before + outage, s.dt)] = True
    z, _ = closed_loop(res, state, weights, m, z_prev=_continued(res, weights, phi), fail=fail,
                       progress=progress, phase='closed loop with the outage')
    z = z * s.feedback_scale
    t = (np.arange(m) + 0.5) * s.dt
    metrics = {**task.score(target[n:], z, s.dt, pattern=pattern, threshold=threshold,
                            restored=before + outage),
               'sensors': sensors, 'n_sensors': len(res.sensor_ids), 'outage_s': outage}
    keep = slice(0, m, 5)
    return TaskResult(name=f'failure_recovery:{sensors}', metrics=metrics,
                      settings=_jsonable(asdict(s)),
                      arrays={'t': t[keep], 'output': z[keep], 'fail': fail[keep]},
                      readout=_readout(res, weights, design, 'failure_recovery', s),
                      wall_s=time.perf_counter() - t0)


# a level change of epsilon counts as "large" from this size on
LARGE_EPSILON_CHANGE = 0.1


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
               span: float | None = None, rest_lead: float | None = None,
               progress: ProgressCallback | None = None) -> TaskResult:
    """Quadratic limit cycle whose shape follows epsilon(t), fed to 15 % input creases (as
    W_in tanh(epsilon - 1)); 500 s of training.  Two closed loops, each scored over the
    ``span`` s after the training (default: the registry's, 125 s or 100 s quick; several
    epsilon changes):

    * the trained loop continued from the end of the training (the paper's Fig. 5(b)); its
      MSE over the whole span, and over the first ``settings.closed_loop`` s (the earlier
      10 s figure, in ``mse``/``mse_combined``/``M`` as the ROS task node scores it);
    * from total rest (settled sheet, z = 0) started ``rest_lead`` s before the window (the
      paper's Fig. 5(c)).  Its phase is its own, so it is scored against the solution of the
      modulated target ODE with the best-fitting phase (``modulated_cycle_fit``); the same
      phase-aligned MSE of the continued loop is reported beside it.

    ``progress`` (progress.ProgressCallback, default None: quiet) hears where each phase is."""
    task = TASKS['modulation']
    design = design or DesignConfig()
    s = settings or default_settings('modulation')
    s.validate()
    span = task.span('span') if span is None else span
    rest_lead = task.span('rest_lead') if rest_lead is None else rest_lead
    if not (isinstance(span, (int, float)) and np.isfinite(span) and span > 0):
        raise ParameterError('span', span, '> 0')
    if not (isinstance(rest_lead, (int, float)) and np.isfinite(rest_lead) and rest_lead >= 0):
        raise ParameterError('rest_lead', rest_lead, '>= 0')
    t0 = time.perf_counter()
    res = make_reservoir(design, s, n_outputs=task.n_outputs)
    n, m = _steps(s.train, s.dt), _steps(s.closed_loop, s.dt)
    ms = _steps(span, s.dt)
    mc = max(m, ms)                                  # closed-loop steps after the training
    lead = _steps(min(rest_lead, s.train), s.dt)
    t = (np.arange(n + mc) + 0.5) * s.dt
    # the target up to the end of the first closed_loop s as the ROS task node computes it
    # (bit-identical), then continued from its last state
    target, u = task.signals(n, m, s.dt, extend=mc - m)
    eps_fn = ModulationInput(float(t[-1]))           # epsilon(t) of the signals, for the fits
    eps = eps_fn(t)
    weights, state, phi = _train(res, target, s, u=u, progress=progress)
    z_cl, _ = closed_loop(res, state, weights, mc, z_prev=_continued(res, weights, phi), u=u[n:],
                          progress=progress)
    z_cl = z_cl * s.feedback_scale
    first = task.score(target[n:n + m], z_cl[:m], s.dt)
    per = mse(target[n:n + ms], z_cl[:ms])
    # from total rest, lead s before the window, the same epsilon(t)
    z_rest, _ = closed_loop(res, res.settled_state(), weights, lead + ms, z_prev=np.zeros(2),
                            u=u[n - lead:n + ms], progress=progress,
                            phase='closed loop from rest')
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
    metrics = {**first,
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
