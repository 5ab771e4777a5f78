"""The computing tasks of paper section 3 (pattern generation, stability, failure recovery,
emulation, modulation) and the ``origami-rc task`` command.

Thresholds are about 10x above the values measured on this implementation (see the comments);
the 9x9 runs use the default (paper) spans and cost a few seconds each."""

from __future__ import annotations

import json

import numpy as np
import pytest

from origami_rc_ros.cli.main import main
from origami_rc_ros.config import DesignConfig
from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.reservoir.readout import Readout, fit_readout, mse
from origami_rc_ros.reservoir.targets import PATTERNS, limit_cycle_period
from origami_rc_ros.cli.tasks_cmd import results_markdown
from origami_rc_ros.reservoir.targets import quadratic_limit_cycle
from origami_rc_ros.reservoir.registry import TASKS, TaskSettings, default_settings
from origami_rc_ros.reservoir.tasks import (emulation, failure_recovery, make_reservoir,
                                            modulated_cycle_fit, modulation, pattern_generation,
                                            stability, time_lag_blocks)
from origami_rc_ros.reservoir.scoring import CycleTemplate, component_periods, measured_period
from origami_rc_ros.reservoir.targets import ModulationInput

SMALL = DesignConfig().with_overrides(geometry={'n': 5, 'm': 5})
SHORT = dict(train=20.0, washout=5.0, fit=12.0, closed_loop=5.0)


# ----------------------------------------------------------------------------- settings

def test_task_settings_validate():
    default_settings('quadratic').validate()
    assert default_settings('quadratic').train == 100.0
    assert default_settings('emulation').feedback_fraction == 0.0
    assert default_settings('emulation').input_fraction == 0.15
    for kw, field in (({'washout': 200.0}, 'settings.washout'),
                      ({'fit': 90.0}, 'settings.fit'),
                      ({'train': 0.0}, 'settings.train'),
                      ({'ridge': -1.0}, 'settings.ridge')):
        with pytest.raises(ParameterError) as exc:
            TaskSettings(**kw).validate()
        assert exc.value.field == field
    with pytest.raises(ParameterError) as exc:
        default_settings('nope')
    assert exc.value.field == 'task'
    with pytest.raises(ParameterError) as exc:
        pattern_generation('circle', SMALL, TaskSettings(**SHORT))
    assert exc.value.field == 'pattern'


# ----------------------------------------------------------------------------- pattern generation

def test_pattern_generation_small_sheet_closed_loop():
    r = pattern_generation('quadratic', SMALL, TaskSettings(**SHORT))
    m = r.metrics
    assert m['n_creases'] == 24 and m['n_feedback'] == round(0.3 * 24) and m['n_sensors'] == 24
    assert len(m['mse']) == 2 and np.all(np.isfinite(m['mse']))
    assert m['M'] == 5000 and r.arrays['output_closed'].shape == (5000, 2)
    # measured: closed loop 4.9e-5, 4.2e-5 ; teacher-forced test 2.0e-6, 2.8e-6
    assert m['mse_combined'] < 1e-3
    assert max(m['teacher_forced_test_mse']) < 3e-5
    assert r.readout.weights.shape == (25, 2)


