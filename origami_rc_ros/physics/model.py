"""Materials, boundary conditions and the assembled bar-and-hinge model (paper section 2.1).

Interpretations of the paper's open points (docs/MODEL.md has the reasoning):

* ``k_s`` [N/m] is the axial stiffness of every bar at its rest length, so ``EA = k_s l0``
  per bar and the current stiffness is ``K_s = EA / l`` (paper: K_s = EA / l(t)).
* ``k_crease``, ``k_crease_actuated`` and ``k_facet`` [N/(m rad)] are torsional stiffnesses per
  unit hinge length: ``K_b = k_b l(t)`` with ``l(t)`` the current length of the hinge bar.
* Damping (``damping``): ``'bar'`` (as in Origami Simulator): bar p-q applies
  ``-c_pq (v_p - v_q)`` to p and the opposite to q, ``c_pq = 2 zeta sqrt(K_s,pq m_pq)`` with
  ``m_pq`` the mean of the two nodal masses; ``'node'`` (the paper's form, after Hiller &
  Lipson): node p gets ``-c_p (v_p - v_avg,p)`` with v_avg the mean velocity of its bar
  neighbours and ``c_p = 2 zeta sqrt(K_s,p m_p)``, K_s,p the mean current stiffness EA/l of its
  bars.  Per bar is about the node's bar count (~6) times the node form.  Neither damps rigid
  translations.
* Hinge force: ``hinge_model='energy'`` (default) is ``-grad(1/2 k_b l (phi - phi0)^2)``;
  ``'paper'`` is the literal ``-k_b l (phi - phi0) grad(phi)``, which is not a gradient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from .errors import ParameterError
from .geometry import CREASE, Sheet
from .kernels import ModelArrays

__all__ = ['Materials', 'BoundaryCondition', 'Model', 'build_model', 'BOUNDARY_PRESETS',
           'DAMPING_MODELS', 'GRAVITY', 'MATERIAL_LIMITS']

GRAVITY = 9.81
HINGE_MODELS = ('energy', 'paper')
DAMPING_MODELS = ('bar', 'node')
BOUNDARY_PRESETS = ('free', 'rollers', 'table', 'support_321', 'clamp_x0', 'clamp_x_edges',
                    'clamp_perimeter', 'pin_corners')


def _positive(name: str, value: float, allow_zero: bool = False, unit: str = '',
              hi: float = math.inf) -> float:
    """A finite value > 0 (>= 0 with allow_zero) and <= hi, the model's validity range."""
    allowed = (('[0, ' if allow_zero else '(0, ') + f'{hi:g}]' if math.isfinite(hi)
               else ('>= 0' if allow_zero else '> 0')) + (f' {unit}' if unit else '')
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
            or not math.isfinite(float(value)):
        raise ParameterError(name, value, f'a finite number, {allowed}')
    if value < 0 or (value == 0 and not allow_zero) or value > hi:
        raise ParameterError(name, value, allowed)
    return float(value)


# the model's validity range (docs/MODEL.md): beyond it the engine overflows or the
# bar-and-hinge model stops describing a paper or polymer sheet
MATERIAL_LIMITS = {'node_mass': 10.0, 'k_s': 1e6, 'k_crease': 1e3, 'k_crease_actuated': 1e3,
                   'k_facet': 1e4, 'zeta': 10.0, 'gravity': 100.0}


