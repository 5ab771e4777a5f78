"""Force kernels: numba vs numpy, forces vs energy gradient, the paper's hinge force,
invariances and damping (paper section 2.1)."""

import math

import numpy as np
import pytest

from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.physics.geometry import (CREASE, FACET, MiuraDesign, build_sheet,
                                             dihedral_angles)
from origami_rc_ros.physics.integrate import forces
from origami_rc_ros.physics.kernels import (conservative_forces_numpy, damping_forces_numpy,
                                            potential_energy_numpy)
from origami_rc_ros.physics.model import BoundaryCondition, Materials, build_model

FREE = BoundaryCondition('free')


def _perturbed(sheet, scale, seed):
    rng = np.random.default_rng(seed)
    return sheet.nodes + rng.normal(scale=scale, size=sheet.nodes.shape)


def _fd_gradient(model, x, h=1e-7):
    grad = np.zeros(x.size)
    flat = x.copy().ravel()
    for d in range(flat.size):
        old = flat[d]
        flat[d] = old + h
        ep = potential_energy_numpy(model, flat.reshape(x.shape))
        flat[d] = old - h
        em = potential_energy_numpy(model, flat.reshape(x.shape))
        flat[d] = old
        grad[d] = (ep - em) / (2 * h)
    return grad.reshape(x.shape)


def _fd_phi_gradient(x, hinges, h=1e-7):
    """d phi_k / d x (k, n, 3) by central differences of dihedral_angles."""
    out = np.zeros((len(hinges),) + x.shape)
    xx = x.copy()
    for a in range(x.shape[0]):
        for c in range(3):
            old = xx[a, c]
            xx[a, c] = old + h
            pp = dihedral_angles(xx, hinges)
            xx[a, c] = old - h
            pm = dihedral_angles(xx, hinges)
            xx[a, c] = old
            out[:, a, c] = (pp - pm) / (2 * h)
    return out


def _model(design, part, hinge_model='energy', actuated=(), offsets=None, gravity=None):
    """A free model with only one force contribution switched on."""
    sheet = build_sheet(design)
    g = (9.81 if part == 'gravity' else 0.0) if gravity is None else gravity
    mat = Materials(gravity=g, hinge_model=hinge_model)
    kind = sheet.hinge_kind
    if part == 'bars':
        k = np.zeros(len(kind))
    elif part == 'creases':
        k = np.where(kind == CREASE, mat.k_crease, 0.0)
    elif part == 'facets':
        k = np.where(kind == FACET, mat.k_facet, 0.0)
    elif part == 'actuated':
        k = np.zeros(len(kind))
        k[list(actuated)] = mat.k_crease_actuated
    elif part == 'gravity':
        k = np.zeros(len(kind))
    else:  # 'all'
        k = None
    model = build_model(sheet, mat, FREE, actuated=actuated, hinge_k=k)
    if part not in ('bars', 'all'):
        model.bar_ea[:] = 0.0
    if offsets is not None:
        model.set_actuation(list(actuated), np.asarray(offsets, dtype=float))
    return model


def _hinge_length_term(model, x):
    """-1/2 k (phi - phi0)^2 dl/dx for every hinge: the part the paper's force omits."""
    h = model.hinge_nodes
    phi = dihedral_angles(x, h)
    dphi = phi - model.rest_angles
    r_pq = x[h[:, 0]] - x[h[:, 1]]
    length = np.linalg.norm(r_pq, axis=1)
    g = (-0.5 * model.hinge_k * dphi ** 2 / length)[:, None] * r_pq
    out = np.zeros_like(x)
    np.add.at(out, h[:, 0], g)
    np.add.at(out, h[:, 1], -g)
    return out


# ----------------------------------------------------------------------------- numba == numpy