@pytest.mark.slow
def test_pattern_generation_fit_is_real_shuffled_fit_far_worse():
    # no noise: deterministic, so the fit can be redone by hand (the closed loop of a
    # noise-free fit is not stable, docs/RESERVOIR.md: only the teacher-forced test is used)
    s = TaskSettings(**SHORT, state_noise=0.0, teacher_noise=0.0)
    r = pattern_generation('quadratic', SMALL, s)
    m = r.metrics
    # the same training by hand: settled sheet, teacher forcing, pseudo-inverse
    dt, scale = s.dt, s.feedback_scale
    res = make_reservoir(SMALL, s, n_outputs=2)
    n, cl = int(round(s.train / dt)), int(round(s.closed_loop / dt))
    w0, w1 = int(round(s.washout / dt)), int(round((s.washout + s.fit) / dt))
    target = PATTERNS['quadratic']((np.arange(n + cl) + 0.5) * dt)[:n]
    phi = res.teacher_forced(res.settled_state(), target / scale, n)
    w = fit_readout(phi[w0:w1], target[w0:w1] / scale, noise=0.0)
    np.testing.assert_allclose(w, r.readout.weights, rtol=1e-7, atol=1e-9)
    real = mse(target[w1:], (w[0] + phi[w1:] @ w[1:]) * scale)
    np.testing.assert_allclose(real, m['teacher_forced_test_mse'], rtol=1e-6)

    # shuffled: states paired with the wrong targets -> the readout learns nothing
    perm = np.random.default_rng(0).permutation(w1 - w0)
    ws = fit_readout(phi[w0:w1][perm], target[w0:w1] / scale, noise=0.0)
    shuffled = mse(target[w1:], (ws[0] + phi[w1:] @ ws[1:]) * scale)
    assert np.all(shuffled >= 100 * real)       # measured: real 2.2e-9, 2.4e-9; ratio 1.4e8, 3.3e8
    # and the fit is not just the mean: a bias-only readout is as bad
    assert np.all(mse(target[w1:], np.tile(target[w0:w1].mean(axis=0), (n - w1, 1)))
                  >= 100 * real)


@pytest.fixture(scope='module')
def quadratic9():
    return pattern_generation('quadratic')      # base design, paper spans (~3 s)


@pytest.fixture(scope='module')
def vdp_stability9():
    # trains Van der Pol on the base design (paper spans), then 200 s closed loop from rest
    return stability('van_der_pol', duration=200.0)


@pytest.mark.slow
def test_quadratic_limit_cycle_base_design(quadratic9):
    m = quadratic9.metrics
    assert m['n_creases'] == 112 and m['n_feedback'] == 34 and m['M'] == 10000
    # measured 7.3e-6 (per output 4.7e-6, 5.6e-6); paper 3.28e-7
    assert m['mse_combined'] < 1e-4
    # teacher-forced test span, measured 8.2e-7, 8.4e-7
    assert max(m['teacher_forced_test_mse']) < 1e-5


