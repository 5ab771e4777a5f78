"""Supports that let the Miura-ori fold, sub-stepped integration and the paper's damping form
(issue 11; docs/MODEL.md)."""

import numpy as np
import pytest

from origami_rc_ros.config import DesignConfig, SimulationSettings
from origami_rc_ros.physics import kernels
from origami_rc_ros.physics.analysis import (choose_substeps, damped_modes, modal_analysis,
                                             omega_max, settled_state, static_equilibrium)
from origami_rc_ros.physics.errors import EquilibriumError, ParameterError, SimulationDiverged
from origami_rc_ros.physics.geometry import MiuraDesign, build_sheet
from origami_rc_ros.physics.integrate import (FixedStepIntegrator, forces, rest_state,
                                              simulate_adaptive, support_reactions)
from origami_rc_ros.physics.model import BoundaryCondition, Materials, build_model


@pytest.fixture(scope='module')
def base_sheet():
    return build_sheet(MiuraDesign(9, 9))


def _held(preset, n=9, m=9):
    return BoundaryCondition(preset).fixed_dofs(n, m)


def test_preset_dof_counts():
    held = _held('support_321')
    assert held.sum() == 6                                  # 3-2-1: statically determinate
    assert held[0].all() and held[8, 1:].all() and not held[8, 0] and held[72, 2]
    rollers = _held('rollers')
    lower = np.array([j % 2 == 0 for j in range(9) for _ in range(9)])
    assert np.array_equal(rollers[:, 2], lower)             # every lower node on the plane
    assert rollers[:, :2].sum() == 3                        # x, y of (0, 0) and y of (n-1, 0)
    assert np.array_equal(_held('table'), rollers)
    assert BoundaryCondition('table').unilateral_dofs(9, 9).sum() == lower.sum()
    assert BoundaryCondition('rollers').unilateral_dofs(9, 9).sum() == 0
    assert _held('free').sum() == 0
    assert BoundaryCondition('clamp_x_edges').fixed_nodes(9, 9).size == 18


def test_rigid_folding_is_admissible_only_where_the_supports_let_it(base_sheet):
    """Rigid folding (theta -> theta + d) moves no held coordinate of the rollers, table or
    3-2-1 supports, but moves the clamped edges: clamping both x edges freezes the mechanism."""
    folded = build_sheet(MiuraDesign(9, 9, theta_deg=60.5))
    delta = folded.nodes - base_sheet.nodes
    assert np.max(np.abs(delta)) > 1e-4
    for preset in ('rollers', 'table', 'support_321'):
        assert np.max(np.abs(delta[_held(preset)])) < 1e-15, preset
    assert np.max(np.abs(delta[_held('clamp_x_edges')])) > 1e-5


@pytest.mark.parametrize('preset,gravity,zero', [('free', 0.0, 6), ('support_321', 0.0, 0),
                                                 ('rollers', 0.0, 0), ('rollers', 9.81, 0),
                                                 ('clamp_x_edges', 9.81, 0)])
def test_zero_modes_and_stability(base_sheet, preset, gravity, zero):
    model = build_model(base_sheet, Materials(gravity=gravity), BoundaryCondition(preset))
    x = static_equilibrium(model).x if gravity > 0 else base_sheet.nodes
    modes = modal_analysis(model, x)
    assert modes.n_zero == zero
    assert np.all(modes.frequencies_hz[zero:] > 0)      # stable: no negative eigenvalue


def test_rollers_equilibrium_under_gravity_folds_the_sheet(base_sheet):
    model = build_model(base_sheet, Materials(), BoundaryCondition('rollers'))
    eq = static_equilibrium(model)
    assert eq.residual < 1e-8 and eq.stable
    held = model.free == 0.0
    np.testing.assert_array_equal(eq.x[held], base_sheet.nodes[held])
    lower = held[:, 2]
    assert np.max(np.abs(eq.x[lower, :2] - base_sheet.nodes[lower, :2])) > 1e-4   # it slid
    # the lowest mode is the folding mechanism, far below the clamped sheet's 6.3 Hz
    assert modal_analysis(model, eq.x, k=1).frequencies_hz[0] < 1.0
    # the plane pushes every lower node up at rest (a table would hold it there as well)
    r = support_reactions(build_model(base_sheet, Materials(), BoundaryCondition('table')), eq.x)
    assert r.min() > 0.02