@pytest.mark.parametrize('hinge_model', ['energy', 'paper'])
@pytest.mark.parametrize('seed, size', [(0, 1.0), (1, 1.0), (2, 1e-4), (3, 1e3)])
def test_numba_forces_equal_numpy_reference(hinge_model, seed, size):
    """Also at 0.1 mm-scale and 10 m-scale sheets (no under/overflow in the kernels)."""
    sheet = build_sheet(MiuraDesign(5, 5, a=0.016 * size, b=0.010 * size))
    act = [0, 4, 9, sheet.n_creases - 1]
    model = build_model(sheet, Materials(hinge_model=hinge_model, zeta=0.3),
                        BoundaryCondition(), actuated=act)
    model.set_actuation(act, np.array([0.3, -0.2, 0.5, -0.4]))
    rng = np.random.default_rng(seed)
    x = _perturbed(sheet, 5e-4 * size, seed)
    v = rng.normal(scale=0.05 * size, size=x.shape)
    f_nb = forces(model, x, v)
    f_np = conservative_forces_numpy(model, x) + damping_forces_numpy(model, x, v)
    scale = np.max(np.abs(f_np))
    assert scale > 1e-3 * min(size, 1.0)
    assert np.max(np.abs(f_nb - f_np)) <= 1e-12 * scale
    # without a velocity: no damping
    f0 = forces(model, x)
    assert np.max(np.abs(f0 - conservative_forces_numpy(model, x))) <= 1e-12 * scale
    assert np.max(np.abs(f_nb - f0)) > 1e-6 * scale          # damping is actually there


# ----------------------------------------------------------------------------- energy gradient

DESIGN_CASES = {
    'base': MiuraDesign(4, 4),
    'near_flat': MiuraDesign(4, 4, theta_deg=2.0),      # b creases at pi -+ 4 deg
    'near_wrap': MiuraDesign(4, 4, theta_deg=85.0),     # b creases at 10 deg and 350 deg
}


@pytest.mark.parametrize('design_name', list(DESIGN_CASES))
@pytest.mark.parametrize('part', ['bars', 'creases', 'facets', 'actuated', 'gravity', 'all'])
def test_energy_model_force_is_minus_energy_gradient(design_name, part):
    design = DESIGN_CASES[design_name]
    sheet = build_sheet(design)
    act = [0, 1, sheet.n_creases - 2, sheet.n_creases - 1]
    offsets = [0.4, -0.3, 0.25, -0.1] if part in ('actuated', 'all') else None
    model = _model(design, part, actuated=act if part in ('actuated', 'all') else (),
                   offsets=offsets)
    for seed, scale in [(1, 1e-4), (2, 4e-4)]:
        x = _perturbed(sheet, scale, seed)
        phi = dihedral_angles(x, sheet.hinges)
        if design_name == 'near_flat':
            assert np.min(np.abs(phi[:sheet.n_creases] - math.pi)) < 0.1
        if design_name == 'near_wrap':
            w = np.minimum(phi, 2 * math.pi - phi)
            assert 0.05 < np.min(w) < 0.25
        f = forces(model, x)
        grad = _fd_gradient(model, x)
        scale_f = np.max(np.abs(f))
        assert scale_f > 1e-6
        assert np.max(np.abs(f + grad)) <= 1e-7 * scale_f, (part, seed)


@pytest.mark.parametrize('design_name', ['base', 'near_flat', 'near_wrap'])
def test_paper_hinge_force_is_k_l_dphi_times_grad_phi(design_name):
    """The paper's eq. (Fb): F = -k_b l (phi - phi0) dphi/dx, with dphi/dx checked by
    differences of the fold angle itself (independent of the Liu-Paulino gradient formulas)."""
    design = DESIGN_CASES[design_name]
    sheet = build_sheet(design)
    act = [0, sheet.n_creases - 1]
    model = _model(design, 'all', hinge_model='paper', actuated=act, offsets=[0.3, -0.2])
    model.bar_ea[:] = 0.0
    x = _perturbed(sheet, 3e-4, 5)
    phi = dihedral_angles(x, sheet.hinges)
    dphi = phi - model.rest_angles
    length = np.linalg.norm(x[sheet.hinges[:, 0]] - x[sheet.hinges[:, 1]], axis=1)
    grad_phi = _fd_phi_gradient(x, sheet.hinges)
    expected = -np.einsum('k,kac->ac', model.hinge_k * length * dphi, grad_phi)
    f = forces(model, x)
    assert np.max(np.abs(expected)) > 1e-5
    assert np.max(np.abs(f - expected)) <= 1e-6 * np.max(np.abs(expected))


