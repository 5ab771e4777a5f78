"""Compiled crawler loop: the sheet's drift-kick-drift step plus ground contact and anchors,
with the feedback creases driven by the teacher (training) or the readout (closed loop).

The step mirrors physics.kernels.dkd_step (same force kernel, same midpoint sampling); it is a
separate function so that the sheet kernels, which the bit-for-bit tests pin, stay untouched.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..physics import kernels
from ..reservoir.loop import feedback_rest_angles, readout_output

__all__ = ['crawl_loop', 'crawl_step', 'fold_measure', 'update_anchors', 'Anchors', 'Ground',
           'CrawlWork', 'CrawlRecord']


class Anchors(NamedTuple):
    """The anchors (one per bottom row of each strip) as the compiled loop reads them: the
    rows and the rule's parameters (from the design) and the anchor state, updated in place."""

    nodes: np.ndarray               # (n_anchors, n) int64: each anchor row's nodes
    creases: np.ndarray             # (n_anchors, k) int64: creases touching the row, -1 padded
    band: float                     # rad: grip above +band, release below -band
    damping: float                  # N s/m tangential grip per node; 0: kinematic anchor
    engage_time: float              # s, time constant of the grip
    anchored: np.ndarray            # (n_anchors,) bool, state: engaged
    grip: np.ndarray                # (n_anchors,) state: grip in [0, 1], follows anchored
    grip_scale: np.ndarray          # (n_anchors,) grip strength per anchor (turning)
    ref: np.ndarray                 # (n_hinges,) fold angles the measure is taken against
    stiffness: float                # N/m tangential spring to the engage point (0: none)
    held: np.ndarray                # (n_anchors,) bool, state: its engage point is set
    points: np.ndarray              # (n, 2) state: each node's engage point [m]
    axes: np.ndarray                # (3,) 1.0 on the axes a kinematic anchor holds, else 0.0


class Ground(NamedTuple):
    """The ground plane z = 0: penalty contact, elasto-plastic Coulomb friction and its
    state, the stick points (updated in place)."""

    stiffness: float                # N/m per node in contact
    damping: float                  # N s/m per node in contact
    friction: float                 # Coulomb coefficient mu
    friction_stiffness: float       # N/m, tangential spring to the stick point
    friction_damping: float         # N s/m, tangential damper of a node in contact
    stick: np.ndarray               # (n, 2) stick points [m], state


class CrawlWork(NamedTuple):
    """Scratch arrays of :func:`crawl_step`, allocated once by the caller."""

    f: np.ndarray                   # (n, 3) forces
    vm: np.ndarray                  # (n, 3) predicted midpoint velocities
    inv: np.ndarray                 # (n,) 1/m_p
    keep: np.ndarray                # (n,) velocity kept on a kinematic anchor's axes (1: free)
    drag: np.ndarray                # (n,) the grips' tangential drag coefficients
    spring: np.ndarray              # (n,) the grips' tangential spring constants


class CrawlRecord(NamedTuple):
    """What :func:`crawl_loop` records per step (and x every ``x_every`` steps)."""

    phi: np.ndarray                 # (n_steps, N_s) mid-step sensor fold angles
    z: np.ndarray                   # (n_steps, n_out) readout outputs (closed loop)
    anchored: np.ndarray            # (n_steps, n_anchors) bool
    grip: np.ndarray                # (n_steps, n_anchors)
    centroid: np.ndarray            # (n_steps, 3) after the step
    x: np.ndarray                   # (n_steps // x_every, n, 3)
    x_every: int                    # 0: no positions
    x_first: np.ndarray             # (n, 3) after the first step (the first body pose)


