"""Bringup on the pip default: the nodes as separate processes over DDS.

``origami-rc bringup van_der_pol`` writes the parameter file (the same layout as
``config/<task>.yaml``), starts simulator, readout and task node, waits for the task's final
score, stops the other two with SIGINT (then SIGTERM/SIGKILL if they linger) and checks that
every child has ended.  Each run gets its own ROS_DOMAIN_ID unless one is set, with discovery
limited to localhost.  Results come back through the files the nodes write (score, closed-loop
outputs, readout, crawler state), never from their output.  A run whose score is marked
invalid (a lockstep command missed, refused or late: nodes/lockstep.py) raises InvalidRun
with the result attached; the CLI prints it and exits 4.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Any

from ..errors import InvalidRun, OrigamiError, ParameterError
from ..nodes.realtime import idle_priority
from ..progress import ProgressReporter
from ..reservoir.registry import get_task
from .parameters import crawl_settings, node_parameters, write_parameters
from .plots import plot_closed_loop
from .supervisor import log_tails, node_command, ros_env, stop

# real time: the teacher-forced seconds at least left after the fit window, for the fit that
# runs meanwhile at idle priority (measured here: 2-3 s for Van der Pol's 51,000 samples, whose
# test span is 34 s; 5.4 s for the crawler's 80,000 beside four busy nodes)
REALTIME_SOLVE_S = 15.0

__all__ = ['PhaseTracker', 'bringup', 'run_phases']


def run_phases(params: dict[str, Any], trained: bool) -> list[tuple[str, int, int]]:
    """The run's phases as (name, first step, end step), from the nodes' parameters: teacher
    forcing then the closed loop for a trained task, the closed loop from rest otherwise."""
    sim = params['simulator']['ros__parameters']
    total = int(sim.get('max_steps', 0))
    if not trained:
        return [('closed loop from rest', 0, total)]
    task = params['task']['ros__parameters']
    n = min(int(round(float(task['train_s']) / float(task['dt']))), total)
    return [('teacher forcing', 0, n)] + ([('closed loop', n, total)] if total > n else [])


class PhaseTracker:
    """Reads the simulator's progress file (step, sim time, state: written once a second)
    and hands the reporter (progress.ProgressReporter) the phase the run is in: its sim time
    done and in all, the steps done in it and the wall time since it began."""

    def __init__(self, task: str, phases: list[tuple[str, int, int]], dt: float, path: Path,
                 reporter: ProgressReporter | None) -> None:
        self.task, self.phases, self.dt, self.path = task, phases, dt, path
        self.reporter = reporter
        self.began: dict[str, tuple[float, int]] = {}     # phase: (wall, step) when seen
        self.last_step = -1

    def update(self) -> None:
        if self.reporter is None:
            return
        try:
            st = json.loads(self.path.read_text())
            step, dt = int(st['step']), self.dt
        except (OSError, ValueError, KeyError, TypeError):   # not yet written: the start
            self.reporter.tick()
            return
        if (st.get('state') == 'waiting' and step == 0) or step == self.last_step:
            self.reporter.tick()         # not started, or not stepping (a solve, the end)
            return
        self.last_step = step
        for name, first, end in self.phases:
            if first <= step < end or (name, first, end) == self.phases[-1]:
                break
        now = time.monotonic()
        wall0, step0 = self.began.setdefault(name, (now, step))
        done = min(step, end) - first
        # the wall time of the phase so far, from the steps seen since it was first seen
        seen = step - step0
        if seen <= 0:
            self.reporter.tick()
            return
        self.reporter(f'{self.task}: {name}', done * dt, (end - first) * dt, done,
                      (now - wall0) * done / seen)

def bringup(task: str, out_dir: Path, design_file: str = '', quick: bool = False,
            timeout: float = 1800.0, domain_id: int | None = None,
            overrides: dict[str, Any] | None = None, *, pattern: str = 'van_der_pol',
            weights_file: str = '', spans: dict[str, float] | None = None,
            record: str | Path | None = None, replay: str | Path | None = None,
            turn: float = 0.0, realtime: bool = False, real_time_factor: float = 1.0,
            progress: ProgressReporter | None = None) -> dict[str, Any]:
    """Runs the task end to end over DDS; returns the score and the children's exit codes.
    ``record``: a recorder node writes every project topic into this bag (MCAP).
    ``replay``: a player node replays the simulator's topics of this bag in lockstep in the
    simulator's place (the readout and task nodes run as against the simulator).
    The solved readout is saved to ``out_dir/<task>_readout.npz``.  ``stability`` without
    ``weights_file`` first runs the ``pattern`` task over DDS (in ``out_dir/<pattern>``) and
    then the closed loop from total rest with a fresh simulator and readout.
    ``realtime``: the simulator stands in for a robot on the wall clock (``mode: realtime`` at
    1 kHz): it does not wait for the controller past its first command; the deadline misses
    and latencies it measured are the result's ``realtime`` (docs/NODES.md, "Real time");
    ``real_time_factor``: its sim seconds per wall second (1: a 1 kHz plant).
    ``progress``: hears where the simulator is (the phase, its sim time, steps/s) from the
    simulator's ``progress_file`` while the nodes run."""
    reporter = progress
    t0 = time.monotonic()
    first = None
    spec = get_task(task, bringup=True)
    crawler = spec.robot == 'crawler'
    if crawler and replay is not None and (spec.trained or not weights_file):
        # a crawler bag holds the gait from rest (not the training): it replays into the
        # readout that drove it
        raise ParameterError('replay', str(replay), 'a crawl bag with the weights_file '
                             '(--weights) of the readout that was recorded')
    if weights_file:                    # a truncated or foreign file: refused before any node
        from ..reservoir.readout import Readout
        Readout.load(weights_file)
    if crawler and replay is not None and 'duration' not in (spans or {}):
        # the gait from rest lasts as long as the recording
        from ..bag import BagReader
        from ..bag.export import JOINT_STATES
        with BagReader(replay) as reader:
            samples = sum(t.count for t in reader.topics() if t.topic == JOINT_STATES)
        spans = {**(spans or {}), 'duration': samples * crawl_settings(quick, overrides).dt}
    out_dir.mkdir(parents=True, exist_ok=True)
    if not spec.trained and not weights_file:
        first_task = spec.training_task(pattern)
        # the crawler's bag holds the gait from rest only (the training span would make it
        # five times larger)
        first = bringup(first_task, out_dir / first_task, design_file, quick, timeout, domain_id,
                        overrides, record=Path(str(record) + '.training')
                        if record and not crawler else None, realtime=realtime,
                        real_time_factor=real_time_factor, progress=progress)
        weights_file = first['files']['readout']
    params_dict = node_parameters(task, design_file, quick, overrides, pattern=pattern,
                                  weights_file=weights_file, spans=spans, turn=turn)
    result_file = (out_dir / f'{task}_closed_loop.npz').resolve()
    readout_file = (out_dir / f'{task}_readout.npz').resolve()
    score_file = (out_dir / f'{task}_score.json').resolve()
    score_file.unlink(missing_ok=True)          # a score of an earlier run must not count
    params_dict['task']['ros__parameters']['result_file'] = str(result_file)
    params_dict['task']['ros__parameters']['score_file'] = str(score_file)
    crawl_file = (out_dir / f'{task}_crawler.json').resolve()
    if crawler:
        params_dict['gait']['ros__parameters']['result_file'] = str(crawl_file)
    timing_file = (out_dir / f'{task}_timing.json').resolve()
    timing_file.unlink(missing_ok=True)
    if not (realtime or real_time_factor == 1.0):
        raise ParameterError('real_time_factor', real_time_factor, '1.0 without realtime')
    if not 1e-3 <= real_time_factor <= 1000.0:
        raise ParameterError('real_time_factor', real_time_factor, '[0.001, 1000]')
    if realtime:
        if replay is not None:
            raise ParameterError('realtime', realtime, 'False with replay (a bag replays in '
                                 'lockstep)')
        params_dict['simulator']['ros__parameters'].update(
            {'mode': 'realtime', 'real_time_factor': real_time_factor,
             'timing_file': str(timing_file)})
        for name in ('readout', 'task', 'gait'):
            if name in params_dict:
                params_dict[name]['ros__parameters']['realtime'] = True
        # the timing summary per phase: where the misses were (nodes/realtime.py)
        phases = [(name, first) for name, first, _ in run_phases(params_dict, spec.trained)]
        if spec.trained and spec.closed_loop:
            # the readout fits in the background while teacher forcing goes on
            # (nodes/readout.py): the fit window ends REALTIME_SOLVE_S before the closed loop
            task_params = params_dict['task']['ros__parameters']
            room = task_params['train_s'] - task_params['washout_s'] - REALTIME_SOLVE_S
            if room <= 0:
                raise ParameterError('train_s', task_params['train_s'],
                                     f'> washout_s + {REALTIME_SOLVE_S:g} s in real time (the '
                                     'fit runs while teacher forcing goes on)')
            task_params['fit_s'] = min(task_params['fit_s'], room)
            fit_end = int(round((task_params['washout_s'] + task_params['fit_s'])
                                / task_params['dt']))
            phases = [('teacher forcing (fit window)', 0),
                      ('teacher forcing (the fit runs)', fit_end)] + phases[1:]
        params_dict['simulator']['ros__parameters'].update(
            {'timing_phase_names': [n for n, _ in phases],
             'timing_phase_steps': [k for _, k in phases]})
    if spec.trained:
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
        # lockstep: the n-th command is logged at the start of step n (bag.writer.LogTimes)
        params_dict['recorder'] = {'ros__parameters': {
            'path': str(Path(record).resolve()), 'lockstep': True,
            'dt': params_dict[first_node]['ros__parameters'].get(
                'dt', params_dict['simulator']['ros__parameters']['dt'])}}
        # the loop starts once the recorder hears every lockstep stream from its first message
        # (discovery between two processes can take seconds; the lockstep topics keep only
        # the last 1000 messages for late joiners)
        params_dict[first_node]['ros__parameters']['min_subscribers'] = \
            4 if crawler else 3                                      # readout, task, (gait,) rec.
        params_dict['readout']['ros__parameters']['min_subscribers'] = 2    # simulator, rec.
        if spec.trained:
            params_dict['task']['ros__parameters']['min_subscribers'] = 2   # readout, rec.
        if crawler:
            params_dict['gait']['ros__parameters']['min_subscribers'] = 2   # simulator, rec.
    sim_params = params_dict['simulator']['ros__parameters']
    if realtime and sim_params.get('min_subscribers', 0) > 0:
        # the sample readers counted above include the task node, which reads none in real
        # time (the simulator's status paces it)
        sim_params['min_subscribers'] -= 1
    progress_file = (out_dir / f'{task}_progress.json').resolve()
    progress_file.unlink(missing_ok=True)
    params_dict[first_node]['ros__parameters']['progress_file'] = str(progress_file)
    params = write_parameters(out_dir / f'{task}.yaml', params_dict)
    tracker = PhaseTracker(task, run_phases(params_dict, spec.trained),
                           float(params_dict['simulator']['ros__parameters']['dt']),
                           progress_file, reporter)
    env = ros_env(domain_id)
    if realtime:
        # one BLAS thread in the nodes beside the 1 kHz loop (the readout's fit worker, at
        # idle priority, takes every core again: nodes/readout.fit_worker_init)
        env.setdefault('OPENBLAS_NUM_THREADS', '1')
    names = (['recorder'] if record is not None else []) + [first_node, 'readout', 'task'] \
        + (['gait'] if crawler else [])
    logs = {n: open(out_dir / f'{n}.log', 'w') for n in names}
    procs: dict[str, subprocess.Popen] = {}
    hung_after_score = False
    try:
        for name in names:
            # the recorder's first line says it is subscribed: the start waits for it
            stdout = subprocess.PIPE if name == 'recorder' else logs[name]
            procs[name] = subprocess.Popen(node_command(name, params), env=env, stdout=stdout,
                                           stderr=logs[name], text=True)
            if realtime and name == 'task':
                # the task node works seconds ahead of the plant (teacher signals) or behind it
                # (the score): it yields the cores to the plant and the readout (set before
                # the node starts its threads, which inherit it)
                idle_priority(procs[name].pid, idle=False)
            if name == 'recorder':      # subscribed before anything is published
                line = procs[name].stdout.readline()
                if not line.startswith('recording'):
                    raise OrigamiError(f'bringup {task}: the recorder did not start: '
                                       f'{line.strip()} (log {out_dir / "recorder.log"})')
        deadline = time.monotonic() + timeout
        scored_at = None
        while procs['task'].poll() is None:
            if score_file.is_file():
                # the score is written whole: a task node that does not exit within 30 s of
                # it hangs in its shutdown (seen once in rclpy's destroy_node) and is stopped
                scored_at = scored_at or time.monotonic()
                if time.monotonic() - scored_at > 30.0:
                    hung_after_score = True
                    break
            failed = {k: p.returncode for k, p in procs.items()
                      if k != 'task' and p.poll() not in (None, 0)}
            if failed:       # a node died: no score can come
                raise OrigamiError(f'bringup {task}: {", ".join(failed)} exited with '
                                   f'{failed}; logs in {out_dir}{log_tails(out_dir, failed)}')
            if time.monotonic() > deadline:
                raise OrigamiError(f'bringup {task}: no final score within {timeout:g} s '
                                   f'(logs in {out_dir})')
            tracker.update()
            time.sleep(0.2)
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
    # exit 4: the run ended and was scored, but is invalid (the score says why)
    if (procs['task'].returncode not in (0, 4) and not hung_after_score) \
            or not score_file.is_file():
        failed = [k for k, c in codes.items() if c != 0] or ['task']
        raise OrigamiError(f'bringup {task}: task node exited {procs["task"].returncode} '
                           f'without a score; exit codes {codes}; logs in {out_dir}'
                           f'{log_tails(out_dir, failed)}')
    score = json.loads(score_file.read_text())
    plot = plot_closed_loop(task, result_file, out_dir / f'{task}_closed_loop.png', score)
    files = {'closed_loop': str(result_file), 'plot': str(plot), 'score': str(score_file)}
    files['readout'] = str(readout_file) if spec.trained else str(weights_file)
    if hung_after_score:
        result_note = (f'the task node wrote its score but did not exit within 30 s; stopped '
                       f'(exit {procs["task"].returncode})')
    result = {'task': task, 'score': score, 'exit_codes': codes, 'wall_s': time.monotonic() - t0,
              'domain_id': int(env['ROS_DOMAIN_ID']), 'parameters': str(params), 'files': files}
    if crawler:
        result['crawler'] = json.loads(crawl_file.read_text()) if crawl_file.is_file() else None
        files['crawler'] = str(crawl_file)
        refused = (result['crawler'] or {}).get('refused_messages', 0)
        if not spec.trained and result['crawler'] is not None:      # the gait from rest
            import numpy as np
            from ..crawler.gait import mse_from_rest
            with np.load(result_file, allow_pickle=False) as d:
                z = np.asarray(d['output'], dtype=float)
            dt = float(params_dict['simulator']['ros__parameters']['dt'])
            result['crawler']['mse_from_rest'] = mse_from_rest(z, dt)   # as run_gait
        if refused:                  # the gait ran on fewer samples than the simulator sent
            score['valid'] = False
            score.setdefault('invalid', []).append(f'the gait node refused {refused} '
                                                   'message(s)')
    if record is not None:
        files['bag'] = str(Path(record).resolve())
        if crawler and not spec.trained:          # the gait from rest
            from ..bag import BagReader
            from ..bag.export import bag_arrays
            from ..crawler.plots import plot_crawl_bag
            with BagReader(record) as reader:
                arrays = bag_arrays(reader)
            dist = result['crawler']['distance_m'] if result['crawler'] else float('nan')
            files['crawl_plot'] = str(plot_crawl_bag(
                arrays, out_dir / 'crawl.png',
                title=f'crawl over DDS (from the bag): {1e3 * dist:.1f} mm'))
    if hung_after_score:
        result['task_shutdown'] = result_note
    if realtime:
        result['realtime'] = (json.loads(timing_file.read_text()) if timing_file.is_file()
                              else None)
        files['timing'] = str(timing_file)
    if first is not None:
        result['training_run'] = first
    if not score.get('valid', False):
        raise InvalidRun(f'bringup {task}', score.get('invalid', ['the task node exited '
                                                              f'{procs["task"].returncode}']),
                         result)
    return result
