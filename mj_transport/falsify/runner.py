"""``mj-transport falsify``: search a campaign's space toward failure, then report and replay.

:func:`run_falsify` is the Python API the command line calls. Every evaluation is a campaign run
(:class:`~mj_transport.falsify.evaluate.CampaignEvaluator`), so each part of the output folder
is a campaign folder (``runs.jsonl``, ``results.csv``, ``summary.json``, ``failures/<index>/``)
and ``mj-transport campaign SPEC --out DIR --only I`` replays record I of it:

* ``OUT/``: the method's evaluations; ``OUT/only/<index>/`` the least robust ones re-run with
  their recordings (each checked to give the same record), ``OUT/worst.mp4`` the worst;
* ``OUT/random/``: random sampling at the same budget; ``progress.csv`` and ``progress.png``: the
  least score against evaluations for both, ``falsify.json`` the evaluations to the first failure;
* ``OUT/shrink/``: the worst failure reduced (obstacles never close dropped, each sampled value
  pulled toward its nominal value while the run still fails); both versions kept;
* ``OUT/estimate/`` and ``OUT/monte_carlo/`` with ``--estimate``; ``OUT/map/`` with ``--map``.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mj_transport.campaign.backends import Backend, make_backend
from mj_transport.campaign.distributions import Distribution
from mj_transport.campaign.runner import check_controller, check_run_limits
from mj_transport.campaign.spec import CampaignSpec, get_dotted, load_spec
from mj_transport.campaign.worker import RunWarnings
from mj_transport.errors import ScenarioError
from mj_transport.falsify.boundary import FailureMap, centres, failure_map
from mj_transport.falsify.choices import METHODS, SCORES
from mj_transport.falsify.estimate import ISEstimate, MCEstimate, estimate_failure, mc_from_counts
from mj_transport.falsify.evaluate import CampaignEvaluator, space_of
from mj_transport.falsify.methods import Z_RANGE, RandomSearch, make_method
from mj_transport.falsify.search import SearchTrace, run_search
from mj_transport.falsify.shrink import Move, shrink
from mj_transport.falsify.space import Space
from mj_transport.io import json_safe, output_folder

__all__ = ["FalsifyOptions", "FalsifyResult", "nominal_point", "run_falsify"]

log = logging.getLogger(__name__)

MAP_Z = Z_RANGE  # a normal key's map axis spans the search's standard deviations either side
NEAR_M = 1.0  # [m] an obstacle whose clearance never fell below this is "never close"


@dataclass
class FalsifyOptions:
    """How to falsify (the command line's options).

    Attributes:
        method: one of :data:`~mj_transport.falsify.methods.METHODS`.
        budget: evaluations (draws; each runs every grid cell).
        score: ``"h"`` (least barrier value) or ``"clearance"`` (least clearance [m]).
        workers: processes (None: the cores).
        backend: ``"local"`` or ``"ray"``.
        address: Ray cluster address.
        out: output folder (None: ``renders/falsify/<name>``).
        seed: the search's seed (the same seed, the same search).
        batch: evaluations run in parallel per step (None: the workers).
        baseline: also run random sampling at the same budget.
        worst: least robust evaluations re-run with their recordings.
        video: render the worst to ``worst.mp4``.
        shrink: reduce the worst failure.
        estimate: the cross-entropy importance-sampling estimate, beside Monte Carlo of equal cost.
        estimate_level, estimate_final: draws per cross-entropy level, and of the final stage.
        map: two sampled scalar keys to map.
        map_size: cells per axis; map_reps: draws per cell.
        run_timeout: per-run time limit [s].
        until_failure: stop the search (and the random baseline) after the batch with its first
            failure: evaluations to the first failure for less than the budget.
        controller: ``"module:attribute"`` of a controller factory ``(config, x0, dt)`` that flies
            every evaluation (search, baseline, replays, shrinking, estimate, map) instead of the
            paper's stack; importable by the workers. Each record names it (``controller``), each
            failure's ``scenario.toml`` heads itself with the ``--controller`` to give, and a
            replay (``campaign --only``) of the folder must give it. None: the paper's stack.
        progress: called as ``progress(stage, done, total)``.
    """

    method: str = "cem"
    budget: int = 100
    score: str = "h"
    workers: int | None = None
    backend: str = "local"
    address: str | None = None
    out: Path | None = None
    seed: int = 0
    batch: int | None = None
    baseline: bool = True
    worst: int = 3
    video: bool = True
    shrink: bool = True
    estimate: bool = False
    estimate_level: int = 100
    estimate_final: int = 300
    map: tuple[str, str] | None = None
    map_size: int = 8
    map_reps: int = 2
    run_timeout: float | None = None
    until_failure: bool = False
    controller: str | None = None
    progress: Callable[[str, int, int], None] | None = field(default=None, repr=False)


@dataclass
class FalsifyResult:
    """What a falsification gave (``summary`` is ``falsify.json``)."""

    out: Path
    spec: CampaignSpec
    trace: SearchTrace
    random: SearchTrace | None = None
    estimate: ISEstimate | None = None
    monte_carlo: MCEstimate | None = None
    map: FailureMap | None = None
    summary: dict[str, Any] = field(default_factory=dict)


def campaign_failures(spec: CampaignSpec, records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The runs of a stage's folder counted as the campaign counts them (its ``summary.json``'s
    ``failure``, its ``failures/`` folder): each record, one grid cell of one evaluation, whose
    outcome is one of the spec's ``failures``. The search's own ``failures`` count evaluations whose
    score is negative instead: a run may fail the spec (``no_arrival``, ``qp_failure``, ``error``,
    a clearance lost between two states) with a positive least h, and a grid makes one evaluation
    several runs.

    Returns:
        ``runs`` (records), ``failing`` (of them, outcomes in ``outcomes``) and ``outcomes`` (the
        spec's ``failures``).
    """
    failing = sum(1 for r in records if r["outcome"] in spec.failures)
    return {"runs": len(records), "failing": failing, "outcomes": list(spec.failures)}


def _check(o: FalsifyOptions, spec: CampaignSpec, space: Space) -> None:
    if o.method not in METHODS:
        raise ScenarioError("--method", o.method, f"expected one of {', '.join(METHODS)}")
    if o.score not in SCORES:
        raise ScenarioError("--score", o.score, f"expected one of {', '.join(SCORES)}")
    for name, v in (("--budget", o.budget), ("--workers", o.workers), ("--batch", o.batch)):
        if v is not None and v < 1:
            raise ScenarioError(name, v, "expected a positive integer")
    for name, v, least in (("--seed", o.seed, 0), ("--worst", o.worst, 0), ("--map-size", o.map_size, 2),
                           ("--map-reps", o.map_reps, 1)):  # fmt: skip
        if v < least:
            raise ScenarioError(name, v, f"expected an integer >= {least}")
    if o.estimate:
        if o.estimate_level < 2:
            raise ScenarioError("--estimate-level", o.estimate_level, "expected at least 2 draws per level")
        if o.estimate_final < 2:
            raise ScenarioError("--estimate-final", o.estimate_final, "expected at least 2 draws")
    check_run_limits(o.run_timeout, o.backend, o.address)
    if o.controller is not None:
        check_controller(o.controller)
    if o.map is not None:
        scalar = [d.key for d in spec.sample if d.dim == 1 and d.kind != "choice"]
        for key in o.map:
            if key not in scalar:
                raise ScenarioError(
                    "--map", key, f"expected two sampled scalar keys of the campaign: {', '.join(scalar)}"
                )
        if o.map[0] == o.map[1]:
            raise ScenarioError("--map", ",".join(o.map), "expected two different keys")


def nominal_point(spec: CampaignSpec, space: Space) -> dict[str, list[float] | None]:
    """Per sampled key, the cube coordinates of its nominal value (the base scenario's, with
    ``[set]``, where it is a number inside the distribution's support; a normal's mean
    otherwise), or None where there is none."""
    from mj_transport.scenario import parse_scenario, scenario_to_dict

    resolved = scenario_to_dict(parse_scenario(spec.probe_raw(spec.cells[0], {}), spec.base_source))
    out: dict[str, list[float] | None] = {}
    for d in spec.sample:
        out[d.key] = _cdf(d, get_dotted(resolved, d.key))
    return out


def _cdf(d: Distribution, value: Any) -> list[float] | None:
    from scipy import special

    if d.kind == "choice":
        return [(d.choices.index(value) + 0.5) / len(d.choices)] if value in d.choices else None
    n = d.dim
    vals = value if isinstance(value, list) else [value] * n
    if len(vals) != n or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
        vals = [None] * n
    u: list[float] = []
    for i, v in enumerate(vals):
        a, b = d.a[i], d.b[i]
        if d.kind == "normal":
            u.append(float(special.ndtr((v - a) / b)) if v is not None and b > 0 else 0.5)
            continue
        if v is None or not a <= v <= b or a == b:
            return None
        u.append((v - a) / (b - a) if d.kind == "uniform" else math.log(v / a) / math.log(b / a))
    return [min(max(x, 0.0), 1.0) for x in u]  # ppf(1) is the upper end exactly


MAP_Z_PROBES = 241  # z values tried for the valid stretch of a normal key's map axis


def _map_axis(spec: CampaignSpec, space: Space, key: str, n: int) -> np.ndarray:
    """A map axis on the cube: equal slices, or for a normal key points even in z over +-MAP_Z,
    cut to the stretch of z around the mean where the key's value is valid (a position noise
    below 0 is no scenario: Monte Carlo redraws such values, and a map cell there had no run)."""
    from mj_transport.campaign.source import check_draw

    col = space.columns(key)[0]
    if space.dims[col].kind != "normal":
        return centres(n)
    from scipy import special

    dist = {d.key: d for d in spec.sample}[key]
    z = np.linspace(-MAP_Z, MAP_Z, MAP_Z_PROBES)

    def valid(zi: float) -> bool:
        try:
            check_draw(spec, {key: float(dist.ppf([float(special.ndtr(zi))]))}, None)
        except ScenarioError:
            return False
        return True

    ok = np.array([valid(float(zi)) for zi in z])
    mid = MAP_Z_PROBES // 2  # z = 0: the mean
    if not ok[mid]:
        return np.asarray(special.ndtr(np.linspace(-MAP_Z, MAP_Z, n)))  # no valid mean: the cells say so
    lo, hi = mid, mid
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < MAP_Z_PROBES - 1 and ok[hi + 1]:
        hi += 1
    return np.asarray(special.ndtr(np.linspace(z[lo], z[hi], n)))


def _map_edges(space: Space, key: str, axis: np.ndarray) -> np.ndarray:
    """The cube coordinates of the map cells' edges along a key's axis (``n + 1`` for the ``n``
    points of :func:`_map_axis`), so that the cells cover exactly the sampled range.

    Equal slices: the slices' ends ``i / n``, ``i = 0..n``, whose first and last are the
    distribution's bounds (``ppf(0)`` and ``ppf(1)``). A normal key (points even in z,
    ``z_0 .. z_{n-1}``): the midpoints ``(z_k + z_{k+1}) / 2`` and the end points themselves,
    ``Phi(z_0)`` and ``Phi(z_{n-1})``, the stretch that was sampled, so the two end cells are
    half cells with their point on the bound.
    """
    col = space.columns(key)[0]
    if space.dims[col].kind != "normal":
        return np.linspace(0.0, 1.0, len(axis) + 1)
    from scipy import special

    z = special.ndtri(np.asarray(axis, dtype=float))
    inner = special.ndtr(0.5 * (z[1:] + z[:-1]))
    return np.concatenate([[axis[0]], inner, [axis[-1]]])


def _curves_csv(path: Path, traces: Mapping[str, SearchTrace]) -> None:
    n = max(len(t.scores) for t in traces.values())
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["evaluation", *(f"{k}_score" for k in traces), *(f"{k}_least" for k in traces)])
        for i in range(n):
            row: list[Any] = [i + 1]
            row += [repr(float(t.scores[i])) if i < len(t.scores) else "" for t in traces.values()]
            row += [repr(float(t.best_so_far[i])) if i < len(t.scores) else "" for t in traces.values()]
            w.writerow(row)


