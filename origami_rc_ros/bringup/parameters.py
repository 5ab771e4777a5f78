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
from ..reservoir.registry import TASKS, TaskSettings, default_settings, get_task
from ..reservoir.tasks import make_reservoir

__all__ = ['NODES', 'crawl_overrides', 'crawl_parameters', 'crawl_settings', 'launch_parameters',
           'node_parameters', 'task_settings', 'write_parameters']


def crawl_overrides(overrides: dict[str, Any] | None) -> tuple[dict[str, Any], str, float]:
    """Splits a crawler bringup's overrides into the GaitSettings' and the robot's: its
    ``anchors`` (crawler.robot.ANCHORS, default the paper's) and ground ``friction``.  The
    anchors' training settings (crawler.gait.ANCHOR_TRAINING) apply unless given."""
    from ..crawler.gait import ANCHOR_TRAINING
    from ..crawler.robot import crawler_design
    gait = dict(overrides or {})
    anchors = gait.pop('anchors', 'paper')
    friction = gait.pop('friction', 0.0)
    crawler_design(anchors, friction)                      # checked: names the field
    return {**ANCHOR_TRAINING[anchors], **gait}, anchors, float(friction)


def crawl_settings(quick: bool = False, overrides: dict[str, Any] | None = None):
    """The crawler's GaitSettings a bringup runs with (as ``origami-rc crawl`` in process)."""
    from ..crawler.gait import GaitSettings
    gait, _, _ = crawl_overrides(overrides)
    s = replace(GaitSettings(**TASKS['crawl_training'].values(quick)), **gait)
    s.validate()
    return s


