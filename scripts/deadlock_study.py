"""Deadlock study (issue 12): random dense sphere fields, both deadlock policies, MuJoCo.

Each field is drawn from a seeded generator: 6-12 spheres (radius 0.4-1.2 m), ``--on-line`` of
them centred on the straight line between the start and goal midpoints of ``paper`` (at a
uniform fraction 0.25-0.75 of the way), the rest uniform in [-3, 3]^3 m. A field that comes
within the inflated radius (collision radius + ACBF margin) + ``--keep-clear`` of the rod at its
start or goal is redrawn, and the redraws are counted. Every field is flown with every
``--u-max`` and every ``--policy`` on the same draw (paired), through
:func:`mj_transport.experiment.simulate`, in a pool of ``--workers`` processes.

Whether a path exists is decided by the escape planner's own test (a grid route for the rod's
midpoint keeping L/2 + escape_clearance off every inflated sphere, see
:mod:`controllers.escape`): a sufficient condition, so "no path" fields may still be passable
with the rod turned along a gap.

Usage::

    PYTHONPATH=. MUJOCO_GL=egl python scripts/deadlock_study.py --fields 70 --out renders/deadlock_study

writes ``runs.jsonl`` (one line per run) and ``summary.md`` (rates with 95 % Wilson intervals).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from collections.abc import Iterable
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from controllers.escape import EscapeParams, EscapePlanner  # noqa: E402
from mj_transport.experiment import Run, simulate  # noqa: E402
from mj_transport.plants import make_plant  # noqa: E402
from mj_transport.scenario import Scenario, parse_scenario, read_scenario_toml, segment_clearance  # noqa: E402

REGION = ((-3.0, -3.0, -3.0), (3.0, 3.0, 3.0))  # [m]
RADIUS = (0.4, 1.2)  # [m]
COUNT = (6, 12)
LINE_FRACTION = (0.25, 0.75)
MAX_REDRAWS = 1000


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k / n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def base_raw() -> dict[str, Any]:
    raw, _ = read_scenario_toml("paper")
    raw["plant"]["kind"] = "mujoco"
    return raw


def scenario_for(obstacles: list[dict[str, Any]], u_max: float, policy: str) -> Scenario:
    raw = base_raw()
    raw["obstacles"] = obstacles
    raw["controller"]["u_max"] = u_max
    raw["controller"].setdefault("deadlock", {})["policy"] = policy
    return parse_scenario(raw, "deadlock_study")


_RADIUS: list[float] = []


def collision_radius() -> float:
    """The MuJoCo transport's collision radius [m] (read once from the model)."""
    if not _RADIUS:
        plant = make_plant(parse_scenario(base_raw(), "deadlock_study"))
        _RADIUS.append(plant.collision_radius)
        plant.close()
    return _RADIUS[0]


def draw_field(
    seed: int, index: int, on_line: int, keep_clear: float, family: str = "line"
) -> tuple[list[dict[str, Any]], int]:
    """Field ``index`` and the number of invalid draws before it.

    ``line``: 6-12 spheres, ``on_line`` of them centred on the straight line. ``pocket``: a
    concave pocket facing the start on the straight line (three spheres of radius r about the
    line, overlapping once inflated, and one on the line behind them), plus 2-8 spheres
    uniform in the region (6-12 in all).
    """
    raw = base_raw()
    start = np.asarray(raw["transport"]["start"], dtype=float)
    goal = np.asarray(raw["transport"]["goal"], dtype=float)
    a, b = start.mean(axis=0), goal.mean(axis=0)
    grow = collision_radius() + float(raw["controller"].get("acbf", {}).get("margin", 0.05))
    inflate = grow + keep_clear
    lo, hi = np.asarray(REGION[0]), np.asarray(REGION[1])
    axis = (b - a) / np.linalg.norm(b - a)
    e1 = np.array([1.0, 0.0, 0.0]) - axis[0] * axis
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    for attempt in range(MAX_REDRAWS):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, attempt)))
        n = int(rng.integers(COUNT[0], COUNT[1] + 1))
        obstacles = []
        if family == "pocket":
            r = float(rng.uniform(0.8, 1.1))
            ring = r + grow + float(rng.uniform(-0.1, 0.15))
            phase = float(rng.uniform(0.0, 2.0 * np.pi))
            c0 = a + float(rng.uniform(0.35, 0.65)) * (b - a)
            for j in range(3):
                ph = phase + 2.0 * np.pi * j / 3.0
                obstacles.append(
                    {"center": [float(v) for v in c0 + ring * (np.cos(ph) * e1 + np.sin(ph) * e2)], "radius": r}
                )
            back = c0 + float(rng.uniform(0.6, 1.0)) * axis
            obstacles.append({"center": [float(v) for v in back], "radius": r})
        for j in range(len(obstacles), n):
            r = float(rng.uniform(*RADIUS))
            if family == "line" and j < on_line:
                c = a + float(rng.uniform(*LINE_FRACTION)) * (b - a)
            else:
                c = lo + rng.random(3) * (hi - lo)
            obstacles.append({"center": [float(v) for v in c], "radius": r})
        ok = all(
            segment_clearance(p[0], p[1], np.asarray(o["center"]), o["radius"] + inflate) > 0.0
            for p in (start, goal)
            for o in obstacles
        )
        if ok:
            return obstacles, attempt
    raise RuntimeError(f"field {index}: {MAX_REDRAWS} invalid draws")


