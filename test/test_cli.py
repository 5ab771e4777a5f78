"""The origami-rc command line: figures, --json output, files, and clear errors for bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml


ROOT = Path(__file__).resolve().parents[1]


def test_geometry_base_design_json(tmp_path, cli):
    path = tmp_path / 'g.json'
    code, out, _ = cli(['geometry', '--json', path])
    assert code == 0
    data = json.loads(path.read_text())
    assert data['creases_N'] == 112 and data['nodes'] == 81 and data['bars'] == 208
    assert data['facet_hinges'] == 64
    assert 'creases N = 112' in out
    ra = data['rest_angles']
    an = data['analytic_rigid_folding_deg']
    assert ra['b_creases']['min_deg'] == pytest.approx(an['b_valley'], abs=1e-9)
    assert ra['a_creases']['max_deg'] == pytest.approx(an['a_mountain'], abs=1e-9)


def test_geometry_from_yaml_and_override(tmp_path, cli):
    cfg = tmp_path / 'd.yaml'
    cfg.write_text(yaml.safe_dump({'geometry': {'n': 7, 'm': 7, 'gamma_deg': 55.0}}))
    path = tmp_path / 'g.json'
    assert cli(['geometry', '--config', cfg, '--json', path])[0] == 0
    data = json.loads(path.read_text())
    assert data['creases_N'] == 60 and data['design']['gamma_deg'] == 55.0
    assert cli(['geometry', '--config', cfg, '--theta', 40, '--json', path])[0] == 0
    data = json.loads(path.read_text())
    assert data['design']['theta_deg'] == 40 and data['design']['n'] == 7
    assert data['rest_angles']['b_creases']['min_deg'] == pytest.approx(180 - 80)


def test_modes_free_free_has_six_zero_modes(tmp_path, cli):
    path = tmp_path / 'm.json'
    code, out, _ = cli(['modes', '--size', 4, '--free', '--k', 8, '--json', path])
    assert code == 0
    data = json.loads(path.read_text())
    assert data['n_zero'] == 6
    assert data['frequencies_hz'][6] > 0.1
    assert 'zero-frequency (rigid-body) modes: 6' in out


def test_modes_clamped_equilibrium_positive(tmp_path, cli):
    path = tmp_path / 'm.json'
    assert cli(['modes', '--size', 5, '--k', 5, '--mass', 0.01, '--json', path])[0] == 0
    data = json.loads(path.read_text())
    assert data['equilibrium']['stable'] and data['n_zero'] == 0
    assert all(f > 0 for f in data['frequencies_hz'])
    lighter = tmp_path / 'm2.json'
    assert cli(['modes', '--size', 5, '--k', 5, '--mass', 0.0025, '--at', 'rest',
                    '--json', lighter])[0] == 0
    heavy_rest = tmp_path / 'm3.json'
    assert cli(['modes', '--size', 5, '--k', 5, '--mass', 0.01, '--at', 'rest',
                    '--json', heavy_rest])[0] == 0
    # around the same (rest) shape, a 4x lighter sheet is exactly 2x faster
    f_light = np.array(json.loads(lighter.read_text())['frequencies_hz'])
    f_heavy = np.array(json.loads(heavy_rest.read_text())['frequencies_hz'])
    np.testing.assert_allclose(f_light / f_heavy, 2.0, rtol=1e-6)


@pytest.mark.slow
def test_simulate_writes_npz_plot_json(tmp_path, cli):
    out_dir = tmp_path / 'sim'
    path = tmp_path / 's.json'
    code, out, _ = cli(['simulate', '--size', 5, '--duration', 0.5, '--input', 'emulation',
                            '--input-creases', '1,4,7', '--out-dir', out_dir, '--json', path])
    assert code == 0, out
    data = json.loads(path.read_text())
    assert data['steps'] == 500 and data['input']['creases'] == [1, 4, 7]
    with np.load(out_dir / 'simulate.npz', allow_pickle=False) as npz:
        assert npz['phi'].shape == (500, 24)
        np.testing.assert_allclose(npz['t'][:2], [0.0005, 0.0015])
        assert np.all(np.isfinite(npz['phi']))
        assert np.ptp(npz['phi'][:, 1]) > 1e-3      # the input crease really moves
    png = (out_dir / 'simulate.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10_000
    assert 'real time' in out


@pytest.mark.slow
def test_simulate_rk45_matches_fixed_step(tmp_path, cli):
    res = {}
    for integ in ('verlet', 'rk45'):
        d = tmp_path / integ
        assert cli(['simulate', '--size', 4, '--duration', 0.3, '--integrator', integ,
                        '--input', 'sine', '--frequency', 2, '--input-creases', '0,2',
                        '--out-dir', d])[0] == 0
        with np.load(d / 'simulate.npz', allow_pickle=False) as npz:
            res[integ] = npz['phi'].copy()
    assert np.max(np.abs(res['verlet'] - res['rk45'])) < 1e-3


@pytest.mark.parametrize('args, field', [
    (['geometry', '--gamma', 95], '--gamma'),
    (['geometry', '--theta', 0], '--theta'),
    (['geometry', '--size', 1], '--size'),
    (['geometry', '--a', 0], '--a'),
    (['geometry', '--b', 'nan'], '--b'),
    (['modes', '--mass', -0.007], '--mass'),
    (['modes', '--zeta', 'nan'], '--zeta'),
    (['modes', '--boundary', 'glued'], 'boundary.preset'),
    (['modes', '--k', 0], '--k'),
    (['simulate', '--dt', 0], '--dt'),
    (['simulate', '--dt', 'nan'], '--dt'),
    (['simulate', '--duration', -1], '--duration'),
    (['simulate', '--input', 'sine', '--input-creases', '0,500'], '--input-creases'),
    (['simulate', '--input', 'sine', '--input-weight', 4.0], '--input-weight'),
    # issue 13: tracebacks or silent acceptance at filing
    (['simulate', '--duration', '1e9'], '--duration'),
    (['simulate', '--duration', '1e6', '--size', '60'], '--duration'),    # memory: this design
    (['simulate', '--dt', '1e-12'], '--dt'),
    (['geometry', '--size', '300'], '--size'),
    (['simulate', '--seed', '-1'], '--seed'),
    (['task', 'stability', '--pattern', 'van_der_pol', '--duration', 'nan'], '--duration'),
    (['task', 'quadratic', '--seed', '-1'], '--seed'),
    (['task', 'quadratic', '--train', '1e9'], '--train'),
    (['task', 'quadratic', '--train', '1e6'], '--train + --closed-loop'),    # memory
    (['geometry', '--a', '1e300'], '--a'),
    (['simulate', '--input', 'sine', '--amplitude', 'inf'], '--amplitude'),
    (['bringup', 'crawl', '--turn', '5'], '--turn'),
    (['crawl', '--turn', '5'], '--turn'),
    (['bringup', 'van_der_pol', '--write-config', 'x.yaml', '--duration', '-10'], '--duration'),
    (['sweep', 'mass', '--jobs', '0'], '--jobs'),
    (['capacity', '--p-value', '2'], '--p-value'),
])
def test_bad_input_names_field_and_range(args, field, cli):
    """Every bad value stops the command at once with exit 2 and one line naming the option
    and the allowed range, before anything is computed."""
    t0 = time.monotonic()
    code, out, err = cli(args)
    assert code == 2, (code, out, err)
    assert field in err and 'allowed' in err, err
    assert 'Traceback' not in err and len(err.strip().splitlines()) == 1, err
    assert time.monotonic() - t0 < 20          # refused up front, not after a run


def test_unwritable_outputs_are_refused_before_the_run(tmp_path, cli):
    """At filing an unwritable --json or --out-dir failed with a traceback after the whole
    computation."""
    for args, field in ((['--json', '/proc/origami/x.json'], '--json'),
                        (['--out-dir', '/proc/origami'], '--out-dir')):
        t0 = time.monotonic()
        code, _, err = cli(['simulate', '--duration', '1000', *args])
        assert code == 2 and field in err and 'writable' in err, err
        assert time.monotonic() - t0 < 5
    code, _, err = cli(['bringup', 'van_der_pol', '--record', '/proc/origami/run.mcap'])
    assert code == 2 and '--record' in err, err


def test_truncated_weights_and_garbage_sweep_log_are_refused(tmp_path, cli):
    from origami_rc_ros.reservoir.readout import Readout
    good = Readout(weights=np.zeros((3, 2)), layout={'sensor_ids': [0, 1], 'n_outputs': 2},
                   design={}, task='pattern:van_der_pol').save(tmp_path / 'w.npz')
    data = Path(good).read_bytes()
    for cut in (10, len(data) // 2, len(data) - 5):
        bad = tmp_path / f'cut{cut}.npz'
        bad.write_bytes(data[:cut])
        code, _, err = cli(['task', 'stability', '--pattern', 'van_der_pol', '--weights', bad])
        assert code == 2 and 'weights' in err and 'Traceback' not in err, err
    log = tmp_path / 'sweep' / 'mass.jsonl'
    log.parent.mkdir()
    for garbage in (b'5\n{"index": 0}\n', b'\xff\xfe\x00garbage\n', b'[1, 2]\n\n'):
        log.write_bytes(garbage)
        code, _, err = cli(['sweep', 'mass', '--resume', '--designs', '1', '--quick',
                            '--out-dir', tmp_path / 'sweep'])
        assert code == 2 and '--resume' in err and 'Traceback' not in err, (garbage, err)


def test_write_config_keeps_the_turn(tmp_path, cli):
    """At filing `bringup crawl --write-config` dropped --turn."""
    out = tmp_path / 'crawl.yaml'
    assert cli(['bringup', 'crawl', '--weights', 'w.npz', '--turn', '0.5', '--write-config',
                out])[0] == 0
    params = yaml.safe_load(out.read_text())
    # the turn goes into the reservoir's input creases (the readout's), the grips stay even
    assert params['readout']['ros__parameters']['turn'] == 0.5
    assert params['gait']['ros__parameters']['turn'] == 0.0


def test_an_invalid_run_exits_4_with_its_result(tmp_path, cli, monkeypatch):
    """bringup of a run whose score is marked invalid (lockstep integrity) prints the result,
    writes --json and exits 4."""
    import origami_rc_ros.bringup as B
    from origami_rc_ros.errors import InvalidRun
    result = {'task': 'van_der_pol', 'domain_id': 7, 'wall_s': 1.0, 'exit_codes': {'task': 4},
              'files': {}, 'score': {'mse_combined': 1.0, 'mse': [1.0, 0.5], 'steps_scored': 10,
                                     'valid': False, 'invalid': ['3 command(s) refused']}}

    def fake(*args, **kwargs):
        raise InvalidRun('bringup van_der_pol', ['3 command(s) refused'], result)
    monkeypatch.setattr(B, 'bringup', fake)
    code, out, err = cli(['bringup', 'van_der_pol', '--json', tmp_path / 'r.json',
                          '--out-dir', tmp_path])
    assert code == 4 and 'INVALID RUN' in err and '3 command(s) refused' in err, err
    assert 'closed-loop MSE 1.000e+00' in out
    assert json.loads((tmp_path / 'r.json').read_text())['score']['valid'] is False


def test_bad_yaml_key_and_file(tmp_path, cli):
    cfg = tmp_path / 'bad.yaml'
    cfg.write_text('materials:\n  k_crase: 1.0\n')
    code, _, err = cli(['geometry', '--config', cfg])
    assert code == 2 and 'materials.k_crase' in err
    code, _, err = cli(['geometry', '--config', tmp_path / 'missing.yaml'])
    assert code == 2 and 'config' in err
    cfg.write_text('geometry: [1, 2\n')
    code, _, err = cli(['geometry', '--config', cfg])
    assert code == 2 and 'valid YAML' in err


@pytest.mark.slow
def test_diverging_run_reports_step_time_cause(tmp_path):
    """dt = 5 ms in one step (auto sub-steps would resolve it) is beyond the stability limit
    of the stiff bar modes (omega dt > 2): a tiny
    perturbation grows until a bar overstretches.  Non-zero exit with step, time and cause and
    no traceback, run as a real process."""
    proc = subprocess.run([sys.executable, '-m', 'origami_rc_ros.cli.main', 'simulate',
                           '--size', '4',
                           '--duration', '5', '--dt', '0.005', '--perturb', '1e-5',
                           '--substeps', '1',
                           '--out-dir', str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    match = re.search(r'diverged at step (\d+) \(t = ([0-9.]+) s\): (.*)', proc.stderr)
    assert match, proc.stderr
    step, t = int(match.group(1)), float(match.group(2))
    assert step > 1 and t == pytest.approx(step * 0.005)
    assert 'strain' in match.group(3) or 'NaN' in match.group(3) or 'fold angle' in match.group(3)
    assert 'Traceback' not in proc.stderr
    assert not (tmp_path / 'simulate.npz').exists()
