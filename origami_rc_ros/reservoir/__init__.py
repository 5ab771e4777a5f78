"""Physical reservoir computing on the origami sheet (paper sections 2.2 and 3).  No ROS."""

from .layout import ReservoirLayout, draw_layout, weight_margin
from .loop import Reservoir
from .readout import Readout, combined_mse, fit_readout, mse
from .registry import TASKS, Task, TaskSettings, default_settings, get_task, task_names
from .tasks import (TaskResult, emulation, failure_recovery, modulation, pattern_generation,
                    stability)

__all__ = [
    'Readout', 'Reservoir', 'ReservoirLayout', 'TASKS', 'Task', 'TaskResult', 'TaskSettings',
    'combined_mse', 'default_settings', 'draw_layout', 'emulation', 'failure_recovery',
    'fit_readout', 'get_task', 'modulation', 'mse', 'pattern_generation', 'stability',
    'task_names', 'weight_margin',
]
