"""Time integration: backends, conservation laws, convergence order, the RK45 reference,
divergence detection and boundary conditions."""

import math

import numpy as np
import pytest

from origami_rc_ros.physics.errors import ParameterError, SimulationDiverged
from origami_rc_ros.physics.geometry import MiuraDesign, build_sheet, dihedral_angles
from origami_rc_ros.physics.integrate import (FixedStepIntegrator, State, crease_angles,
                                              kinetic_energy, rest_state, simulate_adaptive)
from origami_rc_ros.physics.kernels import potential_energy_numpy
from origami_rc_ros.physics.model import BoundaryCondition, Materials, build_model

FREE = BoundaryCondition('free')


def _perturbed_state(sheet, scale=2e-4, vscale=0.0, seed=1):
    rng = np.random.default_rng(seed)
    x = sheet.nodes + rng.normal(scale=scale, size=sheet.nodes.shape)
    v = rng.normal(scale=vscale, size=x.shape) if vscale else np.zeros_like(x)
    return State(x, v)


def _smooth_offsets(t):
    t = np.asarray(t, dtype=float)
    return 0.3 * np.tanh(np.stack([np.sin(2 * np.pi * 3 * t),
                                   np.cos(2 * np.pi * 2 * t) - 1.0,
                                   np.sin(2 * np.pi * 5 * t + 1.0)], axis=-1))


def _midpoint_offsets(fn, n_steps, dt):
    return np.asarray(fn((np.arange(n_steps) + 0.5) * dt))


# ----------------------------------------------------------------------------- backends

def test_numba_and_numpy_backends_same_trajectory():
    sheet = build_sheet(MiuraDesign(4, 4))
    act = [0, 3, sheet.n_creases - 1]
    model = build_model(sheet, Materials(), BoundaryCondition(), actuated=act)
    offsets = _midpoint_offsets(_smooth_offsets, 200, 1e-3)
    out = {}
    for backend in ('numba', 'numpy'):
        state = _perturbed_state(sheet, 1e-4, 0.02, seed=3)
        state.v[model.fixed_nodes] = 0.0
        traj = FixedStepIntegrator(model.copy(), 1e-3, backend=backend).run(
            state, 200, actuated=act, offsets=offsets, snapshot_every=20)
        out[backend] = (traj, state)
    (ta, sa), (tb, sb) = out['numba'], out['numpy']
    assert np.ptp(ta.phi, axis=0).max() > 0.1        # the sheet really moved
    assert np.max(np.abs(ta.phi - tb.phi)) < 1e-9
    assert np.max(np.abs(ta.phi_rate - tb.phi_rate)) < 1e-9 * np.max(np.abs(ta.phi_rate)) + 1e-9
    assert np.max(np.abs(ta.x - tb.x)) < 1e-12
    assert np.max(np.abs(sa.x - sb.x)) < 1e-12
    assert np.max(np.abs(sa.v - sb.v)) < 1e-9
    assert sa.step == sb.step == 200
    assert abs(sa.t - 0.2) < 1e-15
    np.testing.assert_allclose(ta.t, (np.arange(200) + 0.5) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ta.x_t, np.arange(1, 11) * 0.02, rtol=0, atol=1e-15)


@pytest.mark.parametrize('support,substeps,damping', [
    ('clamp_x_edges', 1, 'bar'), ('rollers', 1, 'node'), ('rollers', 3, 'node'),
    ('clamp_x_edges', 3, 'bar')])
