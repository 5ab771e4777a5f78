"""Information processing capacity (IPC) of the origami reservoir, after Dambre, Verstraeten,
Schrauwen & Massar (2012), "Information processing capacity of dynamical systems", Sci. Rep. 2:514.

The sheet is driven through its input creases (the emulation task's layout: 15 % input creases,
no feedback) by an i.i.d. input u_k uniform in [-1, 1], each sample held for ``hold`` seconds.
The states x_k are the sensor fold angles in the last time step dt (1 ms) of the hold of u_k (one
per input sample).  For a target z_k the capacity is

    C[z] = 1 - min_{w, b} <(z_k - w.x_k - b)^2> / <z_k^2>,

the fraction of z that the best linear readout with a bias reproduces (0 <= C <= 1).  The
targets are the products of normalised Legendre polynomials of delayed inputs,
``z_k = prod_i sqrt(2 d_i + 1) P_{d_i}(u_{k - tau_i})`` with distinct delays tau_i; their total
degree is sum_i d_i.  They are orthonormal for i.i.d. uniform inputs, and for a system with N
linearly independent states the capacities of all of them sum to at most N (Dambre's theorem;
to exactly N for a system with fading memory).

Finite data: with T samples a target independent of the states still gets C ~ chi^2(r + 1) / T
(r = rank of the centred states; weights and bias), so the many small estimates would add up to
fake capacity.  As in Dambre et al., every estimate below a threshold is set to 0.  The
threshold used is the larger of ``threshold_factor * chi2.isf(p_value, r + 1) / T`` (defaults
2 and 1e-4) and the largest capacity of ``shuffles`` targets made by shuffling P1(u) in time.
The factor (Dambre et al.'s reference code has the same "orth_factor", 2 for long data sets) is
needed because a product of Legendre polynomials is uncorrelated with, but not independent of,
states that are nonlinear functions of the same inputs: its null estimates spread wider than
chi^2 (on a tanh echo state network, whose even-degree capacities are exactly 0, the largest of
2380 degree-4 estimates was 1.5 times the chi^2 1e-4 quantile; shuffled targets do not show
this).  Above the threshold an estimate is counted minus its expected null part,
``(C - q) / (1 - q)`` with q = (r + 1) / T (the adjusted R^2; ``bias_correction``), so that the
hundreds of kept estimates do not add their bias up either.

The search runs per degree over the oldest delay m of the product (a "layer" holds every
product of that degree whose oldest delay is m) and stops a degree after ``patience``
consecutive layers without capacity above the threshold, or at ``max_delay`` (then the
degree is flagged as truncated).  Nothing here imports ROS.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Iterator

import numpy as np

from ..config import DesignConfig
from ..physics.errors import ParameterError
from .tasks import _jsonable, make_reservoir
from .registry import default_settings

__all__ = ['CapacitySettings', 'CapacityResult', 'StateBasis', 'legendre', 'monomials',
           'layer', 'target', 'describe', 'null_capacities', 'information_processing_capacity',
           'drive_sheet', 'measure_capacity', 'DEFAULT_MAX_DELAY']

Term = tuple[int, int]            # (delay, Legendre degree)
Function = tuple[Term, ...]       # a product, terms ordered by delay

# oldest delay searched per degree (1, 2, 3, ...): the number of products of degree d whose
# oldest delay is at most m grows like m^d / d!, so higher degrees get shorter windows
DEFAULT_MAX_DELAY: tuple[int, ...] = (400, 100, 40, 20, 12, 8, 6, 5)


@dataclass(frozen=True)
class CapacitySettings:
    """How the sheet is driven and how the capacities are estimated (defaults:
    docs/RESERVOIR.md)."""

    hold: float = 0.01             # s each input sample is held (10 steps of 1 ms)
    samples: int = 20000           # input samples used for the estimate (after the washout)
    washout: int = 500             # input samples discarded at the start (>= every max delay)
    max_degree: int = 5            # highest total degree of the products
    max_delay: tuple[int, ...] = ()   # oldest delay per degree (empty: DEFAULT_MAX_DELAY)
    patience: int = 5              # zero layers in a row that end a degree's search
    p_value: float = 1e-4          # chi^2 threshold: P(null capacity > threshold)
    threshold_factor: float = 2.0  # times the chi^2 value (Dambre's orth_factor; see the docs)
    shuffles: int = 200            # shuffled P1(u) targets for the empirical threshold
    # count (C - q) / (1 - q), q = (rank + 1) / T, above the threshold
    bias_correction: bool = True
    state_noise: float = 1e-5      # uniform noise [-a, a] added to the states [rad] (as the tasks)
    input_fraction: float = 0.15   # of the N creases, as the emulation task
    w_in: float = 0.5              # rad, input weight scale (the tasks' default)
    sensors: Any = 'all'           # 'all', 'actuated', a fraction or crease ids
    seed: int = 0                  # crease layout and input weights (the emulation task's)
    input_seed: int = 1            # the i.i.d. input sequence
    noise_seed: int = 2            # state noise and shuffles
    chunk: int = 2000              # input samples simulated per call (bounds the memory)

    def delays(self) -> tuple[int, ...]:
        """Oldest delay searched for degree 1..max_degree."""
        base = tuple(self.max_delay) if self.max_delay else DEFAULT_MAX_DELAY
        out = list(base[:self.max_degree])
        while len(out) < self.max_degree:
            out.append(out[-1] if out else 0)
        return tuple(min(int(d), self.washout) for d in out)

    def validate(self, dt: float | None = None) -> None:
        def integer(name: str, lo: int, hi: int | None = None) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo \
                    or (hi is not None and v > hi):
                raise ParameterError(name, v,
                                     f'an integer in [{lo}, {hi if hi is not None else "inf"}]')

        if not (isinstance(self.hold, (int, float)) and math.isfinite(self.hold)
                and self.hold > 0):
            raise ParameterError('hold', self.hold, '> 0 s (a whole number of time steps)')
        if dt is not None:
            steps = self.hold / dt
            if steps < 1 - 1e-9 or abs(steps - round(steps)) > 1e-6:
                raise ParameterError('hold', self.hold, f'a whole number >= 1 of time steps '
                                     f'dt = {dt:g} s')
        integer('samples', 100)
        integer('washout', 0)
        integer('max_degree', 1, 8)
        integer('patience', 1)
        integer('shuffles', 0, 100000)
        integer('chunk', 1)
        integer('seed', 0)
        integer('input_seed', 0)
        integer('noise_seed', 0)
        for d in self.max_delay:
            if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
                raise ParameterError('max_delay', list(self.max_delay),
                                     'integers >= 0 (oldest delay per degree, in samples)')
        if self.max_delay and max(self.max_delay[:self.max_degree]) > self.washout:
            raise ParameterError('max_delay', list(self.max_delay),
                                 f'<= washout ({self.washout} samples: the delayed inputs of '
                                 'the first evaluated sample must exist)')
        if not (isinstance(self.p_value, (int, float)) and 0 < self.p_value < 1):
            raise ParameterError('p_value', self.p_value, '(0, 1)')
        if not (isinstance(self.threshold_factor, (int, float))
                and math.isfinite(self.threshold_factor)
                and self.threshold_factor >= 1):
            raise ParameterError('threshold_factor', self.threshold_factor, '>= 1')
        if not (isinstance(self.state_noise, (int, float)) and math.isfinite(self.state_noise)
                and self.state_noise >= 0):
            raise ParameterError('state_noise', self.state_noise, '>= 0 rad')
        if not (isinstance(self.input_fraction, (int, float)) and 0 < self.input_fraction <= 1):
            raise ParameterError('input_fraction', self.input_fraction,
                                 '(0, 1] (the sheet needs input creases)')


@dataclass
class CapacityResult:
    """Capacities per product, per delay and degree, and the totals against N_s."""

    n_states: int                              # N_s (sensor creases used as states)
    rank: int                                  # rank of the centred states (<= N_s)
    samples: int                               # T
    threshold: float                           # used: max(chi2, shuffled)
    threshold_chi2: float
    threshold_shuffled: float
    shuffled_mean: float                       # mean null capacity (~ (rank + 1) / T)
    per_degree: dict[int, float]               # thresholded sum per degree
    per_degree_raw: dict[int, float]           # sum of every estimate, no threshold
    evaluated: dict[int, int]                  # products evaluated per degree
    kept: dict[int, int]                       # products above the threshold per degree
    searched_delay: dict[int, int]             # oldest delay searched per degree
    # stopped at max_delay with capacity in the last layers
    truncated: dict[int, bool]
    by_delay: dict[int, np.ndarray]            # degree -> thresholded capacity per oldest delay
    # degree 1: capacity of P1(u_{k - tau}) per delay tau
    memory: np.ndarray
    functions: list[tuple[Function, float]]    # every product above the threshold
    settings: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def total(self) -> float:
        return float(sum(self.per_degree.values()))

    @property
    def linear(self) -> float:
        return float(self.per_degree.get(1, 0.0))

    @property
    def nonlinear(self) -> float:
        return float(sum(v for d, v in self.per_degree.items() if d > 1))

    def summary(self) -> dict[str, Any]:
        """Everything as plain JSON types (the top products by capacity, every degree)."""
        top = sorted(self.functions, key=lambda fc: -fc[1])
        return {
            'n_states': self.n_states, 'rank': self.rank, 'samples': self.samples,
            'total': self.total, 'total_over_n_states': self.total / self.n_states,
            'linear': self.linear, 'nonlinear': self.nonlinear,
            'linear_fraction': self.linear / self.total if self.total > 0 else None,
            'threshold': {'used': self.threshold, 'chi2': self.threshold_chi2,
                          'shuffled_max': self.threshold_shuffled,
                          'shuffled_mean': self.shuffled_mean},
            'per_degree': {str(d): v for d, v in self.per_degree.items()},
            'per_degree_raw_unthresholded': {str(d): v for d, v in self.per_degree_raw.items()},
            'evaluated': {str(d): v for d, v in self.evaluated.items()},
            'kept': {str(d): v for d, v in self.kept.items()},
            'searched_delay': {str(d): v for d, v in self.searched_delay.items()},
            'truncated': {str(d): v for d, v in self.truncated.items()},
            'memory_per_delay': self.memory.tolist(),
            'by_delay': {str(d): v.tolist() for d, v in self.by_delay.items()},
            'top_functions': [{'function': describe(f), 'terms': [list(t) for t in f],
                               'capacity': c} for f, c in top[:40]],
            'settings': self.settings, 'info': self.info,
        }


# ----------------------------------------------------------------------------- basis functions

def legendre(degree: int, x: np.ndarray) -> np.ndarray:
    """sqrt(2 d + 1) P_d(x): orthonormal for x uniform in [-1, 1] (<P_d P_e> = delta_de)."""
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 0:
        raise ParameterError('degree', degree, 'an integer >= 0')
    x = np.asarray(x, dtype=float)
    prev, cur = np.ones_like(x), x.copy()
    if degree == 0:
        return prev
    for n in range(1, degree):
        prev, cur = cur, ((2 * n + 1) * x * cur - n * prev) / (n + 1)
    return math.sqrt(2 * degree + 1) * cur


def monomials(degree: int, n_delays: int, start: int = 0) -> Iterator[Function]:
    """Every product of total ``degree`` over distinct delays in [start, n_delays)."""
    if degree == 0:
        yield ()
        return
    for d in range(start, n_delays):
        for p in range(1, degree + 1):
            for rest in monomials(degree - p, n_delays, d + 1):
                yield ((d, p),) + rest


def layer(degree: int, oldest: int) -> Iterator[Function]:
    """Every product of total ``degree`` whose oldest delay is ``oldest``."""
    for p in range(1, degree + 1):
        for rest in monomials(degree - p, oldest):
            yield rest + ((oldest, p),)


def describe(function: Function) -> str:
    """'P1(u[k-3]) P2(u[k-5])'."""
    return ' '.join(f"P{p}(u[k{'-' + str(d) if d else ''}])" for d, p in function)


def target(function: Function, poly: dict[int, np.ndarray], start: int, length: int) -> np.ndarray:
    """z_k for k = start .. start + length - 1, from ``poly[p]`` = legendre(p, u) of the whole
    input."""
    z = np.ones(length)
    for d, p in function:
        z = z * poly[p][start - d:start - d + length]
    return z


# ----------------------------------------------------------------------------- estimator

class StateBasis:
    """Orthonormal basis of the centred states: C[z] = 1 - min MSE / <z^2> with a bias, for many
    targets at once."""

    def __init__(self, states: np.ndarray, rcond: float | None = None) -> None:
        x = np.asarray(states, dtype=float)
        if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 1 or not np.all(np.isfinite(x)):
            raise ParameterError('states', getattr(x, 'shape', None),
                                 'a finite (T, N_s) array with T >= 2, N_s >= 1')
        self.samples, self.n_states = x.shape
        xc = x - x.mean(axis=0)
        scale = xc.std(axis=0)
        xc = xc[:, scale > 0] / scale[scale > 0]          # constant states carry nothing
        if xc.shape[1] == 0:
            self.u = np.zeros((self.samples, 0))
        else:
            u, s, _ = np.linalg.svd(xc, full_matrices=False)
            tol = (rcond if rcond is not None else max(xc.shape) * np.finfo(float).eps) * s[0]
            self.u = np.ascontiguousarray(u[:, s > tol])
        self.rank = self.u.shape[1]

    def capacities(self, z: np.ndarray) -> np.ndarray:
        """C per column of z (T, K) or for one target (T,)."""
        z = np.asarray(z, dtype=float)
        one = z.ndim == 1
        z = z[:, None] if one else z
        if z.shape[0] != self.samples:
            raise ParameterError('target', z.shape, f'({self.samples}, K) rows like the states')
        mean = z.mean(axis=0)
        zc = z - mean
        proj = self.u.T @ zc
        energy = np.sum(z * z, axis=0)
        # best bias: T mean^2, best weights: the projection of the centred target
        c = ((self.samples * mean ** 2 + np.sum(proj * proj, axis=0))
             / np.where(energy > 0, energy, 1.0))
        c = np.clip(np.where(energy > 0, c, 0.0), 0.0, 1.0)
        return c[0] if one else c

    def chi2_threshold(self, p_value: float) -> float:
        """Capacity a target independent of the states exceeds with probability p_value:
        T C ~ chi^2(rank + 1) (weights and bias)."""
        from scipy.stats import chi2
        return float(chi2.isf(p_value, self.rank + 1) / self.samples)


def null_capacities(basis: StateBasis, n: int, rng: np.random.Generator,
                    u: np.ndarray | None = None) -> np.ndarray:
    """Capacities of ``n`` targets independent of the states: P1(u) shuffled in time (u given)
    or fresh uniform draws."""
    out = np.empty(n)
    for i0 in range(0, n, 256):
        k = min(256, n - i0)
        if u is None:
            z = legendre(1, rng.uniform(-1, 1, (basis.samples, k)))
        else:
            z = np.stack([legendre(1, rng.permutation(u)) for _ in range(k)], axis=1)
        out[i0:i0 + k] = basis.capacities(z)
    return out


def information_processing_capacity(states: np.ndarray, u: np.ndarray, washout: int,
                                    settings: CapacitySettings | None = None,
                                    rng: np.random.Generator | None = None) -> CapacityResult:
    """IPC of states (washout + T, N_s) driven by u (washout + T,) i.i.d. uniform in [-1, 1];
    state row k is the response to u[0..k].  Rows from ``washout`` on are evaluated."""
    s = settings or CapacitySettings()
    states = np.asarray(states, dtype=float)
    u = np.asarray(u, dtype=float).ravel()
    if states.ndim != 2 or len(states) != len(u):
        raise ParameterError('states', states.shape, f'(len(u), N_s) = ({len(u)}, N_s)')
    if not np.all(np.abs(u) <= 1.0):
        raise ParameterError('u', 'outside [-1, 1]', 'inputs in [-1, 1] (Legendre basis)')
    if isinstance(washout, bool) or not isinstance(washout, (int, np.integer)) \
            or not 0 <= washout < len(u) - 1:
        raise ParameterError('washout', washout, f'an integer in [0, {len(u) - 2}]')
    s = replace(s, washout=int(washout), samples=len(u) - int(washout))
    s.validate()
    rng = rng or np.random.default_rng(s.noise_seed)
    t0 = time.perf_counter()
    length = len(u) - washout
    basis = StateBasis(states[washout:])
    poly = {p: legendre(p, u) for p in range(1, s.max_degree + 1)}
    null = null_capacities(basis, s.shuffles, rng, u[washout:]) if s.shuffles else np.zeros(0)
    thr_chi2 = s.threshold_factor * basis.chi2_threshold(s.p_value)
    thr_shuf = float(null.max()) if len(null) else 0.0
    thr = max(thr_chi2, thr_shuf)
    q = (basis.rank + 1) / length          # expected estimate of a null target
    per, raw, evaluated, kept, searched, truncated, by_delay = {}, {}, {}, {}, {}, {}, {}
    functions: list[tuple[Function, float]] = []
    for degree, cap in zip(range(1, s.max_degree + 1), s.delays()):
        total = raw_total = 0.0
        n_eval = n_kept = zero_run = 0
        layers: list[float] = []
        oldest = -1
        for oldest in range(cap + 1):
            funcs = list(layer(degree, oldest))
            c = np.empty(len(funcs))
            for i0 in range(0, len(funcs), 256):
                block = funcs[i0:i0 + 256]
                z = np.stack([target(f, poly, washout, length) for f in block], axis=1)
                c[i0:i0 + len(block)] = basis.capacities(z)
            keep = c >= thr
            value = (c - q) / (1.0 - q) if s.bias_correction else c
            layer_total = float(value[keep].sum())
            functions.extend((f, float(v)) for f, v, k in zip(funcs, value, keep) if k)
            layers.append(layer_total)
            total += layer_total
            raw_total += float(c.sum())
            n_eval += len(funcs)
            n_kept += int(keep.sum())
            zero_run = zero_run + 1 if layer_total == 0.0 else 0
            if zero_run >= s.patience:
                break
        (per[degree], raw[degree], evaluated[degree],
         kept[degree]) = total, raw_total, n_eval, n_kept
        searched[degree] = oldest
        truncated[degree] = bool(zero_run < s.patience)
        by_delay[degree] = np.array(layers)
    memory = by_delay.get(1, np.zeros(0))
    return CapacityResult(
        n_states=states.shape[1], rank=basis.rank, samples=length, threshold=thr,
        threshold_chi2=thr_chi2, threshold_shuffled=thr_shuf,
        shuffled_mean=float(null.mean()) if len(null) else float('nan'),
        per_degree=per, per_degree_raw=raw, evaluated=evaluated, kept=kept,
        searched_delay=searched, truncated=truncated, by_delay=by_delay, memory=memory,
        functions=functions, settings=_jsonable(asdict(s)),
        info={'estimate_wall_s': time.perf_counter() - t0})


# ----------------------------------------------------------------------------- the sheet

def drive_sheet(design: DesignConfig,
                settings: CapacitySettings) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Drives the sheet from its settled state with i.i.d. uniform input samples held for
    ``hold`` s on the input creases.  Returns (states (washout + samples, N_s): the sensor fold
    angles in the last step of each hold, with the state noise added; u; info)."""
    s = settings
    dt = float(design.simulation.dt)
    s.validate(dt)
    hold = int(round(s.hold / dt))
    task = replace(default_settings('emulation'), dt=dt, input_fraction=s.input_fraction,
                   feedback_fraction=0.0, w_in=s.w_in, sensors=s.sensors, seed=s.seed)
    t0 = time.perf_counter()
    res = make_reservoir(design, task, n_outputs=1)
    state = res.settled_state()
    t_settle = time.perf_counter() - t0
    n = s.washout + s.samples
    u = np.random.default_rng(s.input_seed).uniform(-1.0, 1.0, n)
    states = np.empty((n, len(res.sensor_ids)))
    t1 = time.perf_counter()
    for k0 in range(0, n, s.chunk):
        k1 = min(n, k0 + s.chunk)
        phi = res.teacher_forced(state, None, (k1 - k0) * hold, u=np.repeat(u[k0:k1], hold))
        states[k0:k1] = phi[hold - 1::hold]
    t_run = time.perf_counter() - t1
    # how many directions of the clean states stand out of a noise floor: principal components
    # whose std exceeds that of uniform noise [-a, a] (a / sqrt 3)
    clean = states[s.washout:] - states[s.washout:].mean(axis=0)
    pc_std = np.linalg.svd(clean, compute_uv=False) / math.sqrt(len(clean))
    above = {f'{a:g}': int(np.sum(pc_std > a / math.sqrt(3))) for a in (1e-5, 1e-4, 1e-3)}
    if s.state_noise > 0:
        states += np.random.default_rng(s.noise_seed + 1).uniform(-s.state_noise, s.state_noise,
                                                                  states.shape)
    sim_s = n * hold * dt
    info = {'hold_steps': hold, 'dt': dt, 'simulated_s': sim_s, 'settle_wall_s': t_settle,
            'simulate_wall_s': t_run, 'real_time_factor': sim_s / t_run if t_run > 0 else None,
            'n_creases': res.model.n_creases, 'n_inputs': len(res.input_ids),
            'input_ids': res.input_ids.tolist(), 'n_sensors': len(res.sensor_ids),
            'boundary': design.boundary.preset, 'gravity': design.materials.gravity,
            'fold_std_median_rad': float(np.median(states[s.washout:].std(axis=0))),
            'principal_components_above_noise': above}
    return states, u, info


def measure_capacity(design: DesignConfig | None = None,
                     settings: CapacitySettings | None = None) -> CapacityResult:
    """Drives the sheet (``drive_sheet``) and estimates its IPC."""
    design = design or DesignConfig()
    s = settings or CapacitySettings()
    t0 = time.perf_counter()
    states, u, info = drive_sheet(design, s)
    result = information_processing_capacity(states, u, s.washout, s)
    result.info.update(info)
    result.info['wall_s'] = time.perf_counter() - t0
    result.settings = _jsonable(asdict(s))
    result.info['design'] = design.to_dict()
    return result
