"""Training the crawler's reservoir and running the peristaltic gait (paper section 5).

The two strips are the reservoir: every crease is a sensor; four groups of feedback creases
(front and back half of each strip).  Output z1 drives the front groups, z2 the back groups;
the back half's weights are the front half's with the opposite sign, crease by mirrored
crease (the paper: "equal but opposite"), and both strips get the same weights.  The targets
are the ``peristaltic`` pattern (reservoir.targets): harmonics a quarter period apart, z1 =
sin(w t), z2 = sin(w t + pi/2); with the opposite back weights the fold wave runs from head to
tail while the anchors follow the folding of the bottom rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..physics import kernels
from ..physics.errors import ParameterError, SimulationDiverged
from ..physics.integrate import State, divergence_cause
from ..physics.model import Materials
from ..progress import ProgressCallback, run_chunked
from ..reservoir.loop import LayoutArrays, Reservoir, weighted_tanh
from ..reservoir.readout import combined_mse, fit_readout, mse
from ..reservoir.registry import TASKS
from ..reservoir.targets import PATTERNS, limit_cycle_period
from ..reservoir.layout import ReservoirLayout
from .dynamics import Anchors, CrawlRecord, CrawlWork, Ground, crawl_loop, crawl_step
from .robot import Crawler, CrawlerDesign, build_crawler
from .state import actuator_work, locomotion, steady_start, transport_cost

__all__ = ['GaitSettings', 'CrawlerReservoir', 'train_gait', 'run_gait', 'turn_grip',
           'delayed_states', 'mirror_symmetric', 'training_input', 'mse_from_rest',
           'gait_targets', 'run_locomotion', 'cost_of_transport', 'heading', 'anchor_slip',
           'ANCHOR_TRAINING', 'GAIT_PATTERN', 'GAIT_PERIOD']


STRAIN_LIMIT = 0.2      # bar strain at which the crawler run stops as diverged
WRAP_MARGIN = 0.05      # rad: fold angle this close to 0 or 2 pi stops it


# the training that goes with each set of anchors (robot.ANCHORS), GaitSettings' defaults the
# paper's: with the kinematic anchors a readout trained on a teacher with 0.003 noise leaves
# the cycle from rest for a fast oscillation (0.01 keeps it on), and input weights of 0.1 rad
# shift the rows' fold measure past the anchoring band (turning, the loop leaves the cycle
# and the body yaws the wrong way; 0.01 rad turns it on the cycle; bench/crawler_paper_anchors)
ANCHOR_TRAINING = {'paper': {'teacher_noise': 0.01, 'w_in': 0.01},
                   'grip': {'teacher_noise': 0.003, 'w_in': 0.1}}

@dataclass(frozen=True)
class GaitSettings:
    train: float = 100.0           # s of teacher forcing (paper)
    washout: float = 15.0          # s discarded (paper)
    closed_loop: float = 10.0      # s of closed loop scored by the MSE after training
    settle: float = 1.0            # s at rest on the ground before anything is driven
    feedback_fraction: float = 0.5  # of the front-half creases of a strip (then mirrored)
    w_fb: float = 0.5              # rad
    state_noise: float = 1e-5
    teacher_noise: float = ANCHOR_TRAINING['paper']['teacher_noise']
    seed: int = 0
    noise_seed: int = 1
    dt: float = 1e-3
    delay: float = 0.2             # s: the readout also reads the fold angles this long ago
                                   # (0: the current ones only, the default until 2026-12-17)
    reverse_wave: bool = False     # z2 drives the front groups and z1 the back ones
    # turning through the reservoir (issue 15 item 3): input creases, a fraction of the left
    # strip's creases that are not feedback creases, rest angle phi0 + w_in tanh(u), and their
    # mirror creases on the right strip phi0 - w_in tanh(u); trained with a random input
    # held input_hold s at a time.  0: no input creases (turning through the grips, the
    # default until 2026-12-17).
    input_fraction: float = 0.5
    w_in: float = ANCHOR_TRAINING['paper']['w_in']      # rad
    input_hold: float = 10.0       # s

    def validate(self) -> None:
        for name in ('train', 'closed_loop', 'dt', 'w_fb'):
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
        if not 0 <= self.input_fraction <= 1:
            raise ParameterError('gait.input_fraction', self.input_fraction, '[0, 1]')
        for name in ('w_in', 'input_hold'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f'gait.{name}', v, '> 0')
        if not isinstance(self.reverse_wave, bool):
            raise ParameterError('gait.reverse_wave', self.reverse_wave, 'true or false')
        if not (np.isfinite(self.delay) and 0 <= self.delay <= 1.0
                and abs(self.delay / self.dt - round(self.delay / self.dt)) < 1e-9):
            raise ParameterError('gait.delay', self.delay,
                                 f'[0, 1] s, a whole number of steps of {self.dt} s')

    @property
    def delay_steps(self) -> int:
        return int(round(self.delay / self.dt))


GAIT_PATTERN = TASKS['crawl_training'].pattern     # 'peristaltic'
GAIT_PERIOD = limit_cycle_period(GAIT_PATTERN)


def gait_targets(t: np.ndarray) -> np.ndarray:
    return PATTERNS[GAIT_PATTERN](t)


def delayed_states(phi: np.ndarray, history: np.ndarray, hold_first: bool = False
                   ) -> np.ndarray:
    """The readout's states of a run: [phi_s, phi_(s-d)] per sample s (n, 2 n_sensors), the
    samples before the run from ``history`` (d, n_sensors, oldest first), or, with
    ``hold_first``, the run's first sample in their place; d = 0: phi itself.
    A delayed copy of the sensors gives the readout signals a mirror-symmetric robot, whose
    two strips fold alike, does not have otherwise (docs/CRAWLER.md)."""
    d = len(history)
    if d == 0:
        return phi
    if hold_first:
        history = np.tile(phi[:1], (d, 1))
    past = np.vstack([history, phi])[:len(phi)]
    return np.hstack([phi, past])


def mirror_symmetric(weights: np.ndarray, n_strip: int) -> np.ndarray:
    """Readout weights of a mirror-symmetric robot made symmetric: each left-strip crease's
    weight and its mirror crease's (id + n_strip) both become their mean, in every copy of the
    sensors (rows 1 .., blocks of 2 n_strip: the left strip's creases, then the right's).
    While the robot moves symmetrically the two creases read the same angle, so only the sum
    of their weights acts and the outputs do not change; once it moves asymmetrically
    (turning) the symmetric readout answers +u and -u alike (docs/CRAWLER.md)."""
    w = np.array(weights, dtype=float)
    body = w[1:]
    if len(body) % (2 * n_strip):
        raise ParameterError('weights', w.shape, f'1 + a multiple of {2 * n_strip} rows')
    blocks = body.reshape(-1, 2, n_strip, w.shape[1])
    mean = 0.5 * (blocks[:, 0] + blocks[:, 1])
    blocks[:, 0] = mean
    blocks[:, 1] = mean
    w[1:] = blocks.reshape(body.shape)
    return w


def heading(x: np.ndarray, crawler: Crawler) -> float:
    """Angle [rad] of the body axis (tail-row centroid to head-row centroid) from +y, positive
    to the left (counter-clockwise seen from above)."""
    head, tail = crawler.end_rows
    d = x[head].mean(axis=0) - x[tail].mean(axis=0)
    return float(np.arctan2(-d[0], d[1]))


class CrawlerReservoir:
    """The crawler with its feedback layout, and the state it is in.

    Public attributes (the arrays are updated in place by :meth:`step` and :meth:`run`):

    * ``x``, ``v``, ``acc`` (n, 3): positions [m], velocities [m/s] and the last step's
      acceleration (the damping predictor); ``t`` [s]: simulated time;
    * ``centroid`` (3,): the nodes' mean position after the last step;
    * ``anchored``, ``grip``, ``grip_scale``, ``anchor_ref``: the anchor state
      (``anchors``, :class:`~.dynamics.Anchors`); ``stick``: the friction's stick points
      (``ground``, :class:`~.dynamics.Ground`); ``capture_ref``: the next anchored run takes
      its first sample as the anchors' reference;
    * ``args`` (kernels.ModelArrays), ``layout_arrays`` (reservoir.loop.LayoutArrays),
      ``work`` (:class:`~.dynamics.CrawlWork`): what the compiled kernels read, built once.
    """

    def __init__(self, settings: GaitSettings | None = None, design: CrawlerDesign | None = None,
                 materials: Materials | None = None, actuated: np.ndarray | None = None) -> None:
        self.settings = s = settings or GaitSettings()
        s.validate()
        probe = build_crawler(design, materials)
        fb, group, w = self._layout(probe, s)
        self.input_ids, self.w_in = self._inputs(probe, s, fb)
        # the actuated creases (stiffness k_crease_actuated): the layout's input and feedback
        # creases, or those a simulator node is commanded (``actuated``: its command_joints)
        self.crawler = build_crawler(design, materials, actuated=np.concatenate(
            [self.input_ids, fb]) if actuated is None else np.asarray(actuated, dtype=np.int64))
        self.feedback_ids = fb
        self.feedback_group = group
        self.w_fb = w
        self.sensor_ids = np.arange(self.crawler.model.n_creases, dtype=np.int64)
        m = self.crawler.model
        # the last delay_steps sensor samples (oldest first), for the delayed readout; a run
        # from rest has none: its first sample stands for them (as a readout node sees it)
        self.history = np.zeros((s.delay_steps, len(self.sensor_ids)))
        self.hold_first = True
        c, d = self.crawler, self.crawler.design
        self.x = m.sheet.nodes.copy()
        self.v = np.zeros_like(self.x)
        self.acc = np.zeros_like(self.x)
        self.anchors = Anchors(
            nodes=c.anchor_nodes, creases=c.anchor_creases, band=d.anchor_band,
            damping=d.anchor_damping, engage_time=d.anchor_engage_time,
            anchored=np.zeros(c.n_anchors, dtype=np.bool_), grip=np.zeros(c.n_anchors),
            grip_scale=np.ones(c.n_anchors),                    # per anchor: turning
            ref=m.sheet.rest_angles.copy(), stiffness=d.anchor_stiffness,
            held=np.zeros(c.n_anchors, dtype=np.bool_), points=self.x[:, :2].copy(),
            axes=np.array([float(a in d.anchor_axes) for a in 'xyz']))
        self.ground = Ground(stiffness=d.ground_stiffness, damping=d.ground_damping,
                             friction=d.friction, friction_stiffness=d.friction_stiffness,
                             friction_damping=d.friction_damping, stick=self.x[:, :2].copy())
        self.capture_ref = True        # the next anchored run takes its first sample as reference
        self.centroid = self.x.mean(axis=0)
        self.args = m.kernel_args()
        self.layout_arrays = LayoutArrays(
            input_ids=self.input_ids, input_base=m.sheet.rest_angles[self.input_ids].copy(),
            feedback_ids=fb, feedback_base=m.sheet.rest_angles[fb].copy(), feedback_w=w,
            feedback_group=group, sensor_ids=self.sensor_ids)
        n = len(self.x)                 # step(): the kernel's scratch, allocated once
        self.work = CrawlWork(f=np.empty((n, 3)), vm=np.empty((n, 3)), inv=np.empty(n),
                              keep=np.empty(n), drag=np.empty(n), spring=np.empty(n))
        self.t = 0.0

    @property
    def symmetric(self) -> bool:
        """The robot and its feedback layout are mirror-symmetric (the right strip's feedback
        creases are the left's, with their groups and weights): only then is the solved readout
        made symmetric (mirror_symmetric; a layout drawn per strip is not)."""
        if not self.crawler.design.mirrored:
            return False
        nc = self.crawler.strip_creases
        la = self.layout_arrays

        def strip(right: bool) -> list:
            on = (la.feedback_ids >= nc) == right
            return sorted(zip((la.feedback_ids[on] % nc).tolist(),
                              la.feedback_group[on].tolist(), la.feedback_w[on].tolist()))
        sensors = np.sort(self.sensor_ids)
        return strip(False) == strip(True) and np.array_equal(
            sensors[sensors < nc] + nc, sensors[sensors >= nc])

    @property
    def n_states(self) -> int:
        """The readout's states: the sensors, twice with a delay (delayed_states)."""
        return len(self.sensor_ids) * (2 if self.settings.delay_steps else 1)

    # the anchor and ground state lives in the tuples the kernels read; these are its arrays
    @property
    def anchored(self) -> np.ndarray:
        """(n_anchors,) bool: the anchors engaged for the next step (set in place)."""
        return self.anchors.anchored

    @property
    def grip(self) -> np.ndarray:
        """(n_anchors,) the grips in [0, 1], following ``anchored``."""
        return self.anchors.grip

    @property
    def grip_scale(self) -> np.ndarray:
        """(n_anchors,) grip strength per anchor (turning; set in place)."""
        return self.anchors.grip_scale

    @property
    def anchor_ref(self) -> np.ndarray:
        """(n_hinges,) fold angles the anchors' fold measure is taken against."""
        return self.anchors.ref

    @property
    def stick(self) -> np.ndarray:
        """(n, 2) the friction's stick points [m]."""
        return self.ground.stick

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
        chosen = np.sort(rng.permutation(front)[
            :max(1, int(round(s.feedback_fraction * len(front))))])
        mags = s.w_fb * rng.uniform(0.5, 1.0, len(chosen)) * rng.choice([-1.0, 1.0], len(chosen))
        ids, groups, weights = [], [], []
        for k, wk in zip(chosen, mags):
            # the mirror crease: node (i, j) -> (i, m - 1 - j), front half to back half
            mirror = index.get(key(cols[k], m - 1 - rows[k]))
            if mirror is None:
                raise ParameterError('crawler.strip', 'asymmetric',
                                     'a strip symmetric front to back')
            for off in (0, nc):                       # left strip, then the same on the right
                ids += [int(k) + off, int(mirror) + off]
                groups += [1, 0] if s.reverse_wave else [0, 1]
                weights += [float(wk), -float(wk)]
        return np.array(ids, dtype=np.int64), np.array(groups, dtype=np.int64), np.array(weights)

    @staticmethod
    def _inputs(c: Crawler, s: GaitSettings, feedback: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Input creases: input_fraction of the left strip's creases that are not feedback
        creases (drawn with the layout seed, a stream of their own, so the feedback draw does
        not change), each with its mirror crease (id + n_strip) on the right strip and the
        opposite weight: +u folds the two halves apart."""
        nc = c.strip_creases
        free = np.setdiff1d(np.arange(nc), feedback)
        k = int(round(s.input_fraction * len(free)))
        if k == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        rng = np.random.default_rng([s.seed, 15])
        left = np.sort(rng.permutation(free)[:k])
        ids = np.concatenate([left, left + nc]).astype(np.int64)
        # u > 0 turns the robot to the left (counter-clockwise), as the grip turning
        return ids, np.concatenate([np.full(k, -s.w_in), np.full(k, s.w_in)])

    def input_offsets(self, u: np.ndarray) -> np.ndarray:
        """(n, n_in) rest-angle offsets w_in tanh(u) of the input creases for inputs u (n,)."""
        u = np.ascontiguousarray(np.repeat(np.asarray(u, dtype=float)[:, None],
                                           len(self.w_in), axis=1))
        out = np.empty(u.shape)
        # the same compiled tanh as reservoir.loop (the readout node's input commands)
        weighted_tanh(self.w_in, np.arange(len(self.w_in)), u, out)
        return out

    def layout(self) -> ReservoirLayout:
        """The crease layout as the readout node takes it (input creases if any, every
        crease a sensor, two outputs)."""
        return ReservoirLayout(n_creases=self.crawler.model.n_creases,
                               input_ids=tuple(map(int, self.input_ids)),
                               feedback_ids=tuple(map(int, self.feedback_ids)),
                               feedback_group=tuple(map(int, self.feedback_group)),
                               sensor_ids=tuple(map(int, self.sensor_ids)),
                               w_in=tuple(map(float, self.w_in)),
                               w_fb=tuple(map(float, self.w_fb)), n_outputs=2,
                               seed=self.settings.seed)

    def step(self, rest_angles: np.ndarray | None = None,
             command_ids: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """One step with the given rest angles of ``command_ids`` (None: the model's rest
        angles as they are) and the anchor states as
        they are in ``anchored`` / ``grip_scale`` (the simulator node's step: the gait node
        decides those).  Returns (kernel status, mid-step fold angles of every hinge); the
        centroid is in ``self.centroid``."""
        m, s = self.crawler.model, self.settings
        if rest_angles is not None:
            m.rest_angles[command_ids] = rest_angles
        phi = np.empty(len(m.hinge_nodes))
        status = crawl_step(self.x, self.v, self.acc, s.dt, self.args, self.anchors, self.ground,
                            self.work, phi, self.centroid, STRAIN_LIMIT, WRAP_MARGIN)
        if status == kernels.STATUS_OK:
            self.t += s.dt
        return status, phi

    def diverged(self, status: int, step: int, t: float) -> SimulationDiverged:
        """The error for a kernel status at ``step`` (sim time ``t``), naming the cause."""
        cause = divergence_cause(self.crawler.model, State(self.x, self.v), status,
                                 STRAIN_LIMIT, WRAP_MARGIN)
        return SimulationDiverged(step, t, f'crawler: {cause}')

    # -- running
    def run(self, n_steps: int, z_drive: np.ndarray | None = None,
            weights: np.ndarray | None = None,
            z_prev: np.ndarray | None = None,
            anchors: bool = True, x_every: int = 0,
            u: np.ndarray | float = 0.0, progress: ProgressCallback | None = None,
            phase: str = 'crawler', chunk_steps: int | None = None) -> dict[str, np.ndarray]:
        """n_steps from the current state: teacher forcing with z_drive (n_steps, 2), or the
        closed loop with weights (from z_prev); anchors: apply the anchoring rule.
        ``progress`` (progress.ProgressCallback, default None: quiet) hears where the run is,
        after each piece of it (progress.run_chunked; ``chunk_steps`` fixes their length):
        every piece continues the state, the outputs, the delayed sensors and the anchors of
        the one before, so the pieces give the run in one bit for bit."""
        s = self.settings
        closed = weights is not None
        u = np.array(np.broadcast_to(u, (n_steps,)), dtype=float)
        z_drive = (np.zeros((n_steps, 2)) if z_drive is None
                   else np.ascontiguousarray(z_drive, dtype=float))
        w = (np.zeros((1 + self.n_states, 2)) if weights is None
             else np.ascontiguousarray(weights, dtype=float))
        zp = np.zeros(2) if z_prev is None else np.array(z_prev, dtype=float)
        if closed and w.shape != (1 + self.n_states, 2):
            raise ParameterError('weights', w.shape, f'({1 + self.n_states}, 2) for '
                                 f'{len(self.sensor_ids)} sensors and delay {s.delay} s')
        t_start = self.t

        def piece(a: int, b: int) -> dict[str, np.ndarray]:
            return self._run_piece(a, b, z_drive[a:b], closed, w, zp, anchors, x_every, u[a:b],
                                   t_start)
        pieces = run_chunked(piece, n_steps, s.dt, progress, phase, chunk_steps,
                             multiple=max(1, x_every))
        rec = pieces[0] if len(pieces) == 1 else {
            k: (pieces[0][k] if k == 'x_first' else np.concatenate([p[k] for p in pieces]))
            for k in pieces[0]}
        rec['u'] = u
        self.t = t_start + n_steps * s.dt
        rec['z_prev'] = zp
        return rec

    def _run_piece(self, a: int, b: int, z_drive: np.ndarray, closed: bool, w: np.ndarray,
                   zp: np.ndarray, anchors: bool, x_every: int, u: np.ndarray,
                   t_start: float) -> dict[str, np.ndarray]:
        """Steps a..b of a run (crawl_loop; zp, the anchors, the ground and the history
        continue in place); its record without 'u' and 'z_prev'."""
        m, s = self.crawler.model, self.settings
        n_steps = b - a
        n_anchors = self.crawler.n_anchors
        record = CrawlRecord(
            phi=np.empty((n_steps, len(self.sensor_ids))), z=np.zeros((n_steps, 2)),
            anchored=np.empty((n_steps, n_anchors), dtype=np.bool_),
            grip=np.empty((n_steps, n_anchors)), centroid=np.empty((n_steps, 3)),
            x=np.empty((n_steps // x_every if x_every else 0, m.n_nodes, 3)), x_every=x_every,
            x_first=np.full((m.n_nodes, 3), np.nan))
        status, done = crawl_loop(
            self.x, self.v, self.acc, n_steps, s.dt, self.args, self.layout_arrays, self.anchors,
            self.ground, z_drive, self.input_offsets(u), closed,
            w, zp, self.history, self.hold_first, anchors,
            anchors and self.capture_ref, record, STRAIN_LIMIT, WRAP_MARGIN)
        rec = record._asdict()
        del rec['x_every']
        if status != kernels.STATUS_OK:
            raise self.diverged(status, a + done, t_start + (a + done) * s.dt)
        if anchors:
            self.capture_ref = False
        # the samples before this run as the readout saw them (the first one, from rest)
        past = (np.tile(record.phi[:1], (s.delay_steps, 1)) if self.hold_first
                else self.history)
        rec['states'] = delayed_states(record.phi, past)
        if s.delay_steps and n_steps:
            self.history = np.vstack([past, record.phi])[-s.delay_steps:]
            self.hold_first = False
        return rec

    def settle(self, progress: ProgressCallback | None = None) -> None:
        """Rest on the ground under gravity, unactuated, anchors released.  The fold angles of
        the first step of the next run with anchors (still unactuated: its command is z = 0)
        become the anchors' reference, as the gait node takes its first sample over DDS."""
        n = int(round(self.settings.settle / self.settings.dt))
        if n:
            self.run(n, anchors=False, progress=progress, phase='settling')
        self.capture_ref = True
        self.hold_first = True          # the settling is not seen by the readout


def training_input(n: int, s: GaitSettings) -> np.ndarray:
    """The turning input u during teacher forcing (input creases only): uniform in [-1, 1],
    held ``input_hold`` s at a time, the first hold at 0 (so that the readout also learns the
    cycle at zero input), drawn from a stream of its own (the teacher noise's is unchanged)."""
    hold = max(1, int(round(s.input_hold / s.dt)))
    levels = np.random.default_rng([s.noise_seed, 15]).uniform(-1.0, 1.0, n // hold + 1)
    levels[0] = 0.0
    return np.repeat(levels, hold)[:n]


def mse_from_rest(z: np.ndarray, dt: float) -> float:
    """The paper's figure for the gait (Fig. 7 c, 3.9e-4): the MSE of the closed-loop outputs
    z (n, 2) of a run from total rest against the target cycle, over the whole run including
    the start from rest, the targets shifted once to the run's phase (crawler.plots.
    aligned_targets: a run from rest has its own); combined over the outputs as every MSE here
    (reservoir.readout.combined_mse)."""
    from .plots import aligned_targets
    t = (np.arange(len(z)) + 0.5) * dt
    return combined_mse(mse(aligned_targets(t, z), z))


def train_gait(res: CrawlerReservoir, anchors: bool = True,
               progress: ProgressCallback | None = None
               ) -> tuple[np.ndarray, dict[str, Any], dict[str, np.ndarray]]:
    """Settles, teacher-forces for ``train`` s, fits the readout on the span after the washout,
    then runs ``closed_loop`` s on: returns the weights, the MSE figures and the closed-loop
    outputs against their targets.  ``progress`` (progress.ProgressCallback, default None:
    quiet) hears where each phase is."""
    s = res.settings
    res.settle(progress)
    n = int(round(s.train / s.dt))
    m = int(round(s.closed_loop / s.dt))
    t = (np.arange(n + m) + 0.5) * s.dt
    task = TASKS['crawl_training']
    target = task.signals(n, m, s.dt).target
    rng = np.random.default_rng(s.noise_seed)
    teacher = target[:n] + (s.teacher_noise * rng.standard_normal((n, 2)) if s.teacher_noise
                            else 0)
    z_drive = np.vstack([np.zeros((1, 2)), teacher[:-1]])          # one step delay
    u = training_input(n, s) if len(res.input_ids) else 0.0
    rec = res.run(n, z_drive=z_drive, anchors=anchors, u=u, progress=progress,
                  phase='teacher forcing')
    w0 = int(round(s.washout / s.dt))
    # the fit ends one step before the training does: the last sample's target would come with
    # the first closed-loop step's teacher signal, which the node pipeline does not send
    w1 = n - 1
    states = rec['states']
    weights = fit_readout(states[w0:w1], target[w0:w1], noise=s.state_noise, rng=rng)
    if res.symmetric:
        weights = mirror_symmetric(weights, res.crawler.strip_creases)
    z_last = Reservoir.output(weights, states[-1])
    cl = res.run(m, weights=weights, z_prev=z_last, anchors=anchors, progress=progress,
                 phase='closed loop')
    fitted = weights[0] + states[w0:w1] @ weights[1:]
    metrics = {**task.score(target[n:], cl['z'], s.dt),
               'train_mse': mse(target[w0:w1], fitted).tolist(), 'steps_scored': m}
    return weights, metrics, {'t_closed': t[n:], 'target_closed': target[n:], 'z_closed': cl['z']}


def anchor_slip(x: np.ndarray, grip: np.ndarray, anchor_nodes: np.ndarray,
                engaged: float = 0.9) -> float:
    """Largest tangential (x, y) distance [m] an anchor's node moves while the anchor's grip
    stays above ``engaged`` (x (n_steps, n, 3) every step; ideal anchors: 0)."""
    slip = 0.0
    for g in range(grip.shape[1]):
        on = grip[:, g] >= engaged
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            d = x[b - 1, anchor_nodes[g], :2] - x[a, anchor_nodes[g], :2]
            slip = max(slip, float(np.sqrt((d ** 2).sum(axis=1)).max()))
    return slip


def turn_grip(anchor_side: np.ndarray, turn: float) -> np.ndarray:
    """Grip strength of each anchor for a turning input ``turn`` in [-1, 1]: 1 - turn on the
    left strip, 1 + turn on the right one.  The weaker side slips more, so turn > 0 turns the
    robot to the left (counter-clockwise).  (Scaling the two strips' feedback instead, by
    even 5 %, knocked the closed loop off its cycle: docs/CRAWLER.md.)"""
    if not (isinstance(turn, (int, float)) and np.isfinite(turn) and -1.0 <= turn <= 1.0):
        raise ParameterError('turn', turn, '[-1, 1]')
    return np.where(np.asarray(anchor_side) == 0, 1.0 - turn, 1.0 + turn)


def run_locomotion(rec: dict[str, np.ndarray], heading_first: float, heading_last: float,
                   dt: float) -> dict[str, Any]:
    """crawler.state.locomotion of a recorded run: the poses after the first and the last
    step, as the gait node sees them over DDS."""
    c = rec['centroid']
    k0 = steady_start(len(c), dt, GAIT_PERIOD)
    return locomotion((c[0, 0], c[0, 1], heading_first), (c[k0, 0], c[k0, 1]),
                      (c[-1, 0], c[-1, 1], heading_last), (len(c) - 1 - k0) * dt,
                      GAIT_PERIOD, rec['anchored'][k0:].mean(axis=0).tolist())


def cost_of_transport(res: CrawlerReservoir, rec: dict[str, np.ndarray],
                      figures: dict[str, Any], dt: float) -> dict[str, float]:
    """The actuated creases' work over the steady span (crawler.state.actuator_work: the
    step's mid-step fold angles, the rest angles each step is driven by, W_in tanh(u) of the
    input creases and W tanh(z) of the feedback creases, crease lengths at rest), per metre
    travelled and as the dimensionless cost of transport W / (m g d) (d the steady span's
    travel along the first body axis)."""
    m = res.crawler.model
    ids = np.concatenate([res.input_ids, res.feedback_ids])     # the command order
    column = {int(c): i for i, c in enumerate(res.sensor_ids)}
    if not all(int(c) in column for c in ids):
        raise ParameterError('sensor_ids', 'without some actuated creases',
                             'every actuated crease sensed (its fold angle sets the work)')
    k0 = steady_start(len(rec['z']), dt, GAIT_PERIOD)
    kl = m.hinge_k[ids] * m.bar_l0[m.hinge_bar[ids]]
    base = m.sheet.rest_angles[ids]
    z_in = np.vstack([np.zeros((1, rec['z'].shape[1])), rec['z'][:-1]])   # drives each step
    rest = np.hstack([base[:len(res.input_ids)] + res.input_offsets(rec['u']),
                      base[len(res.input_ids):] + res.w_fb * np.tanh(z_in[:, res.feedback_group])])
    before = np.vstack([base[None], rest[:-1]])
    fold = rec['phi'][k0:, [column[int(c)] for c in ids]]
    positive, net = actuator_work(kl, fold, rest[k0:], before[k0:])
    return transport_cost(positive, net, figures, float(m.mass.sum()))


def run_gait(res: CrawlerReservoir, weights: np.ndarray, duration: float, turn: float = 0.0,
             x_every: int = 0, progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Closed-loop gait from total rest (settled on the ground, z = 0) for ``duration`` s,
    with the anchors' grip set by turn_grip(turn).  Metrics: crawler.state.locomotion (the
    figures the gait node reports over DDS), the phase-aligned recovery of the target cycle
    (as the stability task) and, with x_every = 1, the slip of engaged anchors.
    ``progress`` (progress.ProgressCallback, default None: quiet) hears where each phase
    is."""
    s = res.settings
    # with input creases the turn goes into the reservoir; without, into the grips
    by_input = len(res.input_ids) > 0
    grip = turn_grip(res.crawler.anchor_side, turn)            # checks the range
    res.grip_scale[:] = turn_grip(res.crawler.anchor_side, 0.0) if by_input else grip
    res.settle(progress)
    n = int(round(duration / s.dt))
    rec = res.run(n, weights=weights, z_prev=np.zeros(2), x_every=x_every,
                  u=turn if by_input else 0.0, progress=progress, phase='gait from rest')
    metrics = run_locomotion(rec, heading(rec['x_first'], res.crawler),
                             heading(res.x, res.crawler), s.dt)
    metrics.update(cost_of_transport(res, rec, metrics, s.dt))
    metrics['anchor_slip_m'] = anchor_slip(rec['x'], rec['grip'], res.crawler.anchor_nodes) \
        if x_every == 1 else None
    if duration >= 3 * GAIT_PERIOD:
        task = TASKS['crawl']             # scored as the gait node's run over DDS
        score = task.score(task.signals(0, n, s.dt).target, rec['z'], s.dt)
        metrics['recovered_after_s'] = score['recovered_by_s']
        metrics['last_window_aligned_nmse'] = score['windows'][-1]['aligned_nmse']
    metrics['mse_from_rest'] = mse_from_rest(rec['z'], s.dt)
    metrics['turn'] = turn
    return {'metrics': metrics, 'record': rec}
