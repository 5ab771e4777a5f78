"""Force and energy kernels of the bar-and-hinge model.

Two implementations of the same formulas: vectorised numpy (the readable reference, used
to check) and numba-compiled loops (the fast path, cached on disk).  Both take the flat
arrays of :class:`~origami_rc_ros.physics.model.Model`.

Bars: ``F_p = -(EA/l)(l - l0) (x_p - x_q)/l``; energy ``EA (l - l0 - l0 ln(l/l0))`` (whose
derivative is exactly that force, so K_s = EA/l is conservative).

Hinges (Liu & Paulino 2017): ``E = 1/2 k l (phi - phi0)^2`` with ``l = |x_p - x_q|``.
``-dE/dx = -k l (phi - phi0) dphi/dx - 1/2 k (phi - phi0)^2 dl/dx``; the paper's literal
force keeps only the first term (``energy_consistent=False``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    'conservative_forces_numpy', 'damping_forces_numpy', 'potential_energy_numpy',
    'hinge_gradients_numpy', 'element_forces', 'dkd_step', 'run_steps',
    'hinge_angles_rates', 'fold_angle', 'add_node_damping', 'sample_step', 'hold_coordinates',
    'step_status', 'ModelArrays', 'StepWork', 'Actuation', 'Recording',
    'STATUS_OK', 'STATUS_NONFINITE', 'STATUS_STRAIN', 'STATUS_WRAP', 'STATUS_LIFTOFF',
]

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_STRAIN = 2
STATUS_WRAP = 3
STATUS_LIFTOFF = 4


# ----------------------------------------------------------------------------- kernel arguments
# The compiled kernels take these named tuples (numba reads their fields as attributes) instead
# of long positional lists.  Built once where the model or the run is set up.

class ModelArrays(NamedTuple):
    """The model's arrays as the compiled step reads them (:meth:`Model.kernel_args`): the
    model's own arrays, so actuation written into ``rest_angles`` by Python or by a compiled
    loop is seen by both."""

    # nodes
    inv_mass_free: np.ndarray       # (n, 3) 1/m_p on free coordinates, 0 on held ones
    mass: np.ndarray                # (n,) kg
    gravity: np.ndarray             # (3,) m/s^2
    # bars
    bar_nodes: np.ndarray           # (n_bars, 2) int64
    bar_l0: np.ndarray              # (n_bars,) rest lengths [m]
    bar_ea: np.ndarray              # (n_bars,) EA [N]
    bar_mass: np.ndarray            # (n_bars,) kg, in the per-bar damping coefficient
    # damping
    zeta: float                     # damping ratio
    damping_mode: int               # 0: per bar, 1: per node (Model.damping_mode)
    nbr_ptr: np.ndarray             # (n + 1,) int64, CSR of every node's bar neighbours
    nbr_idx: np.ndarray             # int64
    # hinges: the creases (ids 0 .. n_creases - 1), then the facet hinges
    hinge_nodes: np.ndarray         # (n_hinges, 4) int64 [p, q, r, v]
    hinge_k: np.ndarray             # (n_hinges,) N/(m rad) per unit length
    rest_angles: np.ndarray         # (n_hinges,) current rest angles [rad], the model's array
    energy_consistent: bool         # hinge_model 'energy' (True) or 'paper'
    # supports
    push_dofs: np.ndarray           # int64 indices into x.ravel() of the push-only supports


class StepWork(NamedTuple):
    """Scratch arrays of :func:`sample_step`, allocated once by the caller."""

    f: np.ndarray                   # (n, 3) forces
    vm: np.ndarray                  # (n, 3) predicted midpoint velocities
    scratch: np.ndarray             # (n,) the node damping's stiffness sums (ks_sum)
    phi_work: np.ndarray            # (n_hinges,) fold angles of the sub-steps not sampled
    rate_work: np.ndarray           # (0,) their rates (not computed)


class Actuation(NamedTuple):
    """Actuated creases of a run: crease ids[k] gets the rest angle base[k] + offsets[s, k]
    during sample s."""

    ids: np.ndarray                 # (n_act,) int64 crease ids
    base: np.ndarray                # (n_act,) rad
    offsets: np.ndarray             # (n_steps, n_act) rad


class Recording(NamedTuple):
    """What :func:`run_steps` records: the sensor creases' fold angles (and rates) at the
    midpoint of every sample, and the positions at the end of every ``x_every``-th."""

    sensor_ids: np.ndarray          # (n_sensors,) int64 crease ids
    phi: np.ndarray                 # (n_steps, n_sensors)
    rate: np.ndarray                # (n_steps, n_sensors) or (n_steps, 0) without rates
    with_rates: bool
    x: np.ndarray                   # (n_steps // x_every, n, 3)
    x_every: int                    # 0: no positions

TWO_PI = 2.0 * math.pi
# Fast-math without 'nnan'/'ninf' and without 'reassoc' (with 'nsz' it folds isfinite(x) to
# true): the divergence checks must still see NaN and Inf (tested).
_FASTMATH = {'nsz', 'arcp', 'contract', 'afn'}
_MOREBITS = 6.123233995736765886130e-17   # pi/4 - fl(pi/4)


# ----------------------------------------------------------------------------- numpy reference

def hinge_gradients_numpy(x: np.ndarray, hinges: np.ndarray):
    """Fold angles phi (k,) and dphi/dx_{p,q,r,v} (k, 4, 3) by the Liu & Paulino formulas."""
    p, q, r, v = (x[hinges[:, c]] for c in range(4))
    r_pq, r_rq, r_pv = p - q, r - q, p - v
    m = np.cross(r_rq, r_pq)
    n = np.cross(r_pq, r_pv)
    lpq2 = np.einsum('ij,ij->i', r_pq, r_pq)
    lpq = np.sqrt(lpq2)
    mm = np.einsum('ij,ij->i', m, m)
    nn = np.einsum('ij,ij->i', n, n)
    phi = np.arctan2(np.einsum('ij,ij->i', np.cross(m, n), r_pq) / lpq,
                     np.einsum('ij,ij->i', m, n))
    phi = np.where(phi < 0.0, phi + TWO_PI, phi)
    d_r = (lpq / mm)[:, None] * m
    d_v = -(lpq / nn)[:, None] * n
    c_p = np.einsum('ij,ij->i', r_pv, r_pq) / lpq2
    c_r = np.einsum('ij,ij->i', r_rq, r_pq) / lpq2
    d_p = (c_p - 1.0)[:, None] * d_v - c_r[:, None] * d_r
    d_q = -(d_p + d_r + d_v)
    return phi, np.stack([d_p, d_q, d_r, d_v], axis=1), r_pq, lpq


def conservative_forces_numpy(model, x: np.ndarray) -> np.ndarray:
    """Bar, hinge (bending + actuation) and gravity forces (n, 3), numpy reference."""
    f = model.mass[:, None] * model.gravity[None, :]
    bi, bj = model.bar_nodes[:, 0], model.bar_nodes[:, 1]
    d = x[bi] - x[bj]
    length = np.linalg.norm(d, axis=1)
    scal = -(model.bar_ea / length) * (length - model.bar_l0) / length
    np.add.at(f, bi, scal[:, None] * d)
    np.add.at(f, bj, -scal[:, None] * d)
    phi, grads, r_pq, lpq = hinge_gradients_numpy(x, model.hinge_nodes)
    dphi = phi - model.rest_angles
    moment = -model.hinge_k * lpq * dphi
    for c in range(4):
        np.add.at(f, model.hinge_nodes[:, c], moment[:, None] * grads[:, c])
    if model.energy_consistent:
        g = (-0.5 * model.hinge_k * dphi * dphi / lpq)[:, None] * r_pq
        np.add.at(f, model.hinge_nodes[:, 0], g)
        np.add.at(f, model.hinge_nodes[:, 1], -g)
    return f


def damping_forces_numpy(model, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Per-bar relative-velocity damping, c = 2 zeta sqrt(K_s m_bar), K_s = EA / l; or, for
    ``materials.damping == 'node'``, the paper's -c_p (v_p - v_avg) with c_p = 2 zeta
    sqrt(K_s,p m_p), K_s,p the mean EA/l of the node's bars, v_avg its neighbours' mean."""
    f = np.zeros_like(v)
    bi, bj = model.bar_nodes[:, 0], model.bar_nodes[:, 1]
    length = np.linalg.norm(x[bi] - x[bj], axis=1)
    if model.materials.damping == 'node':
        ks = model.bar_ea / length
        ks_sum = np.zeros(len(v))
        np.add.at(ks_sum, bi, ks)
        np.add.at(ks_sum, bj, ks)
        for a in range(len(v)):
            nb = model.nbr_idx[model.nbr_ptr[a]:model.nbr_ptr[a + 1]]
            c = 2.0 * model.materials.zeta * np.sqrt(ks_sum[a] / len(nb) * model.mass[a])
            f[a] = -c * (v[a] - v[nb].mean(axis=0))
        return f
    c = 2.0 * model.materials.zeta * np.sqrt(model.bar_ea / length * model.bar_mass)
    dv = c[:, None] * (v[bi] - v[bj])
    np.add.at(f, bi, -dv)
    np.add.at(f, bj, dv)
    return f


