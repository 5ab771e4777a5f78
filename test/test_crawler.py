"""The crawler model (paper section 5) without ROS: two 3x9 strips, bridge, ground, anchors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from origami_rc_ros.crawler.dynamics import update_anchors
from origami_rc_ros.crawler.gait import (CrawlerReservoir, GaitSettings, anchor_slip, gait_targets,
                                        run_gait, train_gait, turn_grip)
from origami_rc_ros.crawler.robot import (GRIP_ANCHORS, CrawlerDesign, build_crawler,
                                          crawler_design)
from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.physics.geometry import MiuraDesign, dihedral_angles

QUICK = GaitSettings(train=6.0, washout=1.0, closed_loop=1.0, settle=0.5)


def test_two_strips_bridge_and_anchor_rows():
    c = build_crawler()
    m = c.model
    assert m.n_nodes == 2 * 27 and m.n_creases == 2 * 22 and c.strip_creases == 22
    assert len(c.bridge_bars) == 9 + 2 * 8              # a rung per row, crossed diagonals
    rung = m.bar_nodes[c.bridge_bars[0]]
    assert np.isclose(np.linalg.norm(np.subtract(*m.sheet.nodes[rung])), 0.008)
    assert np.isclose(m.bar_ea[c.bridge_bars[0]], 10 * 100.0 * 0.008)
    # rest shape is stress free; anchors: bottom rows j = 0, 2, .., 8 of each strip
    assert np.allclose(dihedral_angles(m.sheet.nodes, m.hinge_nodes), m.sheet.rest_angles)
    assert c.anchor_names[:5] == ('L_row0', 'L_row2', 'L_row4', 'L_row6', 'L_row8')
    assert np.allclose(m.sheet.nodes[c.anchor_nodes.ravel(), 2], 0.0)
    assert np.all((c.anchor_creases == -1) | (c.anchor_creases < m.n_creases))


def test_design_errors_name_the_field():
    with pytest.raises(ParameterError, match='crawler.strip'):
        CrawlerDesign(strip=MiuraDesign(n=3, m=8))
    with pytest.raises(ParameterError, match='crawler.friction'):
        CrawlerDesign(friction=-1.0)
    with pytest.raises(ParameterError, match='gait.washout'):
        GaitSettings(train=5.0, washout=6.0).validate()


def test_feedback_groups_front_back_equal_and_opposite():
    res = CrawlerReservoir(QUICK)
    fb, group, w = res.feedback_ids, res.feedback_group, res.w_fb
    assert len(fb) % 4 == 0 and set(group.tolist()) == {0, 1}
    pairs = w.reshape(-1, 2)                                # (front, mirrored back) pairs
    assert np.allclose(pairs[:, 0], -pairs[:, 1])
    y = res.crawler.crease_y()
    mid = 0.5 * (y.min() + y.max())
    assert np.all(y[fb[group == 0]] > mid) and np.all(y[fb[group == 1]] < mid)
    side = res.crawler.crease_side()[fb]
    assert np.array_equal(w[side == 0], w[side == 1])       # both strips alike
    t = np.array([0.0, 1.0])
    z = gait_targets(t)
    assert np.allclose(z[0], [0.0, 1.0])                    # pi/2 apart


def test_mirrored_robot_folds_and_walks_mirror_symmetrically():
    """CrawlerDesign(mirrored=True): the right strip is the left one reflected across the
    body's mid-plane (fold angles kept in the same sense), the bridge cross-braced, so driving
    both strips' feedback creases alike keeps the motion mirror-symmetric: no sideways travel,
    no heading change.  The default (translated) robot under the same drive is not symmetric,
    which the same measure shows."""
    def drive(design):
        res = CrawlerReservoir(QUICK, design)
        c, nn, nc = res.crawler, res.crawler.strip_nodes, res.crawler.strip_creases
        res.settle()
        n = 3000
        t = (np.arange(n) + 0.5) * QUICK.dt
        z = np.vstack([np.zeros((1, 2)), gait_targets(t)[:-1]])
        rec = res.run(n, z_drive=z)
        x = res.x
        mid = 0.5 * (c.model.sheet.nodes[:, 0].min() + c.model.sheet.nodes[:, 0].max())
        mirror = np.abs(x[:nn] - x[nn:] * [-1, 1, 1] - [2 * mid, 0, 0]).max()
        folds = np.abs(rec['phi'][:, :nc] - rec['phi'][:, nc:2 * nc]).max()
        return c, mirror, folds, np.abs(x - c.model.sheet.nodes).max()
    c, mirror, folds, moved = drive(CrawlerDesign(mirrored=True))
    nc = c.strip_creases
    sheet = c.model.sheet
    np.testing.assert_array_equal(sheet.rest_angles[:nc], sheet.rest_angles[nc:2 * nc])
    assert np.allclose(dihedral_angles(sheet.nodes, c.model.hinge_nodes), sheet.rest_angles)
    assert len(c.bridge_bars) == 9 + 2 * 8                  # rungs and both diagonals per bay
    assert moved > 1e-3                                     # it folded and moved
    assert mirror < 1e-12 and folds < 1e-10                 # measured 1e-16 m, 7e-15 rad
    _, mirror_t, folds_t, _ = drive(CrawlerDesign(mirrored=False))
    assert mirror_t > 1e-3 and folds_t > 1e-2             # measured 12 mm, 0.13 rad
    with pytest.raises(ParameterError, match='crawler.mirrored'):
        CrawlerDesign(mirrored=1)


def test_robot_rests_on_the_ground_and_zero_feedback_goes_nowhere():
    """Settled under gravity on the ground, unactuated: it stays where it is."""
    res = CrawlerReservoir(QUICK)
    w = np.zeros((1 + res.n_states, 2))
    out = run_gait(res, w, 4.0)
    m = out['metrics']
    # from the first sample on (the settled sheet still creeps 0.7 um in 4 s)
    assert abs(m['distance_m']) < 1e-6 and abs(m['heading_change_deg']) < 0.02   # measured 0.006
    assert not out['record']['anchored'].any()
    z = res.x[:, 2]
    assert z.min() > -1e-4 and z.min() < 0.0              # bottom nodes pressed ~0.03 mm in


def held_steps(rec, g):
    """Steps whose start and end both find anchor g fully engaged (grip 1)."""
    full = rec['grip'][:, g] >= 1.0
    return np.flatnonzero(full[:-1] & full[1:])


def test_ideal_anchored_nodes_do_not_move_while_the_sheet_is_driven():
    """Kinematic anchors (anchor_damping 0) of the whole row in x, y and z, held at once
    (engage time one step): teacher-forced folding engages and releases the anchors; while
    an anchor holds, its nodes stay exactly where they were."""
    res = CrawlerReservoir(QUICK, CrawlerDesign(**{**GRIP_ANCHORS, 'anchor_damping': 0.0,
                                                   'anchor_engage_time': 1e-3}))
    res.settle()
    n = 8000
    t = (np.arange(n) + 0.5) * QUICK.dt
    z = np.vstack([np.zeros((1, 2)), 2.0 * gait_targets(t)[:-1]])
    rec = res.run(n, z_drive=z, x_every=1)
    on = rec['anchored']
    assert on.any() and not on.all()                        # grips and lets go
    switches = np.abs(np.diff(on.astype(int), axis=0)).sum()
    assert switches >= 2
    for g in range(res.crawler.n_anchors):
        ids = res.crawler.anchor_nodes[g]
        held = np.flatnonzero(on[:-1, g] & on[1:, g])
        if len(held):
            moved = np.abs(rec['x'][held + 1][:, ids] - rec['x'][held][:, ids]).max()
            assert moved == 0.0


def test_paper_anchors_hold_the_centre_node_in_the_ground_plane_after_a_ramp():
    """The paper's anchors (PAPER_ANCHORS): one node per anchor, the bottom row's centre; its
    hold ramps in over the engage time (the node slows down, no jolt) and then keeps it
    exactly in place in x and y, while z is left to the ground contact."""
    from origami_rc_ros.crawler.robot import PAPER_ANCHORS
    d = CrawlerDesign(**PAPER_ANCHORS)
    c = build_crawler(d)
    assert c.anchor_nodes.shape == (10, 1)
    strip = d.strip
    assert c.anchor_nodes[1, 0] == strip.node_id(1, 2)          # L_row2: its centre node
    assert (c.anchor_creases == build_crawler().anchor_creases).all()   # the rule: the row's
    res = CrawlerReservoir(QUICK, d)
    res.settle()
    n = 8000
    t = (np.arange(n) + 0.5) * QUICK.dt
    z = np.vstack([np.zeros((1, 2)), gait_targets(t)[:-1]])
    rec = res.run(n, z_drive=z, x_every=1)
    grip = rec['grip']
    engaged = np.flatnonzero(~rec['anchored'][:-1, 0] & rec['anchored'][1:, 0]) + 1
    assert len(engaged)
    k = engaged[0]
    ramp = int(round(PAPER_ANCHORS['anchor_engage_time'] / QUICK.dt))
    # the rule engages after step k; the grip rises from step k + 1 on
    np.testing.assert_allclose(grip[k + 1:k + 1 + ramp, 0], np.arange(1, ramp + 1) / ramp,
                               rtol=1e-9)
    checked = 0
    for g in range(c.n_anchors):
        a = c.anchor_nodes[g, 0]
        held = held_steps(rec, g)
        if len(held):
            xy = rec['x'][:, a, :2]
            assert np.abs(xy[held + 1] - xy[held]).max() == 0.0
            checked += 1
    assert checked >= 5
    z_moved = max(np.ptp(rec['x'][held_steps(rec, g) + 1, c.anchor_nodes[g, 0], 2])
                  for g in range(c.n_anchors) if len(held_steps(rec, g)))
    assert z_moved > 0.0                                         # the vertical is not held
    # released at once: the step after the rule lets go has no grip left
    released = np.flatnonzero(rec['anchored'][:-1, 0] & ~rec['anchored'][1:, 0]) + 1
    assert len(released) and (grip[released[released < n - 1] + 1, 0] == 0.0).all()
    with pytest.raises(ParameterError, match='crawler.anchor_axes'):
        CrawlerDesign(anchor_axes='z')
    with pytest.raises(ParameterError, match='crawler.anchor_contact'):
        CrawlerDesign(anchor_contact='edge')


@pytest.mark.slow
def test_paper_anchors_learn_the_gait_and_crawl_from_rest_without_slip(cli, tmp_path):
    """Issue 15 item 1: with the paper's kinematic anchors the closed loop survives the
    switching, learns the gait below the paper's MSE and crawls forward and straight from
    total rest on the target cycle, the engaged anchors slipping under 10 % of the stride
    (layout seed 0)."""
    code, out, err = cli(['crawl', '--anchors', 'paper', '--duration', '24',
                          '--out-dir', tmp_path, '--json', tmp_path / 'r.json'])
    assert code == 0, err
    assert 'paper anchors' in out
    r = json.loads((tmp_path / 'r.json').read_text())
    assert r['design']['anchor_contact'] == 'centre' and r['design']['anchor_damping'] == 0
    assert r['training']['mse_combined'] <= 3.9e-4                # measured 2.1e-5
    g = r['gait']
    assert g['distance_m'] > 20e-3                               # measured 60 mm in 40 s
    assert abs(g['sideways_m']) < 0.05 * g['distance_m']
    assert g['last_window_aligned_nmse'] < 0.05                  # on the target cycle
    assert g['anchor_slip_m'] < 0.1 * g['displacement_per_cycle_mm'] * 1e-3
    code, _, err = cli(['crawl', '--anchors', 'paper', '--friction', '-1', '--out-dir',
                        tmp_path])
    assert code == 2 and '--friction' in err


def test_the_anchoring_rule_has_hysteresis():
    ref = np.full(3, 2.0)
    creases = np.array([[0, 1, -1], [2, -1, -1]])
    anchored = np.zeros(2, dtype=np.bool_)
    phi = np.array([2.0 + 0.02, 2.0 + 0.02, 2.0])          # row 0 unfolds towards flat (pi)
    update_anchors(phi, ref, creases, 0.01, anchored)
    assert not anchored.any()
    phi[:2] = 2.0 - 0.02                                    # folds more: grips
    update_anchors(phi, ref, creases, 0.01, anchored)
    assert anchored.tolist() == [True, False]
    phi[:2] = 2.0 + 0.005                                   # inside the band: keeps gripping
    update_anchors(phi, ref, creases, 0.01, anchored)
    assert anchored.tolist() == [True, False]
    phi[:2] = 2.0 + 0.015                                   # unfolded past -band: lets go
    update_anchors(phi, ref, creases, 0.01, anchored)
    assert anchored.tolist() == [False, False]


def test_gripping_anchors_hold_their_nodes():
    """The viscous, implicit grip (GRIP_ANCHORS, the default until 2026-12-18): while engaged,
    an anchor's nodes move far less than the same nodes do while released."""
    res = CrawlerReservoir(QUICK, crawler_design('grip'))
    res.settle()
    n = 8000
    t = (np.arange(n) + 0.5) * QUICK.dt
    z = np.vstack([np.zeros((1, 2)), gait_targets(t)[:-1]])
    rec = res.run(n, z_drive=z, x_every=1)
    ids = res.crawler.anchor_nodes
    speed = np.linalg.norm(np.diff(rec['x'][:, :, :2], axis=0), axis=2) / QUICK.dt   # (n-1, nodes)
    held, free = [], []
    for g in range(res.crawler.n_anchors):
        on = rec['grip'][1:, g] >= 0.9
        held.append(speed[on][:, ids[g]].ravel())
        free.append(speed[rec['grip'][1:, g] <= 0.1][:, ids[g]].ravel())
    held, free = np.concatenate(held), np.concatenate(free)
    assert len(held) and len(free)
    assert held.mean() < 0.5 * free.mean()          # measured 0.37
    assert anchor_slip(rec['x'], rec['grip'], ids) < 5e-3


