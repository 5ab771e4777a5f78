"""How a task's outputs are scored: the paper's closed-loop MSE, the emulation's MSE and NMSE
over the test span, and the phase-aligned figures of the stability and failure scenarios.

Pure functions of target and output arrays, shared by the in-process tasks
(``reservoir.tasks``, ``crawler.gait``) and the ROS task node, so both score alike.  Nothing
here imports ROS.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .readout import combined_mse, mse
from .targets import PATTERNS, limit_cycle_period

__all__ = ['CycleTemplate', 'PERIOD_TOLERANCE', 'closed_loop_score', 'component_periods',
           'emulation_score', 'measured_period', 'recovery_score', 'recovery_time',
           'stability_score', 'stability_windows']


# the measured period of a closed loop "matches" the target's within this relative error
PERIOD_TOLERANCE = 0.02


def _steps(seconds: float, dt: float) -> int:
    return int(round(seconds / dt))


def closed_loop_score(target: np.ndarray, z: np.ndarray) -> dict[str, Any]:
    """The paper's figure: per-output MSE over the M scored samples, and their mean."""
    per = mse(target, z)
    return {'mse': per.tolist(), 'mse_combined': combined_mse(per), 'M': len(z)}


def emulation_score(target: np.ndarray, z: np.ndarray) -> dict[str, Any]:
    """Emulation (Table 2): MSE per target over the test span, and NMSE = MSE / the target's
    variance over the same span."""
    per = mse(target, z)
    return {'mse': per.tolist(), 'nmse': (per / target.var(axis=0)).tolist(),
            'mse_combined': combined_mse(per), 'M': len(z)}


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


def stability_score(z: np.ndarray, pattern: str, dt: float, every: float = 10.0,
                    threshold: float = 0.05) -> dict[str, Any]:
    """The stability scenario's verdict on a closed loop from total rest (stability_windows):
    pass, the start of the window from which on it stays on the cycle, every window."""
    rows, recovered, passed = stability_windows(z, pattern, dt, every, threshold)
    return {'pattern': pattern, 'pass': passed, 'recovered': passed,
            'recovered_by_s': recovered, 'every_s': every, 'threshold_nmse': threshold,
            'windows': rows}


def recovery_score(z: np.ndarray, pattern: str, dt: float, restored: float,
                   threshold: float = 0.05) -> dict[str, Any]:
    """The failure scenario's verdict (recovery_time): recovered, and how long it took after
    the signals were restored at ``restored`` s into ``z``."""
    rec = recovery_time(z, pattern, dt, restored, threshold)
    return {'pattern': pattern, 'recovered': rec is not None, 'recovery_time_s': rec,
            'threshold_nmse': threshold}