def test_three_two_one_has_no_equilibrium_under_gravity():
    # the 9x9 sheet: residual 2.8 N after 200 iterations (docs/MODEL.md); 5x5 is quicker
    model = build_model(build_sheet(MiuraDesign(5, 5)), Materials(),
                        BoundaryCondition('support_321'))
    with pytest.raises(EquilibriumError):
        static_equilibrium(model, max_iter=30)


def test_table_lift_off_stops_the_run_with_its_cause(base_sheet):
    model = build_model(base_sheet, Materials(), BoundaryCondition('table'), actuated=[0, 1, 2, 3])
    state = settled_state(model)
    integ = FixedStepIntegrator(model)
    with pytest.raises(SimulationDiverged, match='lifts off'):
        integ.run(state, 200, [0, 1, 2, 3], np.full((200, 4), 0.4))
    with pytest.raises(ParameterError, match='boundary.preset'):
        build_model(base_sheet, Materials(gravity=0.0), BoundaryCondition('table'))


def test_held_coordinates_never_move_but_the_rest_slides():
    sheet = build_sheet(MiuraDesign(5, 5))
    model = build_model(sheet, Materials(), BoundaryCondition('rollers'), actuated=[0, 3, 7])
    state = settled_state(model)
    x0 = state.x.copy()
    integ = FixedStepIntegrator(model)
    integ.run(state, 300, [0, 3, 7], np.full((300, 3), 0.3))
    held = model.free == 0.0
    np.testing.assert_array_equal(state.x[held], x0[held])
    assert np.max(np.abs(state.x[~held] - x0[~held])) > 1e-4


# ----------------------------------------------------------------------------- damping

@pytest.mark.parametrize('damping', ['bar', 'node'])
def test_compiled_damping_equals_numpy_reference(damping):
    sheet = build_sheet(MiuraDesign(4, 5))
    model = build_model(sheet, Materials(damping=damping), BoundaryCondition('free'))
    rng = np.random.default_rng(3)
    x = sheet.nodes + 1e-4 * rng.standard_normal(sheet.nodes.shape)
    v = rng.standard_normal(x.shape)
    f_c = forces(model, x, v) - forces(model, x)
    f_np = kernels.damping_forces_numpy(model, x, v)
    np.testing.assert_allclose(f_c, f_np, rtol=1e-10, atol=1e-12)
    # a rigid translation is not damped
    assert np.max(np.abs(forces(model, x, np.tile([0.3, -0.2, 0.1], (len(x), 1)))
                         - forces(model, x))) < 1e-12


def test_node_damping_is_the_paper_form_and_lighter_on_soft_modes(base_sheet):
    model = build_model(base_sheet, Materials(damping='node'), BoundaryCondition('free'))
    x = base_sheet.nodes
    v = np.zeros_like(x)
    v[40] = [0.0, 0.0, 1.0]                                # one node moving alone
    f = forces(model, x, v) - forces(model, x)
    nbrs = model.nbr_idx[model.nbr_ptr[40]:model.nbr_ptr[41]]
    bars = np.flatnonzero((model.bar_nodes == 40).any(axis=1))
    ks = np.mean(model.bar_ea[bars] / model.bar_l0[bars])
    c = 2 * 0.2 * np.sqrt(ks * model.mass[40])
    np.testing.assert_allclose(f[40], [0, 0, -c], rtol=1e-12)            # -c (v_p - v_avg)
    for a in nbrs:                                          # neighbours: -c_a (0 - v_p / deg_a)
        deg = model.nbr_ptr[a + 1] - model.nbr_ptr[a]
        bars_a = np.flatnonzero((model.bar_nodes == a).any(axis=1))
        c_a = 2 * 0.2 * np.sqrt(np.mean(model.bar_ea[bars_a] / model.bar_l0[bars_a])
                                * model.mass[a])
        np.testing.assert_allclose(f[a], [0, 0, c_a / deg], rtol=1e-12)
    others = np.setdiff1d(np.arange(model.n_nodes), np.append(nbrs, 40))
    assert np.all(f[others] == 0.0)                         # no one else feels node 40
    small = build_sheet(MiuraDesign(5, 7))
    held = build_model(small, Materials(), BoundaryCondition('clamp_x_edges'))
    eq = static_equilibrium(held).x
    by_bar = damped_modes(held, eq)
    by_node = damped_modes(build_model(small, Materials(damping='node'),
                                       BoundaryCondition('clamp_x_edges')), eq)
    # per bar overdamps the softest modes (9x9: zeta = 1, decay 27-39 ms); the node form not
    assert by_bar.damping_ratios[0] > 0.99 and np.all(by_bar.damping_ratios[:4] > 0.3)
    assert np.mean(by_node.damping_ratios[:4]) < 0.5 * np.mean(by_bar.damping_ratios[:4])