def path_exists(s: Scenario) -> bool:
    """The escape planner finds a midpoint route from start to goal (see the module docstring)."""
    cfg = s.controller_config(s.believed_masses(), collision_radius())
    start = np.asarray(s.transport.start, dtype=float).mean(axis=0)
    goal = np.asarray(s.transport.goal, dtype=float).mean(axis=0)
    p = s.controller.deadlock
    params = EscapeParams(cell=p.escape_cell, clearance=p.escape_clearance, lookahead=p.escape_lookahead)
    planner = EscapePlanner(
        params, np.asarray(cfg.obstacle_centers), np.asarray(cfg.obstacle_radii), cfg.rod_length, goal, start
    )
    return planner.plan(start) is not None


def outcome(m: dict[str, Any]) -> str:
    """contact, clearance, deadlock, no_arrival or ok (first match)."""
    if m.get("contacts", 0) > 0:
        return "contact"
    geo = m.get("geometric_clearance") or m.get("min_clearance") or []
    if geo and min(geo) < 0.0:
        return "clearance"
    if m.get("arrival_time") is None:
        return "deadlock" if m.get("deadlocked") else "no_arrival"
    return "ok"


def one(job: tuple[int, int, list[dict[str, Any]], float, str, bool, str | None]) -> dict[str, Any]:
    index, redraws, obstacles, u_max, policy, exists, save = job
    s = scenario_for(obstacles, u_max, policy)
    run: Run = simulate(s)
    m = run.metrics
    if save:
        run.save(save)
    return {
        "field": index,
        "redraws": redraws,
        "spheres": len(obstacles),
        "u_max": u_max,
        "policy": policy,
        "path_exists": exists,
        "outcome": outcome(m),
        "arrival_time": m["arrival_time"],
        "deadlocked": m.get("deadlocked"),
        "deadlock_time": m.get("deadlock_time"),
        "perturbations": m.get("deadlock_perturbations"),
        "escapes": m.get("deadlock_escapes"),
        "contacts": m.get("contacts"),
        "geometric_clearance": min(m.get("geometric_clearance") or [math.inf]),
        "final_goal_error": max(m["final_goal_error"]),
        "wall_time": m["wall_time"],
    }


def _rate(rows: list[dict[str, Any]], pred: Any) -> str:
    n = len(rows)
    k = sum(1 for r in rows if pred(r))
    lo, hi = wilson(k, n)
    return f"{k}/{n} = {100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]" if n else "-"


