"""Geometry and topology of the Miura-ori bar-and-hinge sheet (paper section 2, Fig. 1).

Pure numpy checks against closed-form Miura-ori kinematics and against the paper's literal
fold-angle definition; no ROS.
"""

import math

import numpy as np
import pytest

from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.physics.geometry import (CREASE, FACET, Imperfection, MiuraDesign,
                                             analytic_fold_angles, build_sheet,
                                             correlated_perturbation, dihedral_angles,
                                             miura_nodes)
from origami_rc_ros.physics.integrate import forces
from origami_rc_ros.physics.model import BoundaryCondition, Materials, build_model

TWO_PI = 2.0 * math.pi

# (n, m, gamma_deg, theta_deg): paper base design plus a spread of shapes and aspect ratios
DESIGNS = [(9, 9, 48.0, 60.0), (7, 7, 48.0, 60.0), (5, 6, 30.0, 20.0), (6, 5, 70.0, 80.0),
           (5, 5, 60.0, 45.0), (4, 7, 45.0, 5.0)]


def _design(n, m, gamma, theta):
    return MiuraDesign(n=n, m=m, gamma_deg=gamma, theta_deg=theta)


def _parse_label(label):
    kind, rest = label[0], label[2:-1]
    i, j = (int(t) for t in rest.split(','))
    return kind, i, j


def _paper_fold_angle(x, hinges):
    """Literal paper eqs. (phi1, phi2): phi = eta arccos(m.n / |m||n|) mod 2 pi,
    eta = sign(m . r_pv) (1 if zero), m = r_rq x r_pq, n = r_pq x r_pv, r_pq = x_p - x_q."""
    p, q, r, v = (x[hinges[:, c]] for c in range(4))
    r_pq, r_rq, r_pv = p - q, r - q, p - v
    m = np.cross(r_rq, r_pq)
    n = np.cross(r_pq, r_pv)
    cos = np.sum(m * n, axis=1) / (np.linalg.norm(m, axis=1) * np.linalg.norm(n, axis=1))
    s = np.sum(m * r_pv, axis=1)
    eta = np.where(s != 0.0, np.sign(s), 1.0)
    return np.mod(eta * np.arccos(np.clip(cos, -1.0, 1.0)), TWO_PI)


def _wrapped_diff(a, b):
    d = np.mod(a - b + math.pi, TWO_PI) - math.pi
    return np.abs(d)


# ----------------------------------------------------------------------------- counts, ids

@pytest.mark.parametrize('n, expected', [(7, 60), (9, 112)])
def test_crease_count_matches_paper(n, expected):
    design = MiuraDesign(n, n)
    sheet = build_sheet(design)
    assert design.n_creases == expected
    assert sheet.n_creases == expected
    assert np.count_nonzero(sheet.hinge_kind == CREASE) == expected
    # one facet hinge (diagonal) per quadrilateral, two triangles per quadrilateral
    assert np.count_nonzero(sheet.hinge_kind == FACET) == (n - 1) ** 2
    assert len(sheet.triangles) == 2 * (n - 1) ** 2
    # crease bars: all grid edges (boundary ones too); facet bars: one diagonal per facet
    assert np.count_nonzero(sheet.bar_is_crease) == 2 * n * (n - 1)
    assert np.count_nonzero(~sheet.bar_is_crease) == (n - 1) ** 2
    assert sheet.n_nodes == n * n


def test_crease_ids_and_labels_are_stable():
    sheet = build_sheet(MiuraDesign(7, 7))
    n_a = (7 - 2) * (7 - 1)
    assert sheet.crease_labels[0] == 'a(1,0)'
    assert sheet.crease_labels[n_a] == 'b(0,1)'
    assert all(lbl.startswith('a(') for lbl in sheet.crease_labels[:n_a])
    assert all(lbl.startswith('b(') for lbl in sheet.crease_labels[n_a:])
    assert sheet.crease_names[0] == 'crease_000'
    assert sheet.crease_names[59] == 'crease_059'
    assert len(set(sheet.crease_labels)) == 60
    # every label names the hinge edge p-q of its crease id
    nid = sheet.design.node_id
    for k, lbl in enumerate(sheet.crease_labels):
        kind, i, j = _parse_label(lbl)
        p, q = sheet.hinges[k, :2]
        assert p == nid(i, j)
        assert q == (nid(i, j + 1) if kind == 'a' else nid(i + 1, j))
    # the same design builds the same ids
    again = build_sheet(MiuraDesign(7, 7))
    assert again.crease_labels == sheet.crease_labels
    np.testing.assert_array_equal(again.hinges, sheet.hinges)


