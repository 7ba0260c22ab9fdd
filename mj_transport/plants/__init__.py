"""Plants of the transport: the paper's point-mass model and MuJoCo."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mj_transport.plants.base import Plant, PlantDivergedError
from mj_transport.plants.pointmass import PointMassPlant

if TYPE_CHECKING:
    from mj_transport.scenario import Scenario

__all__ = ["Plant", "PlantDivergedError", "PointMassPlant", "make_plant"]


def make_plant(scenario: Scenario) -> Plant:
    """The plant named by ``scenario.plant.kind``, at the scenario's start."""
    tr = scenario.transport
    if scenario.plant.kind == "pointmass":
        return PointMassPlant(tr.drone_mass, scenario.plant.drag, tr.start, scenario.control_dt, scenario.plant.wind)
    from mj_transport.plants.mujoco_plant import MujocoPlant  # MuJoCo only when asked for

    return MujocoPlant(scenario)