def test_run_and_single_steps_are_bit_identical(support, substeps, damping):
    """run() (the teacher-forced and sweep path) and step() one sample at a time (the
    simulator node's path) must give the same bits: DDS runs are compared with in-process
    runs exactly.  run() calls the DKD step directly at substeps = 1, step() goes through
    sample_step, so a fast-math fusion that differs between the two inlined copies fails here."""
    sheet = build_sheet()
    act = [3, 17, 40, 41, 77, 100]
    model = build_model(sheet, Materials(damping=damping), BoundaryCondition(support),
                        actuated=act)
    n = 300
    offsets = 0.3 * np.sin(np.arange(n)[:, None] * 2e-2 + np.arange(len(act)))
    integ = FixedStepIntegrator(model, 1e-3, substeps=substeps)
    base = model.rest_angles.copy()
    start = _perturbed_state(sheet, 1e-4, 1e-3, seed=4)
    ran = State(start.x.copy(), start.v.copy())
    traj = integ.run(ran, n, act, offsets)
    model.rest_angles[:] = base
    stepped = State(start.x.copy(), start.v.copy())
    phi, rate = [], []
    for k in range(n):
        model.rest_angles[act] = base[act] + offsets[k]
        integ.step(stepped)
        phi.append(integ.phi[:model.n_creases].copy())
        rate.append(integ.phi_rate.copy())
    assert np.abs(ran.x - start.x).max() > 1e-5          # it moved
    np.testing.assert_array_equal(stepped.x, ran.x)
    np.testing.assert_array_equal(stepped.v, ran.v)
    np.testing.assert_array_equal(np.array(phi), traj.phi)
    np.testing.assert_array_equal(np.array(rate), traj.phi_rate)


def test_sensor_samples_are_mid_step_fold_angles():
    """Sample k is phi at the half-step position x_k + dt/2 v_k (the DKD drift)."""
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet, Materials(), BoundaryCondition())
    state = _perturbed_state(sheet, 1e-4, 0.0, seed=2)
    dt = 1e-3
    integ = FixedStepIntegrator(model, dt)
    for _ in range(5):
        x_mid = state.x + 0.5 * dt * state.v
        integ.step(state)
        np.testing.assert_allclose(integ.phi, dihedral_angles(x_mid, sheet.hinges), atol=1e-12)


def test_crease_angle_rates_are_time_derivatives():
    sheet = build_sheet(MiuraDesign(5, 5))
    model = build_model(sheet)
    state = _perturbed_state(sheet, 3e-4, 0.05, seed=9)
    phi, rate = crease_angles(model, state.x, state.v)
    np.testing.assert_allclose(phi, dihedral_angles(state.x, sheet.hinges)[:sheet.n_creases],
                               atol=1e-12)
    eps = 1e-7
    fd = (dihedral_angles(state.x + eps * state.v, sheet.hinges)
          - dihedral_angles(state.x - eps * state.v, sheet.hinges))[:sheet.n_creases] / (2 * eps)
    assert np.max(np.abs(rate)) > 0.1
    assert np.max(np.abs(rate - fd)) < 1e-6 * np.max(np.abs(rate))
    some = [3, 0, 17]
    phi_s, rate_s = crease_angles(model, state.x, state.v, creases=some)
    np.testing.assert_array_equal(phi_s, phi[some])
    np.testing.assert_array_equal(rate_s, rate[some])
    assert crease_angles(model, state.x)[1] is None


def test_recorded_rates_are_derivatives_of_recorded_angles():
    sheet = build_sheet(MiuraDesign(4, 4))
    act = [0, 3, sheet.n_creases - 1]
    model = build_model(sheet, Materials(), BoundaryCondition(), actuated=act)
    dt, n = 2e-4, 1000
    traj = FixedStepIntegrator(model, dt).run(rest_state(model), n, actuated=act,
                                              offsets=_midpoint_offsets(_smooth_offsets, n, dt))
    central = (traj.phi[2:] - traj.phi[:-2]) / (2 * dt)
    scale = np.max(np.abs(traj.phi_rate))
    assert scale > 1.0
    assert np.max(np.abs(traj.phi_rate[1:-1] - central)) < 2e-2 * scale


# ----------------------------------------------------------------------------- conservation

def _energy_drift(model, state0, dt, t_end):
    state = state0.copy()
    integ = FixedStepIntegrator(model, dt)
    e0 = kinetic_energy(model, state.v) + potential_energy_numpy(model, state.x)
    worst = 0.0
    for _ in range(int(round(t_end / dt))):
        integ.step(state)
        e = kinetic_energy(model, state.v) + potential_energy_numpy(model, state.x)
        worst = max(worst, abs(e - e0))
    return worst / e0


