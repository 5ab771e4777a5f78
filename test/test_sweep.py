"""The parametric studies (paper section 4): material variation, study cases, failure
classification, parallel determinism, summaries and ``origami-rc sweep``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from origami_rc_ros.config import DesignConfig
from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.physics.geometry import CREASE, build_sheet
from origami_rc_ros.physics.model import Materials, build_model
from origami_rc_ros.progress import format_eta
from origami_rc_ros.reservoir.sweep import (SweepCase, SweepOptions, run_case, run_sweep,
                                            study_cases, summarize)

SMALL = DesignConfig().with_overrides(geometry={'n': 5, 'm': 5})
TINY = SweepOptions(designs=2, grid=2, tasks=('quadratic',), chi=(0.1,), fractions=(0.3,),
                    sizes=((5, 5),))


def test_material_variation_draws_masses_and_passive_crease_stiffness():
    sheet = build_sheet(SMALL.geometry)
    mat = Materials(node_mass_range=(0.001, 0.05), k_crease_range=(0.005, 0.5), variation_seed=3)
    act = [0, 1, 2]
    model = build_model(sheet, mat, actuated=act)
    assert np.all((model.mass >= 0.001) & (model.mass <= 0.05)) and np.ptp(model.mass) > 0.02
    assert np.allclose(model.bar_mass, 0.5 * (model.mass[sheet.bars[:, 0]]
                                              + model.mass[sheet.bars[:, 1]]))  # damping uses them
    k_crease = model.hinge_k[:sheet.n_creases]
    passive = np.setdiff1d(np.arange(sheet.n_creases), act)
    assert np.all(k_crease[act] == mat.k_crease_actuated)
    assert np.all((k_crease[passive] >= 0.005) & (k_crease[passive] <= 0.5))
    assert len(np.unique(k_crease[passive])) == len(passive)
    assert np.all(model.hinge_k[sheet.hinge_kind != CREASE] == mat.k_facet)
    again = build_model(sheet, mat, actuated=act)
    assert np.array_equal(again.mass, model.mass) and np.array_equal(again.hinge_k, model.hinge_k)
    other = build_model(sheet, Materials(node_mass_range=(0.001, 0.05), variation_seed=4))
    assert not np.array_equal(other.mass, model.mass)
    # the two draws are independent streams: varying the stiffness leaves the masses alone
    only_mass = build_model(sheet, Materials(node_mass_range=(0.001, 0.05), variation_seed=3))
    assert np.array_equal(only_mass.mass, model.mass)
    assert np.all(only_mass.hinge_k[passive] == Materials().k_crease)


def test_material_variation_in_design_files():
    d = DesignConfig.from_dict({'materials': {'node_mass_range': [0.001, 0.013],
                                              'variation_seed': 5}})
    assert d.materials.node_mass_range == (0.001, 0.013)
    text = yaml.safe_dump(d.to_dict())                     # plain lists, safe YAML
    assert DesignConfig.from_dict(yaml.safe_load(text)) == d
    for bad, field in (({'node_mass_range': [0.05, 0.001]}, 'materials.node_mass_range'),
                       ({'node_mass_range': 0.05}, 'materials.node_mass_range'),
                       ({'k_crease_range': [-1.0, 0.5]}, 'materials.k_crease_range[0]'),
                       ({'variation_seed': -1}, 'materials.variation_seed')):
        with pytest.raises(ParameterError, match=field.replace('[', r'\[').replace(']', r'\]')):
            DesignConfig.from_dict({'materials': bad})


def test_study_cases_follow_the_paper():
    opt = SweepOptions(designs=3, grid=2)
    fb = study_cases('feedback', opt)
    assert [c.group for c in fb[:6]] == ['FB 9x9'] * 3 + ['FB 7x7'] * 3
    assert [c.settings['seed'] for c in fb[:3]] == [0, 1, 2]
    assert {c.task for c in fb} == {'quadratic', 'van_der_pol'}
    mass = study_cases('mass', opt)
    assert mass[0].config().materials.node_mass_range == (0.001, 0.05)
    assert {c.group for c in mass} == {'M 1-50 g', 'M 1-13 g'}
    assert len({c.config().materials.variation_seed for c in mass}) == 3
    k = study_cases('stiffness', opt)[0].config().materials
    assert k.k_crease_range == (0.005, 0.5) and k.node_mass_range is None
    imp = study_cases('imperfection', opt)
    a = DesignConfig().geometry.a
    assert imp[-1].config().imperfection.chi == pytest.approx(0.4 * a)
    assert imp[-1].config().imperfection.length == pytest.approx(4 * a)
    geo = study_cases('geometry', opt)
    assert len(geo) == 3 * 2 * 2 and {c.task for c in geo} == {'quadratic'}
    g = geo[-1].config().geometry
    assert (g.theta_deg, g.gamma_deg) == (70.0, 80.0) and g.a / g.b == pytest.approx(3.0)
    act = study_cases('actuators', opt)
    assert {(c.settings['feedback_fraction'], c.settings['sensors']) for c in act} == \
        {(f, s) for f in (0.2, 0.3, 0.4, 0.5) for s in ('all', 'actuated')}
    assert study_cases('actuators', SweepOptions())[0].params['seed'] == 0
    assert len(study_cases('actuators', SweepOptions(tasks=('quadratic',)))) == 4 * 2 * 24
    assert len(study_cases('feedback', SweepOptions(tasks=('quadratic',)))) == 2 * 72
    with pytest.raises(ParameterError, match='study'):
        study_cases('colour', opt)
    for bad, field in (({'designs': 0}, 'designs'), ({'tasks': ('lissajous',)}, 'tasks'),
                       ({'fractions': (1.2,)}, 'fractions'),
                       ({'gamma_deg': (30.0, 95.0)}, 'gamma'),
                       ({'dt': 0.5}, 'dt')):
        with pytest.raises(ParameterError, match=field):
            study_cases('feedback', SweepOptions(**bad))


@pytest.mark.slow
def test_run_case_scores_and_classifies_failures():
    ok = run_case(study_cases('feedback', TINY, SMALL)[0], quick=True)
    assert ok['failed'] is False and ok['failure'] is None
    assert ok['mse_combined'] > 0 and ok['cycle_nmse'] < 0.05
    assert 0 < ok['dt_omega_max'] < 2                   # the explicit step is stable here
    # 1 g nodes: the highest mode is too fast for a 1 ms explicit step, and the run says so;
    # the automatic sub-steps resolve it
    light = SweepCase('mass', 'light', 'quadratic', 0, {}, SMALL.with_overrides(
        materials={'node_mass': 0.001}, simulation={'substeps': 1}).to_dict())
    r = run_case(light, quick=True)
    assert r['failed'] and r['failure'] == 'diverged' and 'diverged at step' in r['error']
    assert r['dt_omega_max'] > 2
    substepped = SweepCase('mass', 'light', 'quadratic', 0, {}, SMALL.with_overrides(
        materials={'node_mass': 0.001}).to_dict())
    assert run_case(substepped, quick=True)['failure'] != 'diverged'
    # a crease too close to flat for the feedback weights: an invalid reservoir design
    flat = SweepCase('geometry', 'flat', 'quadratic', 0, {}, SMALL.with_overrides(
        geometry={'theta_deg': 5.0}).to_dict())
    r = run_case(flat, quick=True)
    assert r['failed'] and r['failure'] == 'invalid' and 'w_fb' in r['error']
    # a readout that does not fit: a closed loop off the target cycle
    off = SweepCase('actuators', 'off', 'quadratic', 0, {}, SMALL.to_dict(),
                    {'feedback_fraction': 0.3, 'train': 12.0, 'washout': 2.0, 'fit': 1.0})
    r = run_case(off, quick=True)
    assert r['failed'] and r['failure'] == 'off_cycle' and r['cycle_nmse'] >= 0.05


def _rows(results):
    """The results without their wall time (the one field that differs between runs)."""
    return [{k: v for k, v in r.items() if k != 'wall_s'} for r in results]


@pytest.mark.slow
def test_dask_sweep_equals_serial_bit_for_bit():
    cases = study_cases('feedback', TINY, SMALL)
    seen, reports = [], []
    serial = [run_case(c, quick=True) for c in cases]
    parallel = run_sweep(cases, quick=True, workers=2, on_result=lambda i, r: seen.append(i),
                         on_progress=reports.append)
    assert sorted(seen) == [0, 1]                   # each handed over as it finished
    assert _rows(parallel) == _rows(serial)         # every field, every bit
    assert serial[0]['mse_combined'] != serial[1]['mse_combined']    # two layouts
    last = reports[-1]
    assert (last.done, last.total, last.workers) == (2, 2, 2) and last.eta == 0


def test_cluster_refuses_bad_addresses_and_foreign_workers(monkeypatch):
    from origami_rc_ros.errors import ClusterError
    from origami_rc_ros.reservoir import cluster
    for bad in ('127.0.0.1:8786', 'http://127.0.0.1:8786', 'tcp://127.0.0.1'):
        with pytest.raises(ParameterError, match='scheduler.*tcp://HOST:PORT'):
            with cluster.open_client(bad):
                pass
    with pytest.raises(ParameterError, match='workers'):
        with cluster.open_client('tcp://127.0.0.1:1', workers=2):
            pass
    monkeypatch.setattr(cluster, 'CONNECT_TIMEOUT', 1.0)
    with pytest.raises(ClusterError, match='no Dask scheduler answers at tcp://127.0.0.1:1'):
        with cluster.open_client('tcp://127.0.0.1:1'):
            pass
    # a worker with other sources than the client refuses the task
    with pytest.raises(ClusterError, match='other origami_rc_ros sources'):
        cluster._checked_call(len, [1], 'f' * 64)
    assert cluster._checked_call(len, [1, 2], cluster.package_fingerprint()) == 2
    p = cluster.Progress(done=3, total=12, elapsed=6.0, workers=2)
    assert p.rate == 0.5 and p.eta == 18.0 and format_eta(p.eta) == '18 s'
    assert format_eta(3725) == '1 h 2 min' and format_eta(math.inf) == '?'


def test_base_layouts_from_the_feedback_study(tmp_path):
    from origami_rc_ros.cli.sweep_cmd import best_layouts
    opt = SweepOptions(designs=2, base_layouts=(('quadratic', 32), ('van_der_pol', 15)))
    for study in ('mass', 'stiffness', 'imperfection', 'geometry'):
        for c in study_cases(study, opt):
            want = 32 if c.task == 'quadratic' else 15
            assert c.settings['seed'] == want and c.params['layout_seed'] == want
    # the feedback and actuator studies draw their own layouts
    assert [c.settings['seed'] for c in study_cases('feedback', opt)][:2] == [0, 1]
    assert 'layout_seed' not in study_cases('actuators', opt)[0].params
    assert 'seed' not in study_cases('stiffness', SweepOptions(designs=1))[0].settings
    for bad in ((('colour', 1),), (('quadratic', -1),), (('quadratic', 1), ('quadratic', 2))):
        with pytest.raises(ParameterError, match='base_layouts'):
            SweepOptions(base_layouts=bad).validate()
    rows = [{'task': 'quadratic', 'group': 'FB 7x7', 'best': {'seed': 3}},
            {'task': 'quadratic', 'group': 'FB 9x9', 'best': {'seed': 32}},
            {'task': 'van_der_pol', 'group': 'FB 9x9', 'best': None}]      # none worked
    path = tmp_path / 'feedback.json'
    path.write_text(json.dumps({'study': 'feedback', 'summary': rows}))
    assert best_layouts(path, DesignConfig()) == (('quadratic', 32),)
    with pytest.raises(ParameterError, match='--base-layouts.*working FB 5x5'):
        best_layouts(path, SMALL)
    path.write_text(json.dumps({'study': 'mass', 'summary': rows}))
    with pytest.raises(ParameterError, match="--base-layouts.*study 'feedback'"):
        best_layouts(path, DesignConfig())
    path.write_bytes(b'\x80garbage')
    with pytest.raises(ParameterError, match='--base-layouts'):
        best_layouts(path, DesignConfig())
    with pytest.raises(ParameterError, match='readable file'):
        best_layouts(tmp_path / 'missing.json', DesignConfig())


def test_summarize_statistics_over_working_designs():
    res = [{'task': 'quadratic', 'group': 'G', 'failed': False, 'failure': None,
            'mse_combined': v, 'seed': i, 'index': i} for i, v in enumerate((1e-4, 3e-4))]
    res.append({'task': 'quadratic', 'group': 'G', 'failed': True, 'failure': 'diverged',
                'mse_combined': None, 'seed': 2, 'index': 2})
    res.append({'task': 'quadratic', 'group': 'H', 'failed': True, 'failure': 'off_cycle',
                'mse_combined': 5.0, 'seed': 0, 'index': 3})
    g, h = summarize(res)
    assert (g['n'], g['failed'], g['failures']) == (3, 1, {'diverged': 1})
    assert g['mean'] == pytest.approx(2e-4) and g['std'] == pytest.approx(1e-4)
    assert (g['min'], g['max'], g['best']['seed']) == (1e-4, 3e-4, 0)
    assert h['mean'] is None and h['best'] is None and h['failures'] == {'off_cycle': 1}


@pytest.mark.slow
def test_sweep_command_writes_results_and_resumes(tmp_path, cli):
    out = tmp_path / 'sw'
    args = ['sweep', 'feedback', 'actuators', '--designs', '1', '--quick', '--size', '5',
            '--tasks', 'quadratic', '--jobs', '1', '--out-dir', out]
    code, stdout, err = cli(args)
    assert code == 0, err
    rec = json.loads((out / 'feedback.json').read_text())
    assert rec['summary'][0]['group'] == 'FB 9x9' and len(rec['results']) == 2
    assert len((out / 'actuators.jsonl').read_text().splitlines()) == 8
    assert (out / 'feedback.png').stat().st_size > 0 and (out / 'actuators.png').stat().st_size > 0
    table = (out / 'sweep.md').read_text()
    assert '| feedback | quadratic | FB 9x9 | 1 |' in table and 'N_s = N_a, 0.3N' in table
    assert 'MSE mean' in stdout
    # an interrupted sweep: the cut-off last line is run again, the others are kept
    lines = (out / 'feedback.jsonl').read_text().splitlines()
    (out / 'feedback.jsonl').write_text(lines[0] + '\n' + lines[1][:20])
    code, _, err = cli(args[:2] + args[3:] + ['--resume'])
    assert code == 0, err
    assert 'sweep feedback: 2 designs (1 kept)' in err
    again = json.loads((out / 'feedback.json').read_text())['results']
    assert [r['mse_combined'] for r in again] == [r['mse_combined'] for r in rec['results']]
    assert 'N_s = N_a, 0.3N' in (out / 'sweep.md').read_text()   # the earlier run's study stays
    code, _, err = cli(['sweep', 'colour', '--out-dir', out])
    assert code == 2 and 'study' in err and 'feedback' in err
    # a bad scheduler stops the sweep before any log is touched
    before = (out / 'feedback.jsonl').read_text()
    code, _, err = cli(args[:2] + ['--scheduler', 'http://nowhere:1'] + args[3:10] + args[12:])
    assert code == 2 and 'tcp://HOST:PORT' in err
    assert (out / 'feedback.jsonl').read_text() == before

