"""Bringup on the pip default: the three nodes as separate processes over DDS.

``origami-rc bringup van_der_pol`` writes the parameter file (the same layout as
``config/<task>.yaml``), starts simulator, readout and task node, waits for the task's final
score, stops the other two with SIGINT (then SIGTERM/SIGKILL if they linger) and checks that
every child has ended.  Each run gets its own ROS_DOMAIN_ID unless one is set, with discovery
limited to localhost.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..physics.errors import OrigamiError, ParameterError
from ..reservoir.readout import Readout
from ..reservoir.tasks import (FAILURE_SPANS, TaskSettings, default_settings, make_reservoir,
                               stability_duration)

__all__ = ['node_parameters', 'task_settings', 'write_parameters', 'bringup', 'ros_env', 'stop',
           'BRINGUP_TASKS', 'crawl_parameters', 'crawl_settings', 'CRAWL_QUICK']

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
            'robot': 'crawler', 'n_outputs': 2, 'layout_seed': s.seed,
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
            'design_file': design_file, 'n_outputs': n_outputs, 'layout_seed': s.seed,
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


def _log_tails(out_dir: Path, names, lines: int = 3) -> str:
    """The last lines of the named nodes' logs, for an error message that shows the cause."""
    parts = []
    for name in names:
        path = out_dir / f'{name}.log'
        tail = [ln[:300] for ln in (path.read_text(errors='replace').splitlines()
                                    if path.is_file() else []) if ln.strip()][-lines:]
        if tail:
            parts.append(f'\n  {name}.log: ' + '\n    '.join(tail))
    return ''.join(parts)