@njit(cache=True, fastmath=kernels._FASTMATH, error_model='numpy')
def _ground_forces(x, vm, f, ground):
    """Penalty contact below z = 0, and elasto-plastic Coulomb friction: a node in contact is
    tied to a stick point by a tangential spring k_t (damper c_t); where the spring force
    would exceed mu F_n the stick point slides along, so the node slips at |F_t| = mu F_n.
    Unlike velocity-regularised friction this holds a static load without creep."""
    stick = ground.stick
    k_g = ground.stiffness
    c_g = ground.damping
    mu = ground.friction
    k_t = ground.friction_stiffness
    c_t = ground.friction_damping
    for a in range(x.shape[0]):
        depth = -x[a, 2]
        fn = k_g * depth - c_g * vm[a, 2] if depth > 0.0 else 0.0
        if fn <= 0.0:
            stick[a, 0] = x[a, 0]        # not in contact: the stick point follows the node
            stick[a, 1] = x[a, 1]
            continue
        f[a, 2] += fn
        dx = x[a, 0] - stick[a, 0]
        dy = x[a, 1] - stick[a, 1]
        limit = mu * fn / k_t
        d = math.sqrt(dx * dx + dy * dy)
        if d > limit:                     # slip: drag the stick point behind the node
            scale = limit / d
            dx *= scale
            dy *= scale
            stick[a, 0] = x[a, 0] - dx
            stick[a, 1] = x[a, 1] - dy
        f[a, 0] -= k_t * dx + c_t * vm[a, 0]
        f[a, 1] -= k_t * dy + c_t * vm[a, 1]


# no fastmath: the gait node evaluates the same rule outside the loop and must get the same bits
@njit(cache=True, error_model='numpy')
def fold_measure(phi, rest, creases):
    """Mean over the row's creases (ids, -1 padded) of |phi - pi| - |rest - pi|."""
    s = 0.0
    n = 0
    for c in creases:
        if c < 0:
            continue
        s += abs(phi[c] - math.pi) - abs(rest[c] - math.pi)
        n += 1
    return s / n if n else 0.0


@njit(cache=True, error_model='numpy')
def update_anchors(phi, ref, anchor_creases, band, anchored):
    """The anchoring rule with hysteresis, in place: an anchor engages once its row's fold
    measure against ``ref`` exceeds +band and lets go below -band.  ``phi``: all crease
    angles (indexed by crease id)."""
    for g in range(anchor_creases.shape[0]):
        e = fold_measure(phi, ref, anchor_creases[g])
        if anchored[g] and e < -band:
            anchored[g] = False
        elif not anchored[g] and e > band:
            anchored[g] = True


