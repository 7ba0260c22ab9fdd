"""The closed loop: scenario -> plant -> state -> controller -> input -> plant.

:func:`simulate` runs one scenario and returns a :class:`RunLog`. The log holds per-state
arrays (K + 1 rows: ``t``, ``x``, ``rod_length``, ``clearance`` and the plant's per-state
signals such as ``qpos``, and what the plant measures over the whole run, such as MuJoCo's
``geometric_clearance``) and per-step arrays (K rows, row k for the step from ``t[k]`` to
``t[k+1]``: inputs, selection, estimates, barriers, QP outcomes, timings and the plant's
per-step signals). Nothing reaches into the controller mid-run; what is logged is what each
step returned.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from controllers import TransportController, initial_estimates
from mj_transport.plants import make_plant
from mj_transport.scenario import Scenario, segment_clearance

__all__ = ["RunLog", "simulate"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


@dataclass
class RunLog:
    """Recorded run.

    Attributes:
        scenario: the scenario that was run.
        arrays: named time series (see the module docstring).
        collision_radius: the plant's collision radius the obstacles were inflated by [m].
        wall_time: wall-clock time of the loop [s].
    """

    scenario: Scenario
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    collision_radius: float = 0.0
    wall_time: float = 0.0

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    def save(self, path: Path) -> None:
        """Writes the arrays to an ``.npz`` file."""
        np.savez_compressed(path, **self.arrays)  # type: ignore[arg-type]


def simulate(scenario: Scenario, progress: Callable[[int, int], None] | None = None) -> RunLog:
    """Runs the scenario to its duration.

    Args:
        scenario: what to run.
        progress: called as ``progress(step, total)`` now and then.

    Returns:
        The recorded run.

    Raises:
        PlantDivergedError: the plant diverged (the message says when).
        ScenarioError: the start or goal lies in an obstacle inflated by the plant's size.
    """
    plant = make_plant(scenario)
    try:
        return _run(scenario, plant, progress)
    finally:
        plant.close()


def _run(scenario: Scenario, plant, progress: Callable[[int, int], None] | None) -> RunLog:  # type: ignore[no-untyped-def]
    dt = scenario.control_dt
    K = scenario.steps
    x = plant.reset()
    config = scenario.controller_config(tuple(plant.model_masses), plant.collision_radius)
    controller = TransportController(config, x, dt)
    centers = np.array([o.center for o in scenario.obstacles], dtype=float).reshape(-1, 3)
    radii = np.array([o.radius for o in scenario.obstacles], dtype=float)
    n_obs = len(radii)
    N = config.settings.estimation.models

    xs = np.empty((K + 1, 12))
    xs[0] = x
    per_step: dict[str, np.ndarray] = {
        "u_ref": np.empty((K, 6)),
        "u": np.empty((K, 6)),
        "j_star": np.empty(K, dtype=np.int32),
        "switched": np.empty(K, dtype=bool),
        "theta_hat": np.empty((K, 6)),
        "phi": np.empty(K),
        "J": np.empty((K, N), dtype=np.float32),
        "h": np.empty((K, n_obs)),
        "h1": np.empty((K, n_obs)),
        "eps": np.empty((K, n_obs)),
        "aclf_found": np.empty(K, dtype=bool),
        "acbf_found": np.empty(K, dtype=bool),
        "aclf_slack": np.empty(K),
        "acbf_slack": np.empty((K, n_obs + 1)),
        "acbf_active": np.empty((K, n_obs), dtype=bool),
        "perturbed": np.empty(K, dtype=bool),
        "aclf_us": np.empty(K),
        "acbf_us": np.empty(K),
        "controller_us": np.empty(K),
        "plant_us": np.empty(K),
    }
    plant_series: dict[str, list[np.ndarray]] = {k: [np.asarray(v)] for k, v in plant.initial_signals().items()}
    report_every = max(1, K // 100)
    wall0 = time.perf_counter()
    for k in range(K):
        t0 = time.perf_counter()
        s = controller.step(x)
        t1 = time.perf_counter()
        x = plant.step(s.u)
        t2 = time.perf_counter()
        xs[k + 1] = x
        for name, value in plant.signals().items():
            plant_series.setdefault(name, []).append(np.asarray(value))
        row = per_step
        row["u_ref"][k] = s.u_ref
        row["u"][k] = s.u
        row["j_star"][k] = s.j_star
        row["switched"][k] = s.switched
        row["theta_hat"][k] = s.theta_hat
        row["phi"][k] = s.phi
        row["J"][k] = s.J
        row["h"][k] = s.h
        row["h1"][k] = s.h1
        row["eps"][k] = s.eps
        row["aclf_found"][k] = s.aclf_found
        row["acbf_found"][k] = s.acbf_found
        row["aclf_slack"][k] = s.aclf_slack
        row["acbf_slack"][k] = s.acbf_slack
        row["acbf_active"][k] = s.acbf_active
        row["perturbed"][k] = s.perturbed
        row["aclf_us"][k] = s.aclf_us
        row["acbf_us"][k] = s.acbf_us
        row["controller_us"][k] = (t1 - t0) * 1e6
        row["plant_us"][k] = (t2 - t1) * 1e6
        if progress is not None and (k % report_every == 0 or k == K - 1):
            progress(k + 1, K)
    wall = time.perf_counter() - wall0

    arrays: dict[str, np.ndarray] = {"t": np.arange(K + 1) * dt, "x": xs}
    arrays["rod_length"] = np.linalg.norm(xs[:, 0:3] - xs[:, 6:9], axis=1)
    arrays["clearance"] = np.array([segment_clearance(xi[0:3], xi[6:9], centers, radii) for xi in xs]).reshape(
        K + 1, n_obs
    )
    arrays.update(per_step)
    for name, values in plant_series.items():
        arrays[name] = np.stack(values)
    arrays.update(plant.run_signals(arrays))
    arrays["theta_true"] = np.asarray(scenario.plant.drag, dtype=float)
    arrays["theta_initial"] = initial_estimates(config.settings.estimation)
    arrays["obstacle_centers"] = centers
    arrays["obstacle_radii"] = radii
    arrays["obstacle_radii_controller"] = np.asarray(config.obstacle_radii, dtype=float)
    arrays["goal"] = np.asarray(scenario.transport.goal, dtype=float)
    arrays["phi_discrete_corrections"] = np.asarray(controller.bound.discrete_corrections)
    arrays["deadlock_count"] = np.asarray(controller.deadlock.count)
    log.info("ran %s on %s: %d steps in %.2f s", scenario.name, scenario.plant.kind, K, wall)
    return RunLog(scenario, arrays, plant.collision_radius, wall)