def potential_energy_numpy(model, x: np.ndarray) -> float:
    """Elastic (bars + hinges) plus gravitational energy [J] (exists for the 'energy' model)."""
    bi, bj = model.bar_nodes[:, 0], model.bar_nodes[:, 1]
    length = np.linalg.norm(x[bi] - x[bj], axis=1)
    l0 = model.bar_l0
    e_bar = np.sum(model.bar_ea * (length - l0 - l0 * np.log(length / l0)))
    phi, _, _, lpq = hinge_gradients_numpy(x, model.hinge_nodes)
    e_hinge = np.sum(0.5 * model.hinge_k * lpq * (phi - model.rest_angles) ** 2)
    e_grav = -np.sum(model.mass[:, None] * model.gravity[None, :] * x)
    return float(e_bar + e_hinge + e_grav)


# ----------------------------------------------------------------------------- numba fast path

@njit(cache=True, fastmath=_FASTMATH, error_model='numpy', inline='always')
def fold_angle(s, c):
    """atan2(s, c) mapped to [0, 2 pi), within 2 ulp of libm.

    A branch-light Cephes-style arctangent (range reduction to [0, 1], rational minimax
    approximation): about 8x faster than the libm call, which was a quarter of the hinge cost.
    """
    ax = abs(c)
    ay = abs(s)
    swap = ay > ax
    lo = ay if not swap else ax
    hi = ax if not swap else ay
    # reduce to xr in [-0.205, 0.66]: atan(lo/hi) = pi/4 + atan((lo-hi)/(lo+hi)) above 0.66,
    # with a single division either way (shorter dependency chain than lo/hi then (x-1)/(x+1))
    if lo > 0.66 * hi:
        xr = (lo - hi) / (lo + hi)
        base = 0.25 * math.pi
        extra = 0.5 * _MOREBITS
    else:
        xr = lo / hi
        base = 0.0
        extra = 0.0
    z = xr * xr
    num = ((((-8.750608600031904122785e-01 * z - 1.615753718733365076637e+01) * z
             - 7.500855792314704667340e+01) * z - 1.228866684490136173410e+02) * z
           - 6.485021904942025371773e+01)
    den = (((((z + 2.485846490142306297962e+01) * z + 1.650270098316988542046e+02) * z
             + 4.328810604912902668951e+02) * z + 4.853903996359136964868e+02) * z
           + 1.945506571482613964425e+02)
    t = base + (xr + xr * (z * num / den) + extra)
    if swap:
        t = 0.5 * math.pi - t
    if c < 0.0:
        t = math.pi - t
    if s < 0.0:
        t = TWO_PI - t
        if t >= TWO_PI:  # s = -tiny rounds to 2 pi; the range is [0, 2 pi)
            t = 0.0
    return t


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def element_forces(x, vd, damp, mass, gravity, bar_nodes, bar_l0, bar_ea, bar_mass, zeta,
                   hinge_nodes, hinge_k, rest_angles, energy_consistent, f, phi, rate, with_rates,
                   ks_sum):
    """Fills f (n,3) with bar, hinge and gravity forces at x, plus (if ``damp``) the per-bar
    damping forces at velocities vd, and phi with all fold angles.  If ``with_rates``, rate
    (length k <= n_hinges) gets grad(phi) . vd of the first k hinges, i.e. of the creases.
    A non-empty ``ks_sum`` (n,) gets the sum of the current bar stiffnesses EA/l at every node
    (for :func:`add_node_damping`).
    Returns (max |bar strain|, min distance of a fold angle to 0 or 2 pi)."""
    for a in range(x.shape[0]):
        for c in range(3):
            f[a, c] = mass[a] * gravity[c]
    return add_element_forces(x, vd, damp, bar_nodes, bar_l0, bar_ea, bar_mass, zeta,
                              hinge_nodes, hinge_k, rest_angles, energy_consistent, f, phi, rate,
                              with_rates, ks_sum)


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def add_element_forces(x, vd, damp, bar_nodes, bar_l0, bar_ea, bar_mass, zeta, hinge_nodes,
                       hinge_k, rest_angles, energy_consistent, f, phi, rate, with_rates, ks_sum):
    """element_forces without the gravity initialisation: adds to f."""
    max_strain = 0.0
    node_ks = ks_sum.shape[0] > 0
    if node_ks:
        for a in range(ks_sum.shape[0]):
            ks_sum[a] = 0.0
    for b in range(bar_nodes.shape[0]):
        i = bar_nodes[b, 0]
        j = bar_nodes[b, 1]
        d0 = x[i, 0] - x[j, 0]
        d1 = x[i, 1] - x[j, 1]
        d2 = x[i, 2] - x[j, 2]
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        inv_len = 1.0 / length
        ks = bar_ea[b] * inv_len
        stretch = length - bar_l0[b]
        strain = abs(stretch) / bar_l0[b]
        if strain > max_strain:
            max_strain = strain
        if node_ks:
            ks_sum[i] += ks
            ks_sum[j] += ks
        s = -ks * stretch * inv_len
        f[i, 0] += s * d0
        f[i, 1] += s * d1
        f[i, 2] += s * d2
        f[j, 0] -= s * d0
        f[j, 1] -= s * d1
        f[j, 2] -= s * d2
        if damp:
            c = 2.0 * zeta * math.sqrt(ks * bar_mass[b])
            f[i, 0] -= c * (vd[i, 0] - vd[j, 0])
            f[i, 1] -= c * (vd[i, 1] - vd[j, 1])
            f[i, 2] -= c * (vd[i, 2] - vd[j, 2])
            f[j, 0] += c * (vd[i, 0] - vd[j, 0])
            f[j, 1] += c * (vd[i, 1] - vd[j, 1])
            f[j, 2] += c * (vd[i, 2] - vd[j, 2])
    min_wrap = TWO_PI
    for h in range(hinge_nodes.shape[0]):
        p = hinge_nodes[h, 0]
        q = hinge_nodes[h, 1]
        r = hinge_nodes[h, 2]
        v = hinge_nodes[h, 3]
        pq0 = x[p, 0] - x[q, 0]
        pq1 = x[p, 1] - x[q, 1]
        pq2 = x[p, 2] - x[q, 2]
        rq0 = x[r, 0] - x[q, 0]
        rq1 = x[r, 1] - x[q, 1]
        rq2 = x[r, 2] - x[q, 2]
        pv0 = x[p, 0] - x[v, 0]
        pv1 = x[p, 1] - x[v, 1]
        pv2 = x[p, 2] - x[v, 2]
        # m = r_rq x r_pq, n = r_pq x r_pv
        m0 = rq1 * pq2 - rq2 * pq1
        m1 = rq2 * pq0 - rq0 * pq2
        m2 = rq0 * pq1 - rq1 * pq0
        n0 = pq1 * pv2 - pq2 * pv1
        n1 = pq2 * pv0 - pq0 * pv2
        n2 = pq0 * pv1 - pq1 * pv0
        lpq2 = pq0 * pq0 + pq1 * pq1 + pq2 * pq2
        lpq = math.sqrt(lpq2)
        mm = m0 * m0 + m1 * m1 + m2 * m2
        nn = n0 * n0 + n1 * n1 + n2 * n2
        # one division for 1/|r_pq|^2, 1/|m|^2 and 1/|n|^2 (products stay ~1e-20 m^10 here)
        inv_all = 1.0 / (lpq2 * mm * nn)
        inv_lpq2 = mm * nn * inv_all
        # (m x n) . r_pq / |r_pq| = |r_pq| (m . r_pv): the sine part of the fold angle
        s_ = lpq * (m0 * pv0 + m1 * pv1 + m2 * pv2)
        c_ = m0 * n0 + m1 * n1 + m2 * n2
        ang = fold_angle(s_, c_)
        phi[h] = ang
        w = ang if ang < TWO_PI - ang else TWO_PI - ang
        if w < min_wrap:
            min_wrap = w
        dphi = ang - rest_angles[h]
        mom = -hinge_k[h] * lpq * dphi
        fr = lpq * lpq2 * nn * inv_all
        fv = -lpq * lpq2 * mm * inv_all
        dr0, dr1, dr2 = fr * m0, fr * m1, fr * m2
        dv0, dv1, dv2 = fv * n0, fv * n1, fv * n2
        cp = (pv0 * pq0 + pv1 * pq1 + pv2 * pq2) * inv_lpq2 - 1.0
        cr = (rq0 * pq0 + rq1 * pq1 + rq2 * pq2) * inv_lpq2
        dp0 = cp * dv0 - cr * dr0
        dp1 = cp * dv1 - cr * dr1
        dp2 = cp * dv2 - cr * dr2
        dq0 = -(dp0 + dr0 + dv0)
        dq1 = -(dp1 + dr1 + dv1)
        dq2 = -(dp2 + dr2 + dv2)
        gp = 0.0
        if energy_consistent:
            gp = -0.5 * hinge_k[h] * dphi * dphi * (lpq * inv_lpq2)
        f[p, 0] += mom * dp0 + gp * pq0
        f[p, 1] += mom * dp1 + gp * pq1
        f[p, 2] += mom * dp2 + gp * pq2
        f[q, 0] += mom * dq0 - gp * pq0
        f[q, 1] += mom * dq1 - gp * pq1
        f[q, 2] += mom * dq2 - gp * pq2
        f[r, 0] += mom * dr0
        f[r, 1] += mom * dr1
        f[r, 2] += mom * dr2
        f[v, 0] += mom * dv0
        f[v, 1] += mom * dv1
        f[v, 2] += mom * dv2
        if with_rates and h < rate.shape[0]:
            rate[h] = (dp0 * vd[p, 0] + dp1 * vd[p, 1] + dp2 * vd[p, 2]
                       + dq0 * vd[q, 0] + dq1 * vd[q, 1] + dq2 * vd[q, 2]
                       + dr0 * vd[r, 0] + dr1 * vd[r, 1] + dr2 * vd[r, 2]
                       + dv0 * vd[v, 0] + dv1 * vd[v, 1] + dv2 * vd[v, 2])
    return max_strain, min_wrap


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def hinge_angles_rates(x, v, hinge_nodes, ids, phi_out, rate_out, with_rates):
    """Fold angles (and rates dphi/dt = grad(phi) . v) of the hinges ``ids``."""
    for k in range(ids.shape[0]):
        h = ids[k]
        p = hinge_nodes[h, 0]
        q = hinge_nodes[h, 1]
        r = hinge_nodes[h, 2]
        w = hinge_nodes[h, 3]
        pq0 = x[p, 0] - x[q, 0]
        pq1 = x[p, 1] - x[q, 1]
        pq2 = x[p, 2] - x[q, 2]
        rq0 = x[r, 0] - x[q, 0]
        rq1 = x[r, 1] - x[q, 1]
        rq2 = x[r, 2] - x[q, 2]
        pv0 = x[p, 0] - x[w, 0]
        pv1 = x[p, 1] - x[w, 1]
        pv2 = x[p, 2] - x[w, 2]
        m0 = rq1 * pq2 - rq2 * pq1
        m1 = rq2 * pq0 - rq0 * pq2
        m2 = rq0 * pq1 - rq1 * pq0
        n0 = pq1 * pv2 - pq2 * pv1
        n1 = pq2 * pv0 - pq0 * pv2
        n2 = pq0 * pv1 - pq1 * pv0
        lpq2 = pq0 * pq0 + pq1 * pq1 + pq2 * pq2
        lpq = math.sqrt(lpq2)
        s_ = lpq * (m0 * pv0 + m1 * pv1 + m2 * pv2)
        c_ = m0 * n0 + m1 * n1 + m2 * n2
        ang = fold_angle(s_, c_)
        phi_out[k] = ang
        if with_rates:
            mm = m0 * m0 + m1 * m1 + m2 * m2
            nn = n0 * n0 + n1 * n1 + n2 * n2
            fr = lpq / mm
            fv = -lpq / nn
            cp = (pv0 * pq0 + pv1 * pq1 + pv2 * pq2) / lpq2 - 1.0
            cr = (rq0 * pq0 + rq1 * pq1 + rq2 * pq2) / lpq2
            acc = 0.0
            for c in range(3):
                mc = m0 if c == 0 else (m1 if c == 1 else m2)
                nc = n0 if c == 0 else (n1 if c == 1 else n2)
                dr = fr * mc
                dv = fv * nc
                dp = cp * dv - cr * dr
                dq = -(dp + dr + dv)
                acc += dp * v[p, c] + dq * v[q, c] + dr * v[r, c] + dv * v[w, c]
            rate_out[k] = acc


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def add_node_damping(vd, f, mass, zeta, nbr_ptr, nbr_idx, ks_sum):
    """The paper's damping: node p gets -c_p (v_p - v_avg,p), v_avg,p the mean velocity of its
    bar neighbours, c_p = 2 zeta sqrt(K_s,p m_p) with K_s,p the mean current EA/l of its bars
    (``ks_sum``: their sum, as add_element_forces leaves it)."""
    n = vd.shape[0]
    for a in range(n):
        lo = nbr_ptr[a]
        hi = nbr_ptr[a + 1]
        if hi == lo:
            continue
        inv = 1.0 / (hi - lo)
        c = 2.0 * zeta * math.sqrt(ks_sum[a] * inv * mass[a])
        for k in range(3):
            avg = 0.0
            for e in range(lo, hi):
                avg += vd[nbr_idx[e], k]
            f[a, k] -= c * (vd[a, k] - avg * inv)


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def hold_coordinates(v, inv_mass_free):
    """Zeroes the velocity of the held coordinates (inv_mass_free 0).  Every entry point of
    the step calls it once: the kicks then keep it zero (their acceleration there is f * 0),
    so dkd_step needs no test per coordinate."""
    for a in range(v.shape[0]):
        for c in range(3):
            if inv_mass_free[a, c] == 0.0:
                v[a, c] = 0.0


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def dkd_step(x, v, acc, dt, args, work, phi, rate, with_rates):
    """One drift-kick-drift (position Verlet) step, in place on x, v and acc.  ``args``:
    the model's arrays (:class:`ModelArrays`); ``work``: :class:`StepWork` (its f, vm and
    scratch).

    Leaves in phi (and rate) the fold angles (and rates) at the half-step position, i.e. at
    the midpoint of the step: that is where the sensors are sampled.

    Forces are evaluated once, at the half-step position.  Damping, linear in velocity, needs
    the midpoint velocity; it is predicted as v + dt/2 * acc with acc the previous step's
    acceleration (second order, no extra force pass).  Entries of inv_mass_free are 0 for held
    coordinates, so a velocity that enters as 0 there (:func:`hold_coordinates`, which every
    caller runs first) stays 0.  Returns (max |bar strain|, min fold-angle distance
    to 0/2 pi, all finite, min reaction of the push-only supports [N], +inf without any).
    """
    inv_mass_free = args.inv_mass_free
    mass = args.mass
    gravity = args.gravity
    zeta = args.zeta
    push_dofs = args.push_dofs
    f = work.f
    vm = work.vm
    scratch = work.scratch
    n = x.shape[0]
    h = 0.5 * dt
    for a in range(n):
        for c in range(3):
            x[a, c] += h * v[a, c]
            vm[a, c] = v[a, c] + h * acc[a, c]
            f[a, c] = mass[a] * gravity[c]
    node_damping = args.damping_mode == 1
    stats = add_element_forces(x, vm, not node_damping, args.bar_nodes, args.bar_l0,
                               args.bar_ea, args.bar_mass, zeta, args.hinge_nodes, args.hinge_k,
                               args.rest_angles, args.energy_consistent, f, phi, rate,
                               with_rates, scratch if node_damping else scratch[:0])
    if node_damping:
        add_node_damping(vm, f, mass, zeta, args.nbr_ptr, args.nbr_idx, scratch)
    # a push-only support (the table) holds its coordinate with the reaction -f, which must
    # not pull: a negative reaction means the node would lift off
    reaction = math.inf
    for k in range(push_dofs.shape[0]):
        r = -f[push_dofs[k] // 3, push_dofs[k] % 3]
        if r < reaction:
            reaction = r
    # NaN/Inf anywhere (a velocity, hence a position, a bar length or a fold angle) makes this
    # sum non-finite; three partial sums keep the add chain short (no reassociation allowed).
    s0 = stats[0] + stats[1]
    s1 = 0.0
    s2 = 0.0
    for a in range(n):
        acc[a, 0] = f[a, 0] * inv_mass_free[a, 0]
        acc[a, 1] = f[a, 1] * inv_mass_free[a, 1]
        acc[a, 2] = f[a, 2] * inv_mass_free[a, 2]
        v[a, 0] += dt * acc[a, 0]
        v[a, 1] += dt * acc[a, 1]
        v[a, 2] += dt * acc[a, 2]
        x[a, 0] += h * v[a, 0]
        x[a, 1] += h * v[a, 1]
        x[a, 2] += h * v[a, 2]
        s0 += v[a, 0]
        s1 += v[a, 1]
        s2 += v[a, 2]
    return stats[0], stats[1], math.isfinite(s0 + s1 + s2), reaction


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def sample_step(x, v, acc, dt, substeps, args, work, phi, rate, with_rates, strain_limit,
                wrap_margin):
    """One control period (sample) of length dt as ``substeps`` (odd) DKD steps of dt/substeps
    with the rest angles as they are (``args``: :class:`ModelArrays`, ``work``:
    :class:`StepWork`).  phi (rate) gets the fold angles (rates) at the midpoint of the middle
    sub-step, which is the midpoint of the sample, as with one step.  Returns the kernel status
    (checked after every sub-step)."""
    h = dt / substeps
    mid = substeps // 2
    for k in range(substeps):
        if k == mid:
            status = step_status(dkd_step(x, v, acc, h, args, work, phi, rate, with_rates),
                                 strain_limit, wrap_margin)
        else:
            status = step_status(dkd_step(x, v, acc, h, args, work, work.phi_work,
                                          work.rate_work, False), strain_limit, wrap_margin)
        if status != STATUS_OK:
            return status
    return STATUS_OK


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy', inline='always')
def step_status(stats, strain_limit, wrap_margin):
    """The kernel status of one dkd_step's (strain, wrap, finite, reaction)."""
    strain, wrap, ok, reaction = stats
    if not ok:
        return STATUS_NONFINITE
    if strain > strain_limit:
        return STATUS_STRAIN
    if wrap < wrap_margin:
        return STATUS_WRAP
    if reaction < 0.0:
        return STATUS_LIFTOFF
    return STATUS_OK


@njit(cache=True, fastmath=_FASTMATH, error_model='numpy')
def run_steps(x, v, acc, n_steps, dt, substeps, args, actuation, record, strain_limit,
              wrap_margin):
    """n_steps samples (each ``substeps`` DKD steps) of the model ``args``
    (:class:`ModelArrays`); the creases of ``actuation`` (:class:`Actuation`) get rest angle
    base + offsets[s] during sample s.  Records (:class:`Recording`) the sensor angles (and
    rates) at the midpoint of sample s into record.phi[s] (record.rate[s]) and, every
    record.x_every samples, the positions at the end of the sample into record.x.
    Returns (status, samples done)."""
    rest_angles = args.rest_angles
    sensor_ids = record.sensor_ids
    with_rates = record.with_rates
    rec_x_every = record.x_every
    act_ids = actuation.ids
    n = x.shape[0]
    work = StepWork(np.empty((n, 3)), np.empty((n, 3)), np.empty(n),
                    np.empty(rest_angles.shape[0]), np.empty(0))
    phi = np.empty(rest_angles.shape[0])
    n_sens = sensor_ids.shape[0]
    rate = np.empty(sensor_ids.max() + 1 if n_sens > 0 and with_rates else 0)
    n_act = act_ids.shape[0]
    hold_coordinates(v, args.inv_mass_free)
    for s in range(n_steps):
        for k in range(n_act):
            rest_angles[act_ids[k]] = actuation.base[k] + actuation.offsets[s, k]
        # one step per sample called directly: through sample_step it measured 3-4 % slower
        # (docs/BENCHMARKS.md).  Bit-identity with the closed loop and FixedStepIntegrator.step
        # (both through sample_step) is tested: with fast-math 'contract', LLVM may fuse
        # multiply-adds differently wherever it inlines the step.
        if substeps == 1:
            status = step_status(dkd_step(x, v, acc, dt, args, work, phi, rate, with_rates),
                                 strain_limit, wrap_margin)
        else:
            status = sample_step(x, v, acc, dt, substeps, args, work, phi, rate, with_rates,
                                 strain_limit, wrap_margin)
        if status != STATUS_OK:
            return status, s
        for k in range(n_sens):
            record.phi[s, k] = phi[sensor_ids[k]]
            if with_rates:
                record.rate[s, k] = rate[sensor_ids[k]]
        if rec_x_every > 0 and (s + 1) % rec_x_every == 0:
            record.x[(s + 1) // rec_x_every - 1, :, :] = x
    return STATUS_OK, n_steps
