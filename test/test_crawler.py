"""The crawler model (paper section 5) without ROS: two 3x9 strips, bridge, ground, anchors."""

from __future__ import annotations

import numpy as np
import pytest

from origami_rc_ros.crawler.gait import CrawlerReservoir, GaitSettings, gait_targets, run_gait
from origami_rc_ros.crawler.robot import CrawlerDesign, build_crawler
from origami_rc_ros.physics.errors import ParameterError
from origami_rc_ros.physics.geometry import MiuraDesign, dihedral_angles

QUICK = GaitSettings(train=6.0, washout=1.0, closed_loop=1.0, settle=0.5)


def test_two_strips_bridge_and_anchor_rows():
    c = build_crawler()
    m = c.model
    assert m.n_nodes == 2 * 27 and m.n_creases == 2 * 22 and c.strip_creases == 22
    assert len(c.bridge_bars) == 9 + 8                      # a rung per row, a zig-zag between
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
    z = gait_targets(t, QUICK)
    assert np.allclose(z[0], [0.0, 1.0])                    # pi/2 apart


def test_robot_rests_on_the_ground_and_zero_feedback_goes_nowhere():
    """Settled under gravity on the ground, unactuated: static friction holds it exactly."""
    res = CrawlerReservoir(QUICK)
    w = np.zeros((1 + len(res.sensor_ids), 2))
    out = run_gait(res, w, 4.0)
    m = out['metrics']
    assert m['distance_m'] == 0.0 and abs(m['heading_change_deg']) < 1e-6
    assert not out['record']['anchored'].any()
    z = res.x[:, 2]
    assert z.min() > -1e-4 and z.min() < 0.0              # bottom nodes pressed ~0.03 mm in


def test_anchored_nodes_do_not_drift_while_the_sheet_is_driven():
    """Teacher-forced folding engages and releases the anchors; while an anchor grips, its
    nodes stay exactly where they were."""
    res = CrawlerReservoir(QUICK)
    res.settle()
    n = 8000
    t = (np.arange(n) + 0.5) * QUICK.dt
    z = np.vstack([np.zeros((1, 2)), 2.0 * gait_targets(t, QUICK)[:-1]])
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
