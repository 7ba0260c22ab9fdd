"""Runs the experiments behind REPRODUCTION.md and prints their figures as Markdown tables.

Usage: ``.venv/bin/python scripts/reproduction_table.py [--out renders/reproduction]``.
Each run also leaves its metrics.json under the output folder.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mj_transport.experiment import simulate
from mj_transport.scenario import load_scenario

RUNS: list[tuple[str, str, dict[str, Any]]] = [
    ("pm-on", "paper", {"plant.kind": "pointmass"}),
    ("pm-off", "paper", {"plant.kind": "pointmass", "controller.switching.enabled": False}),
    ("pm-random-on", "paper_random", {"plant.kind": "pointmass"}),
    ("pm-random-off", "paper_random", {"plant.kind": "pointmass", "controller.switching.enabled": False}),
    ("pm-eps-rate", "paper", {"plant.kind": "pointmass", "controller.acbf.include_eps_rate": True}),
    ("mj-on", "paper", {}),
    ("mj-off", "paper", {"controller.switching.enabled": False}),
    ("mj-random-on", "paper_random", {}),
]
for variant in ("literal", "velocity", "exact"):
    for dt in (0.01, 0.001):
        RUNS.append(
            (
                f"pm-{variant}-dt{dt}",
                "paper",
                {"plant.kind": "pointmass", "controller.rod_constraint": variant, "control_dt": dt},
            )
        )
    RUNS.append((f"mj-{variant}", "paper", {"controller.rod_constraint": variant}))

COLUMNS = [
    ("arrival [s]", lambda m: "none" if m["arrival_time"] is None else f"{m['arrival_time']:.2f}"),
    ("min clearance [m]", lambda m: " / ".join(f"{c:.3f}" for c in m["min_clearance"])),
    ("contacts", lambda m: str(m["contacts"])),
    ("rod length [m]", lambda m: f"{m['rod_length_min']:.4f}-{m['rod_length_max']:.4f}"),
    ("end load max [N]", lambda m: f"{m['rod_axial_load_max']:.2f}" if "rod_axial_load_max" in m else "-"),
    (
        "tension max / rms [N]",
        lambda m: f"{m['rod_tension_max']:.2f} / {m['rod_tension_rms']:.3f}" if "rod_tension_max" in m else "-",
    ),
    ("switches", lambda m: str(m["switch_count"])),
    ("j*", lambda m: str(m["selected_model"])),
    ("theta error", lambda m: f"{m['theta_error']:.3f}"),
    ("phi final", lambda m: f"{m['phi_final']:.2f}"),
    ("min h1", lambda m: f"{min(m['min_barrier_h1']):.3f}"),
    ("slack steps (CLF/CBF/rod)", lambda m: f"{m['aclf_slack_steps']}/{m['acbf_slack_steps']}/{m['rod_slack_steps']}"),
]


def main() -> None:
    """Runs every experiment and prints one Markdown table."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, default=Path("renders/reproduction"))
    p.add_argument("--only", nargs="*", help="labels to run (default: all)")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    print("| run | " + " | ".join(c for c, _ in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for label, name, overrides in RUNS:
        if args.only and label not in args.only:
            continue
        m = simulate(load_scenario(name, overrides)).metrics
        (args.out / f"{label}.json").write_text(json.dumps(m, indent=2))
        print(f"| {label} | " + " | ".join(f(m) for _, f in COLUMNS) + " |", flush=True)


if __name__ == "__main__":
    main()