@pytest.mark.parametrize('design_name', ['base', 'near_wrap'])
def test_paper_model_misses_the_length_term(design_name):
    design = DESIGN_CASES[design_name]
    sheet = build_sheet(design)
    act = [0, 2, sheet.n_creases - 1]
    offs = [0.5, -0.3, 0.2]
    energy = _model(design, 'all', 'energy', act, offs)
    paper = _model(design, 'all', 'paper', act, offs)
    x = _perturbed(sheet, 4e-4, 9)
    diff = forces(energy, x) - forces(paper, x)
    term = _hinge_length_term(energy, x)
    assert np.max(np.abs(term)) > 1e-6           # phi != phi0: the term is there
    assert np.max(np.abs(diff - term)) <= 1e-10 * np.max(np.abs(term))
    # at the rest shape with rest angles unmoved, both models agree (phi = phi0)
    e0 = _model(design, 'all', 'energy')
    p0 = _model(design, 'all', 'paper')
    assert np.max(np.abs(forces(e0, sheet.nodes) - forces(p0, sheet.nodes))) < 1e-14
    # and the paper model is not the energy gradient away from rest
    grad = _fd_gradient(paper, x)
    f = forces(paper, x)
    assert np.max(np.abs(f + grad)) > 1e-3 * np.max(np.abs(term))


# ----------------------------------------------------------------------------- invariances

@pytest.mark.parametrize('hinge_model', ['energy', 'paper'])
def test_internal_forces_have_zero_resultant_and_torque(hinge_model):
    sheet = build_sheet(MiuraDesign(5, 5))
    act = [1, 5, 20]
    model = _model(sheet.design, 'all', hinge_model, act, [0.4, -0.5, 0.3])
    rng = np.random.default_rng(4)
    x = _perturbed(sheet, 5e-4, 4) + np.array([0.3, -0.2, 0.1])   # away from the origin
    f = forces(model, x)
    fmax = np.max(np.abs(f))
    assert fmax > 1e-3
    assert np.max(np.abs(f.sum(axis=0))) <= 1e-12 * fmax * len(x)
    lever = np.max(np.linalg.norm(x, axis=1))
    torque = np.cross(x, f).sum(axis=0)
    assert np.max(np.abs(torque)) <= 1e-12 * fmax * lever * len(x)
    # forces rotate with the sheet (objectivity)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    f_rot = forces(model, x @ rot.T)
    assert np.max(np.abs(f_rot - f @ rot.T)) <= 1e-10 * fmax


def test_gravity_force_is_m_g_down():
    sheet = build_sheet(MiuraDesign(4, 4))
    masses = np.linspace(0.005, 0.009, sheet.n_nodes)
    model = build_model(sheet, Materials(gravity=9.81), FREE, node_mass=masses)
    f = forces(model, sheet.nodes)
    np.testing.assert_allclose(f[:, 2], -9.81 * masses, rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(f[:, :2])) < 1e-14


