"""What the gait node computes besides the anchoring (pure: tested without ROS): the crawler
state from the body pose and the readout output."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ['BodyTracker', 'CrawlerStateSample', 'GaitPhase', 'gait_phase', 'locomotion',
           'steady_start', 'steady_sample', 'actuator_work', 'transport_cost', 'ActuatorWorkMeter',
           'SKIP_CYCLES', 'G']

G = 9.81                  # m/s^2, for the cost of transport

# the locomotion rates are measured after the first two gait cycles (the start from rest)
SKIP_CYCLES = 2


def gait_phase(z1: float, z2: float) -> float:
    """Phase [rad] of the gait oscillation, in (-pi, pi]: z1 = sin(w t), z2 = cos(w t) on the
    target cycle, so atan2(z1, z2) = w t (mod 2 pi)."""
    return math.atan2(z1, z2)


@dataclass(frozen=True)
class CrawlerStateSample:
    t: float                  # s (sim time of the sample)
    x: float                  # m, body centroid
    y: float
    heading: float            # rad from +y, counter-clockwise
    forward_velocity: float   # m/s along the heading, over the last ``window`` s
    distance: float           # m along the start heading since the first sample


class BodyTracker:
    """Follows the body centroid and heading (e.g. from odometry), one pose per sample."""

    def __init__(self, window: float) -> None:
        if not (math.isfinite(window) and window > 0):
            raise ParameterError('window', window, '> 0 s')
        self.window = window
        self.history: deque[tuple[float, float, float]] = deque()
        self.start: tuple[float, float, float] | None = None

    def update(self, t: float, x: float, y: float, heading: float) -> CrawlerStateSample:
        if self.start is None:
            self.start = (x, y, heading)
        self.history.append((t, x, y))
        while self.history and self.history[0][0] < t - self.window - 1e-12:
            self.history.popleft()
        t0, x0, y0 = self.history[0]
        ux, uy = -math.sin(heading), math.cos(heading)           # body axis
        v = ((x - x0) * ux + (y - y0) * uy) / (t - t0) if t > t0 else 0.0
        sx, sy, sh = self.start
        dist = (x - sx) * -math.sin(sh) + (y - sy) * math.cos(sh)
        return CrawlerStateSample(t=t, x=x, y=y, heading=heading, forward_velocity=v,
                                  distance=dist)


class GaitPhase:
    """The gait phase of the readout's outputs, fed one output per sample in step order, and
    the gait cycles since the first finite one (the unwrapped phase / 2 pi)."""

    def __init__(self) -> None:
        self.last: float | None = None
        self.unwrapped = 0.0

    def update(self, z1: float, z2: float) -> tuple[float, float]:
        """(phase, cycles) after the output (z1, z2); NaN phase for a NaN output."""
        phase = gait_phase(z1, z2)
        if math.isfinite(phase):
            if self.last is not None:
                d = phase - self.last
                self.unwrapped += d - 2 * math.pi * round(d / (2 * math.pi))
            self.last = phase
        return phase, self.unwrapped / (2 * math.pi)


def steady_sample(dt: float, period: float) -> int:
    """The sample after SKIP_CYCLES gait cycles, where the steady span starts."""
    return int(round(SKIP_CYCLES * period / dt))


def steady_start(n_samples: int, dt: float, period: float) -> int:
    """The first sample of the steady span of a run of ``n_samples``: steady_sample, or 0
    for a run too short to have one."""
    k0 = steady_sample(dt, period)
    return k0 if n_samples - 1 > k0 else 0


def locomotion(first: tuple[float, float, float], steady: tuple[float, float],
               last: tuple[float, float, float], steady_span: float, period: float,
               anchor_duty: list[float]) -> dict[str, float | list[float]]:
    """The crawler's figures, one definition in process (crawler.gait.run_gait) and over DDS
    (the gait node), from body poses (x, y [m], heading [rad] from +y, counter-clockwise):

    * ``distance_m``: the centroid's travel from the first sample to the last along the body
      axis at the first sample; ``sideways_m``: across it, positive to the left;
      ``off_axis_deg``: the direction of travel off that axis; ``heading_change_deg``;
    * ``speed_mm_s``, ``displacement_per_cycle_mm``, ``cycles``: the travel along the first
      axis from the steady sample (after SKIP_CYCLES cycles) to the last, per second and per
      gait cycle; ``anchor_duty``: the fraction of the steady span each anchor grips.

    (Until 2026-12-17 the in-process run reported the +y travel after two cycles, 28.6 mm,
    and the DDS run the travel from the first sample, 35.3 mm, for the same bits.)"""
    x0, y0, h0 = first
    ux, uy = -math.sin(h0), math.cos(h0)          # the body axis at the first sample
    dx, dy = last[0] - x0, last[1] - y0
    forward = dx * ux + dy * uy
    sideways = -dx * uy + dy * ux                  # the axis turned 90 deg to the left
    steady_forward = (last[0] - steady[0]) * ux + (last[1] - steady[1]) * uy
    cycles = steady_span / period
    return {'distance_m': forward, 'sideways_m': sideways,
            'off_axis_deg': math.degrees(math.atan2(sideways, forward)),
            'heading_change_deg': math.degrees(last[2] - h0),
            'speed_mm_s': 1e3 * steady_forward / steady_span if steady_span > 0 else 0.0,
            'displacement_per_cycle_mm': 1e3 * steady_forward / cycles if cycles > 0 else 0.0,
            'cycles': cycles, 'anchor_duty': list(anchor_duty)}


def actuator_work(kl: np.ndarray, fold: np.ndarray, rest: np.ndarray,
                  rest_before: np.ndarray) -> tuple[float, float]:
    """Positive and net work [J] the actuated creases do on the sheet: at each step each
    crease's rest angle moves from ``rest_before`` to ``rest`` (steps x creases) while it is
    folded at ``fold``, which changes its spring energy 1/2 k L (fold - rest)^2 by the work its
    actuator does (``kl``: stiffness per unit length times the crease length).  Positive work
    counts what a motor has to deliver (it cannot take energy back)."""
    d = 0.5 * kl * ((fold - rest) ** 2 - (fold - rest_before) ** 2)
    return float(np.clip(d, 0.0, None).sum()), float(d.sum())


def transport_cost(positive: float, net: float, figures: dict, mass: float) -> dict[str, float]:
    """The cost-of-transport figures from the steady span's actuator work [J] and the
    locomotion ``figures`` (its travel: displacement per cycle x cycles): work per metre and
    the dimensionless W / (m g d), ``mass`` the robot's [kg]."""
    travel = figures['displacement_per_cycle_mm'] * figures['cycles'] * 1e-3
    return {'actuator_work_J': positive, 'net_actuator_work_J': net,
            'work_per_metre_J_m': positive / travel if travel > 0 else float('inf'),
            'cost_of_transport': positive / (mass * G * travel) if travel > 0 else float('inf')}