# ----------------------------------------------------------------------------- sub-steps

def test_choose_substeps_from_the_highest_frequency(base_sheet):
    model = build_model(base_sheet, Materials(), BoundaryCondition('rollers'))
    k, w_dt = choose_substeps(model, 1e-3)
    assert k == 1 and 1.0 < w_dt < 1.5                     # the base design: one step (1.22)
    light = build_model(base_sheet, Materials(node_mass=0.001), BoundaryCondition('rollers'))
    k, w_dt = choose_substeps(light, 1e-3)
    assert w_dt > 1.64 and k % 2 == 1 and w_dt / k <= 1.5
    assert omega_max(light) == pytest.approx(omega_max(model) * np.sqrt(7), rel=1e-6)
    assert SimulationSettings(substeps='auto').substeps_for(light) == k
    with pytest.raises(ParameterError, match='simulation.substeps'):
        SimulationSettings(substeps=2)
    with pytest.raises(ParameterError, match='simulation.substeps'):
        FixedStepIntegrator(model, substeps=0)


@pytest.mark.slow
def test_substeps_keep_a_stiff_design_stable_and_sampled_mid_sample():
    """1 g nodes: the 1 ms step diverges; auto sub-steps run, and the sampled angles agree with
    RK45 at the sample midpoints; numba and numpy agree."""
    sheet = build_sheet(MiuraDesign(5, 5))
    act = [0, 5, 9]
    model = build_model(sheet, Materials(node_mass=0.0008, gravity=0.0),
                        BoundaryCondition('rollers'), actuated=act)
    k, w_dt = choose_substeps(model, 1e-3)
    assert w_dt > 2.0 and k >= 3
    n = 200
    offsets = (0.2 * np.tanh(np.sin(2 * np.pi * 3 * (np.arange(n) + 0.5) * 1e-3))[:, None]
               * np.ones(3))
    with pytest.raises(SimulationDiverged):
        state = rest_state(model)
        state.x += 1e-6 * np.random.default_rng(0).standard_normal(state.x.shape) * model.free
        FixedStepIntegrator(model.copy(), substeps=1).run(state, n, act, offsets)
    state = rest_state(model)
    traj = FixedStepIntegrator(model.copy(), substeps=k).run(state, n, act, offsets)
    assert traj.meta['substeps'] == k
    state_np = rest_state(model)
    integ_np = FixedStepIntegrator(model.copy(), substeps=k, backend='numpy')
    traj_np = integ_np.run(state_np, 50, act, offsets[:50])
    np.testing.assert_allclose(traj_np.phi, traj.phi[:50], atol=1e-12)

    def offsets_fn(t):
        return (0.2 * np.tanh(np.sin(2 * np.pi * 3 * (np.floor(t / 1e-3) + 0.5) * 1e-3))
                * np.ones(3))

    ref, _ = simulate_adaptive(model, rest_state(model), n * 1e-3, t_eval=traj.t, actuated=act,
                               offsets_fn=offsets_fn, rtol=1e-7, atol=1e-10)
    err = np.max(np.abs(ref.phi - traj.phi))
    assert err < 0.05 * np.max(np.abs(traj.phi - traj.phi[0]))


def test_design_file_selects_supports_damping_and_substeps():
    cfg = DesignConfig.from_dict({'boundary': {'preset': 'rollers'},
                                  'materials': {'damping': 'node'},
                                  'simulation': {'substeps': 3}})
    assert cfg.boundary.preset == 'rollers' and cfg.materials.damping == 'node'
    assert cfg.simulation.substeps == 3
    with pytest.raises(ParameterError, match='materials.damping'):
        DesignConfig.from_dict({'materials': {'damping': 'viscous'}})
    with pytest.raises(ParameterError, match='boundary.preset'):
        DesignConfig.from_dict({'boundary': {'preset': 'glued'}})
