"""Static equilibrium and linear modal analysis of a bar-and-hinge model.

The stiffness matrix is the Jacobian of the (analytic) forces by central differences,
``K = -dF/dx``, restricted to the free coordinates; for the energy-consistent hinge model it
is the Hessian of the potential energy (symmetric up to round-off, and symmetrised).
Natural frequencies solve ``K u = omega^2 M u`` with the diagonal nodal mass matrix.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
import scipy.optimize

from . import kernels
from .errors import EquilibriumError
from .integrate import State, forces, rest_state
from .model import Model

__all__ = ['force_jacobian', 'stiffness_matrix', 'Modes', 'modal_analysis', 'Equilibrium',
           'static_equilibrium', 'settled_state', 'omega_max', 'choose_substeps',
           'damping_matrix', 'DampedModes', 'damped_modes',
           'SUBSTEP_LIMIT']

# dt * omega_max allowed per (sub-)step.  The undamped Verlet limit is 2; with explicit damping
# of ratio zeta it is 2 (sqrt(1 + zeta^2) - zeta) = 1.64 for zeta = 0.2, where the parametric
# sweep's 1 ms runs started to diverge (docs/PARAMETRIC.md).  1.5 keeps a margin and leaves the
# base design (1.22 at 1 ms) at one step per sample.
SUBSTEP_LIMIT = 1.5


def force_jacobian(model: Model, x: np.ndarray, dofs: np.ndarray | None = None,
                   step: float | None = None) -> np.ndarray:
    """-dF/dx over ``dofs`` (indices into x.ravel(); default: the free coordinates), by central
    differences of the analytic forces (unsymmetric for the paper's hinge model)."""
    dofs = model.free_dofs if dofs is None else np.asarray(dofs)
    h = step if step is not None else 1e-6 * float(np.min(model.bar_l0))
    x0 = np.array(x, dtype=float)
    flat = x0.ravel()
    jac = np.empty((len(dofs), len(dofs)))
    for col, d in enumerate(dofs):
        old = flat[d]
        flat[d] = old + h
        fp = forces(model, x0).ravel()[dofs]
        flat[d] = old - h
        fm = forces(model, x0).ravel()[dofs]
        flat[d] = old
        jac[:, col] = -(fp - fm) / (2 * h)
    return jac


def stiffness_matrix(model: Model, x: np.ndarray, dofs: np.ndarray | None = None) -> np.ndarray:
    """Symmetric tangent stiffness K (the energy Hessian for the energy-consistent model)."""
    jac = force_jacobian(model, x, dofs)
    return 0.5 * (jac + jac.T)


@dataclass
class Modes:
    frequencies_hz: np.ndarray      # (k,) natural frequencies, ascending (negative: unstable)
    eigenvalues: np.ndarray         # (k,) omega^2 [rad^2/s^2]
    shapes: np.ndarray              # (k, n_nodes, 3) mass-normalised mode shapes
    dofs: np.ndarray
    n_zero: int                     # |omega| below zero_tol_hz


def modal_analysis(model: Model, x: np.ndarray | None = None, free_free: bool = False,
                   k: int | None = None, zero_tol_hz: float = 1e-2) -> Modes:
    """Lowest ``k`` natural frequencies and mode shapes around ``x`` (default: rest shape).

    With ``free_free`` all nodes are free (the model's boundary condition is ignored) and six
    rigid-body modes appear at zero frequency.
    """
    x = model.sheet.nodes if x is None else x
    dofs = np.arange(3 * model.n_nodes) if free_free else model.free_dofs
    kmat = stiffness_matrix(model, x, dofs)
    mdiag = np.repeat(model.mass, 3)[dofs]
    scale = 1.0 / np.sqrt(mdiag)
    w2, vec = scipy.linalg.eigh(kmat * scale[:, None] * scale[None, :])
    vec = vec * scale[:, None]
    count = len(w2) if k is None else min(int(k), len(w2))
    shapes = np.zeros((count, model.n_nodes * 3))
    shapes[:, dofs] = vec[:, :count].T
    freq = np.sign(w2) * np.sqrt(np.abs(w2)) / (2 * np.pi)
    return Modes(frequencies_hz=freq[:count], eigenvalues=w2[:count],
                 shapes=shapes.reshape(count, model.n_nodes, 3), dofs=dofs,
                 n_zero=int(np.count_nonzero(np.abs(freq) < zero_tol_hz)))


@dataclass
class Equilibrium:
    x: np.ndarray                   # (n_nodes, 3) equilibrium positions
    residual: float                 # max |free force| [N]
    max_displacement: float         # max |x - rest| [m]
    min_eigenvalue: float           # smallest omega^2 of the free coordinates
    stable: bool
    iterations: int


def static_equilibrium(model: Model, x0: np.ndarray | None = None, tol: float = 1e-8,
                       max_iter: int = 200) -> Equilibrium:
    """Static equilibrium under gravity (and the current rest angles) near ``x0``.

    Energy model: minimises the potential energy (trust-region Newton with the analytic
    gradient and the difference Hessian), which converges to a minimum rather than a saddle.
    Paper model (no energy): Newton iterations on the forces from the energy-model solution.
    Raises :class:`EquilibriumError` if the force residual does not fall below ``tol`` N.
    """
    dofs = model.free_dofs
    x_full = np.array(model.sheet.nodes if x0 is None else x0, dtype=float)
    start = x_full.ravel()[dofs].copy()

    def unpack(y):
        x_full.ravel()[dofs] = y
        return x_full

    def grad(y):
        return -forces(model, unpack(y)).ravel()[dofs]

    def hess(y):
        return stiffness_matrix(model, unpack(y), dofs)

    iterations = 0
    if model.energy_consistent:
        res = scipy.optimize.minimize(
            lambda y: kernels.potential_energy_numpy(model, unpack(y)), start, jac=grad,
            hess=hess, method='trust-exact', options={'gtol': tol, 'maxiter': max_iter})
        y = res.x
        iterations = int(res.nit)
        # the trust region compares energies, which stop resolving progress a little above a
        # tight force tolerance (measured: stalls at 1.0e-8 - 7e-8 N for 9 of 144 feedback
        # layouts); Newton steps on the forces themselves finish the job from there
        for _ in range(10):
            g = grad(y)
            if np.max(np.abs(g)) <= tol:
                break
            step = np.linalg.solve(hess(y), g)
            if not np.max(np.abs(grad(y - step))) < np.max(np.abs(g)):
                break
            y = y - step
            iterations += 1
    else:
        energy_model = model.copy()
        energy_model.materials = replace(model.materials, hinge_model='energy')
        y = static_equilibrium(energy_model, x0, tol=1e-8, max_iter=max_iter).x.ravel()[dofs]
        for iterations in range(1, max_iter + 1):
            g = grad(y)
            if np.max(np.abs(g)) < tol:
                break
            # the paper's force is not a gradient: its Jacobian is unsymmetric, use it as is
            y = y - np.linalg.solve(force_jacobian(model, unpack(y), dofs), g)
    residual = float(np.max(np.abs(grad(y))))
    if residual > tol:
        raise EquilibriumError(f'static equilibrium not found: force residual {residual:.3e} N '
                               f'after {iterations} iterations (tolerance {tol:.1e} N)')
    x_eq = unpack(y).copy()
    w2 = scipy.linalg.eigvalsh(hess(y) / np.sqrt(np.outer(np.repeat(model.mass, 3)[dofs],
                                                          np.repeat(model.mass, 3)[dofs])))
    return Equilibrium(x=x_eq, residual=residual,
                       max_displacement=float(np.max(np.linalg.norm(x_eq - model.sheet.nodes,
                                                                    axis=1))),
                       min_eigenvalue=float(w2[0]), stable=bool(w2[0] > 0), iterations=iterations)



def settled_state(model: Model) -> State:
    """At rest with the rest angles phi0: in the static equilibrium under gravity when the
    supports hold anything (otherwise, or without gravity, in the rest shape)."""
    model.rest_angles[:] = model.sheet.rest_angles
    state = rest_state(model)
    if model.materials.gravity > 0 and model.supported:
        state.x = static_equilibrium(model).x.copy()
    return state


def omega_max(model: Model, x: np.ndarray | None = None) -> float:
    """Highest natural angular frequency [rad/s] of the held model around ``x`` (rest shape)."""
    x = model.sheet.nodes if x is None else x
    dofs = model.free_dofs
    scale = 1.0 / np.sqrt(np.repeat(model.mass, 3)[dofs])
    w2 = scipy.linalg.eigvalsh(stiffness_matrix(model, x, dofs) * scale[:, None] * scale[None, :])
    return float(np.sqrt(np.max(np.abs(w2))))      # only the eigenvalues, not the shapes


def choose_substeps(model: Model, dt: float, x: np.ndarray | None = None,
                    limit: float = SUBSTEP_LIMIT) -> tuple[int, float]:
    """The smallest odd number of sub-steps k with (dt / k) omega_max <= ``limit``, and
    dt * omega_max.  Odd, so that the middle sub-step's midpoint is the sample's midpoint."""
    w_dt = dt * omega_max(model, x)
    k = max(1, int(np.ceil(w_dt / limit)))
    return (k if k % 2 else k + 1), w_dt


def damping_matrix(model: Model, x: np.ndarray, dofs: np.ndarray | None = None) -> np.ndarray:
    """C = -dF_damping/dv over ``dofs`` at positions x (the damping force is linear in v, so
    unit velocities give it exactly)."""
    dofs = model.free_dofs if dofs is None else np.asarray(dofs)
    f0 = forces(model, x).ravel()[dofs]
    cmat = np.empty((len(dofs), len(dofs)))
    v = np.zeros(3 * model.n_nodes)
    for col, d in enumerate(dofs):
        v[d] = 1.0
        cmat[:, col] = -(forces(model, x, v.reshape(-1, 3)).ravel()[dofs] - f0)
        v[d] = 0.0
    return cmat


@dataclass
class DampedModes:
    frequencies_hz: np.ndarray      # undamped natural frequency |lambda| / 2 pi, ascending
    damping_ratios: np.ndarray      # -Re(lambda) / |lambda|
    decay_times_s: np.ndarray       # 1 / -Re(lambda): amplitude falls by e in this time


def damped_modes(model: Model, x: np.ndarray | None = None) -> DampedModes:
    """Eigenvalues of the linearised damped system M u'' + C u' + K u = 0 around ``x`` (rest
    shape): one entry per oscillating mode (complex pair) or overdamped root, ascending."""
    x = model.sheet.nodes if x is None else x
    dofs = model.free_dofs
    kmat = stiffness_matrix(model, x, dofs)
    cmat = damping_matrix(model, x, dofs)
    inv_m = 1.0 / np.repeat(model.mass, 3)[dofs]
    n = len(dofs)
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -inv_m[:, None] * kmat
    a[n:, n:] = -inv_m[:, None] * cmat
    lam = scipy.linalg.eigvals(a)
    lam = lam[lam.imag >= 0]                     # one of each complex pair, and the real roots
    wn = np.abs(lam)
    order = np.argsort(wn)
    lam, wn = lam[order], wn[order]
    with np.errstate(divide='ignore', invalid='ignore'):
        zeta = np.where(wn > 0, -lam.real / wn, 0.0)
        decay = np.where(lam.real < 0, -1.0 / lam.real, np.inf)
    return DampedModes(frequencies_hz=wn / (2 * np.pi), damping_ratios=zeta, decay_times_s=decay)
