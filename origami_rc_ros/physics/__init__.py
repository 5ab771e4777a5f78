"""Truss-frame (bar-and-hinge) dynamics of Miura-ori sheets.  Imports nothing from ROS."""

from .analysis import Equilibrium, Modes, modal_analysis, static_equilibrium, stiffness_matrix
from .errors import EquilibriumError, OrigamiError, ParameterError, SimulationDiverged
from .geometry import (Imperfection, MiuraDesign, Sheet, analytic_fold_angles, build_sheet,
                       dihedral_angles, miura_dimensions)
from .integrate import (FixedStepIntegrator, State, Trajectory, crease_angles, forces,
                        kinetic_energy, rest_state, simulate_adaptive)
from .model import BoundaryCondition, Materials, Model, build_model

__all__ = [
    'BoundaryCondition', 'Equilibrium', 'EquilibriumError', 'FixedStepIntegrator', 'Imperfection',
    'Materials', 'MiuraDesign', 'Modes', 'Model', 'OrigamiError', 'ParameterError', 'Sheet',
    'SimulationDiverged', 'State', 'Trajectory', 'analytic_fold_angles', 'build_model',
    'crease_angles',
    'build_sheet', 'dihedral_angles', 'forces', 'kinetic_energy', 'miura_dimensions',
    'modal_analysis', 'rest_state', 'simulate_adaptive', 'static_equilibrium', 'stiffness_matrix',
]