class ActuatorWorkMeter:
    """actuator_work one step at a time, as the gait node sees a run over DDS: the k-th
    command (the actuated creases' absolute rest angles, driving step k) and sample k's
    mid-step fold angles of the same creases, on two topics in either order.  Sums the work
    over the whole run and over the steady span from ``k_steady`` on (which of the two
    counts is known only once the run's length is, as for steady_start)."""

    def __init__(self, kl: np.ndarray, base: np.ndarray, k_steady: int) -> None:
        self.kl = np.asarray(kl, dtype=float)
        self.base = np.asarray(base, dtype=float)       # the rest angles before command 0
        self.k_steady = k_steady
        self.commands: dict[int, np.ndarray] = {}
        self.folds: dict[int, np.ndarray] = {}
        self.n_commands = 0
        self.done = 0                                   # steps counted so far
        self.previous = self.base
        self.total = [0.0, 0.0]                         # positive, net from step 0
        self.steady = [0.0, 0.0]                        # from k_steady

    def command(self, rest: np.ndarray) -> None:
        rest = np.asarray(rest, dtype=float)
        if rest.shape != self.kl.shape:
            raise ParameterError('command', f'{rest.size} values', f'{self.kl.size} rest angles')
        self.commands[self.n_commands] = rest
        self.n_commands += 1
        self._count()

    def sample(self, k: int, fold: np.ndarray) -> None:
        if k < self.done or k in self.folds:
            raise ParameterError('sample', k, f'a step not yet counted (>= {self.done})')
        self.folds[k] = np.asarray(fold, dtype=float)
        self._count()

    def _count(self) -> None:
        while self.done in self.folds and self.done in self.commands:
            k = self.done
            rest = self.commands.pop(k)
            positive, net = actuator_work(self.kl, self.folds.pop(k)[None], rest[None],
                                          self.previous[None])
            self.total[0] += positive
            self.total[1] += net
            if k >= self.k_steady:
                self.steady[0] += positive
                self.steady[1] += net
            self.previous = rest
            self.done += 1

    def work(self, n_samples: int) -> tuple[float, float]:
        """(positive, net) work [J] over the steady span of a run of ``n_samples`` (the
        whole run when it is too short for one, as steady_start).  Every one of its steps
        must have been counted: a lost command or sample is an error, not a smaller sum."""
        if self.done < n_samples:
            raise ParameterError('actuator work', f'{self.done} of {n_samples} steps counted',
                                 'a command and a sample for every step')
        return tuple(self.steady if n_samples - 1 > self.k_steady else self.total)
