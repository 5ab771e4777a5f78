"""What the gait node computes besides the anchoring (pure: tested without ROS): the crawler
state from the body pose and the readout output."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..errors import ParameterError

__all__ = ['BodyTracker', 'CrawlerStateSample', 'gait_phase']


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
