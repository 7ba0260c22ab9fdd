"""Plants of the transport, behind the registry of :mod:`mj_transport.plants.registry`."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mj_transport.plants import registry
from mj_transport.plants.base import Plant, PlantDivergedError
from mj_transport.plants.registry import PlantKind, register

if TYPE_CHECKING:
    from mj_transport.scenario import Scenario

__all__ = ["Plant", "PlantDivergedError", "PlantKind", "make_plant", "register"]


def make_plant(scenario: Scenario) -> Plant:
    """The plant of kind ``scenario.plant.kind``, at the scenario's start."""
    factory = registry.attribute(registry.get(scenario.plant.kind), "factory")
    plant: Plant = factory(scenario)
    return plant