def test_bar_force_matches_paper_formula_for_one_bar():
    """F_p = -K_s (l - l0) (x_p - x_q)/l with K_s = EA / l and EA = k_s l0."""
    sheet = build_sheet(MiuraDesign(2, 2))
    model = build_model(sheet, Materials(gravity=0.0, k_s=100.0), FREE,
                        hinge_k=np.zeros(len(sheet.hinges)))
    x = sheet.nodes.copy()
    b = 0
    i, j = sheet.bars[b]
    x[i] += 1e-3 * (x[i] - x[j]) / np.linalg.norm(x[i] - x[j])   # stretch bar 0 only along itself
    f = forces(model, x)
    l0 = model.bar_l0
    # all bars touching node i change length; sum them by the paper's formula
    expected = np.zeros(3)
    for bb, (p, q) in enumerate(sheet.bars):
        if i in (p, q):
            other = q if p == i else p
            d = x[i] - x[other]
            length = np.linalg.norm(d)
            ks = 100.0 * l0[bb] / length
            expected += -ks * (length - l0[bb]) * d / length
    np.testing.assert_allclose(f[i], expected, rtol=1e-12, atol=1e-15)
    assert np.linalg.norm(expected) > 1e-3


# ----------------------------------------------------------------------------- damping

def test_damping_rigid_translation_free_and_dissipative():
    sheet = build_sheet(MiuraDesign(5, 5))
    model = build_model(sheet, Materials(zeta=0.2, gravity=0.0), FREE)
    rng = np.random.default_rng(8)
    x = _perturbed(sheet, 3e-4, 8)
    f_cons = forces(model, x)
    v_rigid = np.tile(np.array([0.3, -1.2, 0.7]), (sheet.n_nodes, 1))
    f_d = forces(model, x, v_rigid) - f_cons
    assert np.max(np.abs(f_d)) < 1e-14
    assert np.max(np.abs(damping_forces_numpy(model, x, v_rigid))) < 1e-14
    v = rng.normal(scale=0.1, size=x.shape)
    f_d = damping_forces_numpy(model, x, v)
    assert np.max(np.abs(f_d)) > 1e-3
    assert np.max(np.abs(f_d.sum(axis=0))) < 1e-13 * np.max(np.abs(f_d))
    assert np.sum(f_d * v) < 0.0                     # damping removes energy
    # linear in v and scales with zeta
    np.testing.assert_allclose(damping_forces_numpy(model, x, 2 * v), 2 * f_d, rtol=1e-12)
    m2 = build_model(sheet, Materials(zeta=0.4, gravity=0.0), FREE)
    np.testing.assert_allclose(damping_forces_numpy(m2, x, v), 2 * f_d, rtol=1e-12)


def test_damping_coefficient_per_bar():
    """Two-node check of c = 2 zeta sqrt(K_s m_bar), K_s = EA / l (docs: per-bar damping)."""
    sheet = build_sheet(MiuraDesign(2, 2))
    model = build_model(sheet, Materials(zeta=0.25, gravity=0.0, k_s=80.0, node_mass=0.01), FREE)
    x = sheet.nodes * 1.01
    v = np.zeros_like(x)
    v[0] = [0.0, 0.0, 0.2]
    f = damping_forces_numpy(model, x, v)
    expected = np.zeros(3)
    for b, (p, q) in enumerate(sheet.bars):
        if 0 in (p, q):
            length = np.linalg.norm(x[p] - x[q])
            c = 2 * 0.25 * math.sqrt(80.0 * model.bar_l0[b] / length * 0.01)
            expected += -c * v[0]
    np.testing.assert_allclose(f[0], expected, rtol=1e-12)


# ----------------------------------------------------------------------------- validation