# ----------------------------------------------------------------------------- shape

@pytest.mark.parametrize('n, m, gamma, theta', DESIGNS)
def test_crease_bar_lengths_are_a_and_b(n, m, gamma, theta):
    design = _design(n, m, gamma, theta)
    sheet = build_sheet(design)
    lengths = sheet.bar_rest_lengths()
    bars = sheet.bars[sheet.bar_is_crease]
    lc = lengths[sheet.bar_is_crease]
    step = np.abs(bars[:, 1] - bars[:, 0])
    is_a = step == n          # (i,j)-(i,j+1)
    is_b = step == 1          # (i,j)-(i+1,j)
    assert np.all(is_a | is_b)
    assert np.count_nonzero(is_a) == n * (m - 1)
    assert np.count_nonzero(is_b) == (n - 1) * m
    np.testing.assert_allclose(lc[is_a], design.a, rtol=1e-12)
    np.testing.assert_allclose(lc[is_b], design.b, rtol=1e-12)
    # the crease lengths reported per crease hinge agree
    cl = sheet.crease_lengths()[:sheet.n_creases]
    labels = [lbl[0] for lbl in sheet.crease_labels]
    np.testing.assert_allclose(cl[[c == 'a' for c in labels]], design.a, rtol=1e-12)
    np.testing.assert_allclose(cl[[c == 'b' for c in labels]], design.b, rtol=1e-12)


@pytest.mark.parametrize('n, m, gamma, theta', DESIGNS)
def test_facets_are_planar(n, m, gamma, theta):
    design = _design(n, m, gamma, theta)
    sheet = build_sheet(design)
    facet = sheet.hinge_kind == FACET
    np.testing.assert_allclose(sheet.rest_angles[facet], math.pi, atol=1e-12)
    # and directly: the four corners of every quadrilateral are coplanar
    x, nid = sheet.nodes, design.node_id
    for j in range(m - 1):
        for i in range(n - 1):
            c00, c10, c01, c11 = (x[nid(i, j)], x[nid(i + 1, j)], x[nid(i, j + 1)],
                                  x[nid(i + 1, j + 1)])
            vol = np.dot(np.cross(c10 - c00, c01 - c00), c11 - c00)
            assert abs(vol) < 1e-12 * design.a * design.b * max(design.a, design.b)


@pytest.mark.parametrize('n, m, gamma, theta', DESIGNS)
def test_sector_angles_developable(n, m, gamma, theta):
    design = _design(n, m, gamma, theta)
    x, nid = build_sheet(design).nodes, design.node_id
    g = math.radians(gamma)

    def angle(u, w):
        return math.acos(np.dot(u, w) / (np.linalg.norm(u) * np.linalg.norm(w)))

    for j in range(1, m - 1):
        for i in range(1, n - 1):
            c = x[nid(i, j)]
            arms = [x[nid(i + 1, j)] - c, x[nid(i, j + 1)] - c, x[nid(i - 1, j)] - c,
                    x[nid(i, j - 1)] - c]
            sect = np.array([angle(arms[k], arms[(k + 1) % 4]) for k in range(4)])
            # developable: sectors sum to 2 pi; Kawasaki: alternate sectors sum to pi
            assert abs(sect.sum() - TWO_PI) < 1e-12
            assert abs(sect[0] + sect[2] - math.pi) < 1e-12
            # the sector multiset is {gamma, gamma, pi - gamma, pi - gamma}: the straight a
            # line is a mirror axis, so the two sectors on each side of it pair up as
            # (gamma, gamma) on one side and (pi - gamma, pi - gamma) on the other
            assert abs(sect[0] - sect[1]) < 1e-12 and abs(sect[2] - sect[3]) < 1e-12
            assert np.allclose(np.sort(sect), np.sort([g, g, math.pi - g, math.pi - g]),
                               atol=1e-12, rtol=0)