def crawl_parameters(task: str, quick: bool = False, *, weights_file: str = '',
                     duration: float | None = None, turn: float = 0.0,
                     overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """ros__parameters of simulator, readout, task and gait node for the crawler:
    ``crawl_training`` is ``train_gait`` over DDS (teacher forcing of the ``peristaltic``
    pattern, solve, closed loop), ``crawl`` the gait from total rest with trained weights
    (scored as the stability task), as ``run_gait(turn=turn)``; ``overrides``: GaitSettings
    fields and the robot's ``anchors`` and ``friction`` (crawl_overrides)."""
    from ..crawler.gait import CrawlerReservoir, turn_grip
    from ..crawler.robot import crawler_design
    spec = get_task(task, robot='crawler')
    s = crawl_settings(quick, overrides)
    _, anchors, friction = crawl_overrides(overrides)
    design = crawler_design(anchors, friction)
    turn_grip(np.array([0, 1]), turn)
    res = CrawlerReservoir(s)
    joints = [f'crease_{k:03d}' for k in res.layout().actuated_ids]   # inputs, then feedback
    by_input = len(res.input_ids) > 0      # the turn goes into the reservoir, else the grips
    training = spec.trained
    if not training and not weights_file:
        raise ParameterError('weights_file', weights_file,
                             'trained crawler readout weights (.npz)')
    n_train = int(round(s.train / s.dt)) if training else 0
    closed_s = s.closed_loop if training else float(duration if duration is not None
                                                     else spec.span('duration', quick))
    n_closed = int(round(closed_s / s.dt))
    return {
        'simulator': {'ros__parameters': {
            'robot': 'crawler', 'dt': s.dt, 'mode': 'lockstep', 'command_timeout': 10.0,
            'missing_command_policy': 'hold', 'max_steps': n_train + n_closed,
            'command_joints': list(joints), 'marker_period': 0.1, 'min_subscribers': 3,
            'max_command_deviation': command_deviation(s.w_fb), 'anchors': anchors,
            'friction': friction}},
        'readout': {'ros__parameters': {
            'robot': 'crawler', 'dt': s.dt, 'n_outputs': 2, 'layout_seed': s.seed,
            'feedback_fraction': s.feedback_fraction, 'input_fraction': s.input_fraction,
            'w_in': s.w_in, 'input_hold': s.input_hold,
            'turn': float(turn) if by_input else 0.0, 'sensors': 'all',
            'w_fb': s.w_fb, 'feedback_scale': 1.0, 'state_noise': s.state_noise,
            'teacher_noise': s.teacher_noise, 'noise_seed': s.noise_seed,
            'train_steps': max(n_train, 1), 'command_joints': list(joints),
            'delay': s.delay, 'reverse_wave': s.reverse_wave,
            'weights_file': '' if training else weights_file, 'use_teacher': training}},
        'task': {'ros__parameters': {
            'task': task, 'dt': s.dt, 'train_s': s.train, 'washout_s': s.washout,
            'fit_s': s.train - s.washout - s.dt, 'closed_loop_s': closed_s, 'ridge': 0.0,
            'state_noise': s.state_noise,
            **({} if training else {'every_s': spec.span('every')})}},
        'gait': {'ros__parameters': {'dt': s.dt, 'turn': 0.0 if by_input else float(turn),
                                     'anchor_band': design.anchor_band,
                                     'state_period': 0.01,
                                     'command_joints': list(joints)}},
    }
NODES = ('simulator', 'readout', 'task')


def task_settings(task: str, quick: bool = False, overrides: dict[str, Any] | None = None,
                  pattern: str | None = None):
    """The TaskSettings a bringup runs with: the in-process defaults (of its sensor set and,
    for a scenario, its pattern) plus overrides."""
    overrides = overrides or {}
    return replace(default_settings(task, quick=quick, sensors=overrides.get('sensors', 'all'),
                                    pattern=pattern), **overrides)


def command_deviation(*w: float) -> float:
    """The simulator's max_command_deviation for a readout with these weight scales: the
    default, or the readout's reach phi0 +- w where that is larger (the same run as in
    process, which does not limit the commands)."""
    from ..nodes.lockstep import MAX_COMMAND_DEVIATION
    return float(min(max(MAX_COMMAND_DEVIATION, *w), np.pi))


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
    spec = get_task(task, bringup=True)
    if spec.robot == 'crawler':
        if design_file:
            raise ParameterError('design_file', design_file, "'' for the crawler")
        return crawl_parameters(task, quick, weights_file=weights_file,
                                duration=(spans or {}).get('duration'), turn=turn,
                                overrides=overrides)
    from ..config import load_config
    design = load_config(design_file or None)
    spans = dict(spans or {})
    if not spec.trained:
        if not weights_file:
            raise ParameterError('weights_file', weights_file, 'trained readout weights (.npz)')
        saved = Readout.load(weights_file, design=design.to_dict()).meta.get('settings') or {}
        s = replace(TaskSettings(**{k: (tuple(v) if isinstance(v, list) else v)
                                    for k, v in saved.items()}), **(overrides or {}))
    else:
        s = task_settings(task, quick, overrides, pattern=pattern)
    s.validate()
    # the nodes feed back every step from the newest output: a latency or hold is modelled
    # in process only, and must not be dropped without a word
    for name, default in (('latency_steps', 0), ('control_period', 1)):
        if getattr(s, name) != default:
            raise ParameterError(f'settings.{name}', getattr(s, name),
                                 f'{default} over DDS (in process only: reservoir.tasks)')
    open_loop = not spec.closed_loop       # emulation: scored in the test span
    res = make_reservoir(design, s, n_outputs=spec.n_outputs)
    joints = [f'crease_{k:03d}' for k in res.layout.actuated_ids]
    n_train = int(round(s.train / s.dt)) if spec.trained else 0
    closed_s = s.closed_loop
    fault = (0.0, 0.0)
    if spec.kind == 'failure_recovery':
        before, outage, after = (float(spans.get(k, spec.span(k, quick)))
                                 for k in ('before', 'outage', 'after'))
        closed_s = before + outage + after
        fault = (n_train * s.dt + before, outage)
    elif spec.kind == 'stability':
        closed_s = float(spans.get('duration', spec.span('duration', quick)))
    n_closed = 0 if open_loop else int(round(closed_s / s.dt))
    return {
        'simulator': {'ros__parameters': {
            'design_file': design_file, 'dt': s.dt, 'mode': 'lockstep', 'command_timeout': 10.0,
            'missing_command_policy': 'hold', 'max_steps': n_train + n_closed,
            'command_joints': list(joints), 'marker_period': 0.1,
            'fault_start_s': fault[0], 'fault_duration_s': fault[1],
            'max_command_deviation': command_deviation(s.w_fb, s.w_in)}},
        'readout': {'ros__parameters': {
            'design_file': design_file, 'dt': s.dt, 'n_outputs': spec.n_outputs,
            'layout_seed': s.seed,
            'feedback_fraction': s.feedback_fraction, 'input_fraction': s.input_fraction,
            'sensors': s.sensors if isinstance(s.sensors, str) else 'all', 'w_fb': s.w_fb,
            'w_in': s.w_in, 'feedback_scale': 1.0 if open_loop else s.feedback_scale,
            'state_noise': s.state_noise,
            'teacher_noise': s.teacher_noise, 'noise_seed': s.noise_seed,
            'train_steps': max(n_train, 1), 'command_joints': list(joints),
            'weights_file': '' if spec.trained else weights_file,
            'use_teacher': spec.trained}},
        'task': {'ros__parameters': {
            'task': task, 'dt': s.dt, 'train_s': s.train, 'washout_s': s.washout, 'fit_s': s.fit,
            'closed_loop_s': closed_s, 'ridge': s.ridge, 'state_noise': s.state_noise,
            'fault_start_s': fault[0], 'fault_duration_s': fault[1],
            **({'pattern': spec.cycle(pattern)} if spec.patterns else {}),
            **({'every_s': spec.span('every')} if spec.kind == 'stability' else {})}},
    }


def write_parameters(path: Path, params: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('# generated by origami-rc bringup; one section per node\n'
                    + yaml.safe_dump(params, sort_keys=False))
    return path


def launch_parameters(task: str, launch_file: str = 'task.launch.py') -> dict[str, Any]:
    """The nodes' ros__parameters for ``ros2 launch origami_rc_ros <launch_file> task:=TASK``:
    node_parameters(task), refused with the list of the tasks the launch file runs (the
    registry's ``launch_file``; stability needs a weights file per run, so none runs it)."""
    get_task(task, launch_file=launch_file)
    return node_parameters(task)
