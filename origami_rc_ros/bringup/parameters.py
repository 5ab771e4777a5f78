"""The parameter compiler of a bringup: the three (four, with the crawler's gait node) nodes'
ros__parameters for a task, exactly what ``config/<task>.yaml`` holds, what the launch files
pass and what ``origami-rc bringup`` runs (one module, so they cannot drift)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import ParameterError
from ..reservoir.readout import Readout
from ..reservoir.tasks import (FAILURE_SPANS, TaskSettings, default_settings, make_reservoir,
                               stability_duration)

__all__ = ['BRINGUP_TASKS', 'CRAWL_QUICK', 'LAUNCH_TASKS', 'NODES', 'crawl_parameters',
           'crawl_settings', 'launch_parameters', 'node_parameters', 'task_settings',
           'write_parameters']

BRINGUP_TASKS = ('quadratic', 'van_der_pol', 'lissajous', 'modulation', 'emulation',
                 'failure_recovery', 'stability', 'crawl_training', 'crawl')
# --quick crawler: shorter training and gait (the smoke run of the tests)
CRAWL_QUICK = {'train': 20.0, 'washout': 5.0, 'closed_loop': 2.0}
CRAWL_DURATION = 40.0     # s of gait from rest
CRAWL_QUICK_DURATION = 12.0


def crawl_settings(quick: bool = False, overrides: dict[str, Any] | None = None):
    """The crawler's GaitSettings a bringup runs with (as ``origami-rc crawl`` in process)."""
    from ..crawler.gait import GaitSettings
    s = replace(GaitSettings(**(CRAWL_QUICK if quick else {})), **(overrides or {}))
    s.validate()
    return s


