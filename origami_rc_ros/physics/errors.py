"""The exceptions the physics raises, defined for the whole package in origami_rc_ros.errors
(re-exported here so that physics code imports nothing outside physics/ but this)."""

from __future__ import annotations

from ..errors import EquilibriumError, OrigamiError, ParameterError, SimulationDiverged

__all__ = ['OrigamiError', 'ParameterError', 'SimulationDiverged', 'EquilibriumError']