def _shrink(
    spec: CampaignSpec, space: Space, ev: CampaignEvaluator, source: CampaignEvaluator, run: int, out: Path
) -> dict[str, Any]:
    """Shrinks the failing draw ``run`` of ``source``; evaluations go to ``ev``."""
    draw = next(d for d in source.draws if d.run == run)
    u0 = space.join(draw.u)
    obstacles = source.obstacles_of(draw)
    rec = min((r for r in source.records if r["run"] == run), key=lambda r: r["score"])
    metrics_path = out / "failures" / str(rec["index"]) / "metrics.json"
    per_obstacle: list[float] = []
    if metrics_path.is_file():
        m = json.loads(metrics_path.read_text())
        per_obstacle = list(m.get("geometric_clearance") or m.get("min_clearance") or [])
    far = [j for j, c in enumerate(per_obstacle) if c > NEAR_M]
    nominal = nominal_point(spec, space)
    Point = tuple[np.ndarray, frozenset[int]]

    def drop(js: Sequence[int], name: str) -> Move[Point]:
        return Move(name, lambda p, t: (p[0], p[1] | frozenset(js)), binary=True)

    def pull(key: str, target: list[float]) -> Move[Point]:
        cols = space.columns(key)

        def apply(p: Point, t: float) -> Point:
            u = p[0].copy()
            u[cols] = u[cols] + t * (np.asarray(target) - u[cols])
            return u, p[1]

        return Move(f"pull {key} toward its nominal value", apply)

    moves: list[Move[Point]] = []
    if far:
        moves.append(drop(far, f"drop obstacles never within {NEAR_M} m: {far}"))
    moves += [drop([j], f"drop obstacle {j}") for j in range(len(obstacles)) if j not in far]
    moves += [pull(k, t) for k, t in nominal.items() if t is not None and k in space.groups]
    runs: dict[int, Point] = {}

    def fails(p: Point) -> bool:
        d = ev.draw(p[0], seed=draw.seed)
        if d is None:
            return False
        if p[1]:
            d = ev.with_obstacles(d, [o for j, o in enumerate(obstacles) if j not in p[1]])
        (s,) = ev.run_draws([d], keep="failures")
        runs[d.run] = p
        return s < 0.0

    result = shrink((u0, frozenset[int]()), moves, fails, steps=3)
    final_run = next((r for r, p in reversed(runs.items()) if p is result.point), None)
    # The run's least robust cell, as for the original (its records arrive in the order they finish).
    final = sorted(
        (r for r in ev.records if r["run"] == final_run and r.get("score") is not None),
        key=lambda r: (r["score"], r["index"]),
    )
    return {
        "original": {"folder": f"failures/{rec['index']}", "index": rec["index"], "score": rec["score"]},
        "shrunk": None
        if not final
        else {"folder": f"shrink/failures/{final[0]['index']}", "index": final[0]["index"], "score": final[0]["score"]},
        "taken": [{"move": n, "t": t} for n, t in result.taken],
        "evaluations": result.evaluations,
        "values": final[0]["values"] if final else rec["values"],
    }