@dataclass(frozen=True)
class Materials:
    """Material properties (paper Table 1 defaults).

    The parametric study of the paper (Table 3) varies two of them from node to node and
    crease to crease: ``node_mass_range`` [kg] draws every nodal mass uniformly from that
    interval instead of ``node_mass``, ``k_crease_range`` [N/(m rad)] every passive crease's
    stiffness instead of ``k_crease`` (the actuated creases keep ``k_crease_actuated``), both
    from ``variation_seed`` (independent streams, so one can vary without the other moving).
    """

    node_mass: float = 0.007          # kg per node
    k_s: float = 100.0                # N/m, axial bar stiffness at rest length
    k_crease: float = 0.2525          # N/(m rad), passive creases
    k_crease_actuated: float = 1.0    # N/(m rad), input and feedback creases (k_c^a)
    k_facet: float = 10.0             # N/(m rad), facet diagonals (K_f)
    zeta: float = 0.2                 # damping ratio
    gravity: float = GRAVITY          # m/s^2 along -z (0 disables)
    hinge_model: str = 'energy'
    damping: str = 'bar'              # 'bar' (per bar) or 'node' (the paper's v_avg form)
    node_mass_range: tuple[float, float] | None = None   # kg, uniform per node (Table 3: 1-50 g)
    k_crease_range: tuple[float, float] | None = None    # N/(m rad), uniform per passive crease
    variation_seed: int = 0

    def __post_init__(self) -> None:
        for name, unit, zero in (('node_mass_range', 'kg', False),
                                 ('k_crease_range', 'N/(m rad)', True)):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, list):
                value = tuple(value)
                object.__setattr__(self, name, value)
            if not isinstance(value, tuple) or len(value) != 2:
                raise ParameterError(f'materials.{name}', value, f'[low, high] in {unit} or null')
            top = MATERIAL_LIMITS['node_mass' if name == 'node_mass_range' else 'k_crease']
            lo = _positive(f'materials.{name}[0]', value[0], allow_zero=zero, unit=unit, hi=top)
            hi = _positive(f'materials.{name}[1]', value[1], allow_zero=zero, unit=unit, hi=top)
            if hi < lo:
                raise ParameterError(f'materials.{name}', value, f'low <= high ({unit})')
            object.__setattr__(self, name, (lo, hi))
        if isinstance(self.variation_seed, bool) or not isinstance(self.variation_seed, int) \
                or self.variation_seed < 0:
            raise ParameterError('materials.variation_seed', self.variation_seed,
                                 'an integer >= 0')
        lim = MATERIAL_LIMITS
        _positive('materials.node_mass', self.node_mass, unit='kg', hi=lim['node_mass'])
        _positive('materials.k_s', self.k_s, unit='N/m', hi=lim['k_s'])
        _positive('materials.k_crease', self.k_crease, allow_zero=True, unit='N/(m rad)',
                  hi=lim['k_crease'])
        _positive('materials.k_crease_actuated', self.k_crease_actuated, allow_zero=True,
                  unit='N/(m rad)', hi=lim['k_crease_actuated'])
        _positive('materials.k_facet', self.k_facet, allow_zero=True, unit='N/(m rad)',
                  hi=lim['k_facet'])
        _positive('materials.zeta', self.zeta, allow_zero=True, hi=lim['zeta'])
        _positive('materials.gravity', self.gravity, allow_zero=True, unit='m/s^2',
                  hi=lim['gravity'])
        if self.hinge_model not in HINGE_MODELS:
            raise ParameterError('materials.hinge_model', self.hinge_model,
                                 f'one of {HINGE_MODELS}')
        if self.damping not in DAMPING_MODELS:
            raise ParameterError('materials.damping', self.damping, f'one of {DAMPING_MODELS}')