def test_energy_conservation_second_order():
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet, Materials(zeta=0.0, gravity=0.0), FREE)
    state0 = _perturbed_state(sheet, 2e-4, 0.0, seed=1)
    dts = [2e-4, 1e-4, 5e-5]
    drift = [_energy_drift(model, state0, dt, 0.02) for dt in dts]
    orders = np.log2(np.array(drift[:-1]) / np.array(drift[1:]))
    # measured: drift 6.8e-3, 1.7e-3, 4.2e-4; orders 2.01, 2.00
    assert drift[-1] < 2e-3
    assert np.all((orders > 1.7) & (orders < 2.5)), (drift, orders)


def test_damped_energy_decreases():
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet, Materials(zeta=0.2, gravity=0.0), FREE)
    state = _perturbed_state(sheet, 2e-4, 0.0, seed=1)
    e0 = potential_energy_numpy(model, state.x)
    FixedStepIntegrator(model, 1e-3).run(state, 300)
    e1 = kinetic_energy(model, state.v) + potential_energy_numpy(model, state.x)
    assert e1 < 0.2 * e0


def test_linear_momentum_conserved_free_sheet_with_damping():
    sheet = build_sheet(MiuraDesign(4, 4))
    act = [0, 3]
    model = build_model(sheet, Materials(gravity=0.0, zeta=0.2), FREE, actuated=act)
    state = _perturbed_state(sheet, 2e-4, 0.05, seed=2)
    p0 = (model.mass[:, None] * state.v).sum(axis=0)
    scale = np.sum(model.mass[:, None] * np.abs(state.v))
    offs = _midpoint_offsets(_smooth_offsets, 1000, 1e-3)[:, :2]
    FixedStepIntegrator(model, 1e-3).run(state, 1000, actuated=act, offsets=offs)
    p1 = (model.mass[:, None] * state.v).sum(axis=0)
    assert np.max(np.abs(p1 - p0)) < 1e-12 * scale


def test_angular_momentum_conserved_free_sheet_without_damping():
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet, Materials(gravity=0.0, zeta=0.0), FREE)
    state = _perturbed_state(sheet, 2e-4, 0.05, seed=2)
    state.x += np.array([0.05, -0.02, 0.01])      # off the origin

    def ang(s):
        return (model.mass[:, None] * np.cross(s.x, s.v)).sum(axis=0)

    l0 = ang(state)
    scale = np.sum(model.mass * np.linalg.norm(np.cross(state.x, state.v), axis=1))
    FixedStepIntegrator(model, 1e-3).run(state, 1000)
    assert np.max(np.abs(ang(state) - l0)) < 1e-12 * scale


def test_free_fall_under_gravity():
    """Internal forces cancel, so the total momentum grows as M g t exactly."""
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet, Materials(gravity=9.81, zeta=0.2), FREE)
    state = _perturbed_state(sheet, 1e-4, 0.0, seed=4)
    com0 = (model.mass[:, None] * state.x).sum(axis=0) / model.mass.sum()
    FixedStepIntegrator(model, 1e-3).run(state, 100)
    p = (model.mass[:, None] * state.v).sum(axis=0)
    np.testing.assert_allclose(p, [0.0, 0.0, -9.81 * model.mass.sum() * 0.1], atol=1e-12)
    com = (model.mass[:, None] * state.x).sum(axis=0) / model.mass.sum()
    # position Verlet is exact for constant acceleration
    np.testing.assert_allclose(com - com0, [0.0, 0.0, -0.5 * 9.81 * 0.1 ** 2], atol=1e-12)


# ----------------------------------------------------------------------------- accuracy

def test_trajectory_converges_second_order():
    sheet = build_sheet(MiuraDesign(4, 4))
    act = [0, 3, sheet.n_creases - 1]
    model = build_model(sheet, Materials(), BoundaryCondition(), actuated=act)
    t_end, dt0 = 0.2, 1e-3

    def run(dt):
        n = int(round(t_end / dt))
        state = rest_state(model)
        FixedStepIntegrator(model.copy(), dt).run(
            state, n, actuated=act, offsets=_midpoint_offsets(_smooth_offsets, n, dt))
        return state

    ref = run(dt0 / 8)
    errs = [np.max(np.abs(run(dt).x - ref.x)) for dt in (dt0, dt0 / 2)]
    # against a dt/8 reference the ratio is (1 - 1/64)/(1/4 - 1/64) = 4.2 for order 2
    order = math.log2(errs[0] / errs[1])
    assert errs[0] > 1e-10                  # the comparison is not trivial
    assert 1.7 < order < 2.5, (errs, order)


