"""Training the crawler's reservoir and running the peristaltic gait (paper section 5).

The two strips are the reservoir: every crease is a sensor; four groups of feedback creases
(front and back half of each strip).  Output z1 drives the front groups, z2 the back groups;
the back half's weights are the front half's with the opposite sign, crease by mirrored
crease (the paper: "equal but opposite"), and both strips get the same weights.  The targets
are harmonics with a pi/2 phase offset, z1 = A sin(w t), z2 = A sin(w t - pi/2), so the fold
wave runs from head to tail while the anchors follow the folding of the bottom rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..physics import kernels
from ..physics.errors import ParameterError, SimulationDiverged
from ..physics.integrate import State, divergence_cause
from ..physics.model import Materials
from ..reservoir.loop import Reservoir
from ..reservoir.readout import combined_mse, fit_readout, mse
from .dynamics import crawl_loop
from .robot import Crawler, CrawlerDesign, build_crawler

__all__ = ['GaitSettings', 'CrawlerReservoir', 'train_gait', 'run_gait',
           'gait_targets', 'locomotion_metrics', 'heading']


STRAIN_LIMIT = 0.2      # bar strain at which the crawler run stops as diverged
WRAP_MARGIN = 0.05      # rad: fold angle this close to 0 or 2 pi stops it


@dataclass(frozen=True)
class GaitSettings:
    period: float = 4.0            # s, of the harmonics
    amplitude: float = 1.0         # of the targets (dimensionless)
    train: float = 100.0           # s of teacher forcing (paper)
    washout: float = 15.0          # s discarded (paper)
    closed_loop: float = 10.0      # s of closed loop scored by the MSE after training
    settle: float = 1.0            # s at rest on the ground before anything is driven
    feedback_fraction: float = 0.5  # of the front-half creases of a strip (then mirrored)
    w_fb: float = 0.5              # rad
    state_noise: float = 1e-5
    teacher_noise: float = 0.003
    seed: int = 0
    noise_seed: int = 1
    dt: float = 1e-3

    def validate(self) -> None:
        for name in ('period', 'amplitude', 'train', 'closed_loop', 'dt', 'w_fb'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f'gait.{name}', v, '> 0')
        for name in ('washout', 'settle', 'state_noise', 'teacher_noise'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ParameterError(f'gait.{name}', v, '>= 0')
        if self.washout >= self.train:
            raise ParameterError('gait.washout', self.washout, f'< train = {self.train} s')
        if not 0 < self.feedback_fraction <= 1:
            raise ParameterError('gait.feedback_fraction', self.feedback_fraction, '(0, 1]')


def gait_targets(t: np.ndarray, s: GaitSettings) -> np.ndarray:
    w = 2 * np.pi / s.period
    return s.amplitude * np.column_stack([np.sin(w * t), np.sin(w * t + np.pi / 2)])


def heading(x: np.ndarray, crawler: Crawler) -> float:
    """Angle [rad] of the body axis (tail-row centroid to head-row centroid) from +y, positive
    to the left (counter-clockwise seen from above)."""
    rest = crawler.model.sheet.nodes[:, 1]
    head = rest >= rest.max() - 1e-9
    tail = rest <= rest.min() + 1e-9
    d = x[head].mean(axis=0) - x[tail].mean(axis=0)
    return float(np.arctan2(-d[0], d[1]))


class CrawlerReservoir:
    """The crawler with its feedback layout, and the state it is in."""

    def __init__(self, settings: GaitSettings | None = None, design: CrawlerDesign | None = None,
                 materials: Materials | None = None) -> None:
        self.settings = s = settings or GaitSettings()
        s.validate()
        probe = build_crawler(design, materials)
        fb, group, w = self._layout(probe, s)
        self.crawler = build_crawler(design, materials, actuated=fb)
        self.feedback_ids = fb
        self.feedback_group = group
        self.w_fb = w
        self.sensor_ids = np.arange(self.crawler.model.n_creases, dtype=np.int64)
        m = self.crawler.model
        self.x = m.sheet.nodes.copy()
        self.v = np.zeros_like(self.x)
        self.acc = np.zeros_like(self.x)
        self.anchored = np.zeros(self.crawler.n_anchors, dtype=np.bool_)
        self.stick = self.x[:, :2].copy()
        self.anchor_ref = m.sheet.rest_angles.copy()
        self.t = 0.0

    @staticmethod
    def _layout(c: Crawler, s: GaitSettings):
        n, m = c.design.strip.n, c.design.strip.m
        nc = c.strip_creases
        bars = c.model.sheet.bars[c.model.hinge_bar[:nc]]          # left strip's creases
        rows = bars // n                                            # j of both end nodes
        cols = bars % n

        def key(i_cols, j_rows):
            return tuple(sorted(zip(i_cols.tolist(), j_rows.tolist())))
        index = {key(cols[k], rows[k]): k for k in range(nc)}
        front = np.flatnonzero(rows.mean(axis=1) > (m - 1) / 2)
        rng = np.random.default_rng(s.seed)
        chosen = np.sort(rng.permutation(front)[:max(1, int(round(s.feedback_fraction * len(front))))])
        mags = s.w_fb * rng.uniform(0.5, 1.0, len(chosen)) * rng.choice([-1.0, 1.0], len(chosen))
        ids, groups, weights = [], [], []
        for k, wk in zip(chosen, mags):
            # the mirror crease: node (i, j) -> (i, m - 1 - j), front half to back half
            mirror = index.get(key(cols[k], m - 1 - rows[k]))
            if mirror is None:
                raise ParameterError('crawler.strip', 'asymmetric', 'a strip symmetric front to back')
            for off in (0, nc):                       # left strip, then the same on the right
                ids += [int(k) + off, int(mirror) + off]
                groups += [0, 1]
                weights += [float(wk), -float(wk)]
        return np.array(ids, dtype=np.int64), np.array(groups, dtype=np.int64), np.array(weights)

    # -- running
    def run(self, n_steps: int, z_drive: np.ndarray | None = None, weights: np.ndarray | None = None,
            z_prev: np.ndarray | None = None, gains: np.ndarray | None = None,
            anchors: bool = True, x_every: int = 0) -> dict[str, np.ndarray]:
        """n_steps from the current state: teacher forcing with z_drive (n_steps, 2), or the
        closed loop with weights (from z_prev).  gains (n_steps, n_fb) scale each feedback
        crease's actuation (turning); default 1."""
        m, s = self.crawler.model, self.settings
        d = self.crawler.design
        closed = weights is not None
        n_fb = len(self.feedback_ids)
        z_drive = np.zeros((n_steps, 2)) if z_drive is None else np.ascontiguousarray(z_drive, dtype=float)
        gains = np.ones((n_steps, n_fb)) if gains is None else np.ascontiguousarray(gains, dtype=float)
        w = np.zeros((1 + len(self.sensor_ids), 2)) if weights is None else np.ascontiguousarray(weights, dtype=float)
        zp = np.zeros(2) if z_prev is None else np.array(z_prev, dtype=float)
        rec = {'phi': np.empty((n_steps, len(self.sensor_ids))), 'z': np.zeros((n_steps, 2)),
               'anchored': np.empty((n_steps, self.crawler.n_anchors), dtype=np.bool_),
               'centroid': np.empty((n_steps, 3)),
               'x': np.empty((n_steps // x_every if x_every else 0, m.n_nodes, 3))}
        base = m.sheet.rest_angles[self.feedback_ids].copy()
        sim = m.materials
        status, done = crawl_loop(
            self.x, self.v, self.acc, n_steps, s.dt, m.mass, m.gravity, m.bar_nodes, m.bar_l0,
            m.bar_ea, m.bar_mass, sim.zeta, m.hinge_nodes, m.hinge_k, m.rest_angles,
            m.energy_consistent, self.feedback_ids, base, self.w_fb,
            self.feedback_group, gains, z_drive, closed, w, self.sensor_ids, zp,
            self.crawler.anchor_nodes, self.crawler.anchor_creases, self.anchor_ref, d.anchor_band,
            self.anchored, anchors, self.stick, d.ground_stiffness, d.ground_damping, d.friction,
            d.friction_stiffness, d.friction_damping,
            rec['phi'], rec['z'], rec['anchored'], rec['centroid'], rec['x'], x_every,
            STRAIN_LIMIT, WRAP_MARGIN)
        if status != kernels.STATUS_OK:
            cause = divergence_cause(m, State(self.x, self.v), status, STRAIN_LIMIT, WRAP_MARGIN)
            raise SimulationDiverged(done, self.t + done * s.dt, f'crawler: {cause}')
        self.t += n_steps * s.dt
        rec['z_prev'] = zp
        return rec

    def settle(self) -> None:
        """Rest on the ground under gravity, unactuated; the settled fold angles become the
        anchors' reference."""
        n = int(round(self.settings.settle / self.settings.dt))
        if n:
            rec = self.run(n, anchors=False)
            self.anchor_ref = self.crawler.model.sheet.rest_angles.copy()
            self.anchor_ref[:len(self.sensor_ids)] = rec['phi'][-1]


def train_gait(res: CrawlerReservoir, anchors: bool = True) -> tuple[np.ndarray, dict[str, Any], dict[str, np.ndarray]]:
    """Settles, teacher-forces for ``train`` s, fits the readout on the span after the washout,
    then runs ``closed_loop`` s on: returns the weights, the MSE figures and the records."""
    s = res.settings
    res.settle()
    n = int(round(s.train / s.dt))
    m = int(round(s.closed_loop / s.dt))
    t = (np.arange(n + m) + 0.5) * s.dt
    target = gait_targets(t, s)
    rng = np.random.default_rng(s.noise_seed)
    teacher = target[:n] + (s.teacher_noise * rng.standard_normal((n, 2)) if s.teacher_noise else 0)
    z_drive = np.vstack([np.zeros((1, 2)), teacher[:-1]])          # one step delay
    rec = res.run(n, z_drive=z_drive, anchors=anchors)
    w0 = int(round(s.washout / s.dt))
    weights = fit_readout(rec['phi'][w0:], target[w0:n], noise=s.state_noise, rng=rng)
    z_last = Reservoir.output(weights, rec['phi'][-1])
    cl = res.run(m, weights=weights, z_prev=z_last, anchors=anchors)
    per = mse(target[n:], cl['z'])
    fitted = weights[0] + rec['phi'][w0:] @ weights[1:]
    metrics = {'mse': per.tolist(), 'mse_combined': combined_mse(per),
               'train_mse': mse(target[w0:n], fitted).tolist(), 'steps_scored': m}
    return weights, metrics, {'t_closed': t[n:], 'target_closed': target[n:], 'z_closed': cl['z'],
                              'centroid_train': rec['centroid']}


def locomotion_metrics(centroid: np.ndarray, anchored: np.ndarray, dt: float, period: float,
                       skip: float) -> dict[str, float]:
    """Forward (+y) displacement per gait cycle and average speed after ``skip`` s, and the
    fraction of time each anchor grips."""
    k0 = int(round(skip / dt))
    y = centroid[k0:, 1]
    span = len(y) * dt
    cycles = span / period
    disp = float(y[-1] - y[0]) if len(y) else 0.0
    return {'distance_m': disp, 'speed_mm_s': 1e3 * disp / span if span else 0.0,
            'displacement_per_cycle_mm': 1e3 * disp / cycles if cycles else 0.0,
            'cycles': cycles, 'anchor_duty': anchored[k0:].mean(axis=0).tolist()}


def run_gait(res: CrawlerReservoir, weights: np.ndarray, duration: float, turn: float = 0.0,
             turn_gain: float = 0.5, x_every: int = 0) -> dict[str, Any]:
    """Closed-loop gait from total rest (settled on the ground, z = 0) for ``duration`` s.
    ``turn`` in [-1, 1] scales the feedback of the left strip by 1 - turn_gain turn and of
    the right one by 1 + turn_gain turn (the bridge lets the halves move differently)."""
    if not -1.0 <= turn <= 1.0:
        raise ParameterError('turn', turn, '[-1, 1]')
    s = res.settings
    res.settle()
    x_start = res.x.copy()
    n = int(round(duration / s.dt))
    side = res.crawler.crease_side()[res.feedback_ids]
    gain = np.where(side == 0, 1.0 - turn_gain * turn, 1.0 + turn_gain * turn)
    rec = res.run(n, weights=weights, z_prev=np.zeros(2), gains=np.repeat(gain[None, :], n, axis=0),
                  x_every=x_every)
    # slip of anchored nodes: how far a node moves while its anchor grips (ideal anchors: 0)
    slip = 0.0
    if x_every == 1:
        for g in range(res.crawler.n_anchors):
            on = rec['anchored'][:, g]
            ids = res.crawler.anchor_nodes[g]
            starts = np.flatnonzero(on & ~np.concatenate([[False], on[:-1]]))
            for a in starts:
                b = a
                while b + 1 < n and on[b + 1]:
                    b += 1
                slip = max(slip, float(np.abs(rec['x'][b, ids] - rec['x'][a, ids]).max()))
    metrics = locomotion_metrics(rec['centroid'], rec['anchored'], s.dt, s.period,
                                 skip=min(2 * s.period, duration / 2))
    metrics['heading_change_deg'] = float(np.degrees(heading(res.x, res.crawler)
                                                     - heading(x_start, res.crawler)))
    metrics['anchor_slip_m'] = slip
    metrics['turn'] = turn
    return {'metrics': metrics, 'record': rec}
