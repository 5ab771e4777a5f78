"""Time integration: a fixed-step second-order scheme and an adaptive RK45 reference.

Fixed step (default, ``dt = 1 ms`` as in the paper): drift-kick-drift position Verlet.  One
force evaluation per step at the half-step position; damping at the midpoint velocity
predicted from the previous step's acceleration.  Symplectic without damping, second order
with it.  Actuation held for a step acts at its midpoint, and the sensors are
sampled there too (fold angles at the half-step position come free with the force pass):
sample k is phi(t = (k + 1/2) dt) under command k.

Adaptive reference: scipy ``solve_ivp`` RK45 (Dormand-Prince, like MATLAB's ode45) on the
free coordinates.

A run stops with :class:`SimulationDiverged` (naming the step, the time and the cause) when
a coordinate becomes NaN/Inf, a bar strain exceeds ``strain_limit`` or a fold angle comes
within ``wrap_margin`` of 0 or 2 pi (facets passing through each other).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import kernels
from .errors import ParameterError, SimulationDiverged
from .model import Model

__all__ = ['State', 'Trajectory', 'FixedStepIntegrator', 'simulate_adaptive', 'rest_state',
           'kinetic_energy', 'forces', 'support_reactions', 'crease_angles', 'divergence_cause',
           'DEFAULT_STRAIN_LIMIT', 'DEFAULT_WRAP_MARGIN']

DEFAULT_STRAIN_LIMIT = 0.5
DEFAULT_WRAP_MARGIN = 0.02


@dataclass
class State:
    """Nodal positions x (n, 3) [m], velocities v (n, 3) [m/s], time t [s], step count and
    the last step's acceleration acc (n, 3) [m/s^2] (the damping predictor; None before the
    first step, then zeros).  The integrators advance these in place."""

    x: np.ndarray
    v: np.ndarray
    t: float = 0.0
    step: int = 0
    acc: np.ndarray | None = None     # last step's acceleration (damping predictor)

    def copy(self) -> State:
        return State(self.x.copy(), self.v.copy(), self.t, self.step,
                     None if self.acc is None else self.acc.copy())


@dataclass
class Trajectory:
    """Recorded run: times, sensor fold angles and rates, optional positions."""

    t: np.ndarray                         # (n_steps,) sample times, mid-step: (k + 1/2) dt
    sensor_ids: np.ndarray                # crease/hinge ids of the columns
    phi: np.ndarray                       # (n_steps, n_sensors) [rad]
    phi_rate: np.ndarray | None           # (n_steps, n_sensors) [rad/s]
    x_t: np.ndarray | None = None         # times of the position snapshots
    x: np.ndarray | None = None           # (n_snap, n_nodes, 3)
    meta: dict = field(default_factory=dict)


def rest_state(model: Model) -> State:
    return State(model.sheet.nodes.copy(), np.zeros_like(model.sheet.nodes))


def kinetic_energy(model: Model, v: np.ndarray) -> float:
    return float(0.5 * np.sum(model.mass[:, None] * v * v))


def forces(model: Model, x: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
    """Total force (n, 3) at (x, v) by the compiled kernels (no damping when v is None)."""
    x = np.ascontiguousarray(x, dtype=float)
    f = np.empty_like(x)
    phi = np.empty(len(model.hinge_k))
    vd = x if v is None else np.ascontiguousarray(v, dtype=float)
    node_damping = v is not None and model.damping_mode == 1
    ks_sum = np.empty(model.n_nodes if node_damping else 0)
    kernels.element_forces(x, vd, v is not None and not node_damping, model.mass, model.gravity,
                           model.bar_nodes, model.bar_l0, model.bar_ea, model.bar_mass,
                           model.materials.zeta, model.hinge_nodes, model.hinge_k,
                           model.rest_angles, model.energy_consistent, f, phi, phi, False, ks_sum)
    if node_damping:
        kernels.add_node_damping(vd, f, model.mass, model.materials.zeta, model.nbr_ptr,
                                 model.nbr_idx, ks_sum)
    return f


def support_reactions(model: Model, x: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
    """Reactions [N] of the push-only supports (the table's z) at (x, v), one per entry of
    ``model.push_dofs``: the force the support exerts to hold its coordinate (negative = it
    would have to pull, the node lifts off).  Static: v None."""
    return -forces(model, x, v).ravel()[model.push_dofs]


def crease_angles(model: Model, x: np.ndarray, v: np.ndarray | None = None,
                  creases: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Fold angles [rad] (and, given v, rates [rad/s]) of the sensor creases at state (x, v)."""
    ids = model.crease_ids(np.arange(model.n_creases) if creases is None else creases, 'creases')
    x = np.ascontiguousarray(x, dtype=float)
    phi = np.empty(len(ids))
    rate = np.empty(len(ids))
    vv = x if v is None else np.ascontiguousarray(v, dtype=float)
    kernels.hinge_angles_rates(x, vv, model.hinge_nodes, ids, phi, rate, v is not None)
    return phi, (rate if v is not None else None)


def _check_dt(dt: float) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not np.isfinite(dt) or dt <= 0:
        raise ParameterError('dt', dt, '> 0 s (finite)')
    return float(dt)


def _check_state(model: Model, state: State) -> None:
    for name, arr in (('state.x', state.x), ('state.v', state.v)):
        if arr.shape != (model.n_nodes, 3):
            raise ParameterError(name, arr.shape, f'shape ({model.n_nodes}, 3)')
        if not np.all(np.isfinite(arr)):
            raise ParameterError(name, 'contains NaN/Inf', 'finite values')


def divergence_cause(model: Model, state: State, status: int, strain_limit: float,
                     wrap_margin: float) -> str:
    """Human-readable cause of a kernel status code, naming the bar or hinge at fault."""
    if status == kernels.STATUS_NONFINITE:
        return 'non-finite (NaN or Inf) position or velocity'
    if status == kernels.STATUS_LIFTOFF:
        r = support_reactions(model, state.x, state.v)
        k = int(np.argmin(r))
        node = int(model.push_dofs[k]) // 3
        # the step saw a negative reaction at its midpoint; at its end (this state) the
        # smallest one may have recovered, so it is reported as 'now'
        return (f'a node lifts off its push-only support (the table): a reaction became '
                f'negative during the step (now smallest at node {node}, {r[k]:+.4f} N): the '
                'sheet pulls it up and the table model does not hold there')
    bi, bj = model.bar_nodes[:, 0], model.bar_nodes[:, 1]
    strain = np.linalg.norm(state.x[bi] - state.x[bj], axis=1) / model.bar_l0 - 1.0
    if status == kernels.STATUS_STRAIN:
        b = int(np.argmax(np.abs(strain)))
        return (f'bar {b} (nodes {int(bi[b])}-{int(bj[b])}) strain {strain[b]:+.3f} '
                f'exceeds the limit +-{strain_limit}')
    phi = kernels.hinge_gradients_numpy(state.x, model.hinge_nodes)[0]
    h = int(np.argmin(np.minimum(phi, 2 * np.pi - phi)))
    kind = 'crease' if h < model.n_creases else 'facet hinge'
    return (f'{kind} {h} fold angle {phi[h]:.4f} rad within {wrap_margin} rad of 0/2pi '
            '(facets passing through each other)')


class FixedStepIntegrator:
    """Fixed-step DKD integrator with reusable work buffers.

    ``dt`` is the sample (control) period: actuation is held and the sensors are sampled once
    per sample.  ``substeps`` (odd) DKD steps of dt/substeps make one sample, for stiff
    designs whose highest natural frequency the step would not resolve
    (:func:`~origami_rc_ros.physics.analysis.choose_substeps`); the sensors are read at the
    midpoint of the middle sub-step, which is the midpoint of the sample.
    ``backend='numba'`` (default) runs the compiled kernels; ``'numpy'`` runs the same scheme
    on the numpy reference forces (slow, for checking the compiled path).

    The integrator holds no trajectory state: :meth:`step` and :meth:`run` advance the
    :class:`State` they are given (its x, v, acc, t and step, in place).  Public attributes:

    * ``model``, ``dt`` (sample period [s]), ``substeps``, ``backend``, ``strain_limit``,
      ``wrap_margin``: as constructed;
    * ``args``: the model's arrays as the kernels read them
      (:class:`~.kernels.ModelArrays`, built once here; shares the model's arrays);
    * ``work``: the compiled step's scratch (:class:`~.kernels.StepWork`, allocated once);
    * ``phi`` (n_hinges,), ``phi_rate`` (n_creases,): the fold angles and the crease rates
      sampled in the middle of the last :meth:`step` (not updated by :meth:`run`).
    """

    def __init__(self, model: Model, dt: float = 1e-3, backend: str = 'numba',
                 strain_limit: float = DEFAULT_STRAIN_LIMIT,
                 wrap_margin: float = DEFAULT_WRAP_MARGIN, substeps: int = 1) -> None:
        if backend not in ('numba', 'numpy'):
            raise ParameterError('backend', backend, "'numba' or 'numpy'")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
                or substeps < 1 or substeps % 2 == 0:
            raise ParameterError('simulation.substeps', substeps, 'an odd integer >= 1')
        if not np.isfinite(strain_limit) or strain_limit <= 0:
            raise ParameterError('strain_limit', strain_limit, '> 0')
        if not np.isfinite(wrap_margin) or not 0 <= wrap_margin < np.pi:
            raise ParameterError('wrap_margin', wrap_margin, '[0, pi) rad')
        self.model = model
        self.dt = _check_dt(dt)
        self.backend = backend
        self.strain_limit = float(strain_limit)
        self.wrap_margin = float(wrap_margin)
        self.substeps = int(substeps)
        n = model.n_nodes
        self.args = model.kernel_args()
        self.work = kernels.StepWork(f=np.empty((n, 3)), vm=np.empty((n, 3)),
                                     scratch=np.empty(n),
                                     phi_work=np.empty(len(model.hinge_k)),
                                     rate_work=np.empty(0))
        self.phi = np.empty(len(model.hinge_k))   # fold angles sampled in the last step
        self.phi_rate = np.empty(model.n_creases)   # and their rates (creases only)

    # -- single steps (used by the ROS simulator node, one control period at a time)
    def step(self, state: State) -> None:
        """Advances the state by one sample in place with the model's current rest angles."""
        m = self.model
        if state.acc is None:
            state.acc = np.zeros_like(state.x)
        if self.backend == 'numpy':
            status = kernels.STATUS_OK
            for k in range(self.substeps):
                reaction = self._step_numpy(state, sample=k == self.substeps // 2)
                strain, wrap, ok = self._stats_numpy(state.x)
                status = (kernels.STATUS_NONFINITE if not ok else
                          kernels.STATUS_STRAIN if strain > self.strain_limit else
                          kernels.STATUS_WRAP if wrap < self.wrap_margin else
                          kernels.STATUS_LIFTOFF if reaction < 0.0 else kernels.STATUS_OK)
                if status != kernels.STATUS_OK:
                    break
        else:
            kernels.hold_coordinates(state.v, self.args.inv_mass_free)
            status = kernels.sample_step(
                state.x, state.v, state.acc, self.dt, self.substeps, self.args, self.work,
                self.phi, self.phi_rate, True, self.strain_limit, self.wrap_margin)
        state.step += 1
        state.t = state.step * self.dt
        if status != kernels.STATUS_OK:
            raise SimulationDiverged(state.step, state.t, divergence_cause(
                m, state, status, self.strain_limit, self.wrap_margin))

    def _step_numpy(self, state: State, sample: bool = True) -> float:
        """One DKD step on the numpy forces; returns the smallest push-only reaction at the
        midpoint (where the compiled step checks it; +inf without such supports)."""
        m = self.model
        dt = self.dt / self.substeps
        h = 0.5 * dt
        state.v *= m.free
        state.x += h * state.v
        vm = state.v + h * state.acc
        if sample:
            phi, grads, _, _ = kernels.hinge_gradients_numpy(state.x, m.hinge_nodes)
            self.phi[:] = phi
            nc = m.n_creases
            self.phi_rate[:] = np.einsum('kcj,kcj->k', grads[:nc], vm[m.hinge_nodes[:nc]])
        f = (kernels.conservative_forces_numpy(m, state.x)
             + kernels.damping_forces_numpy(m, state.x, vm))
        state.acc[:] = f * self.args.inv_mass_free
        state.v += dt * state.acc
        state.x += h * state.v
        return float(np.min(-f.ravel()[m.push_dofs])) if len(m.push_dofs) else math.inf

    def _stats_numpy(self, x: np.ndarray):
        m = self.model
        ok = bool(np.all(np.isfinite(x)))
        if not ok:
            return 0.0, np.pi, False
        length = np.linalg.norm(x[m.bar_nodes[:, 0]] - x[m.bar_nodes[:, 1]], axis=1)
        phi = kernels.hinge_gradients_numpy(x, m.hinge_nodes)[0]
        return (float(np.max(np.abs(length / m.bar_l0 - 1.0))),
                float(np.min(np.minimum(phi, 2 * np.pi - phi))), True)

    # -- batch runs
    def run(self, state: State, n_steps: int, actuated: np.ndarray | None = None,
            offsets: np.ndarray | None = None, sensors: np.ndarray | None = None,
            with_rates: bool = True, snapshot_every: int = 0,
            absolute: bool = False) -> Trajectory:
        """Runs n_steps in place on ``state``.

        ``offsets`` (n_steps, len(actuated)) are the rest-angle offsets W tanh(s) of the
        actuated creases during each step.  ``sensors`` are the crease ids whose fold angles
        (and rates) are sampled in the middle of each step; ``snapshot_every`` > 0 also records
        end-of-step positions.  Afterwards the actuated creases keep the last step's rest
        angles in ``model.rest_angles`` (the command is held, as an actuator would).
        ``absolute``: ``offsets`` are the rest angles themselves, not offsets from phi0.
        """
        m = self.model
        _check_state(m, state)
        if isinstance(n_steps, bool) or int(n_steps) != n_steps or n_steps < 0:
            raise ParameterError('n_steps', n_steps, 'an integer >= 0')
        n_steps = int(n_steps)
        act = m.crease_ids([] if actuated is None else actuated, 'actuated')
        if offsets is None:
            offsets = np.zeros((n_steps, len(act)))
        offsets = np.ascontiguousarray(offsets, dtype=float)
        if offsets.shape != (n_steps, len(act)):
            raise ParameterError('offsets', offsets.shape, f'shape ({n_steps}, {len(act)})')
        if not np.all(np.isfinite(offsets)):
            raise ParameterError('offsets', 'contains NaN/Inf', 'finite rest-angle offsets')
        sens = m.crease_ids(np.arange(m.n_creases) if sensors is None else sensors, 'sensors')
        phi = np.zeros((n_steps, len(sens)))
        rate = np.zeros((n_steps, len(sens))) if with_rates else np.zeros((n_steps, 0))
        n_snap = n_steps // snapshot_every if snapshot_every > 0 else 0
        snaps = np.zeros((n_snap, m.n_nodes, 3))
        base = np.zeros(len(act)) if absolute else m.sheet.rest_angles[act].copy()
        if state.acc is None:
            state.acc = np.zeros_like(state.x)
        t0_step = state.step
        if self.backend == 'numpy':
            done = 0
            for s in range(n_steps):
                m.rest_angles[act] = base + offsets[s]
                self.step(state)     # raises SimulationDiverged
                phi[s] = self.phi[sens]
                if with_rates:
                    rate[s] = self.phi_rate[sens]
                if snapshot_every > 0 and (s + 1) % snapshot_every == 0:
                    snaps[(s + 1) // snapshot_every - 1] = state.x
                done = s + 1
        else:
            status, done = kernels.run_steps(
                state.x, state.v, state.acc, n_steps, self.dt, self.substeps, self.args,
                kernels.Actuation(ids=act, base=base, offsets=offsets),
                kernels.Recording(sensor_ids=sens, phi=phi, rate=rate, with_rates=with_rates,
                                  x=snaps, x_every=snapshot_every),
                self.strain_limit, self.wrap_margin)
            state.step = t0_step + done + (1 if status != kernels.STATUS_OK else 0)
            state.t = state.step * self.dt
            if status != kernels.STATUS_OK:
                raise SimulationDiverged(state.step, state.t, divergence_cause(
                    m, state, status, self.strain_limit, self.wrap_margin))
        t = (t0_step + np.arange(done) + 0.5) * self.dt   # sensors sampled mid-step
        snap_t = ((t0_step + snapshot_every * np.arange(1, n_snap + 1)) * self.dt if n_snap
                  else None)
        return Trajectory(t=t, sensor_ids=sens, phi=phi, phi_rate=rate if with_rates else None,
                          x_t=snap_t, x=snaps if n_snap else None,
                          meta={'dt': self.dt, 'integrator': 'dkd-verlet', 'backend': self.backend,
                                'substeps': self.substeps})


def simulate_adaptive(model: Model, state: State, t_end: float,
                      t_eval: np.ndarray | None = None,
                      actuated: np.ndarray | None = None,
                      offsets_fn: Callable[[float], np.ndarray] | None = None,
                      sensors: np.ndarray | None = None,
                      rtol: float = 1e-8, atol: float = 1e-11):
    """Adaptive RK45 reference run from ``state`` to ``t_end`` (continuous actuation
    ``offsets_fn(t)``).  Returns (Trajectory at t_eval, scipy result)."""
    from scipy.integrate import solve_ivp

    _check_state(model, state)
    m = model.copy()
    act = m.crease_ids([] if actuated is None else actuated, 'actuated')
    base = m.sheet.rest_angles[act].copy()
    free = m.free_dofs
    x_full = state.x.copy()
    inv_m = np.repeat(1.0 / m.mass, 3)[free]
    nf = len(free)

    def rhs(t, y):
        x_full.ravel()[free] = y[:nf]
        v_full = np.zeros_like(x_full)
        v_full.ravel()[free] = y[nf:]
        if len(act):
            m.rest_angles[act] = base + offsets_fn(t)
        f = forces(m, x_full, v_full).ravel()[free]
        return np.concatenate([y[nf:], f * inv_m])

    y0 = np.concatenate([state.x.ravel()[free], state.v.ravel()[free]])
    sens = m.crease_ids(np.arange(m.n_creases) if sensors is None else sensors, 'sensors')
    res = solve_ivp(rhs, (state.t, t_end), y0, method='RK45', t_eval=t_eval, rtol=rtol, atol=atol)
    if not res.success:
        raise SimulationDiverged(-1, float(res.t[-1]), f'RK45 failed: {res.message}')
    xs = np.repeat(state.x[None], len(res.t), axis=0)
    xs.reshape(len(res.t), -1)[:, free] = res.y[:nf].T
    phi = np.stack([kernels.hinge_gradients_numpy(xk, m.hinge_nodes[sens])[0] for xk in xs])
    traj = Trajectory(t=res.t, sensor_ids=sens, phi=phi, phi_rate=None, x_t=res.t, x=xs,
                      meta={'integrator': 'rk45', 'rtol': rtol, 'atol': atol,
                            'nfev': int(res.nfev)})
    return traj, res
