"""The package's exceptions (plain classes, no ROS): every error origami_rc_ros raises is an
OrigamiError; the bag subpackage adds its own below it (bag/errors.py)."""

from __future__ import annotations

__all__ = ['OrigamiError', 'ParameterError', 'SimulationDiverged', 'EquilibriumError',
           'InvalidRun', 'MessageRefused', 'ClusterError']


class OrigamiError(Exception):
    """Base class of every error raised by origami_rc_ros."""


class ParameterError(OrigamiError, ValueError):
    """A parameter is outside its allowed range; the message names the field and the range."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f'{field} = {value!r} is invalid: allowed {allowed}')


class SimulationDiverged(OrigamiError, RuntimeError):
    """The simulation left the physically meaningful range (NaN/Inf, overstretched bar,
    wrapped fold)."""

    def __init__(self, step: int, time: float, cause: str) -> None:
        self.step = step
        self.time = time
        self.cause = cause
        super().__init__(f'simulation diverged at step {step} (t = {time:.6f} s): {cause}')


class EquilibriumError(OrigamiError, RuntimeError):
    """No (stable) static equilibrium was found."""


class InvalidRun(OrigamiError, RuntimeError):
    """A run finished, but not as asked (a lockstep command missed, refused or late): its
    score is written and marked invalid; the reasons are in the message."""

    def __init__(self, what: str, problems: list[str], result: object = None) -> None:
        self.problems = problems
        self.result = result          # what the run produced, for a caller that reports it
        super().__init__(f'{what}: INVALID RUN: ' + '; '.join(problems))


class MessageRefused(OrigamiError, ValueError):
    """A message a node cannot use (wrong names or lengths, non-finite values, undecodable):
    the node refuses it with a warning, counts it, and goes on."""


class ClusterError(OrigamiError, RuntimeError):
    """The distributed engine cannot run the work: no scheduler at the address given, or a
    worker that runs other origami_rc_ros sources than the client."""