@njit(cache=True, fastmath=kernels._FASTMATH, error_model='numpy')
def crawl_step(x, v, acc, dt, args, anchors, ground, work, phi, centroid, strain_limit,
               wrap_margin):
    """One drift-kick-drift step (as kernels.dkd_step, plus the ground and the anchors) of the
    model ``args`` (kernels.ModelArrays) with the rest angles as they are.  The anchor grips
    (:class:`Anchors`) first follow ``anchored`` (first-order, time constant engage_time);
    with anchor damping c > 0 a grip is a tangential drag c * grip_scale * grip on its row's
    nodes, plus with anchor stiffness k > 0 a spring k * grip_scale * grip pulling each node
    back to where it was when the anchor engaged (so an engaged anchor holds its nodes up to
    F / k, ramped in with the grip), both integrated implicitly (stable however strong); with
    c = 0 an engaged anchor holds its nodes fixed on its axes (ideal kinematic anchor), the
    hold ramped in linearly over engage_time and let go at once.  ``ground``:
    :class:`Ground`.  Writes the mid-step fold angles into phi and the centroid after the
    step; returns the kernel status.  ``work``: :class:`CrawlWork`, scratch allocated once by
    the caller."""
    mass = args.mass
    gravity = args.gravity
    anchor_nodes = anchors.nodes
    anchored = anchors.anchored
    grip = anchors.grip
    grip_scale = anchors.grip_scale
    anchor_c = anchors.damping
    anchor_tau = anchors.engage_time
    axes = anchors.axes
    f = work.f
    vm = work.vm
    inv = work.inv
    keep = work.keep
    drag = work.drag
    spring = work.spring
    points = anchors.points
    anchor_k = anchors.stiffness
    n = x.shape[0]
    rate = np.empty(0)
    for a in range(n):
        inv[a] = 1.0 / mass[a]
        keep[a] = 1.0
        drag[a] = 0.0
        spring[a] = 0.0
    for g in range(anchor_nodes.shape[0]):
        if anchor_c > 0.0:
            grip[g] += ((1.0 if anchored[g] else 0.0) - grip[g]) * min(1.0, dt / anchor_tau)
        elif anchored[g]:
            # kinematic: the hold ramps in linearly over engage_time (a node stopped at once
            # jolts the sheet) and lets go at once (a held node starts from rest)
            grip[g] = min(1.0, grip[g] + dt / anchor_tau)
        else:
            grip[g] = 0.0
        if anchor_k > 0.0:
            if anchored[g] and not anchors.held[g]:      # engaged now: here it holds
                for a in anchor_nodes[g]:
                    points[a, 0] = x[a, 0]
                    points[a, 1] = x[a, 1]
            anchors.held[g] = anchored[g]
        for a in anchor_nodes[g]:
            if anchor_c > 0.0:
                drag[a] = anchor_c * grip_scale[g] * grip[g]
                if anchor_k > 0.0:
                    spring[a] = anchor_k * grip_scale[g] * grip[g]
            elif grip[g] > 0.0:
                keep[a] = min(keep[a], 1.0 - min(1.0, grip_scale[g] * grip[g]))
    h = 0.5 * dt
    for a in range(n):
        for c in range(3):
            if keep[a] == 0.0 and axes[c] > 0.0:
                v[a, c] = 0.0            # fully held: not even the first half-drift moves it
            x[a, c] += h * v[a, c]
            vm[a, c] = v[a, c] + h * acc[a, c]
            f[a, c] = mass[a] * gravity[c]
    stats = kernels.add_element_forces(x, vm, True, args.bar_nodes, args.bar_l0, args.bar_ea,
                                       args.bar_mass, args.zeta, args.hinge_nodes, args.hinge_k,
                                       args.rest_angles, args.energy_consistent, f, phi, rate,
                                       False, rate)   # rate, ks_sum: empty
    _ground_forces(x, vm, f, ground)
    tot = stats[0] + stats[1]
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for a in range(n):
        for c in range(3):
            if c < 2 and spring[a] > 0.0:
                # the spring at the end-of-step position x + h vn, implicitly in vn
                fs = f[a, c] - spring[a] * (x[a, c] - points[a, c])
                vn = (v[a, c] + dt * fs * inv[a]) / (1.0 + dt * (drag[a] + h * spring[a]) * inv[a])
                acc[a, c] = (vn - v[a, c]) / dt
                v[a, c] = vn
            elif c < 2 and drag[a] > 0.0:
                vn = (v[a, c] + dt * f[a, c] * inv[a]) / (1.0 + dt * drag[a] * inv[a])
                acc[a, c] = (vn - v[a, c]) / dt
                v[a, c] = vn
            elif keep[a] < 1.0 and axes[c] > 0.0:
                # a kinematic anchor's axis: keep * the free update; held fixed at keep 0
                vn = keep[a] * (v[a, c] + dt * f[a, c] * inv[a])
                acc[a, c] = (vn - v[a, c]) / dt
                v[a, c] = vn
            else:
                acc[a, c] = f[a, c] * inv[a]
                v[a, c] += dt * acc[a, c]
            x[a, c] += h * v[a, c]
            tot += v[a, c]
        cx += x[a, 0]
        cy += x[a, 1]
        cz += x[a, 2]
    centroid[0] = cx / n
    centroid[1] = cy / n
    centroid[2] = cz / n
    if not math.isfinite(tot):
        return kernels.STATUS_NONFINITE
    if stats[0] > strain_limit:
        return kernels.STATUS_STRAIN
    if stats[1] < wrap_margin:
        return kernels.STATUS_WRAP
    return kernels.STATUS_OK