@pytest.mark.slow
def test_fixed_step_agrees_with_adaptive_rk45():
    sheet = build_sheet(MiuraDesign(4, 4))
    act = [0, 2, sheet.n_creases - 1]
    model = build_model(sheet, Materials(), BoundaryCondition(), actuated=act)
    t_end = 0.5
    errs = {}
    for dt in (1e-3, 5e-4):
        n = int(round(t_end / dt))
        traj = FixedStepIntegrator(model.copy(), dt).run(
            rest_state(model), n, actuated=act, offsets=_midpoint_offsets(_smooth_offsets, n, dt))
        # fixed-step sensor k is sampled mid-step, at (k + 1/2) dt
        ref, res = simulate_adaptive(model, rest_state(model), t_end, t_eval=traj.t,
                                     actuated=act, offsets_fn=_smooth_offsets)
        assert res.success
        np.testing.assert_allclose(ref.t, traj.t, rtol=0, atol=1e-15)
        errs[dt] = np.max(np.abs(ref.phi - traj.phi))
        assert np.ptp(ref.phi, axis=0).max() > 0.3
    # measured: 5.6e-4 rad at dt = 1 ms, 1.4e-4 rad at 0.5 ms (response range 0.34 rad)
    assert errs[1e-3] < 2e-3
    assert errs[5e-4] < 5e-4
    assert 3.0 < errs[1e-3] / errs[5e-4] < 5.0
    # the fixed-step integrator leaves the caller's model alone; RK45 works on a copy
    np.testing.assert_array_equal(model.rest_angles, sheet.rest_angles)


# ----------------------------------------------------------------------------- divergence

def test_invalid_state_and_dt_are_parameter_errors():
    sheet = build_sheet(MiuraDesign(3, 3))
    model = build_model(sheet)
    state = rest_state(model)
    state.x[2, 1] = np.nan
    with pytest.raises(ParameterError) as err:
        FixedStepIntegrator(model).run(state, 5)
    assert 'state.x' in str(err.value)
    state = rest_state(model)
    state.v[1, 0] = np.inf
    with pytest.raises(ParameterError) as err:
        FixedStepIntegrator(model).run(state, 5)
    assert 'state.v' in str(err.value)
    with pytest.raises(ParameterError, match='state.x'):
        simulate_adaptive(model, State(np.full_like(sheet.nodes, np.nan),
                                       np.zeros_like(sheet.nodes)), 0.01)
    for dt in (0.0, -1e-3, float('nan'), float('inf')):
        with pytest.raises(ParameterError) as err:
            FixedStepIntegrator(model, dt)
        assert err.value.field == 'dt' and '> 0' in str(err.value)
    with pytest.raises(ParameterError) as err:
        FixedStepIntegrator(model).run(rest_state(model), 3, actuated=[0],
                                       offsets=np.zeros((2, 1)))
    assert 'offsets' in str(err.value)
    with pytest.raises(ParameterError):
        FixedStepIntegrator(model, backend='fortran')


def test_huge_actuation_diverges_with_strain():
    sheet = build_sheet(MiuraDesign(4, 4))
    act = [0, 3]
    model = build_model(sheet, Materials(), BoundaryCondition(), actuated=act)
    state = rest_state(model)
    with pytest.raises(SimulationDiverged) as err:
        FixedStepIntegrator(model).run(state, 1000, actuated=act, offsets=np.full((1000, 2), 10.0))
    msg = str(err.value)
    assert 'step' in msg and 'strain' in msg
    assert 0 < err.value.step < 50
    assert state.step == err.value.step