@pytest.mark.parametrize('n, m, gamma, theta', DESIGNS)
def test_rest_fold_angles_match_rigid_folding_kinematics(n, m, gamma, theta):
    design = _design(n, m, gamma, theta)
    sheet = build_sheet(design)
    ref = analytic_fold_angles(design)
    t = math.radians(theta)
    assert abs(ref['b'] - (math.pi - 2 * t)) < 1e-14
    phi = sheet.rest_angles[:sheet.n_creases]
    assert np.all((phi > 0) & (phi < TWO_PI))
    assert np.all((sheet.rest_angles > 0) & (sheet.rest_angles < TWO_PI))
    for k, lbl in enumerate(sheet.crease_labels):
        kind, i, j = _parse_label(lbl)
        if kind == 'a':
            assert min(abs(phi[k] - ref['a']), abs(phi[k] - (TWO_PI - ref['a']))) < 1e-10, lbl
        else:
            expected = math.pi - 2 * t if j % 2 == 0 else math.pi + 2 * t
            assert abs(phi[k] - expected) < 1e-10, lbl


def test_analytic_a_crease_angle_independent_formula():
    """a-crease angle from the unit-cell normals, independently of analytic_fold_angles:
    the two facets at an a crease are mirror images about x = const, so the fold angle is
    pi - 2 * (angle between a facet normal and the x axis's normal plane)."""
    for gamma, theta in [(48.0, 60.0), (30.0, 20.0), (70.0, 80.0), (60.0, 45.0)]:
        d = MiuraDesign(3, 3, gamma_deg=gamma, theta_deg=theta)
        x = miura_nodes(d)
        nid = d.node_id
        # facet (0,0)-(1,0)-(0,1); normal
        nrm = np.cross(x[nid(1, 0)] - x[nid(0, 0)], x[nid(0, 1)] - x[nid(0, 0)])
        nrm /= np.linalg.norm(nrm)
        # the mirror facet's normal has n_x flipped: the normals differ by 2 asin|n_x|
        alpha = 2.0 * math.asin(abs(nrm[0]))   # angle between the two facet normals
        interior = math.pi - alpha
        ref = analytic_fold_angles(d)['a']
        assert min(abs(interior - ref), abs(TWO_PI - interior - ref)) < 1e-12


def test_mountain_valley_assignment_and_maekawa():
    design = MiuraDesign(9, 9)
    sheet = build_sheet(design)
    x, nid = sheet.nodes, design.node_id
    mv = sheet.mountain_valley
    phi = sheet.rest_angles
    assert set(np.unique(mv)) == {-1, 1}
    for k, lbl in enumerate(sheet.crease_labels):
        kind, i, j = _parse_label(lbl)
        p, q, r, v = sheet.hinges[k]
        if kind == 'b':
            z_crease = x[p, 2]
            assert abs(x[q, 2] - z_crease) < 1e-15       # b creases are horizontal
            if j % 2 == 0:
                assert mv[k] == 1 and phi[k] < math.pi, lbl
                assert x[r, 2] > z_crease and x[v, 2] > z_crease, lbl   # wings above
            else:
                assert mv[k] == -1 and phi[k] > math.pi, lbl
                assert x[r, 2] < z_crease and x[v, 2] < z_crease, lbl   # wings below
    # a creases alternate M/V along each zig-zag column
    for i in range(1, design.n - 1):
        col = [mv[k] for k, lbl in enumerate(sheet.crease_labels)
               if _parse_label(lbl)[:2] == ('a', i)]
        assert all(col[t] == -col[t + 1] for t in range(len(col) - 1))
    # Maekawa: |#M - #V| = 2 at every interior vertex
    crease_of = {}
    for k in range(sheet.n_creases):
        p, q = sheet.hinges[k, :2]
        crease_of.setdefault(int(p), []).append(k)
        crease_of.setdefault(int(q), []).append(k)
    for j in range(1, design.m - 1):
        for i in range(1, design.n - 1):
            ks = crease_of[nid(i, j)]
            assert len(ks) == 4
            n_m = sum(mv[k] == -1 for k in ks)
            n_v = sum(mv[k] == 1 for k in ks)
            assert abs(n_m - n_v) == 2


# ----------------------------------------------------------------------------- fold angle

