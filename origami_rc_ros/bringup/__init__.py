"""Orchestration of the nodes (no node lives here): the parameter compiler that the launch
files and ``origami-rc bringup`` share, the process supervisor, the run end to end and its
figures."""

from .parameters import (NODES, crawl_parameters, crawl_settings, launch_parameters,
                         node_parameters, task_settings, write_parameters)
from .run import bringup
from .supervisor import clean_shared_memory, log_tails, node_command, ros_env, stop

__all__ = [
    'NODES', 'bringup', 'crawl_parameters',
    'crawl_settings', 'launch_parameters', 'log_tails', 'node_command', 'node_parameters',
    'ros_env', 'stop', 'task_settings', 'write_parameters', 'clean_shared_memory',
]
