"""Where a campaign's scenarios come from.

The runner asks a :class:`ScenarioSource` for the next draws and tells it the finished records,
so that independent Monte Carlo (:class:`IndependentSource`, here) and a search toward failure
(cross-entropy, CMA-ES, TPE over the same unit cube) are interchangeable. A :class:`Draw` is one
*run*: its sampled values and obstacles, shared by every grid cell (common random numbers), and
the seed of its random disturbances.

Run i's attempt a draws from ``SeedSequence(seed, spawn_key=(i, 0, a))``; its disturbance seed
is the first word of ``SeedSequence(seed, spawn_key=(i, 1))``. A draw that fails scenario
validation in any cell (a drag outside S, a start inside an obstacle) is redrawn with the next
attempt and the redraws are counted in the run's record.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from mj_transport.campaign.spec import CampaignSpec
from mj_transport.errors import ScenarioError
from mj_transport.scenario import Scenario, parse_scenario, scenario_keys, segment_clearance

__all__ = [
    "MAX_REDRAWS",
    "Draw",
    "IndependentSource",
    "ScenarioSource",
    "check_draw",
    "make_draw",
    "run_seed",
    "unit_dimensions",
]

MAX_REDRAWS = 1000
SEED_KEY = "plant.seed"


@dataclass(frozen=True)
class Draw:
    """One run's draw, shared by every grid cell.

    Attributes:
        run: run number (0, 1, ...); the record index of cell c is ``run * n_cells + c``.
        seed: the seed of the run's random disturbances (``plant.seed`` where the scenario has it).
        u: the unit-cube point per sampled key (and ``"obstacles"``), see :mod:`.distributions`.
        values: the sampled value per dotted key.
        obstacles: the drawn sphere field as ``[[obstacles]]`` tables, or None for the base's;
            an ``on_line`` sphere is given by its fraction of the way (``line_fraction``), which
            each cell's scenario centres on its own start-goal line.
        redraws: draws rejected before this one (invalid scenarios).
        rejections: the reason of each rejected draw (its first line).
    """

    run: int
    seed: int
    u: dict[str, list[float]]
    values: dict[str, Any]
    obstacles: list[dict[str, Any]] | None = None
    redraws: int = 0
    rejections: tuple[str, ...] = field(default=(), compare=False)


class ScenarioSource(Protocol):
    """Proposes the next runs from the results so far."""

    def ask(self, n: int) -> list[Draw]:
        """The next ``n`` draws (fewer when the source is exhausted)."""
        ...

    def tell(self, records: Sequence[Mapping[str, Any]]) -> None:
        """The finished records (``runs.jsonl`` rows, any order, any cell)."""
        ...


def unit_dimensions(spec: CampaignSpec) -> list[tuple[str, int]]:
    """``(name, dimensions)`` of the unit cube a draw lives in: each sampled key, then the field."""
    dims = [(d.key, d.dim) for d in spec.sample]
    if spec.obstacles is not None:
        dims.append(("obstacles", spec.obstacles.dim))
    return dims


class _RadiusCache:
    """The plant's collision radius, built once per plant geometry: the kind, its own options (a
    quadrotor's arm length and hook offset move its rotors) and the rod's length and masses; not
    the drag, disturbances, obstacles or controller, which do not change the plant's shape."""

    def __init__(self) -> None:
        self._by_geometry: dict[str, float] = {}

    def __call__(self, scenario: Scenario) -> tuple[tuple[float, float], float]:
        t = scenario.transport
        key = repr((scenario.plant.kind, scenario.plant.options, t.rod_length, t.rod_mass, t.drone_mass))
        if key not in self._by_geometry:
            from mj_transport.plants import make_plant

            plant = make_plant(scenario)
            try:
                self._by_geometry[key] = float(plant.collision_radius)
            finally:
                plant.close()
        return scenario.believed_masses(), self._by_geometry[key]


_radius = _RadiusCache()  # a memo of a function of the geometry key: shared by the campaigns of a process


def check_draw(spec: CampaignSpec, values: Mapping[str, Any], obstacles: list[dict[str, Any]] | None) -> None:
    """Raises ScenarioError unless the draw gives a valid scenario in every grid cell.

    Valid means: the scenario parser accepts it, the rod at start and goal is clear of every
    obstacle inflated by the plant's collision radius and the ACBF margin (what the loop checks),
    and, for a drawn field, by ``keep_clear`` more.
    """
    for cell in spec.cells:
        scenario = parse_scenario(spec.scenario_raw(cell, values, obstacles), spec.base_source)
        masses, radius = _radius(scenario)
        scenario.controller_config(masses, radius)
        if obstacles is not None and spec.obstacles is not None:
            inflate = radius + scenario.controller.acbf.margin + spec.obstacles.keep_clear
            for label in ("start", "goal"):
                p = np.asarray(getattr(scenario.transport, label), dtype=float)
                for i, o in enumerate(scenario.obstacles):
                    if segment_clearance(p[0], p[1], o.center, o.radius + inflate) <= 0.0:
                        raise ScenarioError(
                            "obstacles",
                            f"sphere {i} at {list(o.center)}",
                            f"within keep_clear ({spec.obstacles.keep_clear} m) of the rod at its {label}",
                        )