def test_hand_built_hinge_valley_mountain_flat():
    hinge = np.array([[0, 1, 2, 3]])
    for h in (0.05, 0.3, 1.0, 3.0):
        # p=(0,0,0), q=(1,0,0); r right of p->q (y<0), v left (y>0); both wings raised
        x = np.array([[0, 0, 0], [1, 0, 0], [0.5, -1, h], [0.5, 1, h]], dtype=float)
        phi = dihedral_angles(x, hinge)[0]
        expected = math.pi - 2 * math.atan(h)      # each wing tilted up by atan(h)
        assert phi < math.pi
        assert abs(phi - expected) < 1e-12
        # both wings lowered: mountain, 2 pi minus the valley angle
        x[2:, 2] = -h
        phi = dihedral_angles(x, hinge)[0]
        assert phi > math.pi
        assert abs(phi - (math.pi + 2 * math.atan(h))) < 1e-12
    flat = np.array([[0, 0, 0], [1, 0, 0], [0.3, -1, 0], [0.7, 1, 0]], dtype=float)
    assert abs(dihedral_angles(flat, hinge)[0] - math.pi) < 1e-12
    # rigid motions do not change the fold angle
    x = np.array([[0, 0, 0], [1, 0, 0], [0.5, -1, 0.4], [0.2, 1, 0.7]], dtype=float)
    rot = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    phi0 = dihedral_angles(x, hinge)[0]
    phi1 = dihedral_angles(x @ rot.T + np.array([0.3, -2.0, 5.0]), hinge)[0]
    assert abs(phi0 - phi1) < 1e-12


def test_dihedral_matches_literal_paper_definition():
    rng = np.random.default_rng(11)
    for gamma, theta in [(48.0, 60.0), (30.0, 20.0), (70.0, 80.0), (48.0, 3.0)]:
        sheet = build_sheet(MiuraDesign(5, 5, gamma_deg=gamma, theta_deg=theta))
        for scale in (0.0, 3e-4, 1.5e-3):
            x = sheet.nodes + rng.normal(scale=scale, size=sheet.nodes.shape)
            ours = dihedral_angles(x, sheet.hinges)
            lit = _paper_fold_angle(x, sheet.hinges)
            assert np.all((ours >= 0) & (ours < TWO_PI))
            # arccos loses ~sqrt(eps) near 0 and pi; compare modulo 2 pi
            assert np.max(_wrapped_diff(ours, lit)) < 1e-6
        # on the rest shape, both conventions give the same valley/mountain side of pi
        lit0 = _paper_fold_angle(sheet.nodes, sheet.hinges)[:sheet.n_creases]
        assert np.all(np.sign(lit0 - math.pi) == np.sign(sheet.rest_angles[:sheet.n_creases]
                                                         - math.pi))


# ----------------------------------------------------------------------------- imperfections

def test_imperfection_seed_reproducible_and_chi_zero_is_perfect():
    design = MiuraDesign(5, 5)
    perfect = build_sheet(design)
    imp = Imperfection(chi=0.4 * design.a, length=4 * design.a, seed=7)
    s1 = build_sheet(design, imp)
    s2 = build_sheet(design, Imperfection(chi=0.4 * design.a, length=4 * design.a, seed=7))
    s3 = build_sheet(design, Imperfection(chi=0.4 * design.a, length=4 * design.a, seed=8))
    np.testing.assert_array_equal(s1.nodes, s2.nodes)
    np.testing.assert_array_equal(s1.rest_angles, s2.rest_angles)
    assert np.max(np.abs(s1.nodes - s3.nodes)) > 1e-3
    assert np.max(np.abs(s1.nodes - perfect.nodes)) > 1e-3
    # topology does not depend on the imperfection
    np.testing.assert_array_equal(s1.hinges, perfect.hinges)
    np.testing.assert_array_equal(s1.bars, perfect.bars)
    np.testing.assert_array_equal(s1.triangles, perfect.triangles)
    zero = build_sheet(design, Imperfection(chi=0.0, length=4 * design.a, seed=7))
    np.testing.assert_array_equal(zero.nodes, perfect.nodes)
    np.testing.assert_array_equal(zero.nodes, miura_nodes(design))
    np.testing.assert_array_equal(zero.rest_angles, perfect.rest_angles)
    # component selection: only z is perturbed
    sz = build_sheet(design, Imperfection(chi=0.1 * design.a, length=4 * design.a, seed=1,
                                          components='z'))
    np.testing.assert_array_equal(sz.nodes[:, :2], perfect.nodes[:, :2])
    assert np.max(np.abs(sz.nodes[:, 2] - perfect.nodes[:, 2])) > 1e-4