def test_spring_anchors_hold_their_nodes_where_they_engaged():
    """anchor_stiffness > 0: a tangential spring to the engage point, ramped in with the grip:
    under the same teacher-forced folding an engaged node drifts far less than with the
    viscous grip alone."""
    def slip(design):
        res = CrawlerReservoir(QUICK, design)
        res.settle()
        n = 8000
        t = (np.arange(n) + 0.5) * QUICK.dt
        rec = res.run(n, z_drive=np.vstack([np.zeros((1, 2)), gait_targets(t)[:-1]]),
                      x_every=1)
        return anchor_slip(rec['x'], rec['grip'], res.crawler.anchor_nodes)
    viscous = slip(crawler_design('grip'))
    spring = slip(crawler_design('grip', anchor_stiffness=5000.0))
    assert spring < 0.25 * viscous and spring > 0
    with pytest.raises(ParameterError, match='anchor_stiffness'):
        crawler_design('grip', anchor_stiffness=-1.0)
    with pytest.raises(ParameterError, match='anchor_stiffness'):
        CrawlerDesign(anchor_stiffness=10.0, anchor_damping=0.0)


@pytest.fixture(scope='module')
def trained():
    res = CrawlerReservoir()
    weights, metrics, _ = train_gait(res)
    return weights, metrics


