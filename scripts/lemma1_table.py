"""Lemma 1 as measured: bound_ratio_max = max over the run and all models of ||theta_j - theta(t)|| / phi.

Lemma 1 promises a ratio <= 1 when the filter error (9) is zero, i.e. when the plant is model (24)
with a constant theta in S. This script measures the ratio where that holds and where it does not
(MuJoCo, wind, gusts, sensor noise, a drag jump), with the true drag at the centre and at a corner
of S, and prints a Markdown table (used in REPRODUCTION.md).

Usage: python scripts/lemma1_table.py [--duration S]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from typing import Any

CASES: list[tuple[str, dict[str, Any]]] = [
    ("pointmass, theta = 1 (centre)", {"plant.kind": "pointmass"}),
    ("pointmass, theta = 0 (corner)", {"plant.kind": "pointmass", "plant.drag": [0.0] * 6}),
    ("pointmass, theta = 2 (corner)", {"plant.kind": "pointmass", "plant.drag": [2.0] * 6}),
    (
        "pointmass, theta = 0, random init",
        {"plant.kind": "pointmass", "plant.drag": [0.0] * 6, "controller.estimation.init": "random"},
    ),
    ("mujoco, theta = 1", {"plant.kind": "mujoco"}),
    ("mujoco, theta = 0", {"plant.kind": "mujoco", "plant.drag": [0.0] * 6}),
    (
        "pointmass, theta = 0, wind 0.5 N",
        {"plant.kind": "pointmass", "plant.drag": [0.0] * 6, "plant.wind": [0.5, 0.0, 0.0]},
    ),
    (
        "pointmass, theta = 0, gust 0.5 N",
        {"plant.kind": "pointmass", "plant.drag": [0.0] * 6, "plant.gust.intensity": 0.5},
    ),
    (
        "pointmass, theta = 0, noise 2 cm",
        {"plant.kind": "pointmass", "plant.drag": [0.0] * 6, "plant.sensor_noise.position": 0.02},
    ),
    (
        "pointmass, drag 0 -> 2 at 10 s",
        {"plant.kind": "pointmass", "plant.drag": [0.0] * 6, "plant.drag_schedule": [[10.0, [2.0] * 6]]},
    ),
]


def _one(case: tuple[str, dict[str, Any], float]) -> tuple[str, dict[str, Any]]:
    from mj_transport.experiment import simulate
    from mj_transport.scenario import load_scenario

    label, over, duration = case
    m = simulate(load_scenario("paper", {**over, "duration": duration})).metrics
    return label, m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(_one, [(label, over, args.duration) for label, over in CASES]))
    print("| run | bound_ratio_max | phi final | theta error | arrival [s] |")
    print("|---|---|---|---|---|")
    for label, m in results:
        arr = m["arrival_time"]
        print(
            f"| {label} | {m['bound_ratio_max']:.7f} | {m['phi_final']:.3f} | {m['theta_error']:.3f} | "
            f"{'none' if arr is None else f'{arr:.2f}'} |"
        )


if __name__ == "__main__":
    main()