def run_falsify(spec: CampaignSpec | str | Path, options: FalsifyOptions | None = None) -> FalsifyResult:
    """Searches, baselines, replays the worst, shrinks, and optionally estimates and maps.

    Raises:
        ScenarioError: bad spec or options (naming the key), a spec with nothing to sample, or
            an output folder that holds runs already.
    """
    t0 = time.perf_counter()
    o = options or FalsifyOptions()
    if not isinstance(spec, CampaignSpec):
        spec = load_spec(spec)
    space = space_of(spec)
    _check(o, spec, space)
    out = output_folder(o.out or Path("renders") / "falsify" / spec.name)
    workers = o.workers or os.cpu_count() or 1
    batch = o.batch or workers
    backend: Backend = make_backend(o.backend, workers, o.address)

    opened: list[CampaignEvaluator] = []
    warned = RunWarnings()  # a warning every run gives (a short rod) is logged once for the whole search

    def evaluator(folder: Path) -> CampaignEvaluator:
        opened.append(
            CampaignEvaluator(
                spec, folder, o.score, shared=backend, run_timeout=o.run_timeout, controller=o.controller, warned=warned
            )
        )
        return opened[-1]

    def stage(name: str, ev: CampaignEvaluator, total: int) -> Callable[[np.ndarray], list[float | None]]:
        def call(U: np.ndarray) -> list[float | None]:
            got = ev(U)
            if o.progress is not None:
                o.progress(name, len(ev.draws), total)
            return got

        return call

    summary: dict[str, Any] = {
        "spec": spec.source,
        "spec_hash": spec.hash,
        "method": o.method,
        "budget": o.budget,
        "score": o.score,
        "score_metric": SCORES[o.score],
        "seed": o.seed,
        "batch": batch,
        "dimensions": space.d,
        "controller": o.controller,
    }
    try:
        ev = evaluator(out)
        trace = run_search(
            make_method(o.method, space, o.seed, batch),
            stage(o.method, ev, o.budget),
            o.budget,
            batch,
            space.d,
            o.until_failure,
        )
        ev.close()
        result = FalsifyResult(out, spec, trace)
        summary["first_failure"] = trace.first_failure
        summary["failures"] = trace.failures
        summary["failures_counted"] = (
            f"evaluations (one draw each, flown in every grid cell) whose least {SCORES[o.score]} is negative"
        )
        summary["least_score"] = float(trace.scores.min())
        summary["evaluations"] = len(trace.scores)
        summary["campaign_failures"] = campaign_failures(spec, ev.records)
        traces = {o.method: trace}
        if o.baseline and o.method != "random":
            ev_r = evaluator(out / "random")
            result.random = run_search(
                RandomSearch(space, o.seed), stage("random", ev_r, o.budget), o.budget, batch, space.d, o.until_failure
            )
            ev_r.close()
            traces["random"] = result.random
            summary["random"] = {
                "first_failure": result.random.first_failure,
                "failures": result.random.failures,
                "least_score": float(result.random.scores.min()),
                "campaign_failures": campaign_failures(spec, ev_r.records),
            }
        _curves_csv(out / "progress.csv", traces)
        from mj_transport.falsify.plots import plot_map, plot_progress

        plot_progress(
            {k: t.best_so_far for k, t in traces.items()},
            out / "progress.png",
            o.score,
            {k: t.first_failure for k, t in traces.items()},
        )
        # The least robust runs, replayed through the campaign command's --only path.
        # (a run without a verdict, a timeout or an error, has no score to rank: left out)
        scored = [r for r in ev.records if r["score"] is not None and math.isfinite(r["score"])]
        ranked = sorted(scored, key=lambda r: (r["score"], r["index"]))[: max(o.worst, 0)]
        summary["worst"] = [
            {k: r[k] for k in ("index", "run", "cell", "score", "outcome", "values") if k in r} for r in ranked
        ]
        if ranked:
            from mj_transport.campaign.runner import CampaignOptions, run_campaign

            replay = run_campaign(
                spec,
                CampaignOptions(
                    only=tuple(r["index"] for r in ranked),
                    out=out,
                    workers=workers,
                    backend=o.backend,
                    address=o.address,
                    run_timeout=o.run_timeout,  # the same limit, or a run that timed out replays to its end
                    controller=o.controller,  # the same controller, or the replay is another experiment
                ),
            )
            same = {r["index"]: r.get("same_as_campaign") for r in replay.records}
            for w in summary["worst"]:
                w["replay"] = f"only/{w['index']}"
                w["same_on_replay"] = same.get(w["index"])
            if o.video:
                from mj_transport.experiment import Run
                from mj_transport.render import render_video

                render_video(Run.load(out / "only" / str(ranked[0]["index"])).log, out / "worst.mp4")
                summary["video"] = "worst.mp4"
        if o.shrink and trace.failures:
            worst_run = min(ev.records, key=lambda r: r["score"])["run"]
            ev_s = evaluator(out / "shrink")
            summary["shrink"] = _shrink(spec, space, ev_s, ev, worst_run, out)
            ev_s.close()
        if o.estimate:
            ev_e = evaluator(out / "estimate")
            est = estimate_failure(
                space, stage("estimate", ev_e, 0), seed=o.seed, n_level=o.estimate_level, n_final=o.estimate_final
            )
            ev_e.close()
            ev_m = evaluator(out / "monte_carlo")
            scores = np.asarray(RandomSearch(space, o.seed + 1).ask(est.cost))
            got = stage("monte carlo", ev_m, est.cost)(scores)
            ev_m.close()
            valid = [s for s in got if s is not None]
            result.estimate = est
            result.monte_carlo = mc_from_counts(sum(s < 0 for s in valid), len(valid))
            summary["estimate"] = est.as_dict()
            summary["monte_carlo"] = result.monte_carlo.as_dict()
        if o.map is not None:
            keys = o.map
            a, b = space.columns(keys[0])[0], space.columns(keys[1])[0]
            ev_map = evaluator(out / "map")
            grids = [_map_axis(spec, space, k, o.map_size) for k in keys]
            fm = failure_map(
                stage("map", ev_map, o.map_size**2 * o.map_reps),
                space.d,
                a,
                b,
                reps=o.map_reps,
                seed=o.seed,
                ua=grids[0],
                ub=grids[1],
            )
            ev_map.close()
            dist = {d.key: d for d in spec.sample}
            xs = [float(dist[keys[0]].ppf([u])) for u in fm.ua]
            ys = [float(dist[keys[1]].ppf([u])) for u in fm.ub]
            xe, ye = (
                [float(dist[k].ppf([u])) for u in _map_edges(space, k, g)] for k, g in zip(keys, grids, strict=True)
            )
            plot_map(xs, ys, fm.min_score, fm.fail_rate, keys, out / "map.png", o.score, xe, ye)
            with (out / "map.csv").open("w", newline="") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow([keys[0], keys[1], f"least_{o.score}", "failure_rate", "draws"])
                for j, y in enumerate(ys):
                    for i, x in enumerate(xs):
                        w.writerow(
                            [
                                repr(x),
                                repr(y),
                                repr(float(fm.min_score[j, i])),
                                repr(float(fm.fail_rate[j, i])),
                                o.map_reps,
                            ]
                        )
            result.map = fm
            summary["map"] = {
                "keys": list(keys),
                "png": "map.png",
                "csv": "map.csv",
                "size": o.map_size,
                "reps": o.map_reps,
            }
    except KeyboardInterrupt:
        summary["interrupted"] = True
        result = FalsifyResult(out, spec, SearchTrace(np.empty((0, space.d)), np.empty(0)))
    finally:
        for e in opened:  # an interrupted stage still leaves its results.csv
            e.close()
        backend.close()
    summary["elapsed_s"] = time.perf_counter() - t0
    (out / "falsify.json").write_text(json.dumps(json_safe(summary), indent=2, default=str, allow_nan=False))
    result.summary = summary
    return result


def options_dict(o: FalsifyOptions) -> dict[str, Any]:
    """JSON-ready options."""
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(o).items() if k != "progress"}