def write_parameters(path: Path, params: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('# generated by origami-rc bringup; one section per node\n'
                    + yaml.safe_dump(params, sort_keys=False))
    return path


def _node_cmd(node: str, params: Path) -> list[str]:
    return [sys.executable, '-m', f'origami_rc_ros.nodes.{node}', '--ros-args',
            '--params-file', str(params)]


def ros_env(domain_id: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    if domain_id is not None or 'ROS_DOMAIN_ID' not in env:
        env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else 1 + os.getpid() % 200)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


def stop(procs: dict[str, subprocess.Popen], grace: float = 10.0,
         natural: float = 0.0) -> dict[str, int]:
    """Waits ``natural`` s for the children to end by themselves, then SIGINT, SIGTERM,
    SIGKILL; returns every child's exit code."""
    deadline = time.monotonic() + natural
    for p in procs.values():
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            break
        for p in alive:
            p.send_signal(sig)
        deadline = time.monotonic() + wait
        for p in alive:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    return {name: p.wait() for name, p in procs.items()}


def bringup(task: str, out_dir: Path, design_file: str = '', quick: bool = False,
            timeout: float = 1800.0, domain_id: int | None = None,
            overrides: dict[str, Any] | None = None, *, pattern: str = 'van_der_pol',
            weights_file: str = '', spans: dict[str, float] | None = None,
            record: str | Path | None = None, replay: str | Path | None = None,
            turn: float = 0.0) -> dict[str, Any]:
    """Runs the task end to end over DDS; returns the score and the children's exit codes.
    ``record``: a recorder node writes every project topic into this bag (MCAP).
    ``replay``: a player node replays the simulator's topics of this bag in lockstep in the
    simulator's place (the readout and task nodes run as against the simulator).
    The solved readout is saved to ``out_dir/<task>_readout.npz``.  ``stability`` without
    ``weights_file`` first runs the ``pattern`` task over DDS (in ``out_dir/<pattern>``) and
    then the closed loop from total rest with a fresh simulator and readout."""
    t0 = time.monotonic()
    first = None
    crawler = task in ('crawl', 'crawl_training')
    if crawler and replay is not None and (task != 'crawl' or not weights_file):
        # a crawler bag holds the gait from rest (not the training): it replays into the
        # readout that drove it
        raise ParameterError('replay', str(replay), 'a crawl bag with the weights_file '
                             '(--weights) of the readout that was recorded')
    if crawler and replay is not None and 'duration' not in (spans or {}):
        # the gait from rest lasts as long as the recording
        from ..bag import BagReader
        from .common import TOPICS
        with BagReader(replay) as reader:
            samples = sum(t.count for t in reader.topics() if t.topic == TOPICS['joint_states'])
        spans = {**(spans or {}), 'duration': samples * crawl_settings(quick, overrides).dt}
    out_dir.mkdir(parents=True, exist_ok=True)
    if task in ('stability', 'crawl') and not weights_file:
        first_task = 'crawl_training' if crawler else pattern
        # the crawler's bag holds the gait from rest only (the training span would make it
        # five times larger)
        first = bringup(first_task, out_dir / first_task, design_file, quick, timeout, domain_id,
                        overrides, record=Path(str(record) + '.training')
                        if record and not crawler else None)
        weights_file = first['files']['readout']
    params_dict = node_parameters(task, design_file, quick, overrides, pattern=pattern,
                                  weights_file=weights_file, spans=spans, turn=turn)
    scored = 'stability' if task == 'crawl' else task     # no solve, no training
    result_file = (out_dir / f'{task}_closed_loop.npz').resolve()
    readout_file = (out_dir / f'{task}_readout.npz').resolve()
    params_dict['task']['ros__parameters']['result_file'] = str(result_file)
    crawl_file = (out_dir / f'{task}_crawler.json').resolve()
    if crawler:
        params_dict['gait']['ros__parameters']['result_file'] = str(crawl_file)
    if scored != 'stability':
        params_dict['readout']['ros__parameters']['weights_out'] = str(readout_file)
    first_node = 'simulator'
    if replay is not None:
        first_node = 'player'
        params_dict['player'] = {'ros__parameters': {
            'bag': str(Path(replay).resolve()), 'lockstep': True, 'command_timeout': 30.0,
            # as the simulator's: the crawler's gait node must hear the first sample
            'min_subscribers':
                params_dict['simulator']['ros__parameters'].get('min_subscribers', 0)}}
    if record is not None:
        params_dict['recorder'] = {'ros__parameters': {'path': str(Path(record).resolve())}}
        # the loop starts once the recorder hears every lockstep stream from its first message
        # (discovery between two processes can take seconds; the lockstep topics keep only
        # the last 1000 messages for late joiners)
        params_dict[first_node]['ros__parameters']['min_subscribers'] = \
            4 if crawler else 3                                      # readout, task, (gait,) rec.
        params_dict['readout']['ros__parameters']['min_subscribers'] = 2    # simulator, rec.
        if scored != 'stability':
            params_dict['task']['ros__parameters']['min_subscribers'] = 2   # readout, rec.
        if crawler:
            params_dict['gait']['ros__parameters']['min_subscribers'] = 2   # simulator, rec.
    params = write_parameters(out_dir / f'{task}.yaml', params_dict)
    env = ros_env(domain_id)
    names = (['recorder'] if record is not None else []) + [first_node, 'readout', 'task'] \
        + (['gait'] if crawler else [])
    logs = {n: open(out_dir / f'{n}.log', 'w') for n in names}
    procs: dict[str, subprocess.Popen] = {}
    out = None
    try:
        for name in names:
            stdout = subprocess.PIPE if name in ('task', 'recorder') else logs[name]
            procs[name] = subprocess.Popen(_node_cmd(name, params), env=env, stdout=stdout,
                                           stderr=logs[name], text=True)
            if name == 'recorder':      # subscribed before anything is published
                line = procs[name].stdout.readline()
                if not line.startswith('recording'):
                    raise OrigamiError(f'bringup {task}: the recorder did not start: '
                                       f'{line.strip()} (log {out_dir / "recorder.log"})')
        deadline = time.monotonic() + timeout
        while procs['task'].poll() is None:
            failed = {k: p.returncode for k, p in procs.items()
                      if k != 'task' and p.poll() not in (None, 0)}
            if failed:       # a node died: no score can come
                raise OrigamiError(f'bringup {task}: {", ".join(failed)} exited with '
                                   f'{failed}; logs in {out_dir}{_log_tails(out_dir, failed)}')
            if time.monotonic() > deadline:
                raise OrigamiError(f'bringup {task}: no final score within {timeout:g} s '
                                   f'(logs in {out_dir})')
            time.sleep(0.2)
        out = procs['task'].stdout.read()
    finally:
        # the simulator (player) ends by itself after its last step, the readout on the final
        # score, each once its last messages are acknowledged (SIGINT, SIGTERM, SIGKILL only if
        # they linger); the recorder last, so that it has everything
        codes = stop({first_node: procs[first_node]}, natural=10.0) if first_node in procs else {}
        codes.update(stop({k: p for k, p in procs.items() if k not in (first_node, 'recorder')},
                          natural=15.0))
        if 'recorder' in procs:
            time.sleep(0.5)
            codes.update(stop({'recorder': procs['recorder']}))
            logs['recorder'].write(procs['recorder'].stdout.read())
        for f in logs.values():
            f.close()
    score_lines = [ln for ln in (out or '').splitlines() if ln.startswith('{')]
    if procs['task'].returncode != 0 or not score_lines:
        failed = [k for k, c in codes.items() if c != 0] or ['task']
        raise OrigamiError(f'bringup {task}: task node exited {procs["task"].returncode} '
                           f'without a score; exit codes {codes}; logs in {out_dir}'
                           f'{_log_tails(out_dir, failed)}')
    score = json.loads(score_lines[-1])
    plot = _plot(scored, result_file, out_dir / f'{task}_closed_loop.png', score)
    files = {'closed_loop': str(result_file), 'plot': str(plot)}
    files['readout'] = str(readout_file) if scored != 'stability' else str(weights_file)
    result = {'task': task, 'score': score, 'exit_codes': codes, 'wall_s': time.monotonic() - t0,
              'domain_id': int(env['ROS_DOMAIN_ID']), 'parameters': str(params), 'files': files}
    if crawler:
        result['crawler'] = json.loads(crawl_file.read_text()) if crawl_file.is_file() else None
        files['crawler'] = str(crawl_file)
    if record is not None:
        files['bag'] = str(Path(record).resolve())
        if task == 'crawl':
            from ..bag import BagReader
            from ..bag.export import bag_arrays
            from ..crawler.plots import plot_crawl_bag
            with BagReader(record) as reader:
                arrays = bag_arrays(reader)
            dist = result['crawler']['distance_m'] if result['crawler'] else float('nan')
            files['crawl_plot'] = str(plot_crawl_bag(
                arrays, out_dir / 'crawl.png',
                title=f'crawl over DDS (from the bag): {1e3 * dist:.1f} mm'))
    if first is not None:
        result['training_run'] = first
    return result


def _plot(task: str, npz: Path, png: Path, score: dict[str, Any] | None = None) -> Path:
    """Closed-loop output over DDS against the target: time series and phase portrait (for
    stability the target is shown from t = 0, the phase the output need not have)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    with np.load(npz, allow_pickle=False) as d:
        t, target, output, per = d['t'], d['target'], d['output'], d['mse']
    fig = plt.figure(figsize=(12, 4.5))
    grid = fig.add_gridspec(2, 3)
    for j in range(2):
        ax = fig.add_subplot(grid[j, :2])
        ax.plot(t, target[:, j], 'k--', lw=1, label='target')
        ax.plot(t, output[:, j], 'C3', lw=0.8, label='closed loop over DDS')
        ax.set_ylabel(f'$x_{j + 1}$')
        if score and score.get('fault_s'):   # the readout's bias while the sensors read 0
            start, length = score['fault_s']
            ax.axvspan(start, start + length, color='0.85', label='sensor and actuator failure')
            lo, hi = float(target[:, j].min()), float(target[:, j].max())
            ax.set_ylim(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo))
        if j == 0:
            ax.legend(fontsize=7, loc='upper left')
    ax.set_xlabel('time [s]')
    ax = fig.add_subplot(grid[:, 2])
    ax.plot(target[:, 0], target[:, 1], 'k--', lw=1)
    shown = np.ones(len(t), dtype=bool)
    if score and score.get('fault_s'):     # phase portrait after the failure
        shown = t >= sum(score['fault_s'])
    ax.plot(output[shown, 0], output[shown, 1], 'C3', lw=0.8)
    title = f'{task}: MSE {float(np.linalg.norm(per)):.2e}'
    if score and task in ('stability', 'failure_recovery'):
        rt = score.get('recovery_time_s')
        title = (f"{task} ({score.get('pattern')}): "
                 + (f'recovered, {rt:.1f} s' if score.get('recovered') else 'not recovered'))
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
