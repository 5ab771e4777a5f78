"""Deadline and latency accounting of the real-time closed loop (pure: no ROS, tested without it).

In ``mode: realtime`` the simulator stands in for a robot: it steps on the wall clock (step k
at ``t0 + k dt / real_time_factor``) whether or not the controller has answered, with the
newest command (zero-order hold), as servos on a real sheet would.  The readout publishes one
command per sample, so the writer's sample ``seq0 + k`` is the command computed for step k
(from sample k - 1).  :class:`DeadlineMeter` keeps, per step, when its sample went out and
when the command computed from it came back, and reports

* **deadline misses**: steps k >= 1 that ran before their own command k had arrived (they ran
  on an older command), the longest run of consecutive misses, and commands that arrived so
  late that a newer one was already in (never applied);
* **latency**: command k's arrival at the plant minus sample k - 1's publication, the whole
  loop (DDS both ways, the readout's computation, the plant's own work): p50, p99, max;
* **overruns**: steps that began more than one period after their slot on the wall clock (the
  stand-in itself could not keep up; a real robot's clock does not wait, so these make the
  stand-in's result unrepresentative, and they are reported).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

__all__ = ['DeadlineMeter', 'TimingSummary', 'idle_priority']


def idle_priority(pid: int = 0, idle: bool = True) -> str:
    """Makes process ``pid`` (0: this one; its main thread, and the threads it starts from
    then on) yield the cores to the real-time loop it runs beside: nice 19, and with ``idle``
    Linux SCHED_IDLE (it runs only on a core nothing else wants, not even a nice-19 process).
    The readout's background fit is idle, the task node's teacher signals and score nice 19:
    they must not starve while the fit takes the spare time.  Returns the policy set."""
    if idle:
        try:
            os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))
            return 'SCHED_IDLE'
        except (AttributeError, OSError):
            pass
    try:
        os.setpriority(os.PRIO_PROCESS, pid, 19)
        return 'nice 19'
    except OSError:
        return 'unchanged'


@dataclass(frozen=True)
class TimingSummary:
    """What a real-time run measured (times in ms)."""

    steps: int
    commands: int
    deadline_misses: int
    miss_fraction: float
    longest_miss_run: int
    never_applied: int
    latency_p50_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    overruns: int
    max_lateness_ms: float
    period_ms: float
    achieved_rate_hz: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def line(self) -> str:
        return (f'{self.steps} steps at {self.achieved_rate_hz:.0f} Hz (period '
                f'{self.period_ms:g} ms): {self.deadline_misses} deadline misses '
                f'({100 * self.miss_fraction:.2f} %, longest run {self.longest_miss_run}), '
                f'latency p50 {self.latency_p50_ms:.3f} / p99 {self.latency_p99_ms:.3f} / max '
                f'{self.latency_max_ms:.3f} ms, {self.overruns} overruns (max lateness '
                f'{self.max_lateness_ms:.3f} ms)')


class DeadlineMeter:
    """Per-step bookkeeping of a real-time run of at most ``capacity`` steps (grows past it).

    ``sample_published(k, t)``: sample k left the plant at wall time t [s];
    ``command_arrived(k, t)``: command k (computed from sample k - 1) reached the plant at t;
    ``step_started(k, applied, lateness)``: step k began ``lateness`` s after its slot, driven
    by command ``applied`` (-1: none yet)."""

    def __init__(self, period: float, capacity: int = 1 << 16) -> None:
        self.period = float(period)
        self.published = np.full(capacity, np.nan)
        self.arrived = np.full(capacity, np.nan)
        self.applied = np.full(capacity, -2, dtype=np.int64)
        self.lateness = np.zeros(capacity)
        self.steps = 0
        self.wall0: float | None = None
        self.wall1 = 0.0

    def _fit(self, k: int) -> None:
        n = len(self.published)
        if k < n:
            return
        grow = max(2 * n, k + 1) - n
        self.published = np.concatenate([self.published, np.full(grow, np.nan)])
        self.arrived = np.concatenate([self.arrived, np.full(grow, np.nan)])
        self.applied = np.concatenate([self.applied, np.full(grow, -2, dtype=np.int64)])
        self.lateness = np.concatenate([self.lateness, np.zeros(grow)])

    def sample_published(self, k: int, t: float) -> None:
        self._fit(k)
        self.published[k] = t
        self.wall1 = t

    def command_arrived(self, k: int, t: float) -> None:
        self._fit(k)
        if np.isnan(self.arrived[k]):
            self.arrived[k] = t

    def step_started(self, k: int, applied: int, lateness: float, t: float) -> None:
        self._fit(k)
        if self.wall0 is None:
            self.wall0 = t
        self.applied[k] = applied
        self.lateness[k] = lateness
        self.steps = max(self.steps, k + 1)

    def misses(self) -> np.ndarray:
        """Per step: did it run before its own command had come (on an older one)?  Step 0
        waits for its command (the loop starts with the controller)."""
        ks = np.arange(self.steps)
        return (self.applied[:self.steps] != ks) & (ks >= 1)

    def misses_per_second(self) -> list[int]:
        """Deadline misses in each second of the run (1 / period steps): where a stall was."""
        per = max(int(round(1.0 / self.period)), 1)
        miss = self.misses()
        return [int(miss[i:i + per].sum()) for i in range(0, len(miss), per)]

    def summary(self, first: int = 0, end: int | None = None) -> TimingSummary:
        """The run's, or the steps [first, end)'s (a phase of the run)."""
        n = self.steps if end is None else min(end, self.steps)
        first = min(max(first, 0), n)
        miss = self.misses()[first:n]
        runs, longest = 0, 0
        for m in miss:
            runs = runs + 1 if m else 0
            longest = max(longest, runs)
        arrived = self.arrived[:n]
        seen = set(int(a) for a in self.applied[:self.steps] if a >= 0)
        got = np.flatnonzero(~np.isnan(arrived[first:])) + first
        never = int(sum(1 for k in got if int(k) not in seen and k < self.steps - 1))
        # command k's latency: from sample k - 1's publication
        lo = max(first, 1)
        lat = (arrived[lo:n] - self.published[lo - 1:max(n - 1, lo - 1)])
        lat = lat[~np.isnan(lat)] * 1e3
        pct = (np.percentile(lat, [50, 99]) if lat.size else np.array([np.nan, np.nan]))
        late = self.lateness[first:n]
        if first == 0 and end is None:
            wall = (self.wall1 - self.wall0) if self.wall0 is not None else 0.0
        else:
            wall = float(self.published[n - 1] - self.published[first]) if n - first > 1 \
                else 0.0
        steps = n - first
        return TimingSummary(
            steps=int(steps), commands=int(got.size), deadline_misses=int(miss.sum()),
            miss_fraction=float(miss.sum() / max(steps - (first == 0), 1)),
            longest_miss_run=int(longest),
            never_applied=never, latency_p50_ms=float(pct[0]), latency_p99_ms=float(pct[1]),
            latency_max_ms=float(lat.max()) if lat.size else float('nan'),
            overruns=int((late > self.period).sum()),
            max_lateness_ms=float(late.max() * 1e3) if late.size else 0.0,
            period_ms=self.period * 1e3,
            achieved_rate_hz=float((steps - 1) / wall) if wall > 0 and steps > 1
            else float('nan'))
