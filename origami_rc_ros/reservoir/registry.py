"""Every task of the project, defined once: its targets and input, number of outputs, default
and quick spans and settings, how it is scored, and where it runs.

The in-process tasks (``reservoir.tasks``, ``crawler.gait``), the ROS task node, the bringup
parameter compiler, the CLI's choices and the launch files' arguments all read ``TASKS``.
Nothing here imports ROS (nor the crawler: the gait's settings are given as overrides of
``crawler.gait.GaitSettings``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np

from ..errors import ParameterError
from .scoring import closed_loop_score, emulation_score, recovery_score, stability_score
from .targets import (PATTERNS, PERISTALTIC_PERIOD, ModulationInput, emulation_targets,
                      quadratic_limit_cycle)

__all__ = ['CYCLES', 'KINDS', 'Signals', 'TASKS', 'Task', 'TaskSettings', 'default_settings',
           'get_task', 'task_names']


@dataclass(frozen=True)
class TaskSettings:
    """Spans in simulated seconds and training options (defaults: the paper's pattern task)."""

    train: float = 100.0            # teacher-forced run [s]
    washout: float = 15.0           # discarded at the start [s]
    fit: float = 51.0               # used to fit the readout, right after the washout [s]
    closed_loop: float = 10.0       # closed-loop run scored by the MSE [s] (M = closed_loop/dt)
    state_noise: float = 1e-5       # amplitude of the white noise added to the states [rad]
    teacher_noise: float = 0.003    # std of white noise added to the fed-back (scaled) teacher
    ridge: float = 0.0              # 0: pseudo-inverse (paper); > 0: ridge regression
    feedback_scale: float = 3.0     # feedback creases get W_fb tanh(z / feedback_scale)
    feedback_fraction: float = 0.3
    input_fraction: float = 0.0
    sensors: Any = 'all'            # 'all', 'actuated', a fraction or crease ids
    w_fb: float = 0.5               # rad, scale of the feedback weights
    w_in: float = 0.5               # rad, scale of the input weights
    seed: int = 0                   # crease layout and weights
    noise_seed: int = 1             # state and teacher noise
    dt: float = 1e-3
    # the feedback timing of training and closed loop alike (docs/RESERVOIR.md, "Control
    # latency and rate tolerance"): the command of step k comes from the output (teacher) of
    # step P floor(k / P) - 1 - L, i.e. L steps late and held for P steps
    latency_steps: int = 0          # L >= 0 [steps of dt]
    control_period: int = 1         # P >= 1 [steps of dt]

    def validate(self) -> None:
        for name in ('train', 'closed_loop', 'dt', 'feedback_scale'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ParameterError(f'settings.{name}', value, '> 0')
        for name in ('washout', 'fit', 'state_noise', 'teacher_noise', 'ridge'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ParameterError(f'settings.{name}', value, '>= 0')
        for name, low in (('latency_steps', 0), ('control_period', 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ParameterError(f'settings.{name}', value, f'an integer >= {low} [steps]')
        if self.washout >= self.train:
            raise ParameterError('settings.washout', self.washout,
                                 f'< the training run ({self.train} s)')
        if self.fit <= 0 or self.washout + self.fit > self.train + 1e-9:
            raise ParameterError('settings.fit', self.fit,
                                 f'(0, train - washout] = (0, {self.train - self.washout}] s')


class Signals(NamedTuple):
    """What a task feeds and scores, at the sample times t_k = (k + 1/2) dt of its run."""

    target: np.ndarray              # (steps, n_outputs): teacher, then the scored reference
    input: np.ndarray | None        # (steps,): u(t_k), common to all input creases; None


def _times(steps: int, dt: float) -> np.ndarray:
    return (np.arange(steps) + 0.5) * dt


def pattern_signals(n: int, m: int, dt: float, pattern: str) -> Signals:
    """A target cycle over the training (n steps) and the closed loop (m steps)."""
    return Signals(PATTERNS[pattern](_times(n + m, dt)), None)


def emulation_signals(n: int, m: int, dt: float, pattern: str | None = None) -> Signals:
    """Table 2: the input u and the three targets over the open-loop run (n steps; the scored
    test span is its end, so m adds nothing)."""
    u, z = emulation_targets(n, dt)
    return Signals(z, u)


def modulation_signals(n: int, m: int, dt: float, pattern: str | None = None,
                       extend: int = 0) -> Signals:
    """The quadratic cycle whose shape follows epsilon(t) (ModulationInput), u = epsilon - 1,
    over n + m steps; ``extend`` more steps continue the target from its last state (the long
    scored span of the in-process task, with its first n + m steps unchanged in every bit)."""
    t = _times(n + m + extend, dt)
    eps_fn = ModulationInput(float(t[-1]))

    def eps(tt):
        return float(eps_fn(tt))
    target = quadratic_limit_cycle(t[:n + m], epsilon=eps)
    if extend > 0:
        more = quadratic_limit_cycle(t[n + m:], epsilon=eps,
                                     burn_in=float(t[n + m] - t[n + m - 1]), x0=target[-1])
        target = np.vstack([target, more])
    return Signals(target, eps_fn(t) - 1.0)


# what each kind of task is: how it runs and how it is scored
KINDS = {
    'pattern': 'teacher forcing, solve, closed loop; paper MSE over the closed loop',
    'modulation': 'a pattern with an input that shapes it; paper MSE over the closed loop',
    'emulation': 'open loop driven by an input; MSE and NMSE over the test span',
    'failure_recovery': 'a pattern whose signals fail for a while; time to recover',
    'stability': 'trained weights, closed loop from total rest; stays on the cycle',
}
# the target cycles a scenario (failure_recovery, stability) can be run with
CYCLES = ('quadratic', 'van_der_pol', 'lissajous')


@dataclass(frozen=True)
class Task:
    """One task.  ``settings``/``quick``/``actuated`` override the settings dataclass
    (TaskSettings; for the crawler GaitSettings) for the paper run, the quick smoke run and
    the sensor set N_s = N_a; ``spans``/``quick_spans`` are the scenario's own spans [s]."""

    name: str
    summary: str
    kind: str
    make_signals: Callable[..., Signals]
    n_outputs: int = 2
    robot: str = 'sheet'                         # 'sheet' or 'crawler'
    pattern: str | None = None                   # target cycle (scenarios: the default one)
    patterns: tuple[str, ...] = ()               # cycles a scenario accepts
    settings: Mapping[str, Any] = field(default_factory=dict)
    quick: Mapping[str, Any] = field(default_factory=dict)
    actuated: Mapping[str, Any] = field(default_factory=dict)
    spans: Mapping[str, float] = field(default_factory=dict)
    quick_spans: Mapping[str, float] = field(default_factory=dict)
    trained_by: str | None = None                # stability: the task that trains its weights
    bringup: bool = True                         # runs over DDS (origami-rc bringup)
    launch_file: str | None = None               # ros2 launch origami_rc_ros <file> task:=name
    paper_mse: float | None = None               # the paper's closed-loop MSE

    def signals(self, n: int, m: int, dt: float, pattern: str | None = None,
                **options) -> Signals:
        """Target (and input) over a training of n steps and a closed loop of m steps, at
        the sample times (k + 1/2) dt (``pattern``: a scenario's cycle; modulation:
        ``extend``)."""
        return self.make_signals(n, m, dt, self.cycle(pattern), **options)

    def training_task(self, pattern: str | None = None) -> str:
        """The task that trains a scenario's readout (its cycle's pattern task unless the
        entry names one)."""
        return self.trained_by or self.cycle(pattern)

    @property
    def trained(self) -> bool:
        """False: the run uses trained weights (no teacher forcing, no solve)."""
        return self.kind != 'stability'

    @property
    def closed_loop(self) -> bool:
        """False: open loop, scored over the test span of the training run."""
        return self.kind != 'emulation'

    def cycle(self, pattern: str | None = None) -> str | None:
        """The target cycle of a run (a scenario's given ``pattern`` or its default)."""
        if not self.patterns:
            return self.pattern
        if pattern is None:
            if self.pattern is None:
                raise ParameterError('pattern', pattern, f'one of {", ".join(self.patterns)}')
            return self.pattern
        if pattern not in self.patterns:
            raise ParameterError('pattern', pattern, f'one of {", ".join(self.patterns)}')
        return pattern

    def span(self, name: str, quick: bool = False) -> float:
        """A scenario span [s] (duration, every, before/outage/after, span, rest_lead)."""
        if quick and name in self.quick_spans:
            return float(self.quick_spans[name])
        if name not in self.spans:
            raise ParameterError(f'{self.name}.span', name, f'one of {sorted(self.spans)}')
        return float(self.spans[name])

    def values(self, quick: bool = False, sensors: Any = 'all',
               pattern: str | None = None) -> dict[str, Any]:
        """The settings overrides of a run.  Scenarios take those of the task that trains
        their readout (their pattern's)."""
        if self.kind in ('failure_recovery', 'stability'):
            return TASKS[self.training_task(pattern)].values(quick, sensors)
        out = dict(self.settings)
        if isinstance(sensors, str) and sensors == 'actuated':
            out.update(self.actuated)
        if not (isinstance(sensors, str) and sensors == 'all'):
            out['sensors'] = sensors
        if quick:
            out.update(self.quick)
        return out

    def score(self, target: np.ndarray, z: np.ndarray, dt: float, *, pattern: str | None = None,
              threshold: float = 0.05, every: float | None = None,
              restored: float | None = None) -> dict[str, Any]:
        """Scores the outputs ``z`` (the scored span, sampled every ``dt`` s) against
        ``target`` over the same span: the MSE always; failure_recovery the recovery after the
        signals were restored ``restored`` s into z; stability the windows every ``every`` s."""
        if self.kind == 'emulation':
            return emulation_score(target, z)
        out = closed_loop_score(target, z)
        if self.kind == 'failure_recovery':
            if restored is None:
                raise ParameterError('restored', restored, 'the end of the failure [s]')
            out.update(recovery_score(z, self.cycle(pattern), dt, restored, threshold))
        elif self.kind == 'stability':
            out.update(stability_score(z, self.cycle(pattern), dt,
                                       self.span('every') if every is None else every, threshold))
        return out


_PATTERN_QUICK = MappingProxyType({'train': 50.0, 'washout': 10.0, 'fit': 30.0})

# Per-task defaults.  Spans are the paper's; the reservoir options are explained in
# docs/RESERVOIR.md.  Crease-layout seeds: the paper took its base design as the best of 72
# random feedback distributions; the Lissajous seed and scale are the best of those tried.
# On the rollers support (issue 11) the layout seeds and noise pairs are chosen on validation
# closed loops inside the training run (quadratic: from t = 80 s; Lissajous and Van der Pol:
# the worst of the starts 70, 80 and 88 s; Lissajous: 30 s loops from 66 and 70 s, which see
# a period error), never on the scored window (bench/noise_grid.py; docs/noise_grid.json,
# docs/layout_validation.json, docs/noise_grid_lissajous_span30_wfb1*.json,
# docs/noise_grid_van_der_pol.json).
#
# Only the feedback creases as sensors (N_s = N_a, paper Fig. 4(e) and Fig. 8): the base
# design's W_fb = 0.5 rad gives no Van der Pol cycle with any of 24 layouts, because a
# feedback crease's fold angle is then 99 % its own command (bench/actuated_sensors.py).  With
# W_fb = 1.0 rad the sheet's response carries enough of the rest; layout, teacher and state
# noise chosen on the validation loops (worst of the starts 70, 80 and 88 s) over 12 layout
# seeds (bench/noise_grid.py --sensors actuated --w-fb 1.0;
# docs/noise_grid_van_der_pol_actuated_wfb1.json).
_EMULATION = {'train': 100.0, 'washout': 50.0, 'fit': 45.0, 'feedback_fraction': 0.0,
              'input_fraction': 0.15, 'teacher_noise': 0.0}
_EMULATION_QUICK = {'train': 40.0, 'washout': 20.0, 'fit': 15.0}
# the crawler's quick run: shorter training and gait (the smoke run of the tests)
_CRAWL_QUICK = {'train': 20.0, 'washout': 5.0, 'closed_loop': 2.0}

_TASK_LIST = (
    Task('quadratic', 'quadratic limit cycle (paper Fig. 3(d))', 'pattern', pattern_signals,
         pattern='quadratic', settings={'teacher_noise': 3e-4, 'state_noise': 1e-6},
         quick=_PATTERN_QUICK, launch_file='task.launch.py', paper_mse=3.28e-7),
    Task('van_der_pol', 'Van der Pol oscillator (paper Fig. 3(e))', 'pattern', pattern_signals,
         pattern='van_der_pol',
         settings={'seed': 17, 'teacher_noise': 1e-4, 'state_noise': 1e-7},
         actuated={'w_fb': 1.0, 'seed': 8, 'teacher_noise': 1e-3, 'state_noise': 1e-7},
         quick=_PATTERN_QUICK, launch_file='task.launch.py', paper_mse=2.03e-5),
    # W_fb = 1.0 rad: with 0.5 rad even the best layout on the 30 s validation loops drifted
    # off the curve (9.1e-3 over 30 s) and from rest settled 6 % off its period
    Task('lissajous', 'Lissajous curve (paper Fig. 3(f))', 'pattern', pattern_signals,
         pattern='lissajous',
         settings={'feedback_scale': 2.0, 'w_fb': 1.0, 'seed': 11, 'teacher_noise': 1e-4,
                   'state_noise': 1e-7},
         quick=_PATTERN_QUICK, launch_file='task.launch.py', paper_mse=5.5e-4),
    # the closed loop is scored over `span` s after the training (several epsilon changes:
    # 125 s after 500 s of training holds five, three of them by more than 0.1; the quick
    # run's 100 s after 150 s holds four, three by more than 0.1), and a second closed loop
    # is started from total rest `rest_lead` s before the same window
    Task('modulation', 'output modulation by an input epsilon(t) (paper Fig. 5)', 'modulation',
         modulation_signals, pattern='quadratic',
         settings={'train': 500.0, 'washout': 15.0, 'fit': 400.0, 'input_fraction': 0.15},
         quick={'train': 150.0, 'washout': 15.0, 'fit': 100.0},
         spans={'span': 125.0, 'rest_lead': 20.0}, quick_spans={'span': 100.0},
         launch_file='task.launch.py', paper_mse=3.8e-4),
    Task('emulation', 'emulation of three nonlinear systems (paper Table 2, Fig. 3(c))',
         'emulation', emulation_signals, n_outputs=3, settings=_EMULATION,
         quick=_EMULATION_QUICK, launch_file='task.launch.py'),
    Task('emulation_input_sensors', 'emulation with only the input creases as sensors',
         'emulation', emulation_signals, n_outputs=3,
         settings={**_EMULATION, 'sensors': 'actuated'}, quick=_EMULATION_QUICK,
         bringup=False),
    # closed loop before the failure, the failure, closed loop after it [s]
    Task('failure_recovery', 'feedback and sensors fail, then come back (paper Fig. 4)',
         'failure_recovery', pattern_signals, pattern='van_der_pol', patterns=CYCLES,
         spans={'before': 20.0, 'outage': 10.0, 'after': 40.0},
         launch_file='task.launch.py'),
    Task('stability', 'closed loop from total rest with trained weights (paper: 1000 s)',
         'stability', pattern_signals, pattern=None, patterns=CYCLES,
         spans={'duration': 1000.0, 'every': 10.0}, quick_spans={'duration': 200.0}),
    # the crawler (paper section 5): settings override crawler.gait.GaitSettings
    Task('crawl_training', 'the crawler: teacher forcing of the peristaltic gait, solve, '
         'closed loop (paper Fig. 7(c))', 'pattern', pattern_signals, robot='crawler',
         pattern='peristaltic', quick=_CRAWL_QUICK, launch_file='crawl.launch.py',
         paper_mse=3.9e-4),
    Task('crawl', 'the crawler: the gait from total rest with trained weights', 'stability',
         pattern_signals, robot='crawler', pattern='peristaltic',
         trained_by='crawl_training',
         spans={'duration': 40.0, 'every': PERISTALTIC_PERIOD}, quick_spans={'duration': 12.0}),
)
TASKS: Mapping[str, Task] = MappingProxyType({t.name: t for t in _TASK_LIST})


def task_names(*, robot: str | None = None, bringup: bool | None = None,
               launch_file: str | None = None, kind: str | None = None) -> tuple[str, ...]:
    """The names of the tasks that match every given filter, in the registry's order."""
    return tuple(t.name for t in _TASK_LIST
                 if (robot is None or t.robot == robot)
                 and (bringup is None or t.bringup == bringup)
                 and (launch_file is None or t.launch_file == launch_file)
                 and (kind is None or t.kind == kind))


def get_task(name: str, **filters) -> Task:
    """The task ``name``; a ParameterError with the list of tasks (matching ``filters``, see
    task_names) if there is none."""
    allowed = task_names(**filters)
    if name not in allowed:
        raise ParameterError('task', name, f'one of {", ".join(allowed)}')
    return TASKS[name]


def default_settings(task: str, quick: bool = False, sensors: Any = 'all',
                     pattern: str | None = None) -> TaskSettings:
    """The settings a sheet task runs with unless told otherwise (``quick``: shorter spans;
    ``sensors='actuated'``: the design chosen for N_s = N_a where the task has one;
    ``pattern``: a scenario's target cycle, whose settings it takes)."""
    return TaskSettings(**get_task(task, robot='sheet').values(quick, sensors, pattern))