@pytest.mark.parametrize('backend', ['numba', 'numpy'])
def test_massive_velocity_diverges(backend):
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet, Materials(gravity=0.0), FREE)
    state = rest_state(model)
    state.v[5] = [0.0, 0.0, 100.0]
    with pytest.raises(SimulationDiverged) as err:
        FixedStepIntegrator(model, backend=backend).run(state, 100)
    assert 'step 1' in str(err.value) and 'strain' in str(err.value)
    # with no strain limit to speak of, the overflow is reported as NaN/Inf
    state = rest_state(model)
    state.v[5] = [0.0, 0.0, 1e200]
    with np.errstate(all='ignore'), pytest.raises(SimulationDiverged) as err:
        FixedStepIntegrator(model, backend=backend, strain_limit=1e300).run(state, 10)
    assert 'step' in str(err.value) and 'NaN' in str(err.value)


def test_small_strain_limit_triggers_strain():
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet)            # gravity sags the sheet
    with pytest.raises(SimulationDiverged) as err:
        FixedStepIntegrator(model, strain_limit=1e-4).run(rest_state(model), 100)
    assert 'strain' in str(err.value) and 'step' in str(err.value)
    # the default limit does not trigger on the same run
    FixedStepIntegrator(model).run(rest_state(model), 100)


def test_fold_near_wrap_is_detected():
    sheet = build_sheet(MiuraDesign(4, 4, theta_deg=89.5))    # b creases 1 deg from 0/2pi
    model = build_model(sheet)
    with pytest.raises(SimulationDiverged) as err:
        FixedStepIntegrator(model).run(rest_state(model), 10)
    assert 'fold angle' in str(err.value)
    with pytest.raises(SimulationDiverged):
        FixedStepIntegrator(model).step(rest_state(model))


# ----------------------------------------------------------------------------- boundaries

@pytest.mark.parametrize('preset', ['clamp_x_edges', 'clamp_x0', 'pin_corners'])
def test_fixed_nodes_never_move(preset):
    sheet = build_sheet(MiuraDesign(5, 5))
    act = [0, 3, 7]
    # the cantilever and the corner-pinned sheet have no equilibrium under gravity: no gravity
    gravity = 9.81 if preset == 'clamp_x_edges' else 0.0
    model = build_model(sheet, Materials(gravity=gravity), BoundaryCondition(preset), actuated=act)
    fixed = model.fixed_nodes
    assert len(fixed) > 0
    state = _perturbed_state(sheet, 0.0, 0.05, seed=6)     # velocity on every node
    traj = FixedStepIntegrator(model).run(state, 300, actuated=act, snapshot_every=30,
                                          offsets=_midpoint_offsets(_smooth_offsets, 300, 1e-3))
    np.testing.assert_array_equal(traj.x[:, fixed], np.broadcast_to(sheet.nodes[fixed],
                                                                     traj.x[:, fixed].shape))
    assert np.all(state.v[fixed] == 0.0)
    free = np.setdiff1d(np.arange(sheet.n_nodes), fixed)
    assert np.max(np.abs(state.x[free] - sheet.nodes[free])) > 1e-4
    ref, _ = simulate_adaptive(model, rest_state(model), 0.05)
    np.testing.assert_array_equal(ref.x[:, fixed], np.broadcast_to(sheet.nodes[fixed],
                                                                   ref.x[:, fixed].shape))


def test_fixed_nodes_never_move_single_steps():
    """step() holds fixed nodes even if the state gives them a velocity (was a bug: only
    run() zeroed it, so single steps drifted the clamps by dt*v per step)."""
    sheet = build_sheet(MiuraDesign(4, 4))
    model = build_model(sheet)
    state = rest_state(model)
    state.v[:] = 0.01
    integ = FixedStepIntegrator(model)
    for _ in range(10):
        integ.step(state)
    np.testing.assert_array_equal(state.x[model.fixed_nodes], sheet.nodes[model.fixed_nodes])
    free = model.free == 1.0
    assert np.max(np.abs(state.x[free] - sheet.nodes[free])) > 5e-5     # the rest did move
    numpy_state = rest_state(model)
    numpy_state.v[:] = 0.01
    integ_np = FixedStepIntegrator(model, backend='numpy')
    for _ in range(10):
        integ_np.step(numpy_state)
    np.testing.assert_array_equal(numpy_state.x[model.fixed_nodes], sheet.nodes[model.fixed_nodes])
    assert np.max(np.abs(numpy_state.x - state.x)) < 1e-12
