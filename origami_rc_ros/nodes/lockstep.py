"""Lockstep integrity and the command check (pure: no ROS, tested without it).

In lockstep the readout publishes exactly one command per step, and DDS numbers every
writer's samples 1, 2, 3, ... (the publication sequence number of the message info).  So the
command that drives step k is the writer's sample ``seq0 + k``, where ``seq0`` is fixed by the
first command: a duplicate, a command for a step already taken, one sent ahead of its step and
every sample of a second writer on the topic fall outside that sequence and are refused (two
writers both number their samples from 1, so each of a second writer's samples either collides
with one of the readout's or lies outside the sequence: at least one of the two is refused).
A run in which any command was missed, refused or came late is not the run that was asked
for: :func:`lockstep_problems` says why, and the task's score is marked invalid.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numba import njit

__all__ = ['CommandSequence', 'LockstepCounts', 'lockstep_problems', 'check_command',
           'FOLD_MARGIN', 'MAX_COMMAND_DEVIATION']


# a commanded rest angle keeps this far from the flat-folded limits 0 and 2 pi [rad]
FOLD_MARGIN = 0.1
# how far a command may move a crease's rest angle from its design value phi0 [rad]: a sudden
# move of every commanded crease of the 9x9 base design towards flat by 0.7 rad is taken,
# by 0.8 rad it tears the sheet (bar strain beyond 0.5 within 10 ms; bench/command_limits.py);
# the readout's phi0 + W tanh(.) never moves one by more than max(w_fb, w_in)
MAX_COMMAND_DEVIATION = 0.6


@njit(cache=True)
def _usable(arr, phi0, lo, hi, max_deviation):
    """Every value finite, in [lo, hi] and within max_deviation of phi0 (empty phi0: not
    checked): the lockstep loop checks every command, so the usual case is one compiled pass."""
    for i in range(arr.shape[0]):
        v = arr[i]
        if not (lo <= v <= hi):            # False for NaN too
            return False
        if phi0.shape[0] and not abs(v - phi0[i]) <= max_deviation:
            return False
    return True


_NO_PHI0 = np.zeros(0)


def check_command(data, n_expected: int, phi0: np.ndarray | None = None,
                  max_deviation: float = np.pi) -> str | None:
    """Why a command is refused, or None if it is usable (pure: tested without ROS): the
    length of command_joints, finite rest angles, within [FOLD_MARGIN, 2 pi - FOLD_MARGIN]
    and within ``max_deviation`` of the creases' design rest angles ``phi0``."""
    if isinstance(data, np.ndarray) and data.dtype == np.float64 and data.ndim == 1 \
            and len(data) == n_expected and (phi0 is None or phi0.shape == data.shape) \
            and _usable(data, _NO_PHI0 if phi0 is None else np.ascontiguousarray(phi0, float),
                        FOLD_MARGIN, 2 * np.pi - FOLD_MARGIN, max_deviation):
        return None
    if len(data) != n_expected:
        return f'command has {len(data)} values, expected {n_expected} (command_joints)'
    arr = np.asarray(data, dtype=float)
    if not np.all(np.isfinite(arr)):
        return 'command contains NaN or Inf'
    bad = np.flatnonzero((arr < FOLD_MARGIN) | (arr > 2 * np.pi - FOLD_MARGIN))
    if bad.size:
        return (f'command rest angle {arr[bad[0]]:.6g} rad (value {bad[0]}) outside '
                f'[{FOLD_MARGIN}, 2 pi - {FOLD_MARGIN}] rad: it would fold the crease flat')
    if phi0 is not None:
        dev = np.abs(arr - phi0)
        i = int(np.argmax(dev))
        if dev[i] > max_deviation:
            return (f'command rest angle {arr[i]:.6g} rad (value {i}) moves its crease '
                    f'{dev[i]:.3g} rad from its design angle {phi0[i]:.6g}: allowed '
                    f'max_command_deviation = {max_deviation:g} rad')
    return None


@dataclass
class CommandSequence:
    """Which DDS sample drives which step.  ``offer(seq, step)``: the command with
    publication sequence number ``seq`` would drive ``step`` (the step after those already
    queued); it is accepted (None) or refused with the reason."""

    seq0: int | None = None
    missed: set[int] = field(default_factory=set)     # steps taken with the missing policy
    refused: Counter = field(default_factory=Counter)  # reason -> count

    def offer(self, seq: int, step: int) -> str | None:
        if self.seq0 is None:
            self.seq0 = seq - step
            return None
        k = seq - self.seq0
        if k == step:
            return None
        if k < step:
            why = 'late' if k in self.missed else 'duplicate'
        else:
            why = 'ahead'
        self.refused[why] += 1
        return why

    def miss(self, step: int) -> None:
        """Step ``step`` ran without its command (missing_command_policy)."""
        self.missed.add(step)

    @property
    def late(self) -> int:
        return self.refused['late']


@dataclass
class LockstepCounts:
    """What a lockstep run reports (SimulatorStatus): steps without their command, refused
    commands (malformed or out of sequence) and commands that came after their step."""

    missed: int = 0
    refused: int = 0
    late: int = 0

    def to_dict(self) -> dict[str, int]:
        return {'missed_commands': self.missed, 'refused_commands': self.refused,
                'late_commands': self.late}


def lockstep_problems(counts: LockstepCounts | None, last_step: int | None = None,
                      needed_step: int | None = None) -> list[str]:
    """Why a lockstep run is not the run that was asked for (empty: it is).  ``counts`` None:
    no simulator status was heard; ``last_step`` < ``needed_step``: none covers the scored
    span."""
    if counts is None:
        return ['no simulator status was received']
    problems = []
    if counts.missed:
        problems.append(f'{counts.missed} step(s) ran without their command '
                        '(missing_command_policy)')
    if counts.late:
        problems.append(f'{counts.late} command(s) arrived after their step')
    if counts.refused - counts.late:
        problems.append(f'{counts.refused - counts.late} command(s) refused (malformed, '
                        'duplicate, ahead of their step or from a second publisher)')
    if needed_step is not None and (last_step is None or last_step < needed_step):
        problems.append(f'the last simulator status covers step {last_step}, the score needs '
                        f'{needed_step}')
    return problems