def test_correlated_perturbation_covariance():
    rng = np.random.default_rng(123)
    pts = rng.uniform(0.0, 0.05, size=(20, 3))
    chi, length = 2e-3, 0.02
    draws = correlated_perturbation(pts, chi, length, np.random.default_rng(5), 20000)
    assert draws.shape == (20, 20000)
    cov_hat = draws @ draws.T / draws.shape[1]
    d = np.linalg.norm(pts[:, None] - pts[None, :], axis=-1)
    cov = chi ** 2 * np.exp(-d / length)
    # sampling error of a covariance entry ~ chi^2 sqrt(2/20000) = 1 % of chi^2
    assert np.max(np.abs(cov_hat - cov)) < 0.05 * chi ** 2
    np.testing.assert_allclose(np.diag(cov_hat), chi ** 2, rtol=0.05)
    assert np.max(np.abs(draws.mean(axis=1))) < 0.05 * chi


def test_imperfection_std_per_node_is_chi():
    design = MiuraDesign(3, 3)
    perfect = miura_nodes(design)
    chi = 0.05 * design.a
    dev = np.stack([build_sheet(design, Imperfection(chi, 4 * design.a, seed=s)).nodes - perfect
                    for s in range(400)])
    std = dev.std(axis=0)
    # 400 samples: std estimate within ~3.5 % (1 sigma); allow 15 %
    np.testing.assert_allclose(std, chi, rtol=0.15)
    # neighbouring nodes (distance << length) are strongly correlated
    c = np.mean(dev[:, 0, 2] * dev[:, 1, 2]) / chi ** 2
    dist = np.linalg.norm(perfect[0] - perfect[1])
    assert abs(c - math.exp(-dist / (4 * design.a))) < 0.15


def test_imperfect_sheet_is_stress_free_in_its_built_shape():
    design = MiuraDesign(5, 5)
    sheet = build_sheet(design, Imperfection(0.4 * design.a, 4 * design.a, seed=3))
    np.testing.assert_allclose(sheet.rest_angles, dihedral_angles(sheet.nodes, sheet.hinges),
                               atol=1e-14)
    # facets of the imperfect sheet are no longer planar
    assert np.max(np.abs(sheet.rest_angles[sheet.hinge_kind == FACET] - math.pi)) > 1e-2
    model = build_model(sheet, Materials(gravity=0.0), BoundaryCondition('free'))
    f = forces(model, sheet.nodes)
    assert np.max(np.abs(f)) < 1e-12
    model_g = build_model(sheet, Materials(), BoundaryCondition('free'))
    f = forces(model_g, sheet.nodes)
    expected = np.zeros_like(f)
    expected[:, 2] = -model_g.materials.node_mass * model_g.materials.gravity
    np.testing.assert_allclose(f, expected, atol=1e-12)


# ----------------------------------------------------------------------------- validation

@pytest.mark.parametrize('kwargs, field, allowed', [
    ({'n': 1}, 'geometry.n', '[2, 100]'),
    ({'m': 0}, 'geometry.m', '[2, 100]'),
    ({'m': 101}, 'geometry.m', '[2, 100]'),
    ({'n': 3.0}, 'geometry.n', 'integer'),
    ({'gamma_deg': 90.0}, 'geometry.gamma_deg', '(0, 90)'),
    ({'gamma_deg': 0.0}, 'geometry.gamma_deg', '(0, 90)'),
    ({'theta_deg': 0.0}, 'geometry.theta_deg', '(0, 90)'),
    ({'theta_deg': 95.0}, 'geometry.theta_deg', '(0, 90)'),
    ({'a': 0.0}, 'geometry.a', '[1e-06, 100] m'),
    ({'b': -1.0}, 'geometry.b', '[1e-06, 100] m'),
    ({'a': 1e300}, 'geometry.a', '[1e-06, 100] m'),
    ({'a': float('nan')}, 'geometry.a', 'finite'),
    ({'b': float('inf')}, 'geometry.b', 'finite'),
])
def test_design_validation(kwargs, field, allowed):
    with pytest.raises(ParameterError) as err:
        MiuraDesign(**kwargs)
    assert field in str(err.value)
    assert allowed in str(err.value)
    assert err.value.field == field


@pytest.mark.parametrize('kwargs, field', [
    ({'chi': -1e-3, 'length': 0.01}, 'imperfection.chi'),
    ({'chi': float('nan'), 'length': 0.01}, 'imperfection.chi'),
    ({'chi': 1e-3, 'length': 0.0}, 'imperfection.length'),
    ({'chi': 1e-3, 'length': 0.01, 'components': 'xw'}, 'imperfection.components'),
])
def test_imperfection_validation(kwargs, field):
    with pytest.raises(ParameterError) as err:
        Imperfection(**kwargs)
    assert field in str(err.value)