@pytest.mark.slow
def test_van_der_pol_base_design_and_stability(vdp_stability9):
    m = vdp_stability9.metrics
    # closed-loop MSE of the training run, measured 4.98e-7 (paper 2.03e-5)
    assert m['training_mse'] < 4e-3
    # recovers from rest within 100 s and stays on the cycle (measured: from 10 s on, worst
    # phase-aligned NMSE from then 1.0e-4)
    assert m['pass'] is True
    rec = m['recovered_by_s']
    assert rec is not None and rec <= 100.0
    after = [w['aligned_nmse'] for w in m['windows'] if w['t_start'] >= rec]
    assert len(after) >= 10 and max(after) < m['threshold_nmse']
    assert min(w['t_start'] for w in m['windows']) == 0.0
    assert m['windows'][-1]['t_start'] + 2 * m['period_target_s'] <= 200.0
    # period of the whole curve measured 6.672 s vs target 6.663 s (0.13 %)
    assert m['period_target_s'] == pytest.approx(limit_cycle_period('van_der_pol'))
    assert abs(m['period_measured_s'] - m['period_target_s']) < 0.01 * m['period_target_s']
    assert m['period_matches'] is True and m['period_rel_error'] < 0.01
    assert len(m['period_components_s']) == 2
    assert all(abs(p - m['period_target_s']) < 0.01 * m['period_target_s']
               for p in m['period_components_s'])
    out = vdp_stability9.arrays['output']
    assert np.all(np.isfinite(out)) and np.abs(out[len(out) // 2:, 0]).max() > 1.5


@pytest.mark.slow
def test_zero_readout_fails_stability_criterion(vdp_stability9):
    s = TaskSettings()
    res = make_reservoir(SMALL, s, n_outputs=2)     # zero weights: z* = 0 on any sheet
    w = np.zeros((1 + len(res.sensor_ids), 2))
    tpl = CycleTemplate('van_der_pol')
    win = int(round(2 * tpl.period / tpl.dt))
    stride = int(round(tpl.dt / s.dt))
    z, _ = res.closed_loop(res.settled_state(), w, win * stride, z_prev=np.zeros(2))
    nmse, _ = tpl.aligned_nmse(z[::stride] * s.feedback_scale)
    assert nmse > 0.5 > vdp_stability9.metrics['threshold_nmse']
    # the template itself: the target shifted in phase passes, a shrunken cycle fails
    t = 37.0 + np.arange(win) * tpl.dt
    target = PATTERNS['van_der_pol'](t)
    ok, shift = tpl.aligned_nmse(target)
    assert ok < 1e-3 and 0 <= shift < tpl.period
    assert tpl.aligned_nmse(0.6 * target)[0] > vdp_stability9.metrics['threshold_nmse']
    assert measured_period(target[:, 1], tpl.dt) == pytest.approx(tpl.period, rel=0.01)
    assert measured_period(np.zeros(100), 0.01) is None


# ----------------------------------------------------------------------------- periods

@pytest.mark.slow
@pytest.mark.parametrize('pattern', ['quadratic', 'van_der_pol', 'lissajous'])
def test_measured_period_is_the_period_of_the_whole_curve(pattern):
    dt = 1e-3
    t = 100.0 + np.arange(0.0, 60.0, dt)
    x = PATTERNS[pattern](t)
    target = limit_cycle_period(pattern)
    # measured (150 s): 4.44288 vs 4.44286, 6.66329 vs 6.66329, 12.56637 vs 12.56637 s
    assert measured_period(x, dt) == pytest.approx(target, rel=1e-4)
    if pattern == 'lissajous':
        # one component alone (the old measure, zero crossings of x2) gives half the period
        assert measured_period(x[:, 1], dt) == pytest.approx(target / 2, rel=1e-3)
        assert component_periods(x, dt) == pytest.approx([target, target / 2], rel=1e-3)


def test_measured_period_tells_a_collapsed_lissajous_from_the_curve():
    dt = 1e-3
    t = np.arange(0.0, 150.0, dt)
    collapsed = np.column_stack([0.3 * np.sin(t + 0.4), np.sin(t)])   # one frequency
    assert measured_period(collapsed, dt) == pytest.approx(2 * np.pi, rel=1e-3)
    assert abs(measured_period(collapsed, dt) - limit_cycle_period('lissajous')) \
        > 0.4 * limit_cycle_period('lissajous')
    assert measured_period(np.zeros((1000, 2)), dt) is None
    assert measured_period(np.full(1000, 2.0), dt) is None
    noise = np.random.default_rng(0).standard_normal((5000, 2))
    assert measured_period(noise, dt) is None                       # never repeats


@pytest.mark.slow
def test_failure_recovery_base_design_all_sensors():
    r = failure_recovery(sensors='all')
    m = r.metrics
    assert m['n_sensors'] == 112 and m['outage_s'] == 10.0
    assert m['recovered'] is True
    assert 0 <= m['recovery_time_s'] < 20.0          # measured 0.5 s
    fail = r.arrays['fail']
    assert fail.any() and not fail[0] and not fail[-1]


@pytest.mark.slow
def test_failure_recovery_with_only_the_feedback_creases_as_sensors():
    """N_s = N_a (paper Fig. 4(e)): the design chosen for it (W_fb 1.0 rad, its own layout
    and noise) generates the cycle before the outage and is back on it right after, while the
    base design's W_fb = 0.5 rad generates no cycle with these sensors at all."""
    s = default_settings('van_der_pol', sensors='actuated')
    assert (s.sensors, s.w_fb) == ('actuated', 1.0)
    assert default_settings('van_der_pol').w_fb == 0.5          # N_s = N keeps the base design
    r = failure_recovery(sensors='actuated')
    m = r.metrics
    assert m['n_sensors'] == 34 and r.settings['w_fb'] == 1.0
    assert m['recovered'] is True and m['recovery_time_s'] <= 1.0   # measured 0.0 s
    t, z = r.arrays['t'], r.arrays['output']
    before = (t > 10.0) & (t < 20.0)                 # on the cycle before the outage too
    assert CycleTemplate('van_der_pol').aligned_nmse(z[before][::2][:667])[0] < 0.05
    base = failure_recovery(settings=default_settings('van_der_pol'), sensors='actuated')
    assert base.metrics['recovered'] is False


# ----------------------------------------------------------------------------- emulation

def test_emulation_small_sheet():
    s = TaskSettings(**{**SHORT, 'feedback_fraction': 0.0, 'input_fraction': 0.15,
                        'teacher_noise': 0.0})
    r = emulation(SMALL, s)
    m = r.metrics
    assert m['outputs'] == ['2nd_order', '10th_order', 'volterra']
    assert len(m['mse']) == 3 and len(m['nmse']) == 3
    assert np.all(np.isfinite(m['nmse']))
    assert m['n_inputs'] == round(0.15 * 24) and m['n_sensors'] == 24
    assert m['M'] == int(round((s.train - s.washout - s.fit) / s.dt))
    # measured NMSE: 0.19 (2nd order), 1.6e-3 (10th order), 0.92 (Volterra)
    assert m['nmse'][1] < 0.02
    assert m['nmse'][0] < 1.0
    assert r.readout.weights.shape == (25, 3)
    assert r.arrays['output'].shape[1] == 3


def test_emulation_seed_spread_small_sheet():
    s = TaskSettings(**{**SHORT, 'feedback_fraction': 0.0, 'input_fraction': 0.15,
                        'teacher_noise': 0.0})
    r = emulation(SMALL, s, seeds=2)
    m = r.metrics
    sp = m['seed_spread']
    assert sp['layout_seeds'] == [0, 1] and sp['noise_seeds'] == [1, 2]
    for key in ('by_layout', 'by_noise'):
        for q in ('mse', 'nmse'):
            assert set(sp[key][q]) == {'2nd_order', '10th_order', 'volterra'}
            for j, v in enumerate(sp[key][q].values()):
                assert len(v['values']) == 2
                assert v['min'] <= v['mean'] <= v['max'] and v['std'] >= 0
                assert v['values'][0] == m[q][j]           # the first member is the run itself
    # another layout is another reservoir; another noise seed only a slightly other fit
    layout = sp['by_layout']['nmse']['10th_order']['values']
    noise = sp['by_noise']['nmse']['10th_order']['values']
    assert layout[0] != layout[1] and noise[0] != noise[1]
    assert abs(noise[1] - noise[0]) < abs(layout[1] - layout[0])
    with pytest.raises(ParameterError):
        emulation(SMALL, s, seeds=0)


# ----------------------------------------------------------------------------- modulation

def test_modulation_input_level_changes_in_the_scored_window():
    train = default_settings('modulation').train
    eps = ModulationInput(train + 200.0)
    # the earlier score, 10 s after 500 s of training, saw a constant epsilon
    t = train + np.arange(0.0, 10.0, 1e-3)
    assert np.ptp(eps(t)) == 0.0 and eps(t)[0] == pytest.approx(0.823, abs=1e-3)
    assert eps.changes(train, train + 10.0) == []
    for quick in (False, True):
        start = default_settings('modulation', quick=quick).train
        span = TASKS['modulation'].span('span', quick)
        assert span >= 100.0
        changes = eps.changes(start, start + span)
        assert sum(abs(c['to'] - c['from']) > 0.1 for c in changes) >= 3
        for c in changes:
            assert start <= c['t_start_s'] < c['t_end_s'] <= start + span
            assert eps(c['t_start_s']) == pytest.approx(c['from'])
            assert eps(c['t_end_s']) == pytest.approx(c['to'])
    assert len(eps.changes(train, train + TASKS['modulation'].span('span'))) == 5


@pytest.mark.slow
def test_modulated_cycle_fit_aligns_phase_only():
    dt = 1e-3
    eps = ModulationInput(200.0)
    t = 40.0 + (np.arange(30000) + 0.5) * dt      # 40-70 s: the ramp at 45-50 s
    x = quadratic_limit_cycle(t, epsilon=lambda tt: float(eps(tt)))
    y = quadratic_limit_cycle(t, epsilon=lambda tt: float(eps(tt)), x0=(-0.3, 0.9))
    raw = np.mean((y - x)[10000:] ** 2)
    assert raw > 0.1                                 # the same cycle in another phase
    fit, theta = modulated_cycle_fit(y, eps, float(t[0]), dt, start=10000)
    assert fit.shape == y.shape and 0 <= theta < 2 * np.pi
    assert np.mean((fit - y)[10000:] ** 2) < 1e-9    # measured 5e-13
    # but a cycle of another epsilon(t) is not explained by a phase: measured 0.036
    w = quadratic_limit_cycle(t, epsilon=1.0)
    fit_w, _ = modulated_cycle_fit(w, eps, float(t[0]), dt, start=10000)
    assert np.mean((fit_w - w)[10000:] ** 2) > 1e-2


def test_time_lag_blocks_reports_a_drift():
    dt = 1e-3
    t = np.arange(0.0, 40.0, dt)
    target = np.column_stack([np.sin(t), np.cos(t)])
    lag = 0.005 * t                                  # the output falls behind by 5 ms per s
    out = np.column_stack([np.sin(t - lag), np.cos(t - lag)])
    rows = time_lag_blocks(out, target, dt, t0=100.0, block=10.0)
    assert [r['t_start_s'] for r in rows] == [100.0, 110.0, 120.0, 130.0]
    for r, mid in zip(rows, (5.0, 15.0, 25.0, 35.0)):
        assert r['lag_s'] == pytest.approx(0.005 * mid, abs=3e-3)
        # a drift inside the block is left: lag spread 50 ms -> MSE (0.05)^2 / 12 = 2e-4
        assert r['mse_at_lag'] < min(3e-4, 0.3 * r['mse'])


@pytest.mark.slow
def test_modulation_small_sheet_scores_a_long_window_and_from_rest(tmp_path):
    from origami_rc_ros.reservoir.plots import plot_task
    s = TaskSettings(train=40.0, washout=5.0, fit=30.0, closed_loop=3.0, input_fraction=0.15)
    r = modulation(SMALL, s, span=60.0, rest_lead=10.0)
    m, a = r.metrics, r.arrays
    assert m['M'] == 3000 and m['first_s'] == pytest.approx(3.0) and m['M_modulated'] == 60000
    assert m['window_s'] == [40.0, 100.0] and m['from_rest_start_s'] == pytest.approx(30.0)
    assert m['level_changes'] == 3 and len(m['epsilon_changes']) == 3
    np.testing.assert_allclose(m['mse'], mse(a['target_closed'][:3000], a['output_closed'][:3000]))
    np.testing.assert_allclose(m['mse_modulated'], mse(a['target_closed'], a['output_closed']))
    assert a['output_rest'].shape == a['target_rest'].shape == (70000, 2)
    np.testing.assert_allclose(m['mse_from_rest'],
                               mse(a['target_rest'][10000:], a['output_rest'][10000:]))
    assert np.all(np.isfinite(m['mse_from_rest'] + m['mse_modulated_aligned']))
    # the phase-aligned error of the continued loop cannot be much above its plain one
    assert m['mse_modulated_aligned_combined'] <= 1.01 * m['mse_modulated_combined']
    assert len(m['lag_blocks']) == 4
    assert plot_task(r, tmp_path / 'm.png').read_bytes()[:4] == b'\x89PNG'   # with from rest
    with pytest.raises(ParameterError):
        modulation(SMALL, s, span=0.0)


def test_results_markdown_modulation_and_period_rows():
    mod = {'mse': [1e-4, 2e-4], 'mse_combined': 2.2e-4, 'M': 10000, 'first_s': 10.0,
           'mse_modulated': [1e-2, 2e-2], 'mse_modulated_combined': 2.2e-2,
           'window_s': [500.0, 625.0], 'level_changes': 5, 'large_level_changes': 3,
           'mse_modulated_aligned_combined': 1.5e-2, 'mse_from_rest_combined': 1.6e-2,
           'from_rest_start_s': 480.0}
    stab = {'pass': False, 'recovered_by_s': None,
            'windows': [{'t_start': 0.0, 'aligned_nmse': 0.9}],
            'duration_s': 1000.0, 'threshold_nmse': 0.05, 'period_measured_s': 6.3,
            'period_target_s': 12.566, 'period_matches': False, 'period_components_s': [6.3, 6.3]}
    emu = {'mse': [1.0, 2.0, 3.0], 'nmse': [0.1, 0.2, 0.3], 'mse_combined': 3.7, 'n_sensors': 112,
           'seed_spread': {'layout_seeds': [0, 1], 'noise_seed': 1, 'noise_seeds': [1, 2],
                           'layout_seed': 0,
                           **{k: {'nmse': {n: {'mean': 0.1, 'std': 0.01, 'min': 0.09, 'max': 0.11}
                                           for n in ('2nd_order', '10th_order', 'volterra')}}
                              for k in ('by_layout', 'by_noise')}}}
    text = results_markdown({'command': 'origami-rc reproduce', 'wall_s': 1.0, 'rows': [
        {'task': 'modulation', 'metrics': mod, 'paper': 3.8e-4},
        {'task': 'stability:lissajous', 'metrics': stab, 'paper': None},
        {'task': 'emulation', 'metrics': emu, 'paper': None}]})
    row = [line for line in text.splitlines() if line.startswith('| modulation')][0]
    assert '125 s, 5 epsilon changes' in row and 'MSE 2.20e-02; from rest 1.60e-02' in row
    assert '58x' in row and 'first 10 s 2.20e-04' in row
    row = [line for line in text.splitlines() if line.startswith('| stability:lissajous')][0]
    assert 'period of the curve 6.300 s vs 12.566 s (does not match' in row
    assert '| layouts 0-1 | 1.00e-01 +- 1.0e-02 [9.00e-02, 1.10e-01]' in text


# ----------------------------------------------------------------------------- CLI

@pytest.mark.slow
def test_cli_task_quadratic_quick_writes_files(tmp_path, cli):
    out_dir = tmp_path / 'out'
    code, out, err = cli(['task', 'quadratic', '--quick', '--size', 5, '--out-dir', out_dir,
                           '--json', tmp_path / 'r.json'])
    assert code == 0, err
    data = json.loads((tmp_path / 'r.json').read_text())
    assert data['task'] == 'pattern:quadratic'
    assert data['settings']['train'] == 50.0 and data['settings']['washout'] == 10.0
    assert np.isfinite(data['metrics']['mse_combined']) and len(data['metrics']['mse']) == 2
    assert data['metrics']['n_creases'] == 24
    png = out_dir / 'quadratic.png'
    assert png.is_file() and png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert data['files']['plot'] == str(png)
    npz = out_dir / 'quadratic_readout.npz'
    assert data['files']['weights'] == str(npz)
    ro = Readout.load(npz, design=SMALL.to_dict())
    assert ro.weights.shape == (25, 2) and ro.task == 'pattern:quadratic'
    assert 'MSE' in out and 'pattern:quadratic' in out


@pytest.mark.slow
def test_cli_task_emulation_seeds(tmp_path, cli):
    code, out, err = cli(['task', 'emulation', '--quick', '--size', 5, '--seeds', 2,
                           '--out-dir', tmp_path / 'o', '--json', tmp_path / 'r.json'])
    assert code == 0, err
    data = json.loads((tmp_path / 'r.json').read_text())
    sp = data['metrics']['seed_spread']
    assert sp['layout_seeds'] == [0, 1] and sp['noise_seeds'] == [1, 2]
    assert 'layout seeds 0-1 (noise seed 1): NMSE 2nd_order' in out
    assert 'noise seeds 1-2 (layout seed 0): MSE' in out
    code, _, err = cli(['task', 'quadratic', '--size', 5, '--seeds', 2, '--out-dir',
                        tmp_path / 'q'])
    assert code == 2 and '--seeds' in err


@pytest.mark.slow
def test_cli_task_dt_is_not_silently_ignored(tmp_path, cli):
    """--dt is a design option of ``task``; the run must use it (or refuse it), not train at
    1 ms while the readout file claims another step."""
    code, _, _ = cli(['task', 'quadratic', '--quick', '--size', 5, '--dt', 0.002,
                       '--out-dir', tmp_path, '--json', tmp_path / 'r.json'])
    if code == 0:
        data = json.loads((tmp_path / 'r.json').read_text())
        assert data['settings']['dt'] == 0.002
    else:
        assert code == 2


@pytest.mark.parametrize('args, needle', [
    (['task', 'stability', '--size', 5], '--pattern'),
    (['task', 'quadratic', '--size', 5, '--washout', 200], 'settings.washout'),
    (['task', 'quadratic', '--size', 5, '--feedback-fraction', 0.9, '--input-fraction', 0.2],
     'feedback_fraction + input_fraction'),
    (['task', 'quadratic', '--size', 5, '--w-fb', 3.0], 'w_fb'),
])
def test_cli_task_bad_input_exits_2(tmp_path, cli, args, needle):
    code, out, err = cli(args + ['--out-dir', tmp_path])
    assert code == 2
    assert needle in err and 'origami-rc: error:' in err
    assert not list(tmp_path.iterdir())             # nothing written


def test_cli_unknown_task_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(['task', 'bogus'])
    assert exc.value.code == 2
    assert 'bogus' in capsys.readouterr().err


# ----------------------------------------------------------------------------- paper fidelity

@pytest.mark.slow
@pytest.mark.parametrize('pattern', ['quadratic', 'van_der_pol', 'lissajous'])
def test_default_design_reaches_the_papers_pattern_mse(pattern):
    """Issue 11: the default design (rollers support under gravity, the task defaults chosen on
    validation loops) generates each pattern at or below the paper's closed-loop MSE over the
    first 10 s (measured 4.13e-8, 4.98e-7, 1.95e-5 against 3.28e-7, 2.03e-5, 5.5e-4), in
    the closed loop that the task scores, and the loop stayed finite (no divergence)."""
    from origami_rc_ros.reservoir.tasks import pattern_generation
    from origami_rc_ros.reservoir.registry import default_settings

    res = pattern_generation(pattern, DesignConfig(), default_settings(pattern))
    assert res.metrics['M'] == 10000
    assert res.metrics['mse_combined'] <= TASKS[pattern].paper_mse, res.metrics['mse_combined']


@pytest.mark.slow
@pytest.mark.parametrize('pattern', ['quadratic', 'lissajous'])
def test_default_design_is_stable_from_rest(pattern):
    """Issue 11: from total rest the trained loop is on the target cycle within 100 s and stays
    there, with the curve's own period (Van der Pol: test_van_der_pol_base_design_and_stability).
    200 s here; `origami-rc task stability --pattern P` runs the paper's 1000 s (measured for
    Lissajous: on the cycle from 0 s on, worst window NMSE 1.2e-3, period 12.574 s vs 12.566 s)."""
    from origami_rc_ros.reservoir.scoring import PERIOD_TOLERANCE

    m = stability(pattern, duration=200.0).metrics
    assert m['pass'] is True, m['windows']
    after = [w['aligned_nmse'] for w in m['windows'] if w['t_start'] >= m['recovered_by_s']]
    assert len(after) >= 10 and max(after) < m['threshold_nmse']
    assert m['period_matches'] is True and m['period_rel_error'] <= PERIOD_TOLERANCE
