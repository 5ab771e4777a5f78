"""Static equilibrium and modal analysis (base design, paper Table 1; NOTES on boundaries)."""

import numpy as np
import pytest

from origami_rc_ros.physics.analysis import (force_jacobian, modal_analysis, static_equilibrium,
                                             stiffness_matrix)
from origami_rc_ros.physics.errors import EquilibriumError, SimulationDiverged
from origami_rc_ros.physics.geometry import MiuraDesign, build_sheet
from origami_rc_ros.physics.integrate import FixedStepIntegrator, State, forces, rest_state
from origami_rc_ros.physics.kernels import potential_energy_numpy
from origami_rc_ros.physics.model import BoundaryCondition, Materials, build_model


@pytest.fixture(scope='module')
def base_sheet():
    return build_sheet(MiuraDesign(9, 9))


@pytest.fixture(scope='module')
def base_equilibrium(base_sheet):
    model = build_model(base_sheet, Materials(), BoundaryCondition('clamp_x_edges'))
    return model, static_equilibrium(model)


def _rigid_body_basis(x):
    """Six vectors (3n,) of rigid translations and infinitesimal rotations about the centroid."""
    c = x - x.mean(axis=0)
    basis = []
    for k in range(3):
        t = np.zeros_like(x)
        t[:, k] = 1.0
        basis.append(t.ravel())
    for k in range(3):
        w = np.zeros(3)
        w[k] = 1.0
        basis.append(np.cross(w, c).ravel())
    return np.array(basis).T


def test_free_free_has_six_rigid_body_modes(base_sheet):
    model = build_model(base_sheet, Materials(), BoundaryCondition('free'))
    modes = modal_analysis(model, free_free=True)
    f = modes.frequencies_hz
    assert modes.n_zero == 6
    assert np.all(np.abs(f[:6]) < 1e-2)
    assert f[6] > 0.5                         # measured 1.77 Hz
    assert np.all(np.diff(f) >= -1e-9)
    # the six zero modes span the rigid-body motions (mass-weighted, uniform mass)
    zero = modes.shapes[:6].reshape(6, -1).T
    rb = _rigid_body_basis(base_sheet.nodes)
    q, _ = np.linalg.qr(zero)
    residual = rb - q @ (q.T @ rb)
    assert np.max(np.linalg.norm(residual, axis=0) / np.linalg.norm(rb, axis=0)) < 1e-4
    # mass-normalised shapes: u^T M u = 1
    m = np.repeat(model.mass, 3)
    for u in modes.shapes[:10]:
        assert abs(np.sum(m * u.ravel() ** 2) - 1.0) < 1e-9


def test_default_boundary_has_stable_equilibrium_under_gravity(base_sheet, base_equilibrium):
    model, eq = base_equilibrium
    assert model.boundary.preset == 'clamp_x_edges'
    assert eq.residual < 1e-8
    free_f = forces(model, eq.x).ravel()[model.free_dofs]
    assert np.max(np.abs(free_f)) < 1e-8
    assert eq.stable and eq.min_eigenvalue > 0
    # the sheet sags visibly but stays near its rest shape (measured 10.0 mm)
    assert 1e-3 < eq.max_displacement < 15e-3
    disp = eq.x - base_sheet.nodes
    assert np.mean(disp[model.free[:, 2] == 1.0, 2]) < 0.0          # it sags downwards
    np.testing.assert_array_equal(eq.x[model.fixed_nodes], base_sheet.nodes[model.fixed_nodes])
    # it is a minimum of the potential energy: random small moves of the free nodes raise it
    rng = np.random.default_rng(0)
    e0 = potential_energy_numpy(model, eq.x)
    for _ in range(5):
        dx = np.zeros_like(eq.x)
        dx[model.free == 1.0] = rng.normal(scale=1e-5, size=int(model.free.sum()))
        assert potential_energy_numpy(model, eq.x + dx) > e0
    modes = modal_analysis(model, eq.x)
    assert modes.n_zero == 0
    assert np.all(modes.frequencies_hz > 0)
    assert np.all(modes.eigenvalues > 0)


def test_equilibrium_is_an_equilibrium_of_the_dynamics(base_equilibrium):
    model, eq = base_equilibrium
    state = State(eq.x.copy(), np.zeros_like(eq.x))
    dyn = model.copy()
    assert dyn.materials.zeta == pytest.approx(0.2)
    traj = FixedStepIntegrator(dyn, 1e-3).run(state, 500, snapshot_every=50)
    assert np.max(np.abs(traj.x - eq.x[None])) < 1e-6
    # from the rest shape instead, the sheet does move by millimetres
    state = rest_state(dyn)
    FixedStepIntegrator(dyn, 1e-3).run(state, 100)
    assert np.max(np.abs(state.x - eq.x)) > 1e-4