def crawl_parameters(task: str, quick: bool = False, *, weights_file: str = '',
                     duration: float | None = None, turn: float = 0.0,
                     overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """ros__parameters of simulator, readout, task and gait node for the crawler:
    ``crawl_training`` is ``train_gait`` over DDS (teacher forcing of the ``peristaltic``
    pattern, solve, closed loop), ``crawl`` the gait from total rest with trained weights
    (scored as the stability task), as ``run_gait(turn=turn)``."""
    from ..crawler.gait import GAIT_PATTERN, CrawlerReservoir, turn_grip
    s = crawl_settings(quick, overrides)
    turn_grip(np.array([0, 1]), turn)
    joints = [f'crease_{k:03d}' for k in CrawlerReservoir(s).feedback_ids]
    training = task == 'crawl_training'
    if not training and not weights_file:
        raise ParameterError('weights_file', weights_file,
                             'trained crawler readout weights (.npz)')
    n_train = int(round(s.train / s.dt)) if training else 0
    closed_s = s.closed_loop if training else float(duration if duration is not None
                                                     else (CRAWL_QUICK_DURATION if quick
                                                           else CRAWL_DURATION))
    n_closed = int(round(closed_s / s.dt))
    return {
        'simulator': {'ros__parameters': {
            'robot': 'crawler', 'dt': s.dt, 'mode': 'lockstep', 'command_timeout': 10.0,
            'missing_command_policy': 'hold', 'max_steps': n_train + n_closed,
            'command_joints': list(joints), 'marker_period': 0.1, 'min_subscribers': 3}},
        'readout': {'ros__parameters': {
            'robot': 'crawler', 'dt': s.dt, 'n_outputs': 2, 'layout_seed': s.seed,
            'feedback_fraction': s.feedback_fraction, 'input_fraction': 0.0, 'sensors': 'all',
            'w_fb': s.w_fb, 'feedback_scale': 1.0, 'state_noise': s.state_noise,
            'teacher_noise': s.teacher_noise, 'noise_seed': s.noise_seed,
            'train_steps': max(n_train, 1), 'command_joints': list(joints),
            'weights_file': '' if training else weights_file, 'use_teacher': training}},
        'task': {'ros__parameters': {
            'task': GAIT_PATTERN if training else 'stability', 'pattern': GAIT_PATTERN,
            'dt': s.dt, 'train_s': s.train, 'washout_s': s.washout,
            'fit_s': s.train - s.washout - s.dt, 'closed_loop_s': closed_s, 'ridge': 0.0,
            'state_noise': s.state_noise, 'every_s': 4.0}},
        'gait': {'ros__parameters': {'dt': s.dt, 'turn': float(turn), 'state_period': 0.01}},
    }
NODES = ('simulator', 'readout', 'task')


def task_settings(task: str, quick: bool = False, overrides: dict[str, Any] | None = None):
    """The TaskSettings a bringup runs with: the in-process defaults (of its sensor set)
    plus overrides."""
    overrides = overrides or {}
    return replace(default_settings(task, quick=quick, sensors=overrides.get('sensors', 'all')),
                   **overrides)


def node_parameters(task: str, design_file: str = '', quick: bool = False,
                    overrides: dict[str, Any] | None = None, *, pattern: str = 'van_der_pol',
                    weights_file: str = '', spans: dict[str, float] | None = None,
                    turn: float = 0.0) -> dict[str, Any]:
    """ros__parameters of the three nodes (paper spans, or --quick), so that the run over DDS
    is the in-process task: ``pattern_generation(task, design, task_settings(...))``,
    ``emulation``, ``modulation``, ``failure_recovery`` (Van der Pol by default; ``spans``
    before/outage/after [s], ``overrides`` e.g. sensors='actuated') or ``stability(pattern,
    readout=Readout.load(weights_file))`` (``spans`` duration [s]); the crawler's tasks as
    ``crawl_parameters`` (``turn``: its turning input)."""
    if task not in BRINGUP_TASKS:
        raise ParameterError('task', task, f'one of {BRINGUP_TASKS}')
    if task in ('crawl', 'crawl_training'):
        if design_file:
            raise ParameterError('design_file', design_file, "'' for the crawler")
        return crawl_parameters(task, quick, weights_file=weights_file,
                                duration=(spans or {}).get('duration'), turn=turn,
                                overrides=overrides)
    from ..config import load_config
    design = load_config(design_file or None)
    spans = dict(spans or {})
    if task == 'stability':
        if not weights_file:
            raise ParameterError('weights_file', weights_file, 'trained readout weights (.npz)')
        saved = Readout.load(weights_file, design=design.to_dict()).meta.get('settings') or {}
        s = replace(TaskSettings(**{k: (tuple(v) if isinstance(v, list) else v)
                                    for k, v in saved.items()}), **(overrides or {}))
    else:
        s = task_settings(pattern if task == 'failure_recovery' else task, quick, overrides)
    s.validate()
    emulation = task == 'emulation'      # open loop: three outputs, scored in the test span
    n_outputs = 3 if emulation else 2
    res = make_reservoir(design, s, n_outputs=n_outputs)
    joints = [f'crease_{k:03d}' for k in res.layout.actuated_ids]
    n_train = 0 if task == 'stability' else int(round(s.train / s.dt))
    closed_s = s.closed_loop
    fault = (0.0, 0.0)
    if task == 'failure_recovery':
        before, outage, after = (float(spans.get(k, d))
                                 for k, d in zip(('before', 'outage', 'after'), FAILURE_SPANS))
        closed_s = before + outage + after
        fault = (n_train * s.dt + before, outage)
    elif task == 'stability':
        closed_s = float(spans.get('duration', stability_duration(quick)))
    n_closed = 0 if emulation else int(round(closed_s / s.dt))
    return {
        'simulator': {'ros__parameters': {
            'design_file': design_file, 'dt': s.dt, 'mode': 'lockstep', 'command_timeout': 10.0,
            'missing_command_policy': 'hold', 'max_steps': n_train + n_closed,
            'command_joints': list(joints), 'marker_period': 0.1,
            'fault_start_s': fault[0], 'fault_duration_s': fault[1]}},
        'readout': {'ros__parameters': {
            'design_file': design_file, 'dt': s.dt, 'n_outputs': n_outputs, 'layout_seed': s.seed,
            'feedback_fraction': s.feedback_fraction, 'input_fraction': s.input_fraction,
            'sensors': s.sensors if isinstance(s.sensors, str) else 'all', 'w_fb': s.w_fb,
            'w_in': s.w_in, 'feedback_scale': 1.0 if emulation else s.feedback_scale,
            'state_noise': s.state_noise,
            'teacher_noise': s.teacher_noise, 'noise_seed': s.noise_seed,
            'train_steps': max(n_train, 1), 'command_joints': list(joints),
            'weights_file': weights_file if task == 'stability' else '',
            'use_teacher': task != 'stability'}},
        'task': {'ros__parameters': {
            'task': task, 'dt': s.dt, 'train_s': s.train, 'washout_s': s.washout, 'fit_s': s.fit,
            'closed_loop_s': closed_s, 'ridge': s.ridge, 'state_noise': s.state_noise,
            'pattern': pattern, 'fault_start_s': fault[0], 'fault_duration_s': fault[1]}},
    }


def write_parameters(path: Path, params: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('# generated by origami-rc bringup; one section per node\n'
                    + yaml.safe_dump(params, sort_keys=False))
    return path


# what each launch file runs (stability needs a weights file per run)
LAUNCH_TASKS = {'task.launch.py': ('quadratic', 'van_der_pol', 'lissajous', 'modulation',
                                   'emulation', 'failure_recovery'),
                'crawl.launch.py': ('crawl_training',)}


def launch_parameters(task: str, launch_file: str = 'task.launch.py') -> dict[str, Any]:
    """The nodes' ros__parameters for ``ros2 launch origami_rc_ros <launch_file> task:=TASK``:
    node_parameters(task), refused with the list of tasks the launch file runs."""
    allowed = LAUNCH_TASKS[launch_file]
    if task not in allowed:
        raise ParameterError('task', task, f'one of {", ".join(allowed)} ({launch_file})')
    return node_parameters(task)