@pytest.mark.parametrize('kwargs, field, allowed', [
    ({'node_mass': -1.0}, 'materials.node_mass', '(0, 10] kg'),
    ({'node_mass': 0.0}, 'materials.node_mass', '(0, 10] kg'),
    ({'node_mass': 100.0}, 'materials.node_mass', '(0, 10] kg'),
    ({'k_crease': float('nan')}, 'materials.k_crease', 'finite'),
    ({'k_s': 0.0}, 'materials.k_s', '(0, 1e+06] N/m'),
    ({'k_facet': -1.0}, 'materials.k_facet', '[0, 10000]'),
    ({'zeta': -0.1}, 'materials.zeta', '[0, 10]'),
    ({'gravity': 1e3}, 'materials.gravity', '[0, 100] m/s^2'),
    ({'gravity': float('inf')}, 'materials.gravity', 'finite'),
    ({'hinge_model': 'magic'}, 'materials.hinge_model', 'energy'),
])
def test_materials_validation(kwargs, field, allowed):
    with pytest.raises(ParameterError) as err:
        Materials(**kwargs)
    assert field in str(err.value)
    assert allowed in str(err.value)


def test_boundary_validation_and_presets():
    with pytest.raises(ParameterError) as err:
        BoundaryCondition('bogus')
    assert 'boundary.preset' in str(err.value)
    assert 'clamp_x_edges' in str(err.value)
    with pytest.raises(ParameterError) as err:
        BoundaryCondition('free', extra_fixed=(100,)).fixed_nodes(3, 3)
    assert 'boundary.extra_fixed' in str(err.value)
    n, m = 5, 4
    ids = {p: set(BoundaryCondition(p).fixed_nodes(n, m).tolist())
           for p in ('free', 'clamp_x0', 'clamp_x_edges', 'clamp_perimeter', 'pin_corners')}

    def nid(i, j):
        return i + n * j

    assert ids['free'] == set()
    assert ids['clamp_x0'] == {nid(0, j) for j in range(m)}
    assert ids['clamp_x_edges'] == {nid(i, j) for j in range(m) for i in (0, n - 1)}
    assert ids['pin_corners'] == {nid(i, j) for i in (0, n - 1) for j in (0, m - 1)}
    assert len(ids['clamp_perimeter']) == 2 * n + 2 * m - 4
    assert BoundaryCondition().preset == 'rollers'


def test_build_model_validation():
    sheet = build_sheet(MiuraDesign(3, 3))
    with pytest.raises(ParameterError) as err:
        build_model(sheet, actuated=[sheet.n_creases])
    assert 'actuated' in str(err.value)
    with pytest.raises(ParameterError):
        build_model(sheet, actuated=[0, 0])
    with pytest.raises(ParameterError) as err:
        build_model(sheet, node_mass=np.full(sheet.n_nodes, -1.0))
    assert 'node_mass' in str(err.value)
    with pytest.raises(ParameterError) as err:
        build_model(sheet, hinge_k=np.full(len(sheet.hinges), np.nan))
    assert 'hinge_k' in str(err.value)


# ----------------------------------------------------------------------------- compiled angles

def test_compiled_fold_angles_match_numpy_over_full_circle():
    """The compiled kernels' fold angles (sampled by the integrator at x + dt/2 v = x for
    v = 0) equal the numpy atan2 reference on wildly deformed states covering [0, 2 pi)."""
    from origami_rc_ros.physics.integrate import FixedStepIntegrator, State
    sheet = build_sheet(MiuraDesign(5, 5))
    model = build_model(sheet, Materials(gravity=0.0), FREE)
    integ = FixedStepIntegrator(model, 1e-12, strain_limit=1e9, wrap_margin=0.0)
    rng = np.random.default_rng(17)
    seen = []
    for seed in range(20):
        x = sheet.nodes + rng.normal(scale=8e-3, size=sheet.nodes.shape)
        integ.step(State(x.copy(), np.zeros_like(x)))
        ref = dihedral_angles(x, sheet.hinges)
        assert np.all((integ.phi >= 0.0) & (integ.phi < 2 * math.pi))
        assert np.max(np.abs(integ.phi - ref)) < 1e-12
        seen.append(ref)
    seen = np.concatenate(seen)
    # the states really span the circle (every 30-degree bin is hit)
    hist = np.histogram(seen, bins=12, range=(0, 2 * math.pi))[0]
    assert np.all(hist > 0)