@njit(cache=True, fastmath=kernels._FASTMATH, error_model='numpy')
def crawl_loop(x, v, acc, n_steps, dt, args, layout, anchors, ground, z_drive, in_offsets,
               closed, weights,
               z_prev, history, hold_first, use_anchors, capture_ref, record, strain_limit,
               wrap_margin):
    """n_steps of the crawler (model ``args``: kernels.ModelArrays, crease ``layout``:
    reservoir.loop.LayoutArrays).  Input crease k gets phi0 + in_offsets[s, k] (turning);
    feedback crease k gets
    phi0 + W_fb tanh(z) with z = z_drive[s] (teacher forcing: the teacher of step s, already
    delayed) or, when ``closed``, the readout output (``weights``) of the previous step
    (z_prev, updated in place).  With a ``history`` of d > 0 samples (d, n_sensors: the
    sensor angles of the d samples before this run, oldest first; with ``hold_first`` the
    run's first sample stands for all of them, as for a run from rest) the readout reads
    sample s and sample s - d, [phi_s, phi_(s-d)] (crawler.gait.delayed_states); d = 0:
    phi_s alone.  After each step the anchoring rule (update_anchors, against
    ``anchors.ref``; with ``capture_ref`` the first step's fold angles become the reference)
    sets ``anchors.anchored`` for the next step, as the gait node does over DDS.  Records
    (:class:`CrawlRecord`) the mid-step sensor angles, the outputs, the anchor states and
    grips, the centroid, and every x_every steps x.  Returns (status, steps done)."""
    fb_ids = layout.feedback_ids
    sensor_ids = layout.sensor_ids
    rest_angles = args.rest_angles
    anchor_ref = anchors.ref
    anchored = anchors.anchored
    rec_phi = record.phi
    x_every = record.x_every
    n_out = z_drive.shape[1]
    phi = np.empty(args.hinge_nodes.shape[0])
    fb_rest = np.empty(fb_ids.shape[0])
    z = np.empty(n_out)
    centroid = np.empty(3)
    n_s = sensor_ids.shape[0]
    d = history.shape[0]
    state = np.empty(2 * n_s if d > 0 else n_s)
    n = x.shape[0]
    work = CrawlWork(np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n), np.empty(n),
                     np.empty(n))
    in_ids = layout.input_ids
    for s in range(n_steps):
        for k in range(in_ids.shape[0]):
            rest_angles[in_ids[k]] = layout.input_base[k] + in_offsets[s, k]
        zc = z_prev if closed else z_drive[s]
        feedback_rest_angles(layout.feedback_base, layout.feedback_w, layout.feedback_group, zc,
                             fb_rest)
        for k in range(fb_ids.shape[0]):
            rest_angles[fb_ids[k]] = fb_rest[k]
        status = crawl_step(x, v, acc, dt, args, anchors, ground, work, phi, centroid,
                            strain_limit, wrap_margin)
        if status != kernels.STATUS_OK:
            return status, s
        for i in range(n_s):
            rec_phi[s, i] = phi[sensor_ids[i]]
        if closed:
            for i in range(n_s):
                state[i] = rec_phi[s, i]
            if d > 0:
                for i in range(n_s):
                    state[n_s + i] = (rec_phi[s - d, i] if s >= d else
                                      rec_phi[0, i] if hold_first else history[s, i])
            readout_output(weights, state, z)
            for j in range(n_out):
                z_prev[j] = z[j]
                record.z[s, j] = z[j]
        if use_anchors:
            if capture_ref and s == 0:
                for c in range(anchor_ref.shape[0]):
                    anchor_ref[c] = phi[c]
            update_anchors(phi, anchor_ref, anchors.creases, anchors.band, anchored)
        for g in range(anchors.nodes.shape[0]):
            record.anchored[s, g] = anchored[g]
            record.grip[s, g] = anchors.grip[g]
        for c in range(3):
            record.centroid[s, c] = centroid[c]
        if s == 0:
            for i in range(n):
                for c in range(3):
                    record.x_first[i, c] = x[i, c]
        if x_every > 0 and (s + 1) % x_every == 0:
            record.x[(s + 1) // x_every - 1] = x
    return kernels.STATUS_OK, n_steps
