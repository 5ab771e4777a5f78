"""The plants behind the simulator node's one interface (origami_rc_ros.plants): pure, no ROS."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from origami_rc_ros.config import DesignConfig
from origami_rc_ros.errors import ParameterError
from origami_rc_ros.physics.analysis import settled_state
from origami_rc_ros.physics.integrate import FixedStepIntegrator
from origami_rc_ros.plants import CrawlerPlant, SheetPlant, make_plant

PKG = Path(__file__).resolve().parents[1] / 'origami_rc_ros'


def _small() -> DesignConfig:
    return DesignConfig().with_overrides(geometry={'n': 5, 'm': 5})


def test_sheet_plant_steps_as_the_integrator():
    design = _small()
    plant = make_plant('sheet', design, 1e-3)
    assert isinstance(plant, SheetPlant) and plant.anchor_names == ()
    ids = np.array([0, 3, 7])
    plant.prepare(ids)
    ref_state = settled_state(plant.model)
    ref = FixedStepIntegrator(plant.model, 1e-3, strain_limit=design.simulation.strain_limit,
                              wrap_margin=design.simulation.wrap_margin,
                              substeps=plant.integrator.substeps)
    assert np.array_equal(plant.state.x, ref_state.x)
    for k in range(20):
        plant.model.rest_angles[ids] = plant.sheet.rest_angles[ids] + 0.01 * np.sin(k)
        phi, rate = plant.step()
        ref.step(ref_state)
        assert np.array_equal(phi, ref.phi) and np.array_equal(rate, ref.phi_rate)
    assert plant.state.step == 20 and np.array_equal(plant.state.x, ref_state.x)
    assert plant.body_pose() is None
    with pytest.raises(ParameterError):
        plant.set_anchors(np.zeros(0, dtype=bool), np.zeros(0))


def test_crawler_plant_steps_as_the_crawler_reservoir():
    from origami_rc_ros.crawler.gait import CrawlerReservoir, GaitSettings
    plant = make_plant('crawler', DesignConfig(), 1e-3)
    assert isinstance(plant, CrawlerPlant) and len(plant.anchor_names) > 0
    # the simulator's command_joints: the layout's input creases, then its feedback creases
    plant.prepare(np.asarray(plant.reservoir.layout().actuated_ids))
    ref = CrawlerReservoir(GaitSettings(dt=1e-3))
    ref.settle()
    n = len(plant.anchor_names)
    anchored = np.arange(n) % 2 == 0
    for k in range(30):
        plant.set_anchors(anchored, np.full(n, 1.2))
        ref.anchored[:] = anchored
        ref.grip_scale[:] = 1.2
        phi, rate = plant.step()
        status, phi_ref = ref.step()
        assert status == 0 and rate is None and np.array_equal(phi, phi_ref)
    assert plant.state.step == 30 and plant.state.t == pytest.approx(0.03)
    centroid, heading = plant.body_pose()
    assert np.array_equal(centroid, ref.centroid) and np.isfinite(heading)
    plant.release_anchors()
    assert not plant.reservoir.anchored.any()
    # commanded creases other than the default layout's (another layout seed): those are the
    # actuated ones, with the actuated creases' stiffness
    other = make_plant('crawler', DesignConfig(), 1e-3)
    ids = np.asarray(plant.reservoir.feedback_ids)
    other.prepare(ids)
    assert set(other.model.actuated) == set(ids.tolist())
    k = other.model.hinge_k
    assert len(set(k[ids])) == 1 and k[ids][0] != k[plant.reservoir.input_ids][0]


def test_unknown_plant_is_refused():
    with pytest.raises(ParameterError) as exc:
        make_plant('worm', DesignConfig(), 1e-3)
    assert exc.value.field == 'robot' and 'sheet' in str(exc.value)


def test_simulator_has_no_robot_branches_and_nodes_declare_build_wire():
    """The simulator drives one plant interface (no branch on the robot past its parameter
    check), and every node's __init__ is declare, build and wire."""
    src = (PKG / 'nodes' / 'simulator.py').read_text()
    assert src.count("self.robot ==") == 1 and 'self.crawler' not in src
    for f in ('simulator', 'readout', 'task', 'gait', 'recorder', 'player'):
        tree = ast.parse((PKG / 'nodes' / f'{f}.py').read_text())
        cls = next(n for n in tree.body if isinstance(n, ast.ClassDef)
                   and any(getattr(b, 'id', None) == 'Node' for b in n.bases))
        methods = {n.name: n for n in cls.body if isinstance(n, ast.FunctionDef)}
        assert {'declare_node_parameters', 'build', 'wire'} <= set(methods), f
        calls = [c.func.attr for c in ast.walk(methods['__init__']) if isinstance(c, ast.Call)
                 and isinstance(c.func, ast.Attribute)]
        assert calls == ['__init__', 'declare_node_parameters', 'build', 'wire'], (f, calls)
