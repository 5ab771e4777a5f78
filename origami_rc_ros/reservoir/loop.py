"""Driving the origami reservoir: teacher forcing (open loop) and the closed loop.

Timing, per step k of length dt (see docs/RESERVOIR.md): the command held during step k is
``phi0 + W_in tanh(u_k)`` on input creases and ``phi0 + W_fb tanh(z_{k-1})`` on feedback
creases; the sensors are sampled in the middle of step k, giving phi_k, and the readout gives
``z*_k = W^T [1 phi_k]`` at t_k = (k + 1/2) dt.  In the closed loop z_{k-1} is z*_{k-1}; under
teacher forcing it is the target at t_{k-1}.  So both phases see the same one-step delay and
the readout is fitted to exactly what it must produce in the closed loop.

Control latency and rate (docs/RESERVOIR.md, "Control latency and rate tolerance"): with a
latency of L steps and a control period of P steps the feedback creases of step k get
``phi0 + W_fb tanh(z_j)`` with ``j = P floor(k / P) - 1 - L``: the command is updated only at
the steps k = 0, P, 2P, ... of the run's clock (``State.step``, counted from rest) and held in
between, from the output (closed loop) or teacher (teacher forcing) that is L steps older than
the newest one at the update.  L = 0, P = 1 is the timing above, j = k - 1.  Both phases use
the same j, so the readout is fitted on the dynamics it runs with.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..physics import kernels
from ..physics.errors import ParameterError, SimulationDiverged
from ..physics.analysis import settled_state
from ..physics.integrate import FixedStepIntegrator, State, divergence_cause
from ..physics.model import Model
from .layout import ReservoirLayout

__all__ = ['Reservoir', 'LayoutArrays', 'readout_output', 'feedback_rest_angles', 'weighted_tanh',
           'feedback_source']


@njit(cache=True, fastmath=kernels._FASTMATH, error_model='numpy')
def readout_output(weights, phi, z):
    """z[j] = W[0, j] + sum_i W[1 + i, j] phi[i], summed in a fixed order so that every user
    (the compiled closed loop, the ROS readout node) gets bit-identical outputs."""
    for j in range(weights.shape[1]):
        acc = weights[0, j]
        for i in range(phi.shape[0]):
            acc += weights[1 + i, j] * phi[i]
        z[j] = acc


@njit(cache=True, error_model='numpy')
def feedback_rest_angles(base, w_fb, group, z, out):
    """Commanded rest angles phi0 + W_fb tanh(z_group) of the feedback creases."""
    for k in range(base.shape[0]):
        offset = w_fb[k] * math.tanh(z[group[k]])
        out[k] = base[k] + offset


@njit(cache=True, fastmath=kernels._FASTMATH, error_model='numpy')
def _readout_rows(weights, phi, out):
    for s in range(phi.shape[0]):
        readout_output(weights, phi[s], out[s])


@njit(cache=True, error_model='numpy')
def _feedback_commands(base, w_fb, group, z, out):
    """Rows of feedback_rest_angles for outputs z (n_steps, n_out): the teacher-forcing side
    uses the very function the closed loop uses, so both round identically."""
    for s in range(z.shape[0]):
        feedback_rest_angles(base, w_fb, group, z[s], out[s])


@njit(cache=True, error_model='numpy')
def weighted_tanh(w, columns, z, out):
    """out[s, k] = w[k] tanh(z[s, columns[k]]) with the same tanh as the closed loop."""
    for s in range(z.shape[0]):
        for k in range(w.shape[0]):
            out[s, k] = w[k] * math.tanh(z[s, columns[k]])


@njit(cache=True, error_model='numpy')
def feedback_source(step, latency, period):
    """The step whose output (or teacher) drives the feedback creases during ``step`` of the
    run's clock: the newest one at the last command update (every ``period`` steps), delayed
    by ``latency`` steps; ``step - 1`` for latency 0 and period 1.  Negative: before rest."""
    return (step // period) * period - 1 - latency


def _check_timing(latency_steps, control_period, prefix: str = '') -> None:
    for name, value, low in (('latency_steps', latency_steps, 0),
                             ('control_period', control_period, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ParameterError(prefix + name, value, f'an integer >= {low} [steps of dt]')


class LayoutArrays(NamedTuple):
    """The crease layout as the compiled loops read it (built once with the reservoir): the
    input creases, the feedback creases (rest angle phi0 + W_fb tanh(z_group)) and the
    sensor creases, all by crease id."""

    input_ids: np.ndarray           # (N_in,) int64
    input_base: np.ndarray          # (N_in,) their phi0 [rad]
    feedback_ids: np.ndarray        # (N_fb,) int64
    feedback_base: np.ndarray       # (N_fb,) their phi0 [rad]
    feedback_w: np.ndarray          # (N_fb,) W_fb [rad]
    feedback_group: np.ndarray      # (N_fb,) int64: the output that drives each
    sensor_ids: np.ndarray          # (N_s,) int64


@njit(cache=True, fastmath=kernels._FASTMATH, error_model='numpy')
def _closed_loop(x, v, acc, n_steps, dt, substeps, args, layout, in_offsets, weights, z_before,
                 clock, latency, period, fail, rec_phi, rec_z, strain_limit, wrap_margin):
    """n_steps of the closed loop on the model ``args`` (kernels.ModelArrays) with the crease
    ``layout`` (:class:`LayoutArrays`): inputs get phi0 + in_offsets[s], feedback creases
    phi0 + W_fb tanh(z_j) (0 where ``fail``) with j = feedback_source(clock + s, latency,
    period) - clock: an earlier output of this run (rec_z, which is the ring buffer) or, before
    its first step, a row of ``z_before`` (h, n_out; its last row is the output of the step
    before the first, older steps than its first row take that row).  The readout ``weights``
    give each step's output.  Records sensor angles and outputs; returns (status, steps
    done)."""
    rest_angles = args.rest_angles
    in_ids = layout.input_ids
    fb_ids = layout.feedback_ids
    sensor_ids = layout.sensor_ids
    n = x.shape[0]
    work = kernels.StepWork(np.empty((n, 3)), np.empty((n, 3)), np.empty(n),
                            np.empty(rest_angles.shape[0]), np.empty(0))
    phi = np.empty(rest_angles.shape[0])
    rate = np.empty(0)
    n_out = weights.shape[1]
    n_s = sensor_ids.shape[0]
    n_before = z_before.shape[0]
    zero = np.zeros(n_out)
    z = np.empty(n_out)
    fb_rest = np.empty(fb_ids.shape[0])
    kernels.hold_coordinates(v, args.inv_mass_free)
    for s in range(n_steps):
        for k in range(in_ids.shape[0]):
            rest_angles[in_ids[k]] = layout.input_base[k] + in_offsets[s, k]
        j = feedback_source(clock + s, latency, period) - clock
        if fail[s]:
            source = zero
        elif j >= 0:
            source = rec_z[j]
        else:
            source = z_before[max(n_before + j, 0)]
        feedback_rest_angles(layout.feedback_base, layout.feedback_w, layout.feedback_group,
                             source, fb_rest)
        for k in range(fb_ids.shape[0]):
            rest_angles[fb_ids[k]] = fb_rest[k]
        status = kernels.sample_step(x, v, acc, dt, substeps, args, work, phi, rate, False,
                                     strain_limit, wrap_margin)
        if status != kernels.STATUS_OK:
            return status, s
        for i in range(n_s):
            rec_phi[s, i] = 0.0 if fail[s] else phi[sensor_ids[i]]   # failed sensors read 0
        readout_output(weights, rec_phi[s], z)
        for c in range(n_out):
            rec_z[s, c] = z[c]
    return kernels.STATUS_OK, n_steps


class Reservoir:
    """An origami sheet with a crease layout: the physical reservoir computer."""

    def __init__(self, model: Model, layout: ReservoirLayout, dt: float = 1e-3,
                 strain_limit: float | None = None, wrap_margin: float | None = None,
                 substeps: int = 1, latency_steps: int = 0, control_period: int = 1) -> None:
        """``latency_steps`` L and ``control_period`` P: the feedback timing of both phases
        (module docstring; 0 and 1: every step, from the output of the step before)."""
        layout.validate(model.sheet.rest_angles[:model.n_creases])
        _check_timing(latency_steps, control_period)
        self.latency_steps = int(latency_steps)
        self.control_period = int(control_period)
        if set(map(int, model.actuated)) != set(map(int, layout.actuated_ids)):
            raise ParameterError('model.actuated', sorted(map(int, model.actuated)),
                                 'the layout\'s input and feedback creases (build the model with '
                                 'actuated=layout.actuated_ids)')
        self.model = model
        self.layout = layout
        limits = {k: v for k, v in (('strain_limit', strain_limit), ('wrap_margin', wrap_margin))
                  if v is not None}
        self.integrator = FixedStepIntegrator(model, dt, substeps=substeps, **limits)
        self.dt = self.integrator.dt
        self.input_ids = np.array(layout.input_ids, dtype=np.int64)
        self.feedback_ids = np.array(layout.feedback_ids, dtype=np.int64)
        self.sensor_ids = np.array(layout.sensor_ids, dtype=np.int64)
        self.w_in = np.array(layout.w_in, dtype=float)
        self.w_fb = np.array(layout.w_fb, dtype=float)
        self.feedback_group = np.array(layout.feedback_group, dtype=np.int64)
        base = model.sheet.rest_angles
        self.layout_arrays = LayoutArrays(
            input_ids=self.input_ids, input_base=base[self.input_ids].copy(),
            feedback_ids=self.feedback_ids, feedback_base=base[self.feedback_ids].copy(),
            feedback_w=self.w_fb, feedback_group=self.feedback_group, sensor_ids=self.sensor_ids)

    # -- commands
    @staticmethod
    def output(weights: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """z* = W^T [1 phi] with the closed loop's own summation (bit-identical to it)."""
        z = np.empty(weights.shape[1])
        readout_output(np.ascontiguousarray(weights, dtype=float),
                       np.ascontiguousarray(phi, dtype=float), z)
        return z

    @staticmethod
    def outputs(weights: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Rows of output() for states phi (n_steps, N_s), bit-identical to it."""
        phi = np.ascontiguousarray(phi, dtype=float)
        out = np.empty((len(phi), weights.shape[1]))
        _readout_rows(np.ascontiguousarray(weights, dtype=float), phi, out)
        return out

    def input_commands(self, u: np.ndarray | None, n_steps: int) -> np.ndarray:
        """Commanded rest angles phi0 + W_in tanh(u) of the input creases per step."""
        return (self.model.sheet.rest_angles[self.input_ids][None, :]
                + self.input_offsets(u, n_steps))

    def input_offsets(self, u: np.ndarray | None, n_steps: int) -> np.ndarray:
        """W_in tanh(u) per step (u: (n_steps,) common to all inputs, or (n_steps, n_in))."""
        n_in = len(self.input_ids)
        if u is None or n_in == 0:
            if u is not None and np.size(u) and n_in == 0:
                raise ParameterError('input', 'given',
                                     'input creases in the layout (input_fraction > 0)')
            return np.zeros((n_steps, n_in))
        u = np.ascontiguousarray(u, dtype=float)
        u = np.repeat(u[:, None], n_in, axis=1) if u.ndim == 1 else u
        if u.shape != (n_steps, n_in):
            raise ParameterError('input', u.shape, f'({n_steps},) or ({n_steps}, {n_in})')
        out = np.empty((n_steps, n_in))
        weighted_tanh(self.w_in, np.arange(n_in), u, out)
        return out

    def feedback_commands(self, z: np.ndarray) -> np.ndarray:
        """Commanded rest angles phi0 + W_fb tanh(z_group) per step, z (n_steps, n_outputs)."""
        z = np.ascontiguousarray(z, dtype=float)
        out = np.empty((len(z), len(self.w_fb)))
        _feedback_commands(self.model.sheet.rest_angles[self.feedback_ids], self.w_fb,
                           self.feedback_group, z, out)
        return out

    def settled_state(self) -> State:
        """At rest in the static equilibrium under gravity with unactuated creases."""
        return settled_state(self.model)

    @property
    def lookback(self) -> int:
        """How many steps before a run's first step its feedback can reach back to: the
        number of rows of ``z_before``/``z_prev`` that make a run continue another exactly."""
        return self.latency_steps + self.control_period

    def _before(self, z: np.ndarray | None, name: str) -> np.ndarray:
        """The outputs/teacher of the steps before a run, oldest first, as (h, n_out)."""
        n_out = self.layout.n_outputs
        if z is None:
            return np.zeros((1, n_out))        # from rest
        z = np.array(z, dtype=float)
        if z.ndim == 1 and z.size == n_out:
            return z.reshape(1, n_out)
        if z.ndim != 2 or z.shape[1] != n_out or len(z) == 0:
            raise ParameterError(name, z.shape, f'({n_out},) or (h >= 1, {n_out}), oldest first')
        return np.ascontiguousarray(z)

    def feedback_sources(self, first_step: int, n_steps: int) -> np.ndarray:
        """For the steps first_step .. first_step + n_steps - 1 of the run's clock, the index
        of the step whose output (or teacher) drives the feedback, relative to first_step
        (negative: before the run)."""
        steps = first_step + np.arange(n_steps)
        # the closed loop's own rule, applied to the whole array at once
        return (feedback_source.py_func(steps, self.latency_steps, self.control_period)
                - first_step)

    # -- phases
    def teacher_forced(self, state: State, z_teacher: np.ndarray | None, n_steps: int,
                       u: np.ndarray | None = None,
                       z_before: np.ndarray | None = None) -> np.ndarray:
        """Open loop for n_steps: feedback creases get the teacher (delayed one step, and by
        the latency and hold of the reservoir, timed by ``state.step``), input creases get u.
        ``z_before``: the teacher of the step before the first (default 0: from rest), or of
        the h steps before it (h, n_out), oldest first; steps before those take its first row.
        With the last ``lookback`` teacher rows a run split in two pieces equals the run in
        one.  Returns the sensor fold angles (n_steps, N_s)."""
        # absolute rest angles: inputs phi0 + W_in tanh(u) (added like the closed loop does),
        # feedback by the closed loop's own function
        parts = [self.input_commands(u, n_steps)]
        if len(self.feedback_ids):
            if z_teacher is None or np.shape(z_teacher) != (n_steps, self.layout.n_outputs):
                raise ParameterError('teacher', np.shape(z_teacher),
                                     f'({n_steps}, {self.layout.n_outputs})')
            before = self._before(z_before, 'z_before')
            rows = np.maximum(self.feedback_sources(int(state.step), n_steps) + len(before), 0)
            z_prev = np.vstack([before, z_teacher])[rows]
            parts.append(self.feedback_commands(z_prev))
        commands = np.hstack(parts)
        traj = self.integrator.run(state, n_steps, self.layout.actuated_ids, commands,
                                   sensors=self.sensor_ids, with_rates=False, absolute=True)
        return traj.phi

    def closed_loop(self, state: State, weights: np.ndarray, n_steps: int,
                    z_prev: np.ndarray | None = None, u: np.ndarray | None = None,
                    fail: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Feeds z* = W^T [1 phi] back (every step, or with the reservoir's latency and hold,
        timed by ``state.step``).  ``z_prev``: the output that drives the first step (default
        0: from total rest), or the outputs of the h steps before the first (h, n_out), oldest
        first; steps before those take its first row (``lookback`` rows continue a run
        exactly).  ``fail`` (n_steps,) bool: steps whose feedback and sensor signals are zero.
        Returns (z* (n_steps, n_out), sensor angles (n_steps, N_s))."""
        m = self.model
        weights = np.ascontiguousarray(weights, dtype=float)
        n_out = self.layout.n_outputs
        if weights.shape != (1 + len(self.sensor_ids), n_out):
            raise ParameterError('weights', weights.shape,
                                 f'(1 + N_s, n_outputs) = {(1 + len(self.sensor_ids), n_out)}')
        fail = (np.zeros(n_steps, dtype=np.bool_) if fail is None
                else np.asarray(fail, dtype=np.bool_))
        if fail.shape != (n_steps,):
            raise ParameterError('fail', fail.shape, f'({n_steps},)')
        before = self._before(z_prev, 'z_prev')
        in_off = np.ascontiguousarray(self.input_offsets(u, n_steps))
        rec_phi = np.zeros((n_steps, len(self.sensor_ids)))
        rec_z = np.zeros((n_steps, n_out))
        if state.acc is None:
            state.acc = np.zeros_like(state.x)
        integ = self.integrator
        status, done = _closed_loop(
            state.x, state.v, state.acc, n_steps, self.dt, integ.substeps, integ.args,
            self.layout_arrays, in_off, weights, before, int(state.step), self.latency_steps,
            self.control_period, fail, rec_phi, rec_z, integ.strain_limit, integ.wrap_margin)
        start = state.step
        state.step = start + done + (1 if status != kernels.STATUS_OK else 0)
        state.t = state.step * self.dt
        if status != kernels.STATUS_OK:
            raise SimulationDiverged(state.step, state.t, 'closed loop: ' + divergence_cause(
                m, state, status, integ.strain_limit, integ.wrap_margin))
        return rec_z, rec_phi
