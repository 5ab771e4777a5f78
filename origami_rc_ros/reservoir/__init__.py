"""Physical reservoir computing on the origami sheet (paper sections 2.2 and 3).  No ROS."""

from .layout import ReservoirLayout, draw_layout, weight_margin
from .loop import Reservoir
from .readout import Readout, combined_mse, fit_readout, mse
from .tasks import (TaskResult, TaskSettings, emulation, failure_recovery, modulation,
                    pattern_generation, stability)

__all__ = [
    'Readout', 'Reservoir', 'ReservoirLayout', 'TaskResult', 'TaskSettings',
    'combined_mse', 'draw_layout', 'emulation', 'failure_recovery', 'fit_readout', 'modulation',
    'mse', 'pattern_generation', 'stability', 'weight_margin',
]
