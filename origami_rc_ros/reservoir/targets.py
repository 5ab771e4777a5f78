"""Target signals of the computing tasks (paper section 3, Table 2; corrections in
docs/RESERVOIR.md).

Time is simulated seconds (one model time unit of the limit-cycle ODEs = 1 s).  Every function
takes the sample times ``t`` (the sensor sampling instants, (k + 1/2) dt) and returns an array
(len(t), n_outputs).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from ..errors import OrigamiError
from ..signals import emulation_input

__all__ = [
    'quadratic_limit_cycle', 'van_der_pol', 'lissajous', 'peristaltic', 'PERISTALTIC_PERIOD',
    'emulation_targets', 'quadratic_family', 'quadratic_field',
    'LISSAJOUS_OMEGA', 'limit_cycle_period', 'PATTERNS', 'ModulationInput',
]

# Lissajous x1 = sin(w1 t + pi/2), x2 = sin(w2 t) with w1/w2 = 0.5 (paper) and w2 = 1 rad/s,
# so its period (4 pi = 12.6 s) is on the scale of the Van der Pol cycle (6.7 s) and the
# quadratic cycle (4.4 s) that the same reservoir generates.
LISSAJOUS_OMEGA = (0.5, 1.0)
LISSAJOUS_PHASE = np.pi / 2


def _qlc_rhs(t, x, eps_fn):
    r2 = x[0] * x[0] + x[1] * x[1]
    return [x[0] + x[1] - eps_fn(t) * x[0] * r2, -2.0 * x[0] + x[1] - x[1] * r2]


def _vdp_rhs(t, x, mu):
    return [x[1], -x[0] + mu * (1.0 - x[0] * x[0]) * x[1]]


def _integrate(rhs, x0, t, args, burn_in):
    """Integrates from x0 for burn_in seconds (onto the limit cycle), then samples at t."""
    t = np.asarray(t, dtype=float)
    t0 = float(t[0]) - burn_in
    sol = solve_ivp(rhs, (t0, float(t[-1])), x0, method='RK45', t_eval=t, args=args,
                    rtol=1e-10, atol=1e-12)
    if not sol.success:
        raise OrigamiError(f'target integration failed: {sol.message}')
    return sol.y.T


def quadratic_limit_cycle(t: np.ndarray, epsilon=1.0, burn_in: float = 50.0,
                          x0=(0.5, 0.0)) -> np.ndarray:
    """x1' = x1 + x2 - eps(t) x1 (x1^2 + x2^2), x2' = -2 x1 + x2 - x2 (x1^2 + x2^2).

    ``epsilon``: a number or a function of t (output modulation task).  The integration
    starts at t[0] - burn_in from ``x0`` (continue a trajectory: its last state and the time
    since it)."""
    eps_fn = epsilon if callable(epsilon) else (lambda _t, e=float(epsilon): e)
    return _integrate(_qlc_rhs, [float(x0[0]), float(x0[1])], t, (eps_fn,), burn_in)


@njit(cache=True)
def quadratic_field(a, b, e):
    """The quadratic limit cycle's vector field (x1', x2') at (a, b) with epsilon e (numbers or
    arrays alike)."""
    r2 = a * a + b * b
    return a + b - e * a * r2, -2.0 * a + b - b * r2


@njit(cache=True)
def _quadratic_rk4(x0, h, e0, e_half, out):
    for k in range(x0.shape[0]):
        a, b = x0[k, 0], x0[k, 1]
        out[0, k, 0], out[0, k, 1] = a, b
        for i in range(e0.shape[0] - 1):
            k1a, k1b = quadratic_field(a, b, e0[i])
            k2a, k2b = quadratic_field(a + 0.5 * h * k1a, b + 0.5 * h * k1b, e_half[i])
            k3a, k3b = quadratic_field(a + 0.5 * h * k2a, b + 0.5 * h * k2b, e_half[i])
            k4a, k4b = quadratic_field(a + h * k3a, b + h * k3b, e0[i + 1])
            a = a + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
            b = b + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
            out[i + 1, k, 0], out[i + 1, k, 1] = a, b


def quadratic_family(x0: np.ndarray, t0: float, h: float, n_steps: int, epsilon) -> np.ndarray:
    """Solutions of the quadratic limit-cycle ODE from many initial states at once: classic
    RK4 with step ``h`` from ``x0`` (K, 2) at t0; ``epsilon`` a number or a vectorised
    function of t.  Returns the states at t0 + i h, i = 0..n_steps, shape (n_steps + 1, K, 2).
    (For phase alignment; at h = 0.01 s it agrees with the RK45 targets to ~1e-8.)"""
    ts = t0 + h * np.arange(n_steps + 1)
    if callable(epsilon):
        e0 = np.asarray(epsilon(ts), dtype=float).reshape(-1)
        e_half = np.asarray(epsilon(ts + h / 2), dtype=float).reshape(-1)
    else:
        e0 = e_half = np.full(n_steps + 1, float(epsilon))
    x0 = np.ascontiguousarray(np.asarray(x0, dtype=float).reshape(-1, 2))
    out = np.empty((n_steps + 1, len(x0), 2))
    _quadratic_rk4(x0, float(h), np.ascontiguousarray(e0), np.ascontiguousarray(e_half), out)
    return out


def van_der_pol(t: np.ndarray, mu: float = 1.0, burn_in: float = 50.0) -> np.ndarray:
    """x1' = x2, x2' = -x1 + mu (1 - x1^2) x2 (mu = 1, period about 6.66 s)."""
    return _integrate(_vdp_rhs, [2.0, 0.0], t, (float(mu),), burn_in)


def lissajous(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    w1, w2 = LISSAJOUS_OMEGA
    return np.column_stack([np.sin(w1 * t + LISSAJOUS_PHASE), np.sin(w2 * t)])


# the crawler's gait (paper section 5): harmonics a quarter period apart, z1 = sin(w t),
# z2 = sin(w t + pi/2); 4 s period
PERISTALTIC_PERIOD = 4.0


def peristaltic(t: np.ndarray) -> np.ndarray:
    w = 2 * np.pi / PERISTALTIC_PERIOD
    t = np.asarray(t, dtype=float)
    return np.column_stack([np.sin(w * t), np.sin(w * t + np.pi / 2)])


PATTERNS = {'quadratic': quadratic_limit_cycle, 'van_der_pol': van_der_pol, 'lissajous': lissajous,
            'peristaltic': peristaltic}


def limit_cycle_period(name: str) -> float:
    """Period [s] of a pattern, measured from its own target (zero up-crossings of x2)."""
    if name == 'lissajous':
        return 2 * np.pi / min(LISSAJOUS_OMEGA)
    if name == 'peristaltic':
        return PERISTALTIC_PERIOD
    t = np.arange(0.0, 100.0, 1e-3)
    x2 = PATTERNS[name](t)[:, 1]
    up = np.flatnonzero((x2[:-1] < 0) & (x2[1:] >= 0))
    return float(np.mean(np.diff(t[up])))


def emulation_targets(steps: int, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Input u and the three emulation targets (Table 2, discrete at step dt), for steps k.

    u(k) = u(t_k) with t_k = (k + 1/2) dt, the sample time of step k.
    z1: 2nd-order system  z1(k+1) = 0.4 z1(k) + 0.4 z1(k) z1(k-1) + 0.6 u(k)^3 + 0.1
    z2: 10th-order (NARMA) z2(k+1) = 0.3 z2(k) + 0.05 z2(k) sum_{i=0}^{9} z2(k-i)
                                     + 1.5 u(k-9) u(k) + 0.1
    z3: Volterra series, the continuous double integral
            z3(t) = 100 int_0^T int_0^T h(t1, t2) u(t - t1) u(t - t2) dt1 dt2
        discretised as the double sum times dt^2:
            z3(k+1) = 100 dt^2 sum_{t1,t2=0}^{T} h(t1,t2) u(k-t1) u(k-t2),
        h = exp(-(t1 dt - mu)^2/(2 s^2) - (t2 dt - mu)^2/(2 s^2)), mu = 0.1 s, s = 0.05 s,
        window T dt = 0.2 s (Hauser et al. 2011); h is separable, so z3 = 100 (dt g * u)^2.
        (Table 2 prints the bare sum, whose size then grows as 1/dt^2: std 2.9e3 at 1 ms;
        with dt^2 the std is 2.9e-3, independent of the step.)
    Returns (u (steps,), z (steps, 3)).
    """
    t = (np.arange(steps) + 0.5) * dt
    u = emulation_input(t)
    z = np.zeros((steps, 3))
    z1 = np.zeros(steps + 1)
    z2 = np.zeros(steps + 1)
    for k in range(steps):
        z1[k + 1] = (0.4 * z1[k] + 0.4 * z1[k] * (z1[k - 1] if k >= 1 else 0.0)
                     + 0.6 * u[k] ** 3 + 0.1)
        hist = z2[max(0, k - 9):k + 1].sum()
        z2[k + 1] = (0.3 * z2[k] + 0.05 * z2[k] * hist
                     + 1.5 * (u[k - 9] if k >= 9 else 0.0) * u[k] + 0.1)
    window = int(round(0.2 / dt))
    tau = np.arange(window + 1) * dt
    g = np.exp(-(tau - 0.1) ** 2 / (2 * 0.05 ** 2))
    conv = dt * np.convolve(u, g)[:steps]     # dt sum_tau g(tau) u(k - tau) ~ int g u
    z[:, 0] = z1[1:]
    z[:, 1] = z2[1:]
    z[:, 2] = 100.0 * conv ** 2
    return u, z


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