@pytest.mark.slow
def test_trained_closed_loop_generates_the_gait(trained):
    _, metrics = trained
    assert metrics['mse_combined'] < 3.9e-4                 # the paper's figure


@pytest.mark.slow
def test_gait_from_rest_moves_forward_and_zero_feedback_does_not(trained):
    weights, _ = trained
    g = run_gait(CrawlerReservoir(), weights, 24.0)['metrics']
    assert g['distance_m'] > 0.01                            # > 10 mm in 4 cycles
    assert g['last_window_aligned_nmse'] < 0.05
    none = run_gait(CrawlerReservoir(), np.zeros_like(weights), 24.0)['metrics']
    assert abs(none['distance_m']) < 1e-6                    # the settled sheet's creep


@pytest.mark.slow
def test_the_sign_of_the_turning_input_sets_the_sign_of_the_heading_change(trained):
    weights, _ = trained
    left = run_gait(CrawlerReservoir(), weights, 24.0, turn=0.5)['metrics']
    right = run_gait(CrawlerReservoir(), weights, 24.0, turn=-0.5)['metrics']
    straight = run_gait(CrawlerReservoir(), weights, 24.0)['metrics']
    assert left['heading_change_deg'] > straight['heading_change_deg'] + 1.0
    assert right['heading_change_deg'] < straight['heading_change_deg'] - 0.2
    assert left['heading_change_deg'] > 0 > right['heading_change_deg']
    # the mirror-symmetric robot with its symmetric readout: +u and -u are mirror images
    # (before the readout was made symmetric: +6.5 / -4.6 deg at u = +-0.9)
    assert right['heading_change_deg'] == pytest.approx(-left['heading_change_deg'], rel=1e-6)
    assert right['sideways_m'] == pytest.approx(-left['sideways_m'], rel=1e-6)
    assert abs(straight['sideways_m']) < 1e-12 and abs(straight['heading_change_deg']) < 1e-9
    with pytest.raises(ParameterError, match='turn'):
        turn_grip(np.array([0, 1]), 1.5)


