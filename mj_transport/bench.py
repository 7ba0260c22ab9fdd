"""Timing of the closed loop, read from recorded runs: where a control step's time goes.

:func:`bench` runs a scenario ``repeat`` times and returns the median, mean and 99th percentile
of every timed part of a step, pooled over the runs (the loop and the controller time themselves
with ``time.perf_counter``; nothing here reaches into the controller):

* ``bank``: identification errors, performance index, switching;
* ``rows``: CLF row, deadlock check, barrier and rod rows (the QPs' inputs);
* ``aclf_qp``, ``acbf_qp``: each QP's closed-form check or OSQP update and solve;
* ``advance``: filters, update law, phi, index integral;
* ``controller``: the whole controller step (the parts above plus the glue between them);
* ``plant``: the plant step (MuJoCo: ten physics steps, every one's contacts seen);
* ``log``: disturbance model, plant signals and the log rows;
* ``loop``: controller + plant + log, one control step of the loop.

OSQP is set up on the first step that needs it (in each QP, each run; in a fresh process that
includes importing ``scipy.sparse``, about 0.3 s): a one-time cost, not a step's. The controller
logs it (``setup_us``), and every per-step figure here leaves it out (``controller`` and ``loop``
less it; ``aclf_qp`` and ``acbf_qp`` never hold it); ``osqp_setup_us_total`` and
``osqp_setups`` report it apart. The wall time and the realtime factor include it.

:func:`sweep` repeats it over obstacle counts and model counts (``mj-transport bench --sweep``).
Figures are medians: on a shared machine they move by 10-20 % from run to run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mj_transport.scenario import Obstacle, Scenario, load_scenario

__all__ = ["PARTS", "bench", "sweep", "sweep_scenarios"]

PARTS = {
    "bank": "bank_us",
    "rows": "rows_us",
    "aclf_qp": "aclf_us",
    "acbf_qp": "acbf_us",
    "advance": "advance_us",
    "controller": "controller_us",
    "plant": "plant_us",
    "log": "log_us",
}
"""Reported part -> the per-step log array [us] it is read from."""


def bench(scenario: Scenario, repeat: int = 1) -> dict[str, Any]:
    """Runs ``scenario`` ``repeat`` times; the timings of a control step.

    Returns:
        ``scenario``, ``plant``, ``kernels``, ``models``, ``obstacles``, ``steps``, ``repeat``; for each part
        of :data:`PARTS` and for ``loop``, ``<part>_us_median``, ``<part>_us_mean`` and
        ``<part>_us_p99`` [us] (parts the run did not time are left out; the mean is what a run's
        wall time adds up, work done every few steps included, such as the loop's chunked
        measurement of Lemma 1's ratio); ``wall_time_s_median`` [s] and
        ``realtime_factor`` (simulated seconds per wall second, median run); where the
        controller logs ``setup_us``, ``osqp_setups`` (the steps that set OSQP up, over all runs)
        and ``osqp_setup_us_total`` [us], which the per-step figures leave out.
    """
    from mj_transport.loop import simulate

    if repeat < 1:
        raise ValueError(f"bench: repeat must be at least 1, got {repeat}")
    runs = [simulate(scenario) for _ in range(repeat)]
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "plant": scenario.plant.kind,
        "kernels": scenario.controller.kernels,
        "models": scenario.controller.estimation.models,
        "obstacles": len(scenario.obstacles),
        "steps": scenario.steps,
        "repeat": repeat,
    }
    pooled = {}
    for part, key in PARTS.items():
        if all(key in r.arrays for r in runs):
            pooled[part] = np.concatenate([np.asarray(r[key], dtype=float) for r in runs])
    setup = None
    if "controller" in pooled and all("setup_us" in r.arrays for r in runs):
        setup = np.concatenate([np.asarray(r["setup_us"], dtype=float) for r in runs])
        pooled["controller"] = pooled["controller"] - setup  # one-time, not a step's: reported apart
    pooled["loop"] = np.sum([pooled[p] for p in ("controller", "plant", "log") if p in pooled], axis=0)
    for part, values in pooled.items():
        result[f"{part}_us_median"] = float(np.median(values))
        result[f"{part}_us_mean"] = float(np.mean(values))
        result[f"{part}_us_p99"] = float(np.percentile(values, 99))
    if setup is not None:
        result["osqp_setups"] = int(np.count_nonzero(setup))
        result["osqp_setup_us_total"] = float(setup.sum())
    wall = float(np.median([r.wall_time for r in runs]))
    result["wall_time_s_median"] = wall
    result["realtime_factor"] = scenario.duration / wall if wall > 0 else float("inf")
    return result


def _ring(n: int, scenario: Scenario) -> tuple[Obstacle, ...]:
    """``n`` small spheres on a ring around the route's midpoint, 3 m out, none near the transport."""
    start = np.mean(np.asarray(scenario.transport.start, dtype=float), axis=0)
    goal = np.mean(np.asarray(scenario.transport.goal, dtype=float), axis=0)
    mid = 0.5 * (start + goal)
    reach = 0.5 * float(np.linalg.norm(goal - start)) + 3.0
    out = []
    for i in range(n):
        a = 2.0 * np.pi * i / max(n, 1)
        c = mid + reach * np.array([np.cos(a), np.sin(a), 0.0])
        out.append(Obstacle(center=(float(c[0]), float(c[1]), float(c[2])), radius=0.2))
    return tuple(out)


def sweep_scenarios(
    base: str = "paper",
    plant: str | None = "pointmass",
    spheres: Sequence[int] = (1, 4, 20, 60, 100),
    models: Sequence[int] = (11, 101, 1001),
    overrides: Mapping[str, Any] | None = None,
) -> list[tuple[str, Scenario]]:
    """The scenarios of :func:`sweep`: ``base`` (with ``overrides``, dotted keys) with its obstacles
    plus extra far spheres (to make ``spheres`` in all; fewer than ``base`` has keeps its first
    ones), then with ``models`` models. ``plant`` sets ``plant.kind``; None keeps ``base``'s own.
    """
    import dataclasses

    common = {**({} if plant is None else {"plant.kind": plant}), **(overrides or {})}
    sc = load_scenario(base, common)
    out: list[tuple[str, Scenario]] = []
    for n in spheres:
        own = sc.obstacles[:n]
        obstacles = own + _ring(n - len(own), sc)
        out.append((f"{n} spheres", dataclasses.replace(sc, obstacles=obstacles)))
    for n in models:
        out.append((f"{n} models", load_scenario(base, {**common, "controller.estimation.models": n})))
    return out


def sweep(scenarios: Sequence[tuple[str, Scenario]], repeat: int = 1) -> list[dict[str, Any]]:
    """:func:`bench` of each ``(label, scenario)``; each result carries its ``label``."""
    return [{"label": label, **bench(sc, repeat)} for label, sc in scenarios]
