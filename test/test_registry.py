"""The task registry: each task defined once, and every consumer (library, CLI, bringup,
launch files, task node) reading it.  Pure: no DDS."""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from origami_rc_ros.errors import ParameterError
from origami_rc_ros.reservoir.registry import (CYCLES, KINDS, TASKS, TaskSettings,
                                               default_settings, get_task, task_names)
from origami_rc_ros.reservoir.targets import PATTERNS

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / 'origami_rc_ros'


def test_every_entry_is_complete_and_its_settings_are_valid():
    from origami_rc_ros.crawler.gait import GaitSettings
    gait_fields = {f.name for f in fields(GaitSettings)}
    sheet_fields = {f.name for f in fields(TaskSettings)}
    for name, task in TASKS.items():
        assert task.name == name and task.kind in KINDS, name
        assert task.robot in ('sheet', 'crawler'), name
        for quick in (False, True):
            values = task.values(quick, pattern=CYCLES[0] if task.patterns else None)
            if task.robot == 'crawler':
                assert set(values) <= gait_fields, name
                GaitSettings(**values).validate()
            else:
                assert set(values) <= sheet_fields, name
                default_settings(name, quick, pattern=CYCLES[0] if task.patterns else None
                                 ).validate()
        for span in task.quick_spans:
            assert span in task.spans, (name, span)       # a quick span shortens a paper span
            assert task.span(span, quick=True) <= task.span(span), (name, span)
        if task.pattern is not None:
            assert task.pattern in PATTERNS, name
        assert task.launch_file is None or task.bringup, name
    # the paper's closed-loop MSE for every pattern the paper gives one for
    assert {n for n, t in TASKS.items() if t.paper_mse} == \
        {'quadratic', 'van_der_pol', 'lissajous', 'modulation', 'crawl_training'}


def test_scenarios_take_their_patterns_settings():
    for pattern in CYCLES:
        assert default_settings('stability', pattern=pattern) == default_settings(pattern)
        assert default_settings('failure_recovery', pattern=pattern, quick=True) == \
            default_settings(pattern, quick=True)
    # the N_s = N_a design where the pattern has one
    assert default_settings('failure_recovery', sensors='actuated') == \
        default_settings('van_der_pol', sensors='actuated')
    assert default_settings('van_der_pol', sensors='actuated').w_fb == 1.0
    assert default_settings('emulation_input_sensors').sensors == 'actuated'
    assert TASKS['failure_recovery'].cycle() == 'van_der_pol'
    with pytest.raises(ParameterError, match='quadratic, van_der_pol, lissajous'):
        TASKS['stability'].cycle()                     # stability names its cycle
    with pytest.raises(ParameterError) as exc:
        TASKS['stability'].cycle('peristaltic')
    assert exc.value.field == 'pattern'


def test_unknown_task_is_refused_with_the_list():
    with pytest.raises(ParameterError) as exc:
        get_task('foo')
    assert exc.value.field == 'task'
    assert all(name in str(exc.value) for name in TASKS)
    with pytest.raises(ParameterError) as exc:
        default_settings('crawl')                      # a crawler task has GaitSettings
    assert 'crawl' not in str(exc.value).split('allowed')[-1].split(', ')
    with pytest.raises(ParameterError):
        TASKS['stability'].span('nope')


@pytest.mark.parametrize('name', list(TASKS))
def test_score_of_a_perfect_output(name):
    """Each kind's scorer on outputs equal to the target: MSE 0; the scenarios on the cycle
    (stability passes from its first window on; failure recovered at once)."""
    task = TASKS[name]
    dt = 1e-3
    pattern = task.cycle(CYCLES[1] if task.patterns else None)
    if task.kind == 'emulation':
        target = task.signals(3000, 0, dt).target
        score = task.score(target[2000:], target[2000:], dt)
        assert score['mse'] == [0.0, 0.0, 0.0] and score['nmse'] == [0.0, 0.0, 0.0]
        assert score['M'] == 1000
        return
    n, m = 0, int(round(40.0 / dt))
    target = task.signals(n, m, dt, pattern).target
    score = task.score(target, target.copy(), dt, pattern=pattern, restored=5.0, every=4.0)
    assert score['mse_combined'] == 0.0 and score['M'] == m
    if task.kind == 'failure_recovery':
        assert score['recovered'] is True and score['recovery_time_s'] == 0.0
    if task.kind == 'stability':
        assert score['pass'] is True and score['recovered_by_s'] == 0.0
        assert max(w['aligned_nmse'] for w in score['windows']) < 1e-3


def test_a_wrong_output_scores_as_wrong():
    task = TASKS['stability']
    dt = 1e-3
    target = task.signals(0, 40000, dt, 'van_der_pol').target
    score = task.score(target, np.zeros_like(target), dt, pattern='van_der_pol')
    assert score['pass'] is False and score['recovered_by_s'] is None
    assert score['mse_combined'] > 1.0
    with pytest.raises(ParameterError):           # failure needs the end of the outage
        TASKS['failure_recovery'].score(target, target, dt)


def test_modulation_signals_extend_without_changing_the_first_steps():
    task = TASKS['modulation']
    short = task.signals(2000, 1000, 1e-3)
    long = task.signals(2000, 1000, 1e-3, extend=500)
    assert np.array_equal(long.target[:3000], short.target)        # bit for bit
    assert long.target.shape == (3500, 2) and long.input.shape == (3500,)
    assert np.array_equal(long.input[:3000], short.input)


def test_consumers_read_the_registry():
    """The CLI's choices, the task node's choices, the launch file's list and the bringup all
    come from the registry (no second list of task names anywhere in the package)."""
    out = subprocess.run([sys.executable, '-m', 'origami_rc_ros.cli.main', 'task', 'foo'],
                         capture_output=True, text=True)
    assert out.returncode == 2
    for name in task_names(robot='sheet'):
        assert name in out.stderr, out.stderr
    out = subprocess.run([sys.executable, '-m', 'origami_rc_ros.cli.main', 'bringup', 'foo'],
                         capture_output=True, text=True)
    assert out.returncode == 2
    for name in task_names(bringup=True):
        assert name in out.stderr, out.stderr
    assert 'emulation_input_sensors' not in out.stderr
    src = (PKG / 'nodes' / 'task.py').read_text()
    assert 'choices=task_names()' in src and 'choices=CYCLES' in src
    # no tuple literal of task names outside the registry
    names = set(TASKS)
    for f in sorted(PKG.rglob('*.py')):
        if f.name == 'registry.py':
            continue
        tree = ast.parse(f.read_text())
        exports = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Assign)
                   and any(getattr(t, 'id', None) == '__all__' for t in n.targets)}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and len(node.elts) >= 3 \
                    and id(node) not in exports:
                consts = {e.value for e in node.elts if isinstance(e, ast.Constant)}
                assert len(consts & names) < 3, f'{f.relative_to(ROOT)}:{node.lineno}'
