"""Shared fixtures: point-mass runs of the paper scenario, computed once per session."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # headless, before anything imports MuJoCo

from mj_transport.loop import RunLog, simulate
from mj_transport.metrics import compute_metrics
from mj_transport.scenario import load_scenario


@pytest.fixture(scope="session")
def paper_pointmass() -> tuple[RunLog, dict]:
    """The paper scenario on the point-mass plant, switching on."""
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass"}))
    return run, compute_metrics(run)


@pytest.fixture(scope="session")
def paper_pointmass_no_switching() -> tuple[RunLog, dict]:
    """The paper scenario on the point-mass plant, switching off (model 1 throughout)."""
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "controller.switching.enabled": False}))
    return run, compute_metrics(run)


@pytest.fixture(scope="session")
def paper_mujoco() -> tuple[RunLog, dict]:
    """The paper scenario on MuJoCo (its default plant), switching on."""
    run = simulate(load_scenario("paper"))
    return run, compute_metrics(run)


@pytest.fixture(scope="session")
def paper_mujoco_no_switching() -> tuple[RunLog, dict]:
    """The paper scenario on MuJoCo, switching off."""
    run = simulate(load_scenario("paper", {"controller.switching.enabled": False}))
    return run, compute_metrics(run)


@pytest.fixture(scope="session")
def paper_quadrotor() -> tuple[RunLog, dict]:
    """The paper scenario on thrust-level quadrotors, switching on."""
    run = simulate(load_scenario("paper", {"plant.kind": "quadrotor"}))
    return run, compute_metrics(run)


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[Any]:
    """One local 2-CPU Ray cluster for every Ray test (campaigns and falsification), shut down at the end."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
