"""Runs the "Beyond the paper" experiments of REPRODUCTION.md and prints their tables.

Usage: ``PYTHONPATH=. .venv/bin/python scripts/beyond_paper.py [--out renders/beyond] [--workers 2]``.

1. Wind: the paper's scenario with a constant wind along +x of 0 to 1 N, the drag of draw 0 the
   paper's (1 everywhere) and of the other draws uniform in S (seeded), with
   ``controller.estimation.disturbance`` off and on, on both plants.
2. Drag jump: the true drag jumps at t = 5 s (onto the grid's diagonal, and off it), with the
   paper's index, with forgetting, and with forgetting and re-seeding; grid and random banks.
3. The unchanged ``paper`` scenario with each option on (what the options cost there).

Each run leaves its metrics.json under the output folder; the tables are printed as Markdown.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from mj_transport.experiment import simulate
from mj_transport.scenario import load_scenario

WINDS = (0.0, 0.25, 0.5, 0.75, 1.0)  # [N] along +x
DRAWS = 4  # per wind cell: the paper's drag, then uniform samples in S
JUMPS = {"diag": [1.6] * 6, "mixed": [1.9, 0.1, 1.9, 0.1, 1.9, 0.1]}  # [N s/m] at t = 5 s
VARIANTS: dict[str, dict[str, Any]] = {
    "paper index": {},
    "forgetting 1 per s": {"controller.switching.forgetting": 1.0},
    "forgetting + reseed": {"controller.switching.forgetting": 1.0, "controller.switching.reseed": True},
    "reseed, per-axis bound": {
        "controller.switching.forgetting": 1.0,
        "controller.switching.reseed": True,
        "controller.estimation.bound": "per_axis",
    },
}
PLANTS = ("pointmass", "mujoco")
WIND_OPTIONS: dict[str, dict[str, Any]] = {
    "off": {},
    "on": {"controller.estimation.disturbance": True},
    "on+per_axis": {"controller.estimation.disturbance": True, "controller.estimation.bound": "per_axis"},
}


def wind_cells() -> list[tuple[str, dict[str, Any]]]:
    rng = np.random.default_rng(11)
    drags = [[1.0] * 6] + [rng.uniform(0.0, 2.0, 6).round(3).tolist() for _ in range(DRAWS - 1)]
    cells = []
    for plant in PLANTS:
        for w in WINDS:
            for option, extra in WIND_OPTIONS.items():
                for d, drag in enumerate(drags):
                    name = f"wind/{plant}/w{w}/{option}/d{d}"
                    cells.append(
                        (name, {"plant.kind": plant, "plant.wind": [w, 0.0, 0.0], "plant.drag": drag, **extra})
                    )
    return cells


def jump_cells() -> list[tuple[str, dict[str, Any]]]:
    cells = []
    for plant in PLANTS:
        for jump, theta in JUMPS.items():
            for init in ("grid", "random"):
                for label, over in VARIANTS.items():
                    name = f"jump/{plant}/{jump}/{init}/{label.replace(' ', '_')}"
                    cells.append(
                        (
                            name,
                            {
                                "plant.kind": plant,
                                "plant.drag_schedule": [[5.0, theta]],
                                "controller.estimation.init": init,
                                **over,
                            },
                        )
                    )
    return cells


def paper_cells() -> list[tuple[str, dict[str, Any]]]:
    opts = {
        "off": {},
        "disturbance": {"controller.estimation.disturbance": True},
        "forgetting": {"controller.switching.forgetting": 1.0},
        "forgetting+reseed": {"controller.switching.forgetting": 1.0, "controller.switching.reseed": True},
        "per_axis": {"controller.estimation.bound": "per_axis"},
        "disturbance+per_axis": {"controller.estimation.disturbance": True, "controller.estimation.bound": "per_axis"},
    }
    return [(f"paper/{plant}/{k}", {"plant.kind": plant, **v}) for plant in PLANTS for k, v in opts.items()]


def run_one(cell: tuple[str, dict[str, Any], str]) -> tuple[str, dict[str, Any]]:
    name, over, out = cell
    run = simulate(load_scenario("paper", over))
    path = Path(out) / name
    run.save(path, log=False)
    return name, run.metrics


def least_clearance(m: dict[str, Any]) -> float:
    """The least clearance of the run: MuJoCo's geometric one, else the segment model's [m]."""
    return float(min(m.get("geometric_clearance") or m["min_clearance"]))


def wind_table(results: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| plant | wind [N] | estimation.disturbance | arrivals | final goal error [m] (median, max) "
        "| contacts | least clearance [m] | arrival time [s] (median) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for plant in PLANTS:
        for w in WINDS:
            for option in WIND_OPTIONS:
                key = f"wind/{plant}/w{w}/{option}/d"
                if key + "0" not in results:
                    continue
                ms = [results[key + str(d)] for d in range(DRAWS)]
                err = [max(m["final_goal_error"]) for m in ms]
                arr = [m["arrival_time"] for m in ms if m["arrival_time"] is not None]
                lines.append(
                    f"| {plant} | {w:.2f} | {option} | {len(arr)}/{len(ms)} "
                    f"| {np.median(err):.4f}, {max(err):.4f} | {sum(m['contacts'] for m in ms)} "
                    f"| {min(least_clearance(m) for m in ms):.3f} "
                    f"| {np.median(arr) if arr else float('nan'):.2f} |"
                )
    return "\n".join(lines)


def _time(v: Any) -> str:
    return "never" if v is None else f"{v:.2f}"


def jump_table(results: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| plant | jump at 5 s | bank | index | re-convergence [s] | restarts at [s] | theta error at end "
        "| arrival [s] | contacts | least clearance [m] | bound ratio max |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in results.items():
        if not name.startswith("jump/"):
            continue
        _, plant, jump, init, label = name.split("/", 4)
        restarts = m.get("restart_times")
        lines.append(
            f"| {plant} | {jump} | {init} | {label.replace('_', ' ')} | {_time(m['theta_reconvergence_time'][0])} "
            f"| {', '.join(f'{t:.2f}' for t in restarts) if restarts else '-'} | {m['theta_error']:.3f} "
            f"| {_time(m['arrival_time'])} | {m['contacts']} | {least_clearance(m):.3f} "
            f"| {m['bound_ratio_max']:.3f} |"
        )
    return "\n".join(lines)


def paper_table(results: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| plant | options | arrival [s] | least clearance [m] | contacts | controller step [us] (median) |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in results.items():
        if name.startswith("paper/"):
            _, plant, opt = name.split("/")
            lines.append(
                f"| {plant} | {opt} | {_time(m['arrival_time'])} | {least_clearance(m):.3f} | {m['contacts']} "
                f"| {m['controller_step_us_median']:.0f} |"
            )
    return "\n".join(lines)


def main() -> None:
    """Runs every cell (in worker processes) and prints the three tables."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="renders/beyond")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--only", choices=("wind", "jump", "paper"), default=None)
    p.add_argument("--from-summary", action="store_true", help="print the tables of OUT/summary.json, run nothing")
    args = p.parse_args()
    if args.from_summary:
        results = json.loads((Path(args.out) / "summary.json").read_text())
        results = {k.replace("forgetting_1/s", "forgetting_1_per_s"): v for k, v in results.items()}
        print(wind_table(results), jump_table(results), paper_table(results), sep="\n\n")
        return
    cells = []
    if args.only in (None, "wind"):
        cells += wind_cells()
    if args.only in (None, "jump"):
        cells += jump_cells()
    if args.only in (None, "paper"):
        cells += paper_cells()
    with ProcessPoolExecutor(args.workers) as pool:
        results = dict(pool.map(run_one, [(n, o, args.out) for n, o in cells]))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "summary.json").write_text(json.dumps(results, indent=1))
    if args.only in (None, "wind"):
        print(wind_table(results), end="\n\n")
    if args.only in (None, "jump"):
        print(jump_table(results), end="\n\n")
    if args.only in (None, "paper"):
        print(paper_table(results))


if __name__ == "__main__":
    main()