@dataclass(frozen=True)
class BoundaryCondition:
    """Supports: which coordinates of which nodes are held at their rest position.

    Presets (x = the direction of the n nodes, z up; docs/MODEL.md has the measurements):

    * ``free``: nothing held (six zero modes; with gravity the sheet falls).
    * ``rollers`` (default): planar roller supports.  The lower nodes of the rest shape (rows j
      even) are held in z only and slide freely in x and y (sliders on a plane), so the sheet
      folds as a mechanism under gravity.  The in-plane rigid motions are removed by statically
      determinate pins: x and y of the node (0, 0), y of the node (n-1, 0).
    * ``table``: the same supports, but the plane only pushes (a frictionless table): a node
      the sheet pulls up stops the run with the lift-off as its cause.  Needs gravity.
    * ``support_321``: statically determinate point supports (3-2-1): x, y, z of node (0, 0),
      y and z of node (n-1, 0), z of node (0, m-1); exactly the six rigid-body motions removed.
    * ``clamp_x0``: the edge i = 0 (a cantilever).
    * ``clamp_x_edges``: both edges i = 0 and i = n-1 (the old default; it freezes the
      Miura-ori's folding, whose rigid mode changes both in-plane dimensions).
    * ``clamp_perimeter``: every boundary node.
    * ``pin_corners``: the four corner nodes.

    ``extra_fixed`` node ids are held in all three coordinates in addition.
    """

    preset: str = 'rollers'
    extra_fixed: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.preset not in BOUNDARY_PRESETS:
            raise ParameterError('boundary.preset', self.preset, f'one of {BOUNDARY_PRESETS}')

    def fixed_dofs(self, n: int, m: int) -> np.ndarray:
        """(n m, 3) bool: True where a coordinate of a node is held."""
        ii, jj = np.meshgrid(np.arange(n), np.arange(m), indexing='xy')
        ii, jj = ii.ravel(), jj.ravel()
        held = np.zeros((n * m, 3), dtype=bool)
        all3 = np.zeros(n * m, dtype=bool)
        if self.preset == 'clamp_x0':
            all3 = ii == 0
        elif self.preset == 'clamp_x_edges':
            all3 = (ii == 0) | (ii == n - 1)
        elif self.preset == 'clamp_perimeter':
            all3 = (ii == 0) | (ii == n - 1) | (jj == 0) | (jj == m - 1)
        elif self.preset == 'pin_corners':
            all3 = ((ii == 0) | (ii == n - 1)) & ((jj == 0) | (jj == m - 1))
        elif self.preset in ('rollers', 'table'):
            held[jj % 2 == 0, 2] = True
            held[0, 0:2] = True
            held[n - 1, 1] = True
        elif self.preset == 'support_321':
            held[0, :] = True
            held[n - 1, 1:] = True
            held[n * (m - 1), 2] = True
        held[all3, :] = True
        for k in self.extra_fixed:
            if not 0 <= int(k) < n * m:
                raise ParameterError('boundary.extra_fixed', k, f'node ids in [0, {n * m - 1}]')
            held[int(k), :] = True
        return held

    def unilateral_dofs(self, n: int, m: int) -> np.ndarray:
        """(n m, 3) bool: held coordinates whose support can only push in +direction (the
        table's z); the rest of the held coordinates are bilateral."""
        out = np.zeros((n * m, 3), dtype=bool)
        # the plane's z; the pins and extra_fixed hold both ways
        if self.preset == 'table':
            out[:, 2] = self.fixed_dofs(n, m)[:, 2]
            out[[int(k) for k in self.extra_fixed], :] = False
        return out

    def fixed_nodes(self, n: int, m: int) -> np.ndarray:
        """Ids of the nodes held in all three coordinates."""
        return np.flatnonzero(self.fixed_dofs(n, m).all(axis=1))


