"""Design files: the shipped base design equals the code defaults; round trip; strict keys."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from origami_rc_ros.config import DesignConfig, load_config
from origami_rc_ros.physics.errors import ParameterError

ROOT = Path(__file__).resolve().parents[1]


def test_base_design_yaml_is_the_paper_default():
    assert load_config(ROOT / 'config' / 'base_design.yaml') == DesignConfig()
    cfg = DesignConfig()
    assert (cfg.geometry.n, cfg.geometry.m, cfg.geometry.a, cfg.geometry.b) == (9, 9, 0.016, 0.010)
    assert (cfg.geometry.gamma_deg, cfg.geometry.theta_deg) == (48.0, 60.0)
    mat = cfg.materials
    assert (mat.node_mass, mat.k_s, mat.k_crease, mat.k_crease_actuated, mat.k_facet, mat.zeta) \
        == (0.007, 100.0, 0.2525, 1.0, 10.0, 0.2)


def test_round_trip_through_yaml(tmp_path):
    cfg = DesignConfig().with_overrides(
        geometry={'n': 7, 'theta_deg': 55.0}, materials={'hinge_model': 'paper'},
        boundary={'preset': 'clamp_perimeter', 'extra_fixed': [3, 4]},
        imperfection={'chi': 0.001, 'length': 0.064, 'seed': 5})
    path = tmp_path / 'd.yaml'
    path.write_text(yaml.safe_dump(cfg.to_dict()))
    again = load_config(path)
    assert again == cfg
    assert again.boundary.extra_fixed == (3, 4) and again.imperfection.seed == 5


@pytest.mark.parametrize('data, field', [
    ({'geometri': {}}, 'config.geometri'),
    ({'geometry': {'gama_deg': 40}}, 'geometry.gama_deg'),
    ({'geometry': {'n': '9'}}, 'geometry.n'),
    ({'geometry': [1, 2]}, 'geometry'),
    ({'materials': {'hinge_model': 'linear'}}, 'materials.hinge_model'),
    ({'materials': {'k_facet': -1}}, 'materials.k_facet'),
    ({'simulation': {'integrator': 'euler'}}, 'simulation.integrator'),
    ({'simulation': {'dt': float('inf')}}, 'simulation.dt'),
    ({'imperfection': {'chi': 0.001}}, 'imperfection.length'),
    ({'imperfection': {'chi': 0.001, 'length': 0.01, 'components': 'xw'}},
     'imperfection.components'),
    ({'boundary': {'extra_fixed': [1000]}}, None),
])
def test_strict_validation(data, field):
    if field is None:   # node ids are checked when the boundary meets a sheet size
        cfg = DesignConfig.from_dict(data)
        with pytest.raises(ParameterError, match='boundary.extra_fixed'):
            cfg.boundary.fixed_nodes(9, 9)
        return
    with pytest.raises(ParameterError) as info:
        DesignConfig.from_dict(data)
    assert field in str(info.value) and 'allowed' in str(info.value)


def test_yaml_is_read_safely(tmp_path):
    path = tmp_path / 'evil.yaml'
    path.write_text('geometry: !!python/object/apply:os.system ["echo pwned"]\n')
    with pytest.raises(ParameterError, match='valid YAML'):
        load_config(path)


@pytest.mark.parametrize('content, rule', [
    (b'\x00\x01\x02binary\xff', 'UTF-8'),
    ('geometry: {n: 9}\n# caf\xe9\n'.encode('latin-1'), 'UTF-8'),
    (b'a: ' + b'[' * 200 + b']' * 200 + b'\n', 'nested'),
    (b'geometry: {n: 9, n: 5}\n', 'duplicate key'),
    (b'geometry: &g {n: 9}\nmaterials: *g\n', 'anchor'),
    # a "billion laughs": at filing it expanded until MemoryError after 70-80 s
    (b'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
     + b''.join(f'{c}: &{c} [{",".join([f"*{p}"] * 9)}]\n'.encode()
                for p, c in zip('abcdefgh', 'bcdefghi'))
     + b'geometry: {n: *i}\n', 'anchor'),
    (b'boundary: {extra_fixed: 5}\n', 'boundary.extra_fixed'),
])
def test_hostile_yaml_is_refused_in_one_line(tmp_path, content, rule):
    """Binary, non-UTF-8, deeply nested, duplicate keys, aliases and a wrong type each give
    one ParameterError naming the rule, at once, without echoing an expanded value."""
    import time
    path = tmp_path / 'design.yaml'
    path.write_bytes(content)
    t0 = time.monotonic()
    with pytest.raises(ParameterError) as info:
        load_config(path)
    msg = str(info.value)
    assert rule in msg and 'allowed' in msg, msg
    assert len(msg) < 400 and '\n' not in msg and time.monotonic() - t0 < 1.0


def test_oversized_yaml_is_refused_before_reading(tmp_path):
    from origami_rc_ros.yaml_files import MAX_BYTES
    path = tmp_path / 'big.yaml'
    with open(path, 'wb') as f:            # sparse: 100 MB at filing ran for minutes
        f.truncate(100 * 2**20)
    with pytest.raises(ParameterError, match=f'at most {MAX_BYTES} bytes'):
        load_config(path)
    path.write_text('geometry: {n: 5}\n' + '#' * 100 + '\n')
    assert load_config(path).geometry.n == 5      # a normal file with comments reads


@pytest.mark.parametrize('data, field', [
    ({'geometry': {'a': 1e300}}, 'geometry.a'),          # NaN in the JSON at filing
    ({'geometry': {'n': 300}}, 'geometry.n'),
    ({'materials': {'node_mass': 1e9}}, 'materials.node_mass'),
    ({'materials': {'gravity': 1e6}}, 'materials.gravity'),
    ({'simulation': {'dt': 1e-12}}, 'simulation.dt'),
])
def test_physical_ranges(data, field):
    with pytest.raises(ParameterError) as info:
        DesignConfig.from_dict(data)
    assert field in str(info.value) and 'allowed' in str(info.value)