def test_input_creases_turn_through_the_reservoir():
    """Issue 15 item 3: input creases, half the left strip's non-feedback creases with
    -w_in and their mirrors with +w_in; the feedback draw does not change with them; the
    training input holds each value input_hold s, the first at 0.  Without input creases
    the turn goes into the grips."""
    from dataclasses import replace
    from origami_rc_ros.crawler.gait import training_input
    res = CrawlerReservoir(QUICK)
    nc = res.crawler.strip_creases
    k = len(res.input_ids) // 2
    assert k == round(0.5 * (nc - len(res.feedback_ids) // 2))
    np.testing.assert_array_equal(res.input_ids[k:], res.input_ids[:k] + nc)
    np.testing.assert_array_equal(res.w_in, np.r_[np.full(k, -0.01), np.full(k, 0.01)])
    assert not set(res.input_ids) & set(res.feedback_ids)
    assert set(res.crawler.model.actuated) == set(res.input_ids) | set(res.feedback_ids)
    plain = CrawlerReservoir(replace(QUICK, input_fraction=0.0))
    np.testing.assert_array_equal(plain.feedback_ids, res.feedback_ids)
    assert len(plain.input_ids) == 0
    lay = res.layout()
    assert list(lay.actuated_ids) == list(res.input_ids) + list(res.feedback_ids)
    u = training_input(25000, GaitSettings())
    assert np.all(u[:10000] == 0.0) and np.all(np.abs(u) <= 1.0)
    assert len(np.unique(u)) == 3 and np.all(u[10000:20000] == u[10000])
    w = np.zeros((1 + res.n_states, 2))
    run_gait(plain, np.zeros((1 + plain.n_states, 2)), 0.5, turn=0.5)
    np.testing.assert_array_equal(plain.grip_scale[plain.crawler.anchor_side == 0], 0.5)
    run_gait(res, w, 0.5, turn=0.5)
    np.testing.assert_array_equal(res.grip_scale, 1.0)
    np.testing.assert_allclose(res.crawler.model.rest_angles[res.input_ids],
                               res.crawler.model.sheet.rest_angles[res.input_ids]
                               + np.tanh(0.5) * res.w_in, rtol=0, atol=1e-15)


def test_mse_from_rest_aligns_the_phase_once_and_counts_the_start():
    """The paper's Fig. 7 (c) figure: the run's own phase is not an error, its start from rest
    is."""
    from origami_rc_ros.crawler.gait import mse_from_rest
    dt = 1e-3
    t = (np.arange(16000) + 0.5) * dt
    on_cycle = gait_targets(t + 1.3)                          # another phase, on the cycle
    assert mse_from_rest(on_cycle, dt) < 1e-20
    from_rest = on_cycle * np.minimum(t / 4.0, 1.0)[:, None]  # grows onto it over a period
    late = mse_from_rest(from_rest, dt)
    assert 1e-3 < late < 0.5
    np.testing.assert_allclose(late, np.linalg.norm(np.mean((from_rest - on_cycle) ** 2, axis=0)),
                               rtol=1e-6)


def test_only_a_mirror_symmetric_layout_gets_a_symmetric_readout():
    """train_gait and the readout node symmetrise the solved weights only when the robot and
    its feedback layout are mirror images: a layout drawn per strip (bench/crawler_mirror.py's
    robot_independent) or a translated robot keeps the weights as solved."""
    res = CrawlerReservoir(QUICK)
    assert res.symmetric
    assert not CrawlerReservoir(QUICK, CrawlerDesign(mirrored=False)).symmetric
    la = res.layout_arrays
    nc = res.crawler.strip_creases
    right = int(np.flatnonzero(la.feedback_ids >= nc)[0])
    w = la.feedback_w.copy()
    w[right] *= 1.5                        # one right-strip weight unlike its left twin
    res.layout_arrays = la._replace(feedback_w=w)
    assert not res.symmetric
    res.layout_arrays = la
    res.sensor_ids = res.sensor_ids[res.sensor_ids < nc]      # the left strip's sensors only
    assert not res.symmetric


def test_the_symmetric_readout_changes_nothing_while_the_robot_moves_symmetrically():
    from origami_rc_ros.crawler.gait import mirror_symmetric
    rng = np.random.default_rng(2)
    w = rng.normal(size=(1 + 4 * 3, 2))                 # 3 creases per strip, two copies
    sym = mirror_symmetric(w, 3)
    blocks = sym[1:].reshape(2, 2, 3, 2)
    np.testing.assert_array_equal(blocks[:, 0], blocks[:, 1])
    half = rng.normal(size=(5, 2, 3))                   # a symmetric motion: L == R
    states = np.concatenate([half[:, :1], half[:, :1], half[:, 1:], half[:, 1:]],
                            axis=1).reshape(5, 12)
    np.testing.assert_allclose(states @ sym[1:], states @ w[1:], rtol=1e-12, atol=1e-12)
    assert not np.allclose(sym, w)
    with pytest.raises(ParameterError, match='weights'):
        mirror_symmetric(w[:-1], 3)


@pytest.mark.slow
def test_crawl_command_writes_figures_and_refuses_short_runs(cli, tmp_path):
    code, out, err = cli(['crawl', '--duration', '12', '--out-dir', tmp_path,
                          '--json', tmp_path / 'r.json', '--progress-every', '0.001'])
    assert code == 0, err
    assert 'closed-loop MSE after training' in out and 'mm forward' in out
    for phase in ('crawl training: teacher forcing: ', 'crawl training: closed loop: ',
                  'crawl (turn 0): gait from rest: '):         # progress lines, on stderr
        assert phase in err and phase not in out
    for f in ('crawl.png', 'crawl.npz', 'crawl.json'):
        assert (tmp_path / f).stat().st_size > 0
    code, _, err = cli(['crawl', '--duration', '2', '--out-dir', tmp_path])
    assert code == 2 and '--duration' in err and 'Traceback' not in err
    code, _, err = cli(['crawl', '--turn', '3', '--out-dir', tmp_path])
    assert code == 2 and 'turn' in err


def test_delayed_states_hold_the_samples_before_the_run():
    from origami_rc_ros.crawler.gait import delayed_states
    phi = np.arange(12.0).reshape(6, 2)
    assert delayed_states(phi, np.zeros((0, 2))) is phi          # no delay: phi itself
    history = np.array([[-2.0, -1.0], [-4.0, -3.0]])
    x = delayed_states(phi, history)
    np.testing.assert_array_equal(x[:, :2], phi)
    np.testing.assert_array_equal(x[:, 2:], np.vstack([history, phi[:4]]))
    held = delayed_states(phi, history, hold_first=True)         # a run from rest
    np.testing.assert_array_equal(held[:2, 2:], [phi[0], phi[0]])
    np.testing.assert_array_equal(held[2:, 2:], phi[:4])
    with pytest.raises(ParameterError, match='gait.delay'):
        GaitSettings(delay=0.0005).validate()                    # half a step
    with pytest.raises(ParameterError, match='gait.reverse_wave'):
        GaitSettings(reverse_wave=1).validate()
    from origami_rc_ros.bringup.parameters import crawl_parameters
    readout = crawl_parameters('crawl_training', overrides={'delay': 0.1, 'reverse_wave': True}
                               )['readout']['ros__parameters']
    assert readout['delay'] == 0.1 and readout['reverse_wave'] is True      # to the node


def test_delayed_closed_loop_reads_what_delayed_states_says():
    """The compiled closed loop's outputs are the readout of delayed_states of its own
    record, across two runs (the second continues the first's history)."""
    s = GaitSettings(train=6.0, washout=1.0, closed_loop=1.0, settle=0.5, delay=0.05)
    res = CrawlerReservoir(s, CrawlerDesign(mirrored=True))
    res.settle()
    rng = np.random.default_rng(0)
    w = rng.normal(0, 0.05, (1 + 2 * 44, 2))
    w[0] = 0.0
    first = res.run(400, weights=w, z_prev=np.zeros(2))
    held = np.tile(first['phi'][:1], (50, 1))
    np.testing.assert_array_equal(first['states'][:, 44:], np.vstack([held, first['phi']])[:400])
    second = res.run(300, weights=w, z_prev=first['z_prev'])
    np.testing.assert_array_equal(second['states'][:50, 44:], first['phi'][-50:])
    for rec in (first, second):
        np.testing.assert_allclose(rec['z'], w[0] + rec['states'] @ w[1:], rtol=0, atol=1e-12)
    assert np.abs(np.diff(first['z'], axis=0)).max() > 1e-6          # the outputs moved
    with pytest.raises(ParameterError, match='weights'):
        res.run(10, weights=np.zeros((45, 2)))                   # weights without the delay


@pytest.mark.slow
def test_mirrored_crawler_with_a_delayed_readout_learns_the_gait_and_goes_straight(cli,
                                                                                   tmp_path):
    """Issue 15 item 2: the mirror-symmetric robot does not drift sideways, and with the
    readout also reading the angles 0.2 s ago it learns the gait (below the paper's MSE) and
    crawls forward from rest (layout seed 0)."""
    code, out, err = cli(['crawl', '--mirrored', '--delay', '0.2', '--duration', '16',
                          '--out-dir', tmp_path, '--json', tmp_path / 'r.json'])
    assert code == 0, err
    r = json.loads((tmp_path / 'r.json').read_text())
    assert r['training']['mse_combined'] <= 3.9e-4                # measured 1.5e-6
    g = r['gait']
    assert g['distance_m'] > 5e-3                                # forward from rest
    assert abs(g['sideways_m']) < 1e-9 and abs(g['heading_change_deg']) < 1e-9
    assert g['last_window_aligned_nmse'] < 0.05                  # on the target cycle


def test_locomotion_figures_are_measured_along_the_first_body_axis():
    """crawler.state.locomotion, the one definition in process and over DDS: forward along
    the body axis at the first sample, sideways to its left, rates over the steady span."""
    import math
    from origami_rc_ros.crawler.state import locomotion, steady_start
    h = math.radians(30.0)                      # the body axis points 30 deg left of +y
    ux, uy = -math.sin(h), math.cos(h)
    first = (1.0, 2.0, h)
    # 10 mm along the axis and 1 mm to its left, turning by 2 deg
    last = (1.0 + 0.010 * ux - 0.001 * uy, 2.0 + 0.010 * uy + 0.001 * ux, h + math.radians(2))
    steady = (1.0 + 0.004 * ux, 2.0 + 0.004 * uy)
    m = locomotion(first, steady, last, steady_span=3.0, period=1.5, anchor_duty=[0.5, 0.25])
    assert m['distance_m'] == pytest.approx(0.010) and m['sideways_m'] == pytest.approx(0.001)
    assert m['off_axis_deg'] == pytest.approx(math.degrees(math.atan2(1, 10)))
    assert m['heading_change_deg'] == pytest.approx(2.0)
    assert m['speed_mm_s'] == pytest.approx(6.0 / 3.0) and m['cycles'] == pytest.approx(2.0)
    assert m['displacement_per_cycle_mm'] == pytest.approx(3.0)
    assert m['anchor_duty'] == [0.5, 0.25]
    assert steady_start(10_000, 1e-3, 1.5) == 3000 and steady_start(3001, 1e-3, 1.5) == 0


def test_actuator_work_is_the_spring_energy_a_moving_rest_angle_adds():
    """A crease held at 0 whose rest angle moves 0 -> 0.1 rad gains 1/2 k L 0.01 (the motor's
    work); moving back gives it back (net 0, positive work counts the first move only)."""
    from origami_rc_ros.crawler.state import actuator_work
    kl = np.array([2.0])
    fold = np.zeros((2, 1))
    rest = np.array([[0.1], [0.0]])
    before = np.array([[0.0], [0.1]])
    positive, net = actuator_work(kl, fold, rest, before)
    assert positive == pytest.approx(0.5 * 2.0 * 0.01) and net == pytest.approx(0.0)


@pytest.mark.parametrize('n', [50, 12])            # a run with a steady span, one without
def test_the_work_meter_counts_commands_and_samples_in_any_order_as_in_process(n):
    """ActuatorWorkMeter (the gait node's cost of transport over DDS) gets the k-th command
    and sample k on two topics, in either order; its sums equal actuator_work over the
    steady span (or the whole run), and a lost command is an error, not a smaller sum."""
    from origami_rc_ros.crawler.state import ActuatorWorkMeter, actuator_work
    rng = np.random.default_rng(3)
    kl, base = rng.uniform(0.1, 1.0, 4), rng.uniform(2.0, 4.0, 4)
    rest = base + rng.normal(0, 0.1, (n, 4))
    fold = base + rng.normal(0, 0.1, (n, 4))
    before = np.vstack([base[None], rest[:-1]])
    k0 = 20 if n - 1 > 20 else 0
    expected = actuator_work(kl, fold[k0:], rest[k0:], before[k0:])
    meter = ActuatorWorkMeter(kl, base, k_steady=20)
    order = [('c', k) for k in range(n)] + [('s', k) for k in range(n)]
    for i in rng.permutation(len(order)):
        kind, k = order[i]
        if kind == 's':
            meter.sample(k, fold[k])
        else:                                   # commands keep their order (one publisher)
            meter.command(rest[meter.n_commands])
    np.testing.assert_allclose(meter.work(n), expected, rtol=1e-12)
    assert expected[0] > 0
    short = ActuatorWorkMeter(kl, base, k_steady=20)
    for k in range(n):
        short.sample(k, fold[k])
        if k != n // 2:                         # one command lost ...
            short.command(rest[k])
    with pytest.raises(ParameterError, match='steps counted'):
        short.work(n)                           # ... and the run's work is refused
    with pytest.raises(ParameterError, match='command'):
        short.command(rest[0][:3])


def test_the_animation_refuses_a_bag_without_sheet_markers(tmp_path, cli):
    from origami_rc_ros.bag import BagWriter
    with BagWriter(tmp_path / 'b') as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    code, _, err = cli(['bag', 'animate', tmp_path / 'b', '--out', tmp_path / 'a.gif'])
    assert code == 2 and 'no /origami/sheet_markers' in err and 'Traceback' not in err, err
    assert not (tmp_path / 'a.gif').exists()