@dataclass
class Model:
    """Flat arrays of one bar-and-hinge model, ready for the force kernels.

    ``rest_angles`` is the current rest angle of every hinge: actuation moves it
    (``W tanh(s) + phi0`` on actuated creases); ``sheet.rest_angles`` keeps phi0.
    """

    sheet: Sheet
    materials: Materials
    boundary: BoundaryCondition
    actuated: np.ndarray            # crease ids with stiffness k_crease_actuated
    mass: np.ndarray                # (n_nodes,) kg
    bar_nodes: np.ndarray           # (n_bars, 2) int64
    bar_l0: np.ndarray              # (n_bars,) m
    bar_ea: np.ndarray              # (n_bars,) N  (EA = k_s l0)
    bar_mass: np.ndarray            # (n_bars,) kg, mass used in the damping coefficient
    hinge_nodes: np.ndarray         # (n_hinges, 4) int64 [p, q, r, v]
    hinge_bar: np.ndarray           # (n_hinges,) int64
    hinge_k: np.ndarray             # (n_hinges,) N/(m rad) per unit length
    rest_angles: np.ndarray         # (n_hinges,) current rest angles [rad]
    free: np.ndarray                # (n_nodes, 3) float: 1.0 free / 0.0 held coordinate
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    push_dofs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    nbr_ptr: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    nbr_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def n_nodes(self) -> int:
        return len(self.mass)

    @property
    def n_creases(self) -> int:
        return self.sheet.n_creases

    @property
    def energy_consistent(self) -> bool:
        return self.materials.hinge_model == 'energy'

    @property
    def fixed_nodes(self) -> np.ndarray:
        """Nodes held in all three coordinates."""
        return np.flatnonzero(np.all(self.free == 0.0, axis=1))

    @property
    def supported(self) -> bool:
        """True if any coordinate is held (a static equilibrium under gravity can exist)."""
        return bool(np.any(self.free == 0.0))

    @property
    def free_dofs(self) -> np.ndarray:
        """Indices into x.ravel() of the free coordinates."""
        return np.flatnonzero(self.free.ravel())

    @property
    def damping_mode(self) -> int:
        """0: per bar, 1: per node against the neighbours' mean velocity (kernel flag)."""
        return DAMPING_MODELS.index(self.materials.damping)

    def kernel_args(self) -> ModelArrays:
        """The arrays the compiled kernels read (:class:`~.kernels.ModelArrays`).  They are
        the model's own arrays (rest_angles is shared, so actuation written into the model or
        by a compiled loop is seen by both); build it once, after the last change of the
        model's arrays."""
        inv_mass_free = np.ascontiguousarray(self.free / self.mass[:, None])
        return ModelArrays(
            inv_mass_free=inv_mass_free, mass=self.mass, gravity=self.gravity,
            bar_nodes=self.bar_nodes, bar_l0=self.bar_l0, bar_ea=self.bar_ea,
            bar_mass=self.bar_mass, zeta=float(self.materials.zeta),
            damping_mode=self.damping_mode, nbr_ptr=self.nbr_ptr, nbr_idx=self.nbr_idx,
            hinge_nodes=self.hinge_nodes, hinge_k=self.hinge_k, rest_angles=self.rest_angles,
            energy_consistent=self.energy_consistent, push_dofs=self.push_dofs)

    def crease_ids(self, ids: Iterable[int], field_name: str = 'creases') -> np.ndarray:
        out = np.asarray(list(ids), dtype=np.int64)
        if out.size and (out.min() < 0 or out.max() >= self.n_creases):
            raise ParameterError(field_name, out.tolist(),
                                 f'crease ids in [0, {self.n_creases - 1}]')
        if len(np.unique(out)) != len(out):
            raise ParameterError(field_name, out.tolist(), 'distinct crease ids')
        return out

    def set_actuation(self, crease_ids: Sequence[int] | np.ndarray, offsets: np.ndarray) -> None:
        """Move rest angles of creases to phi0 + offset (offset = W tanh(signal))."""
        ids = np.asarray(crease_ids, dtype=np.int64)
        self.rest_angles[ids] = self.sheet.rest_angles[ids] + offsets

    def copy(self) -> Model:
        return Model(**{k: (v.copy() if isinstance(v, np.ndarray) else v)
                        for k, v in self.__dict__.items()})


