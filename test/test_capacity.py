"""Information processing capacity (Dambre et al. 2012): estimator, threshold, search, CLI."""

from __future__ import annotations

import json
from math import comb

import numpy as np
import pytest

from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.reservoir.capacity import (CapacitySettings, StateBasis,
                                               information_processing_capacity, layer, legendre,
                                               monomials, null_capacities, target)


def _delay_line(n: int, taps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    u = np.random.default_rng(seed).uniform(-1, 1, n)
    x = np.stack([np.concatenate([np.zeros(d), u[:n - d]]) for d in range(taps)], axis=1)
    return x, u


def _esn(n: int, size: int = 20, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A tanh echo state network without bias: odd in u, so its even-degree capacity is 0."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, n)
    w = rng.normal(size=(size, size))
    w *= 0.8 / np.max(np.abs(np.linalg.eigvals(w)))
    w_in = rng.uniform(-1, 1, size)
    x, out = np.zeros(size), np.empty((n, size))
    for k in range(n):
        x = np.tanh(w @ x + 0.6 * w_in * u[k])
        out[k] = x
    return out, u


def test_legendre_orthonormal_under_uniform():
    x = np.random.default_rng(3).uniform(-1, 1, 400000)
    p = np.stack([legendre(d, x) for d in range(6)])
    gram = p @ p.T / len(x)
    assert np.allclose(gram, np.eye(6), atol=0.02)
    assert np.allclose(legendre(2, x), np.sqrt(5) * (3 * x ** 2 - 1) / 2)
    with pytest.raises(ParameterError, match='degree'):
        legendre(-1, x)


def test_products_enumerated_once():
    # products of degree d over D delays = monomials of degree d in D variables
    for degree, delays in ((1, 7), (2, 6), (3, 5), (4, 4)):
        funcs = list(monomials(degree, delays))
        assert len(funcs) == len(set(funcs)) == comb(delays + degree - 1, degree)
        by_layer = [f for m in range(delays) for f in layer(degree, m)]
        assert sorted(by_layer) == sorted(funcs)
        assert all(sum(p for _, p in f) == degree for f in funcs)


@pytest.mark.slow
def test_delay_line_memory_equals_its_taps():
    x, u = _delay_line(6200, taps=8)
    r = information_processing_capacity(x, u, 200, CapacitySettings(max_degree=3))
    assert r.rank == 8
    assert np.allclose(r.memory[:8], 1.0, atol=1e-9)
    assert np.all(r.memory[8:] == 0.0)
    assert r.linear == pytest.approx(8.0, abs=1e-6)
    assert r.nonlinear == 0.0
    assert r.total <= r.n_states + 1e-9
    assert not any(r.truncated.values())
    # the unthresholded sums show what the threshold removes: noise adding up
    assert r.per_degree_raw[2] + r.per_degree_raw[3] > 0.0


def test_quadratic_states_have_degree_two_capacity():
    u = np.random.default_rng(1).uniform(-1, 1, 5100)
    x = np.stack([u, u ** 2], axis=1)
    r = information_processing_capacity(x, u, 100, CapacitySettings(max_degree=3))
    assert r.per_degree[1] == pytest.approx(1.0, abs=1e-9)
    assert r.per_degree[2] == pytest.approx(1.0, abs=1e-9)   # P2(u_k) = a u_k^2 + b
    assert r.per_degree[3] == 0.0        # P3 is orthogonal to 1, u and u^2
    assert r.total == pytest.approx(2.0, abs=1e-9)


@pytest.mark.slow
def test_echo_state_network_total_below_bound_and_no_even_degrees():
    x, u = _esn(10200)
    r = information_processing_capacity(x, u, 200, CapacitySettings(max_degree=4))
    assert r.per_degree[2] == 0.0 and r.per_degree[4] == 0.0
    assert 0.6 * r.n_states < r.total <= r.n_states
    assert r.per_degree[3] > 1.0


def test_random_target_thresholded_to_zero():
    x, u = _esn(5200, size=30, seed=4)
    basis = StateBasis(x[200:])
    rng = np.random.default_rng(9)
    null = null_capacities(basis, 500, rng)                  # fresh uniform targets
    thr = 2.0 * basis.chi2_threshold(1e-4)
    assert np.all(null < thr)
    assert null.mean() == pytest.approx((basis.rank + 1) / basis.samples, rel=0.15)
    # the same capacity estimate, once more by hand: 1 - min MSE / <z^2> with a bias
    z = legendre(1, rng.uniform(-1, 1, basis.samples))
    a = np.hstack([np.ones((basis.samples, 1)), x[200:]])
    w, *_ = np.linalg.lstsq(a, z, rcond=None)
    assert basis.capacities(z) == pytest.approx(1 - np.mean((z - a @ w) ** 2) / np.mean(z ** 2))


def test_target_alignment():
    u = np.arange(10, dtype=float) / 10
    poly = {1: legendre(1, u)}
    z = target(((0, 1), (2, 1)), poly, start=3, length=4)
    assert np.allclose(z, 3 * u[3:7] * u[1:5])


@pytest.mark.parametrize('field, value', [('hold', -0.01), ('hold', 0.0015), ('max_degree', 0),
                                          ('max_degree', 9), ('samples', 10), ('p_value', 1.5),
                                          ('threshold_factor', 0.5), ('state_noise', -1.0)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ParameterError, match=field):
        CapacitySettings(**{field: value}).validate(dt=1e-3)


@pytest.mark.slow
def test_cli_small_sheet_end_to_end(tmp_path, cli):
    path = tmp_path / 'c.json'
    code, out, err = cli(['capacity', '--size', 5, '--samples', 2000, '--washout', 100,
                          '--max-degree', 2, '--out-dir', tmp_path, '--json', path])
    assert code == 0, err
    data = json.loads(path.read_text())
    assert data['n_states'] == 24 and data['info']['n_inputs'] == 4
    assert 0 < data['total'] <= data['n_states']
    assert data['total'] == pytest.approx(data['linear'] + data['nonlinear'])
    assert data['memory_per_delay'][0] > 0.9
    assert set(data['per_degree']) == {'1', '2'}
    assert data['threshold']['used'] >= data['threshold']['shuffled_max']
    pcs = data['info']['principal_components_above_noise']
    assert 0 < pcs['0.001'] <= pcs['0.0001'] <= pcs['1e-05'] <= 24
    assert (tmp_path / 'capacity.png').stat().st_size > 1000
    assert 'total' in out and 'memory capacity per delay' in out
    # redraw from the JSON
    code, out, _ = cli(['capacity', '--plot', path, path, '--labels', 'a', 'b',
                        '--out-dir', tmp_path / 'again', '--png', 'two.png'])
    assert code == 0 and (tmp_path / 'again' / 'two.png').is_file()
    code, _, err = cli(['capacity', '--plot', tmp_path / 'capacity.png', '--out-dir', tmp_path])
    assert code == 2 and '--plot = ' in err


@pytest.mark.parametrize('args, field', [(['--hold', -0.01], '--hold'),
                                         (['--hold', 0.0105], '--hold'),
                                         (['--max-degree', 0], '--max-degree'),
                                         (['--samples', 5], '--samples'),
                                         (['--max-delay', 'x'], '--max-delay'),
                                         (['--max-delay', '900', '--washout', 100], '--max-delay'),
                                         (['--state-noise', -1], '--state-noise')])
def test_cli_bad_arguments_name_the_field(args, field, cli, tmp_path):
    code, _, err = cli(['capacity', '--size', 4, '--out-dir', tmp_path] + args)
    assert code == 2
    # argparse's range check (argument --hold: ...) or the capacity settings' (--hold = ...)
    assert (f'{field} = ' in err or f'argument {field}: ' in err) and 'allowed' in err, err
