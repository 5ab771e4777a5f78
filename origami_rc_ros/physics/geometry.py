"""Miura-ori sheet geometry and bar-and-hinge topology (paper section 2, Fig. 1, Table 1).

Coordinates (SI units, metres).  Node (i, j), i = 0..n-1 along x, j = 0..m-1 along y,
has id ``i + n*j`` and rest position (Schenk & Guest 2013 unit-cell dimensions)::

    x = i S,   y = j L + V (i mod 2),   z = H (j mod 2)

    H = a sin(theta) sin(gamma)          L = a sqrt(1 - sin^2(theta) sin^2(gamma))
    S = b cos(theta) tan(gamma) / sqrt(1 + cos^2(theta) tan^2(gamma))
    V = b / sqrt(1 + cos^2(theta) tan^2(gamma))

so edges (i,j)-(i,j+1) are the *a creases* (length a, straight in plan, zig-zag in
elevation) and edges (i,j)-(i+1,j) are the *b creases* (length b, horizontal, zig-zag in
plan).  theta is the dihedral angle between the facets and the x-y plane, gamma the facet's
acute sector angle.  Every quadrilateral facet is split along its shorter diagonal into two
triangles; the diagonal is a bar and a *facet hinge*.

Crease ids are stable: id k < N_a are the interior a creases ordered by (i, j) with
i = 1..n-2, j = 0..m-2; then the interior b creases ordered by (j, i) with j = 1..m-2,
i = 0..n-2.  Crease id k is also hinge index k; facet hinges follow (ordered by facet
(j, i)).  A 7x7 sheet has N = 60 creases, a 9x9 sheet N = 112.

Fold angle (paper eq. phi1/phi2, Liu & Paulino 2017): for hinge p-q with wing nodes r and v,
``m = r_rq x r_pq``, ``n = r_pq x r_pv``, ``phi = eta arccos(m.n/|m||n|) mod 2 pi`` with
``eta = sign(m.r_pv)``.  Wings are assigned so that a valley seen from +z has
phi in (0, pi), a mountain phi in (pi, 2 pi), and a flat hinge phi = pi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError

__all__ = [
    'MiuraDesign',
    'Imperfection',
    'Sheet',
    'miura_dimensions',
    'miura_nodes',
    'build_sheet',
    'dihedral_angles',
    'analytic_fold_angles',
    'correlated_perturbation',
    'CREASE',
    'FACET',
]

CREASE = 0
FACET = 1


def _check_finite(field_name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ParameterError(field_name, value, 'a finite number')


# the model's validity range (docs/MODEL.md): nodes per side (the engine's memory and the
# equilibrium solver grow with n m) and crease lengths (the force kernels are tested against
# the numpy reference from 1.6 um to 16 m creases: test_forces.py; 1e300 m overflowed to NaN)
MAX_SIDE = 100
CREASE_LENGTH = (1e-6, 100.0)


@dataclass(frozen=True)
class MiuraDesign:
    """Geometric design of a Miura-ori sheet (paper Table 1: 9x9, a=16 mm, b=10 mm, 48 deg,
    60 deg)."""

    n: int = 9
    m: int = 9
    a: float = 0.016
    b: float = 0.010
    gamma_deg: float = 48.0
    theta_deg: float = 60.0

    def __post_init__(self) -> None:
        for name in ('n', 'm'):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) \
                    or not 2 <= value <= MAX_SIDE:
                raise ParameterError(f'geometry.{name}', value, f'an integer in [2, {MAX_SIDE}] '
                                     '(nodes along ' + ('x' if name == 'n' else 'y') + ')')
        for name in ('a', 'b'):
            value = getattr(self, name)
            _check_finite(f'geometry.{name}', value)
            if not CREASE_LENGTH[0] <= value <= CREASE_LENGTH[1]:
                raise ParameterError(f'geometry.{name}', value,
                                     f'[{CREASE_LENGTH[0]:g}, {CREASE_LENGTH[1]:g}] m '
                                     '(crease length)')
        for name in ('gamma_deg', 'theta_deg'):
            value = getattr(self, name)
            _check_finite(f'geometry.{name}', value)
            if not 0.0 < value < 90.0:
                raise ParameterError(f'geometry.{name}', value,
                                     'the open interval (0, 90) degrees')

    @property
    def gamma(self) -> float:
        return math.radians(self.gamma_deg)

    @property
    def theta(self) -> float:
        return math.radians(self.theta_deg)

    @property
    def n_nodes(self) -> int:
        return self.n * self.m

    @property
    def n_creases(self) -> int:
        return (self.n - 2) * (self.m - 1) + (self.n - 1) * (self.m - 2)

    def node_id(self, i: int, j: int) -> int:
        return i + self.n * j


@dataclass(frozen=True)
class Imperfection:
    """Spatially correlated nodal perturbation (paper Table 3, after Liu et al. 2020).

    Each perturbed coordinate is a zero-mean Gaussian field over the nodes with covariance
    ``C_ij = chi^2 exp(-|N_i - N_j| / length)`` (so ``chi`` is the standard deviation at a node
    and ``length`` the correlation length; Table 3: chi = 0.4 a, length = 4 a).  The perturbed
    shape is the new stress-free rest shape (a manufacturing imperfection).
    """

    chi: float
    length: float
    seed: int = 0
    components: str = 'xyz'

    def __post_init__(self) -> None:
        _check_finite('imperfection.chi', self.chi)
        if self.chi < 0:
            raise ParameterError('imperfection.chi', self.chi, '>= 0 m')
        _check_finite('imperfection.length', self.length)
        if self.length <= 0:
            raise ParameterError('imperfection.length', self.length, '> 0 m')
        if not self.components or any(c not in 'xyz' for c in self.components) \
                or len(set(self.components)) != len(self.components):
            raise ParameterError('imperfection.components', self.components,
                                 "a non-empty subset of 'xyz'")


def miura_dimensions(design: MiuraDesign) -> dict[str, float]:
    """Unit-cell dimensions H, S, L, V of the rigidly folded Miura-ori."""
    st, ct = math.sin(design.theta), math.cos(design.theta)
    sg, tg = math.sin(design.gamma), math.tan(design.gamma)
    root = math.sqrt(1.0 + ct * ct * tg * tg)
    return {
        'H': design.a * st * sg,
        'S': design.b * ct * tg / root,
        'L': design.a * math.sqrt(1.0 - st * st * sg * sg),
        'V': design.b / root,
    }


def miura_nodes(design: MiuraDesign) -> np.ndarray:
    """Rest positions (n*m, 3) of the perfect Miura-ori; node (i, j) is row i + n*j."""
    d = miura_dimensions(design)
    i, j = np.meshgrid(np.arange(design.n), np.arange(design.m), indexing='xy')
    i, j = i.ravel(), j.ravel()
    return np.column_stack([i * d['S'], j * d['L'] + d['V'] * (i % 2),
                            d['H'] * (j % 2)]).astype(float)


def analytic_fold_angles(design: MiuraDesign) -> dict[str, float]:
    """Interior dihedral angles of rigid-folding Miura-ori (flat = pi).

    b creases (facets at +-theta to the x-y plane meeting along a horizontal line): pi - 2 theta.
    a creases (mirror-symmetric facets about the plane x = const):
    2 arccos(sin(theta) / sqrt(1 + cos^2(theta) tan^2(gamma))).
    """
    st, ct, tg = math.sin(design.theta), math.cos(design.theta), math.tan(design.gamma)
    return {
        'a': 2.0 * math.acos(st / math.sqrt(1.0 + ct * ct * tg * tg)),
        'b': math.pi - 2.0 * design.theta,
    }


def correlated_perturbation(points: np.ndarray, chi: float, length: float,
                            rng: np.random.Generator, n_components: int) -> np.ndarray:
    """Samples (n_points, n_components) of a Gaussian field with covariance
    chi^2 exp(-d/length)."""
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    cov = chi * chi * np.exp(-d / length)
    # The exponential kernel is positive definite; a tiny jitter keeps Cholesky happy at chi>0.
    chol = np.linalg.cholesky(cov + 1e-12 * max(chi * chi, 1e-30) * np.eye(len(points)))
    return chol @ rng.standard_normal((len(points), n_components))


def _dihedral_numpy(x: np.ndarray, hinges: np.ndarray) -> np.ndarray:
    p, q, r, v = (x[hinges[:, k]] for k in range(4))
    r_pq, r_rq, r_pv = p - q, r - q, p - v
    m = np.cross(r_rq, r_pq)
    n = np.cross(r_pq, r_pv)
    e = r_pq / np.linalg.norm(r_pq, axis=1, keepdims=True)
    # atan2 form of eta*arccos(.) mod 2pi: sign((m x n).r_pq) = sign(m.r_pv) (see docs/MODEL.md)
    phi = np.arctan2(np.einsum('ij,ij->i', np.cross(m, n), e), np.einsum('ij,ij->i', m, n))
    return np.where(phi < 0.0, phi + 2.0 * np.pi, phi)


def dihedral_angles(x: np.ndarray, hinges: np.ndarray) -> np.ndarray:
    """Fold angles in [0, 2 pi) of hinges (k, 4) = [p, q, r, v] at positions x (n, 3)."""
    return _dihedral_numpy(np.asarray(x, dtype=float), np.asarray(hinges))


@dataclass(frozen=True)
class Sheet:
    """Bar-and-hinge discretisation of a Miura-ori sheet in its stress-free rest state."""

    design: MiuraDesign
    nodes: np.ndarray                 # (n_nodes, 3) rest positions [m]
    triangles: np.ndarray             # (n_tri, 3) node ids, counter-clockwise seen from +z
    bars: np.ndarray                  # (n_bars, 2) node ids
    bar_is_crease: np.ndarray         # (n_bars,) bool: crease bar (True) or facet diagonal
    hinges: np.ndarray                # (n_hinges, 4) [p, q, r, v]; creases first (id = index)
    hinge_kind: np.ndarray            # (n_hinges,) CREASE or FACET
    hinge_bar: np.ndarray             # (n_hinges,) bar index of edge p-q
    crease_labels: tuple[str, ...]    # 'a(i,j)' / 'b(i,j)': start node of the crease edge
    rest_angles: np.ndarray           # (n_hinges,) fold angles of the rest shape [rad]
    imperfection: Imperfection | None = None
    meta: dict = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_creases(self) -> int:
        return int(np.count_nonzero(self.hinge_kind == CREASE))

    @property
    def crease_names(self) -> tuple[str, ...]:
        """Names used on topics and in files: 'crease_000' ... (zero-padded crease id)."""
        return tuple(f'crease_{k:03d}' for k in range(self.n_creases))

    @property
    def mountain_valley(self) -> np.ndarray:
        """+1 valley (phi < pi), -1 mountain (phi > pi), 0 flat, per crease, in the rest shape."""
        phi = self.rest_angles[:self.n_creases]
        return np.where(np.abs(phi - np.pi) < 1e-9, 0, np.where(phi < np.pi, 1, -1))

    def crease_lengths(self) -> np.ndarray:
        return self.bar_rest_lengths()[self.hinge_bar]

    def bar_rest_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.nodes[self.bars[:, 0]] - self.nodes[self.bars[:, 1]], axis=1)


def _topology(design: MiuraDesign, plan: np.ndarray):
    n, m = design.n, design.m
    nid = design.node_id
    tris: list[tuple[int, int, int]] = []
    diagonals: list[tuple[int, int]] = []
    for j in range(m - 1):
        for i in range(n - 1):
            c00, c10, c11, c01 = nid(i, j), nid(i + 1, j), nid(i + 1, j + 1), nid(i, j + 1)
            d1 = np.linalg.norm(plan[c00] - plan[c11])
            d2 = np.linalg.norm(plan[c10] - plan[c01])
            # Shorter diagonal; counter-clockwise triangles (x right, y up).
            if d1 <= d2 * (1 - 1e-12):
                tris += [(c00, c10, c11), (c00, c11, c01)]
                diagonals.append((c00, c11))
            else:
                tris += [(c00, c10, c01), (c10, c11, c01)]
                diagonals.append((c10, c01))
    triangles = np.array(tris, dtype=np.int64)

    # Directed edge -> third vertex (to the left of the directed edge for CCW triangles).
    left_of: dict[tuple[int, int], int] = {}
    for a, b, c in tris:
        left_of[(a, b)] = c
        left_of[(b, c)] = a
        left_of[(c, a)] = b

    crease_edges: list[tuple[int, int, str]] = []
    for i in range(1, n - 1):
        for j in range(m - 1):
            crease_edges.append((nid(i, j), nid(i, j + 1), f'a({i},{j})'))
    for j in range(1, m - 1):
        for i in range(n - 1):
            crease_edges.append((nid(i, j), nid(i + 1, j), f'b({i},{j})'))

    bar_list: list[tuple[int, int]] = []
    bar_is_crease: list[bool] = []
    bar_index: dict[frozenset, int] = {}

    def add_bar(a: int, b: int, crease: bool) -> int:
        key = frozenset((a, b))
        if key not in bar_index:
            bar_index[key] = len(bar_list)
            bar_list.append((a, b))
            bar_is_crease.append(crease)
        return bar_index[key]

    for j in range(m):
        for i in range(n - 1):
            add_bar(nid(i, j), nid(i + 1, j), True)
    for i in range(n):
        for j in range(m - 1):
            add_bar(nid(i, j), nid(i, j + 1), True)
    for a, b in diagonals:
        add_bar(a, b, False)

    hinges: list[tuple[int, int, int, int]] = []
    kinds: list[int] = []
    hinge_bar: list[int] = []
    for (p, q), kind in ([((p, q), CREASE) for p, q, _ in crease_edges]
                         + [(d, FACET) for d in diagonals]):
        # r to the right of p->q (= left of q->p), v to the left of p->q: valley seen from +z
        # then has phi in (0, pi) (checked in test_geometry).
        r = left_of[(q, p)]
        v = left_of[(p, q)]
        hinges.append((p, q, r, v))
        kinds.append(kind)
        hinge_bar.append(bar_index[frozenset((p, q))])
    return (triangles, np.array(bar_list, dtype=np.int64), np.array(bar_is_crease, dtype=bool),
            np.array(hinges, dtype=np.int64), np.array(kinds, dtype=np.int64),
            np.array(hinge_bar, dtype=np.int64), tuple(lbl for _, _, lbl in crease_edges))


def _check_triangles(nodes: np.ndarray, triangles: np.ndarray, what: str) -> None:
    e1 = nodes[triangles[:, 1]] - nodes[triangles[:, 0]]
    e2 = nodes[triangles[:, 2]] - nodes[triangles[:, 0]]
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    scale = np.maximum(np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)) ** 2
    bad = np.flatnonzero(area2 < 1e-6 * scale)
    if bad.size:
        raise ParameterError(what, f'triangle {int(bad[0])} degenerate',
                             'a geometry whose triangulated facets all have non-zero area')


def build_sheet(design: MiuraDesign | None = None,
                imperfection: Imperfection | None = None) -> Sheet:
    """Nodes, triangles, bars and hinges of a Miura-ori sheet; rest state = built shape."""
    design = design or MiuraDesign()
    perfect = miura_nodes(design)
    # Topology (diagonal choice, wing assignment) from the perfect plan view, so that it does
    # not depend on the random imperfection.
    (triangles, bars, bar_is_crease, hinges, kinds, hinge_bar,
     labels) = _topology(design, perfect[:, :2])
    nodes = perfect.copy()
    if imperfection is not None and imperfection.chi > 0:
        rng = np.random.default_rng(imperfection.seed)
        cols = ['xyz'.index(c) for c in imperfection.components]
        nodes[:, cols] += correlated_perturbation(perfect, imperfection.chi, imperfection.length,
                                                  rng, len(cols))
        _check_triangles(nodes, triangles, 'imperfection.chi')
    _check_triangles(nodes, triangles, 'geometry')
    rest = dihedral_angles(nodes, hinges)
    return Sheet(design=design, nodes=nodes, triangles=triangles, bars=bars,
                 bar_is_crease=bar_is_crease, hinges=hinges, hinge_kind=kinds,
                 hinge_bar=hinge_bar, crease_labels=labels, rest_angles=rest,
                 imperfection=imperfection, meta=miura_dimensions(design))