def build_model(sheet: Sheet, materials: Materials | None = None,
                boundary: BoundaryCondition | None = None,
                actuated: Iterable[int] = (),
                node_mass: np.ndarray | None = None,
                hinge_k: np.ndarray | None = None) -> Model:
    """Assembles a model.  ``node_mass`` and ``hinge_k`` override the uniform arrays."""
    materials = materials or Materials()
    boundary = boundary or BoundaryCondition()
    n_nodes, n_creases = sheet.n_nodes, sheet.n_creases
    if node_mass is None and materials.node_mass_range is not None:
        lo, hi = materials.node_mass_range
        mass = np.random.default_rng([materials.variation_seed, 0]).uniform(lo, hi, n_nodes)
    elif node_mass is None:
        mass = np.full(n_nodes, materials.node_mass)
    else:
        mass = np.asarray(node_mass, dtype=float)
        if mass.shape != (n_nodes,) or not np.all(np.isfinite(mass)) or np.any(mass <= 0):
            raise ParameterError('node_mass', 'array', f'{n_nodes} finite values > 0 kg')
    l0 = sheet.bar_rest_lengths()
    if hinge_k is None:
        k = np.where(sheet.hinge_kind == CREASE, materials.k_crease,
                     materials.k_facet).astype(float)
        if materials.k_crease_range is not None:     # creases are the first hinges
            lo, hi = materials.k_crease_range
            k[:n_creases] = np.random.default_rng([materials.variation_seed, 1]).uniform(
                lo, hi, n_creases)
    else:
        k = np.asarray(hinge_k, dtype=float).copy()
        if k.shape != (len(sheet.hinges),) or not np.all(np.isfinite(k)) or np.any(k < 0):
            raise ParameterError('hinge_k', 'array',
                                 f'{len(sheet.hinges)} finite values >= 0 N/(m rad)')
    n_x, n_y = sheet.design.n, sheet.design.m
    if boundary.preset == 'table' and materials.gravity <= 0:
        raise ParameterError('boundary.preset', 'table', "gravity > 0 (the table only pushes; "
                             "without weight use 'rollers')")
    held = np.zeros((n_nodes, 3), dtype=bool)
    push = np.zeros((n_nodes, 3), dtype=bool)
    if boundary.preset != 'free' or boundary.extra_fixed:
        if n_x * n_y != n_nodes:      # a composite sheet (the crawler): not one n x m grid
            raise ParameterError('boundary.preset', boundary.preset,
                                 "'free' without extra_fixed for a sheet that is not one "
                                 "n x m grid")
        held = boundary.fixed_dofs(n_x, n_y)
        push = boundary.unilateral_dofs(n_x, n_y)
    model_free = np.where(held, 0.0, 1.0)
    push_dofs = np.flatnonzero(push.ravel()).astype(np.int64)
    # bar neighbours of every node (CSR), for the node-averaged damping
    nbrs: list[list[int]] = [[] for _ in range(n_nodes)]
    for i, j in sheet.bars:
        nbrs[int(i)].append(int(j))
        nbrs[int(j)].append(int(i))
    nbr_ptr = np.cumsum([0] + [len(b) for b in nbrs]).astype(np.int64)
    nbr_idx = np.array([j for b in nbrs for j in b], dtype=np.int64)
    model = Model(
        sheet=sheet, materials=materials, boundary=boundary,
        actuated=np.zeros(0, dtype=np.int64), mass=mass,
        bar_nodes=sheet.bars.astype(np.int64), bar_l0=l0, bar_ea=materials.k_s * l0,
        bar_mass=0.5 * (mass[sheet.bars[:, 0]] + mass[sheet.bars[:, 1]]),
        hinge_nodes=sheet.hinges.astype(np.int64), hinge_bar=sheet.hinge_bar.astype(np.int64),
        hinge_k=k, rest_angles=sheet.rest_angles.copy(), free=model_free,
        gravity=np.array([0.0, 0.0, -materials.gravity]), push_dofs=push_dofs,
        nbr_ptr=nbr_ptr, nbr_idx=nbr_idx)
    act = model.crease_ids(actuated, 'actuated')
    model.actuated = act
    if hinge_k is None:
        model.hinge_k[act] = materials.k_crease_actuated
    return model