def test_stiffness_symmetric_for_energy_model_not_for_paper():
    sheet = build_sheet(MiuraDesign(5, 5))
    act = [0, 4, 9, 20]
    rng = np.random.default_rng(2)
    x = sheet.nodes + rng.normal(scale=3e-4, size=sheet.nodes.shape)
    asym = {}
    for hm in ('energy', 'paper'):
        model = build_model(sheet, Materials(hinge_model=hm), BoundaryCondition('clamp_x_edges'),
                            actuated=act)
        model.set_actuation(act, np.array([0.4, -0.3, 0.2, 0.5]))
        jac = force_jacobian(model, x)
        asym[hm] = np.max(np.abs(jac - jac.T)) / np.max(np.abs(jac))
        k = stiffness_matrix(model, x)
        np.testing.assert_array_equal(k, k.T)
    assert asym['energy'] < 1e-6              # measured ~2e-10 (difference round-off)
    assert asym['paper'] > 1e-3               # measured ~4e-2: not a gradient


def test_stiffness_matrix_is_energy_hessian():
    sheet = build_sheet(MiuraDesign(3, 3))
    model = build_model(sheet, Materials(), BoundaryCondition('free'))
    rng = np.random.default_rng(5)
    x = sheet.nodes + rng.normal(scale=2e-4, size=sheet.nodes.shape)
    k = stiffness_matrix(model, x)
    # second differences of the energy along random directions
    h = 1e-5
    e0 = potential_energy_numpy(model, x)
    for _ in range(5):
        d = rng.normal(size=x.shape)
        d /= np.linalg.norm(d)
        curv = (potential_energy_numpy(model, x + h * d) - 2 * e0
                + potential_energy_numpy(model, x - h * d)) / h ** 2
        quad = d.ravel() @ k @ d.ravel()
        assert abs(curv - quad) < 1e-4 * abs(quad)


def test_lowest_mode_frequency_matches_free_vibration():
    """Released from equilibrium + a small lowest-mode displacement (no damping), the
    modal coordinate follows cos(2 pi f1 t) with the f1 of modal_analysis."""
    sheet = build_sheet(MiuraDesign(5, 5))
    model = build_model(sheet, Materials(zeta=0.0), BoundaryCondition('clamp_x_edges'))
    eq = static_equilibrium(model)
    modes = modal_analysis(model, eq.x, k=3)
    f1 = modes.frequencies_hz[0]
    assert f1 > 1.0
    u = modes.shapes[0]
    amp = 1e-6 / np.max(np.abs(u))
    state = State(eq.x + amp * u, np.zeros_like(eq.x))
    dt, n = 2e-4, 5000                          # 1 s, several periods
    traj = FixedStepIntegrator(model, dt).run(state, n, snapshot_every=10)
    m = model.mass[:, None]
    q = np.einsum('tac,ac->t', (traj.x - eq.x[None]) * m[None], u) / amp
    expected = np.cos(2 * np.pi * f1 * traj.x_t)
    assert np.max(np.abs(q - expected)) < 0.02
    # a 2 % error in the frequency would be visible
    wrong = np.cos(2 * np.pi * 1.02 * f1 * traj.x_t)
    assert np.max(np.abs(q - wrong)) > 0.05


@pytest.mark.slow
def test_cantilever_has_no_equilibrium_near_rest(base_sheet):
    """NOTES: with 7 g per node and gravity, a 9x9 sheet clamped along one edge has no
    equilibrium near its rest shape."""
    model = build_model(base_sheet, Materials(), BoundaryCondition('clamp_x0'))
    with pytest.raises(EquilibriumError, match='residual'):
        # the default (two-edge) clamp converges in ~10 iterations; give it 25
        static_equilibrium(model, max_iter=25)
    # dynamically, the sheet collapses: bars overstretch within a fraction of a second
    with pytest.raises(SimulationDiverged, match='strain'):
        FixedStepIntegrator(model, 1e-3).run(rest_state(model), 500)


def test_equilibrium_converges_where_the_trust_region_stalls():
    """Layout seed 24 of the base design (its 34 actuated creases stiffer): the energy
    minimiser stalls at a force residual of 1.1e-8 N; Newton steps on the forces finish it."""
    from dataclasses import replace as _replace
    from origami_rc_ros.config import DesignConfig
    from origami_rc_ros.reservoir.tasks import make_reservoir
    from origami_rc_ros.reservoir.registry import default_settings
    design = DesignConfig().with_overrides(boundary={'preset': 'clamp_x_edges'})
    res = make_reservoir(design, _replace(default_settings('quadratic'), seed=24), 2)
    eq = static_equilibrium(res.model)
    assert eq.residual <= 1e-8 and eq.stable
    assert 0.005 < eq.max_displacement < 0.02          # the gravity sag, as the base design's
