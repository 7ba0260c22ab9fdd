"""Points of the cube as campaign runs: the objective every falsification method calls.

:func:`space_of` reads a campaign's unit cube (:func:`~mj_transport.campaign.source.unit_dimensions`)
with a kind per coordinate. :class:`CampaignEvaluator` turns a batch of points into draws
(:func:`~mj_transport.campaign.source.make_draw`: the distributions' ppf, the run's disturbance
seed, the scenario checks), runs every draw's grid cells as campaign jobs on a campaign backend
(local pool or Ray), appends each record to ``runs.jsonl`` as it finishes, keeps the failing
runs' files like a campaign, and returns one score per point, told in the order asked.

The score of a run is its robustness: ``h`` the least barrier value over the run (``min_h``,
negative when the transport entered an inflated obstacle), ``clearance`` the least clearance
[m] (MuJoCo's geometric one where there is one, else the segment's). A draw's score is the least
over its grid cells. A run that diverged scores ``-inf`` (a failure); one that raised or timed
out ``+inf`` (no verdict); an invalid point None (no run, no cost).

The folder is a campaign's: ``mj-transport campaign SPEC --out DIR --only I`` replays record I.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mj_transport.campaign.backends import Backend, make_backend
from mj_transport.campaign.outputs import RunsFile, write_files, write_results_csv
from mj_transport.campaign.runner import jobs_for
from mj_transport.campaign.source import SEED_KEY, Draw, make_draw, unit_dimensions
from mj_transport.campaign.spec import CampaignSpec
from mj_transport.campaign.stats import summarize
from mj_transport.campaign.worker import RunWarnings
from mj_transport.errors import ScenarioError
from mj_transport.falsify.choices import SCORES
from mj_transport.falsify.space import Dim, Space
from mj_transport.io import json_safe

__all__ = ["CampaignEvaluator", "record_score", "space_of"]


def space_of(spec: CampaignSpec) -> Space:
    """The campaign's cube with a kind per coordinate.

    Raises:
        ScenarioError: the campaign samples nothing (no ``[sample]`` and no ``[obstacles]``).
    """
    kinds = {d.key: d.kind for d in spec.sample}
    dims: list[Dim] = []
    for name, n in unit_dimensions(spec):
        if name == "obstacles":
            assert spec.obstacles is not None
            span = spec.obstacles.count_max - spec.obstacles.count_min + 1
            dims += [Dim(name, "choice", span)] + [Dim(name, "uniform")] * (n - 1)
        elif kinds[name] == "choice":
            choices = next(d.choices for d in spec.sample if d.key == name)
            dims.append(Dim(name, "choice", len(choices)))
        else:
            dims += [Dim(name, "normal" if kinds[name] == "normal" else "uniform")] * n
    if not dims:
        raise ScenarioError(
            "sample",
            spec.raw.get("sample"),
            "nothing to search: falsify needs a [sample] table or an [obstacles] field",
        )
    return Space(tuple(dims))


def record_score(rec: Mapping[str, Any], score: str) -> float:
    """The robustness of one record (see the module docstring)."""
    value = rec.get(SCORES[score])
    if value is not None:
        return float(value)
    return -math.inf if rec.get("outcome") == "diverged" else math.inf


class CampaignEvaluator:
    """Runs points of the cube as campaign runs into one campaign folder.

    Args:
        spec: the campaign.
        out: the folder (``runs.jsonl``, ``failures/<index>/``, ``logs/<index>/``).
        score: ``"h"`` or ``"clearance"``.
        backend: ``"local"`` or ``"ray"``.
        workers: processes (or a local Ray cluster's CPUs).
        address: Ray cluster address.
        run_timeout: per-run limit [s].
        keep_logs: recordings kept, as for a campaign.
        shared: run on this backend instead of starting one (it is not closed here).
        controller: ``"module:attribute"`` of a controller factory ``(config, x0, dt)`` that
            flies every run instead of the paper's stack (importable by the workers; its
            records and failures name it), or None.
        warned: logs each warning of the runs once (shared by evaluators of one search), or
            None for its own.
    """

    def __init__(
        self,
        spec: CampaignSpec,
        out: Path,
        score: str = "h",
        backend: str = "local",
        workers: int = 1,
        address: str | None = None,
        run_timeout: float | None = None,
        keep_logs: str = "failures",
        shared: Backend | None = None,
        controller: str | None = None,
        warned: RunWarnings | None = None,
    ) -> None:
        if score not in SCORES:
            raise ScenarioError("--score", score, f"expected one of {', '.join(SCORES)}")
        self.spec = spec
        self.space = space_of(spec)
        self.out = out
        self.score = score
        self.run_timeout = run_timeout
        self.keep_logs = keep_logs
        self.controller = controller
        if (out / "runs.jsonl").exists():
            raise ScenarioError("--out", str(out), "holds runs already; choose another --out")
        self._runs = RunsFile(out / "runs.jsonl")
        self._own = shared is None
        self.backend: Backend = shared if shared is not None else make_backend(backend, workers, address)
        self.next_run = 0
        self.records: list[dict[str, Any]] = []
        self.draws: list[Draw] = []
        self.invalid = 0
        self.closed = False
        self.warned = warned if warned is not None else RunWarnings()

    def draw(self, u: np.ndarray, seed: int | None = None) -> Draw | None:
        """The draw at ``u`` with the next run number, or None when it is not a valid scenario.

        Args:
            u: the point.
            seed: the disturbance seed to keep (shrinking keeps the failure's); None: the run's own.
        """
        try:
            d = make_draw(self.spec, self.next_run, self.space.split(u))
        except ScenarioError:
            self.invalid += 1
            return None
        if seed is not None:
            values = dict(d.values)
            if SEED_KEY in values:
                values[SEED_KEY] = seed
            d = dataclasses.replace(d, seed=seed, values=values)
        self.next_run += 1
        return d

    def run_draws(self, draws: Sequence[Draw], keep: str | None = None) -> list[float]:
        """Runs the draws (every grid cell), returns each draw's least score over its cells."""
        keep = keep or self.keep_logs
        jobs = [j for d in draws for j in jobs_for(self.spec, d, None, self.run_timeout, keep, self.controller)]
        by_run: dict[int, float] = {d.run: math.inf for d in draws}
        for rec in self.backend.run(jobs):
            self.warned.take(rec)
            files = rec.pop("files", None)
            if files:
                folder = "failures" if rec["outcome"] in self.spec.failures else "logs"
                write_files(self.out / folder / str(rec["index"]), files)
            rec["score"] = record_score(rec, self.score)
            self._runs.append(rec)
            self.records.append(rec)
            by_run[rec["run"]] = min(by_run[rec["run"]], rec["score"])
        self.draws += list(draws)
        return [by_run[d.run] for d in draws]

    def __call__(self, U: np.ndarray) -> list[float | None]:
        """One score per row of ``U`` (None where the point is not a valid scenario)."""
        draws = [self.draw(u) for u in np.atleast_2d(U)]
        scores = iter(self.run_draws([d for d in draws if d is not None]))
        return [None if d is None else next(scores) for d in draws]

    @staticmethod
    def with_obstacles(draw: Draw, obstacles: list[dict[str, Any]]) -> Draw:
        """The same draw with another obstacle list."""
        return dataclasses.replace(draw, obstacles=obstacles)

    def obstacles_of(self, draw: Draw) -> list[dict[str, Any]]:
        """The obstacles a draw runs with (its field's, or the base scenario's)."""
        if draw.obstacles is not None:
            return [dict(o) for o in draw.obstacles]
        raw = self.spec.scenario_raw({}, draw.values, None)
        return [dict(o) for o in raw.get("obstacles", [])]

    def close(self) -> None:
        """Writes ``results.csv`` and ``summary.json`` of the folder; stops the backend it started."""
        import json

        if self.closed:
            return
        self.closed = True
        self._runs.close()
        if self._own:
            self.backend.close()
        self.records.sort(key=lambda r: r["index"])
        write_results_csv(self.records, self.out / "results.csv")
        summary = summarize(self.records, self.spec.cells, self.spec.failures)
        (self.out / "summary.json").write_text(json.dumps(json_safe(summary), indent=2, default=str, allow_nan=False))