def make_draw(spec: CampaignSpec, run: int, u: Mapping[str, Sequence[float]], seed_key: bool | None = None) -> Draw:
    """The draw at the unit-cube point ``u`` (one list per name of :func:`unit_dimensions`).

    What a search proposes goes through here: the values are the distributions' ``ppf`` of
    ``u``, the disturbance seed is run ``run``'s, and the draw is checked like any other.

    Args:
        spec: the campaign.
        run: the run number the draw gets.
        u: coordinates in [0, 1) per sampled key (and ``"obstacles"``).
        seed_key: set ``plant.seed`` to the run's seed (None: when the campaign does not fix it).

    Raises:
        ScenarioError: the draw is not a valid scenario in some cell.
    """
    if seed_key is None:
        chosen = {*spec.fixed, *(k for k, _ in spec.grid), *(d.key for d in spec.sample)}
        seed_key = SEED_KEY in scenario_keys() and SEED_KEY not in chosen
    values: dict[str, Any] = {d.key: d.ppf(u[d.key]) for d in spec.sample}
    obstacles = spec.obstacles.ppf(u["obstacles"]) if spec.obstacles is not None else None
    seed = run_seed(spec, run)
    if seed_key:
        values[SEED_KEY] = seed
    check_draw(spec, values, obstacles)
    return Draw(run, seed, {k: [float(c) for c in v] for k, v in u.items()}, values, obstacles)


def run_seed(spec: CampaignSpec, run: int) -> int:
    """The disturbance seed of run ``run``."""
    return int(np.random.SeedSequence(spec.seed, spawn_key=(run, 1)).generate_state(1, np.uint32)[0])


class IndependentSource:
    """Independent draws from the campaign's distributions, run after run.

    Args:
        spec: the campaign.
        start: the first run number :meth:`ask` hands out.
        stop: one past the last, or None for no end.
    """

    def __init__(self, spec: CampaignSpec, start: int = 0, stop: int | None = None) -> None:
        self.spec = spec
        self.next_run = start
        self.stop = stop
        chosen = {*spec.fixed, *(k for k, _ in spec.grid), *(d.key for d in spec.sample)}
        # The campaign sets the disturbance seed unless its file fixes, grids or samples it.
        self._seed_key = SEED_KEY in scenario_keys() and SEED_KEY not in chosen
        self._failed: tuple[int, ScenarioError] | None = None  # the run that could not be drawn

    def draw(self, run: int) -> Draw:
        """Run ``run``'s draw (the same every time).

        Raises:
            ScenarioError: :data:`MAX_REDRAWS` draws in a row were invalid (the spec cannot be met).
        """
        spec = self.spec
        dims = unit_dimensions(spec)
        rejections: list[str] = []
        for attempt in range(MAX_REDRAWS):
            rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(run, 0, attempt)))
            u = {name: [float(v) for v in rng.random(dim)] for name, dim in dims}
            try:
                draw = make_draw(spec, run, u, seed_key=self._seed_key)
            except ScenarioError as exc:
                rejections.append(str(exc).splitlines()[0])
                continue
            return Draw(draw.run, draw.seed, draw.u, draw.values, draw.obstacles, attempt, tuple(rejections))
        drawn = " and ".join(
            name for name, present in (("sample", spec.sample), ("obstacles", spec.obstacles)) if present
        )
        raise ScenarioError(
            drawn or "sample",
            f"{MAX_REDRAWS} draws of run {run}",
            f"every draw gave an invalid scenario, so {'no run can' if run == 0 else f'run {run} cannot'} be made; "
            f"the last draw failed on {rejections[-1]}",
        )

    def ask(self, n: int) -> list[Draw]:
        """The next ``n`` runs' draws, or those before the first run that cannot be drawn.

        Raises:
            ScenarioError: the next run cannot be drawn (see :meth:`draw`); a run before it in
                the same call is handed out first, and the error comes on the next call, so the
                runs that can be made do not depend on how many are asked at a time.
        """
        if self._failed is not None and self._failed[0] == self.next_run:
            raise self._failed[1]
        end = self.next_run + n if self.stop is None else min(self.next_run + n, self.stop)
        out = []
        for r in range(self.next_run, end):
            try:
                out.append(self.draw(r))
            except ScenarioError as exc:
                if not out:
                    raise
                self._failed = (r, exc)  # not drawn again: 1000 invalid draws take a while
                self.next_run = r
                return out
        self.next_run = max(self.next_run, end)
        return out

    def tell(self, records: Sequence[Mapping[str, Any]]) -> None:
        """Independent draws learn nothing from results."""
