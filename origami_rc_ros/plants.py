"""The physical plants a simulator drives, behind one interface: the origami sheet of a design
file, and the crawler of docs/CRAWLER.md (two strips on the ground, with anchors).

A plant owns its model and state and advances one sample step at a time from the rest angles
the caller writes into ``model.rest_angles``; the ROS simulator node (and anything else that
wants the lockstep view of a plant) uses only this interface.  Nothing here imports ROS.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

import numpy as np

from .config import DesignConfig
from .errors import ParameterError
from .physics.analysis import settled_state
from .physics.geometry import Sheet, build_sheet
from .physics.integrate import FixedStepIntegrator, State
from .physics.model import Model, build_model

__all__ = ['CrawlerPlant', 'PLANTS', 'Plant', 'SheetPlant', 'make_plant']


class Plant(Protocol):
    """What a simulator needs of a plant.

    * ``sheet``: the crease pattern (crease count and rest angles) before ``prepare``;
    * ``prepare(command_ids)``: builds the model with those creases actuated and brings it to
      rest (the state step 0 starts from): ``model``, ``state``;
    * ``step()``: one sample step from ``model.rest_angles`` (and the anchors); the mid-step
      fold angles of every hinge and the crease rates (None where the plant has none);
      raises SimulationDiverged with the step and the cause;
    * anchors (``anchor_names`` empty for a plant without): ``set_anchors(anchored, grip)``
      and ``release_anchors()``;
    * ``body_pose()``: centroid (3,) [m] and heading [rad], None without a body."""

    sheet: Sheet
    model: Model
    state: State
    dt: float
    description: str
    anchor_names: tuple[str, ...]
    has_rates: bool                     # step() returns crease rates

    def prepare(self, command_ids: np.ndarray) -> None: ...

    def step(self) -> tuple[np.ndarray, np.ndarray | None]: ...

    def set_anchors(self, anchored: np.ndarray, grip: np.ndarray) -> None: ...

    def release_anchors(self) -> None: ...

    def body_pose(self) -> tuple[np.ndarray, float] | None: ...


class SheetPlant:
    """A Miura-ori sheet of a design: its boundary, gravity and sub-stepped integrator; starts
    from its settled (gravity equilibrium) state."""

    anchor_names: tuple[str, ...] = ()
    has_rates = True

    def __init__(self, design: DesignConfig, dt: float) -> None:
        self.design = design
        self.dt = dt
        self.sheet = build_sheet(design.geometry, design.imperfection)
        self.description = f'{design.geometry.n}x{design.geometry.m} sheet'

    def prepare(self, command_ids: np.ndarray) -> None:
        sim = self.design.simulation
        self.model = build_model(self.sheet, self.design.materials, self.design.boundary,
                                 actuated=command_ids)
        self.integrator = FixedStepIntegrator(
            self.model, self.dt, strain_limit=sim.strain_limit, wrap_margin=sim.wrap_margin,
            substeps=replace(sim, dt=self.dt).substeps_for(self.model))
        self.state = settled_state(self.model)

    def step(self) -> tuple[np.ndarray, np.ndarray | None]:
        self.integrator.step(self.state)
        return self.integrator.phi, self.integrator.phi_rate

    def set_anchors(self, anchored: np.ndarray, grip: np.ndarray) -> None:
        raise ParameterError('anchors', 'an anchor command', 'none for the sheet (no anchors)')

    def release_anchors(self) -> None:
        raise ParameterError('anchors', 'an anchor release', 'none for the sheet (no anchors)')

    def body_pose(self) -> None:
        return None


class CrawlerPlant:
    """The two-strip crawler with its anchors and ground contact; settles on the ground for
    ``GaitSettings.settle`` s before step 0.  Publishes no crease rates."""

    description = 'two-strip crawler (settled on the ground)'
    has_rates = False

    def __init__(self, dt: float, anchors: str = 'paper', friction: float = 0.0) -> None:
        from .crawler.gait import CrawlerReservoir, GaitSettings
        from .crawler.robot import crawler_design
        self.dt = dt
        self.reservoir = CrawlerReservoir(GaitSettings(dt=dt), crawler_design(anchors, friction))
        self.model = self.reservoir.crawler.model
        self.sheet = self.model.sheet
        self.anchor_names = tuple(self.reservoir.crawler.anchor_names)

    def prepare(self, command_ids: np.ndarray) -> None:
        # the commanded creases are the actuated ones (their stiffness): rebuilt if the
        # default layout's are not those (another layout seed, input creases)
        if set(map(int, command_ids)) != set(map(int, self.model.actuated)):
            from .crawler.gait import CrawlerReservoir
            self.reservoir = CrawlerReservoir(self.reservoir.settings,
                                              self.reservoir.crawler.design,
                                              actuated=command_ids)
            self.model = self.reservoir.crawler.model
            self.sheet = self.model.sheet
        self.reservoir.settle()               # at rest on the ground before step 0
        self.state = State(x=self.reservoir.x, v=self.reservoir.v)

    def step(self) -> tuple[np.ndarray, np.ndarray | None]:
        status, phi = self.reservoir.step()
        if status:
            raise self.reservoir.diverged(status, self.state.step, self.reservoir.t + self.dt)
        self.state.step += 1
        self.state.t = self.state.step * self.dt
        return phi, None

    def set_anchors(self, anchored: np.ndarray, grip: np.ndarray) -> None:
        self.reservoir.anchored[:] = anchored
        self.reservoir.grip_scale[:] = grip

    def release_anchors(self) -> None:
        self.reservoir.anchored[:] = False

    def body_pose(self) -> tuple[np.ndarray, float]:
        from .crawler.gait import heading
        return self.reservoir.centroid, heading(self.reservoir.x, self.reservoir.crawler)


PLANTS = ('sheet', 'crawler')


def make_plant(robot: str, design: DesignConfig, dt: float, anchors: str = 'paper',
               friction: float = 0.0) -> Plant:
    """The plant ``robot`` ('sheet': the design's; 'crawler': the crawler's own design, with
    the named ``anchors`` and ground ``friction``, crawler.robot.crawler_design)."""
    if robot == 'sheet':
        return SheetPlant(design, dt)
    if robot == 'crawler':
        return CrawlerPlant(dt, anchors, friction)
    raise ParameterError('robot', robot, f'one of {", ".join(PLANTS)}')
