"""What the gait node computes besides the anchoring (pure: tested without ROS): the crawler
state from the body pose and the readout output."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ['BodyTracker', 'CrawlerStateSample', 'gait_phase', 'locomotion', 'steady_start',
           'steady_sample', 'actuator_work', 'SKIP_CYCLES', 'G']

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
    gait_phase: float         # rad
    cycles: float             # unwrapped gait phase / 2 pi since the first sample


class BodyTracker:
    """Follows the body centroid and heading (e.g. from odometry) and the gait phase."""

    def __init__(self, window: float) -> None:
        if not (math.isfinite(window) and window > 0):
            raise ParameterError('window', window, '> 0 s')
        self.window = window
        self.history: deque[tuple[float, float, float]] = deque()
        self.start: tuple[float, float, float] | None = None
        self.phase0: float | None = None
        self.phase_last = 0.0
        self.unwrapped = 0.0

    def update(self, t: float, x: float, y: float, heading: float, z1: float,
               z2: float) -> CrawlerStateSample:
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
        phase = gait_phase(z1, z2)           # NaN while there is no output (training)
        if math.isfinite(phase):
            if self.phase0 is None:
                self.phase0 = self.phase_last = phase
            d = phase - self.phase_last
            d -= 2 * math.pi * round(d / (2 * math.pi))
            self.unwrapped += d
            self.phase_last = phase
        return CrawlerStateSample(t=t, x=x, y=y, heading=heading, forward_velocity=v,
                                  distance=dist, gait_phase=phase,
                                  cycles=self.unwrapped / (2 * math.pi))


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