def summary(rows: list[dict[str, Any]], fields: int, redraws: int) -> str:
    out = [
        f"{fields} fields ({redraws} invalid draws redrawn), {len(rows)} runs; rates with 95 % Wilson intervals.",
        "",
        "| policy | subset | runs | arrival | deadlock | contact | median arrival [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    policies = sorted({r["policy"] for r in rows}, key=lambda p: ("perturb", "escape").index(p))
    subsets: list[tuple[str, Any]] = [("all", lambda r: True), ("path exists", lambda r: r["path_exists"])]
    subsets += [(f"u_max = {u:g}", lambda r, u=u: r["u_max"] == u) for u in sorted({r["u_max"] for r in rows})]
    subsets += [
        ("6-8 spheres", lambda r: r["spheres"] <= 8),
        ("9-12 spheres", lambda r: r["spheres"] >= 9),
    ]
    subsets += [
        (f"u_max = {u:g}, {lab}", lambda r, u=u, f=f: r["u_max"] == u and f(r))
        for u in sorted({r["u_max"] for r in rows})
        for lab, f in (("6-8", lambda r: r["spheres"] <= 8), ("9-12", lambda r: r["spheres"] >= 9))
    ]
    for pol in policies:
        for name, f in subsets:
            sel = [r for r in rows if r["policy"] == pol and f(r)]
            arr = [r["arrival_time"] for r in sel if r["arrival_time"] is not None]
            med = f"{float(np.median(arr)):.2f}" if arr else "-"
            out.append(
                f"| {pol} | {name} | {len(sel)} | {_rate(sel, lambda r: r['outcome'] == 'ok')} | "
                f"{_rate(sel, lambda r: r['outcome'] == 'deadlock')} | "
                f"{_rate(sel, lambda r: r['outcome'] == 'contact')} | {med} |"
            )
    pert = {(r["field"], r["u_max"]): r for r in rows if r["policy"] == "perturb"}
    stuck = [r for r in rows if r["policy"] == "perturb" and r["outcome"] == "deadlock"]
    if stuck:
        per = [r["perturbations"] for r in stuck]
        out += ["", f"perturb deadlocks: {len(stuck)}, perturbations per stuck run {min(per)}-{max(per)}."]
    freed = [
        r
        for r in rows
        if r["policy"] == "escape"
        and r["outcome"] == "ok"
        and pert.get((r["field"], r["u_max"]), {}).get("outcome") == "deadlock"
    ]
    out.append(f"runs perturb leaves deadlocked and escape brings home: {len(freed)}")
    escaped = [r for r in rows if r["policy"] == "perturb" and (r["perturbations"] or 0) > 0]
    if escaped:
        out.append(
            f"perturb runs with at least one perturbation: {len(escaped)}, of which arrived "
            f"{sum(1 for r in escaped if r['outcome'] == 'ok')}"
        )
    return "\n".join(out) + "\n"


def jobs(args: argparse.Namespace) -> Iterable[tuple[int, int, list[dict[str, Any]], float, str, bool, str | None]]:
    for i in range(args.first, args.first + args.fields):
        obstacles, redraws = draw_field(args.seed, i, args.on_line, args.keep_clear, args.family)
        exists = path_exists(scenario_for(obstacles, 20.0, "escape"))
        for u in args.u_max:
            for pol in args.policy:
                yield (i, redraws, obstacles, u, pol, exists, None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=70)
    ap.add_argument("--first", type=int, default=0, help="index of the first field")
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--on-line", type=int, default=2, help="spheres on the straight line (family line)")
    ap.add_argument("--family", choices=["line", "pocket"], default="line")
    ap.add_argument("--summarize", action="store_true", help="only summarise OUT/runs.jsonl")
    ap.add_argument("--keep-clear", type=float, default=0.3, help="[m] beyond the inflated radius")
    ap.add_argument("--u-max", type=float, nargs="+", default=[3.0, 6.0, 20.0])
    ap.add_argument("--policy", nargs="+", default=["perturb", "escape"], choices=["perturb", "escape"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("renders/deadlock_study"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    if args.summarize:
        rows = [json.loads(line) for line in (args.out / "runs.jsonl").read_text().splitlines()]
        # Only complete fields (every u_max and policy flown).
        per = {}
        for r in rows:
            per.setdefault(r["field"], []).append(r)
        full = max(len(v) for v in per.values())
        rows = [r for v in per.values() if len(v) == full for r in v]
        args.fields = len({r["field"] for r in rows})
    else:
        all_jobs = list(jobs(args))
        with get_context("spawn").Pool(args.workers) as pool, (args.out / "runs.jsonl").open("w") as fh:
            for rec in pool.imap_unordered(one, all_jobs):
                rows.append(rec)
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
    rows.sort(key=lambda r: (r["field"], r["u_max"], r["policy"]))
    redraws = sum({r["field"]: r["redraws"] for r in rows}.values())
    text = f"family {args.family}, seed {args.seed}: " + summary(rows, args.fields, redraws)
    (args.out / "summary.md").write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
