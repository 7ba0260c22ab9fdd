"""Runs the quadrotor experiments of REPRODUCTION.md ("Beyond the paper: thrust-level quadrotors").

Usage: ``PYTHONPATH=. .venv/bin/python scripts/quadrotor_table.py [--out renders/quadrotor] [--only LABEL ...]``.

1. The paper scenario on the three plants: point mass, MuJoCo, quadrotors (the input bound lowered
   to what the vehicle can realise, the default), quadrotors keeping the paper's u_max = 20
   (``plant.quadrotor.limit_u_max = false``: the thrust-vector prioritisation alone), and the
   bundled ``paper_quadrotor`` (u_max = 4).
2. A campaign over the rotor limit and the motor lag on ``paper --plant quadrotor`` (one run each,
   everything else default; the input bound follows each vehicle's rotor limit).

Each run leaves its metrics.json under the output folder; the tables are printed as Markdown.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mj_transport.experiment import simulate
from mj_transport.scenario import load_scenario

QUAD = {"plant.kind": "quadrotor"}
PLANT_RUNS: list[tuple[str, str, dict[str, Any]]] = [
    ("point mass", "paper", {"plant.kind": "pointmass"}),
    ("MuJoCo", "paper", {"plant.kind": "mujoco"}),
    ("quadrotor (bound lowered)", "paper", QUAD),
    ("quadrotor, u_max 20 kept", "paper", {**QUAD, "plant.quadrotor.limit_u_max": False}),
    ("paper_quadrotor (u_max 4)", "paper_quadrotor", {}),
]
CAMPAIGN: list[tuple[float, float]] = [(4.5, 0.03), (5.0, 0.03), (6.0, 0.03), (8.0, 0.03), (12.0, 0.03)]
CAMPAIGN += [(8.0, 0.01), (8.0, 0.05), (8.0, 0.08), (8.0, 0.12)]
HOVER = 1.5 * 9.81 / 4  # [N] per rotor, drone with half the rod


def _arrival(m: dict[str, Any]) -> str:
    return "none" if m["arrival_time"] is None else f"{m['arrival_time']:.2f}"


def _geo(m: dict[str, Any]) -> str:
    g = m.get("geometric_clearance")
    if not g:
        return "-"
    i = min(range(len(g)), key=lambda j: g[j])
    return f"{g[i]:.3f} (O{i + 1})"


def _quad(m: dict[str, Any], key: str, fmt: str) -> str:
    return format(m[key], fmt) if key in m else "-"


def _limits(m: dict[str, Any]) -> str:
    if "tilt_limit_fraction" not in m:
        return "-"
    return " / ".join(f"{100 * m[f'{k}_limit_fraction']:.1f}" for k in ("tilt", "collective", "descent"))


PLANT_COLUMNS = [
    ("u_max [m/s²]", lambda m: f"{m['controller_u_max']:g}"),
    ("arrival [s]", _arrival),
    ("min segment clearance O1-O4 [m]", lambda m: " / ".join(f"{c:.3f}" for c in m["min_clearance"])),
    ("min geometric clearance [m]", _geo),
    ("contacts", lambda m: str(m["contacts"])),
    (
        "rod tension max / rms [N]",
        lambda m: f"{m['rod_tension_max']:.2f} / {m['rod_tension_rms']:.2f}" if "rod_tension_max" in m else "-",
    ),
    ("θ error", lambda m: f"{m['theta_error']:.3f}"),
    ("max tilt [°]", lambda m: _quad(m, "tilt_max_deg", ".1f")),
    (
        "rotor-saturated steps [%]",
        lambda m: _quad({k: 100 * v for k, v in m.items() if k == "saturation_fraction"}, "saturation_fraction", ".1f"),
    ),
    ("tilt / collective / descent limit [% steps]", _limits),
    (
        "accel. tracking RMS / max [m/s²]",
        lambda m: (
            f"{m['accel_tracking_rms']:.2f} / {m['accel_tracking_max']:.1f}" if "accel_tracking_rms" in m else "-"
        ),
    ),
    ("max \\|u\\|", lambda m: f"{m['u_max_abs']:.1f}"),
]
CAMPAIGN_COLUMNS = [
    ("u_max [m/s²]", lambda m: f"{m['controller_u_max']:g}"),
    ("arrival [s]", _arrival),
    ("contacts", lambda m: str(m["contacts"])),
    ("min geometric clearance [m]", _geo),
    ("rotor-saturated steps [%]", lambda m: f"{100 * m['saturation_fraction']:.0f}"),
    ("max tilt [°]", lambda m: f"{m['tilt_max_deg']:.0f}"),
    ("accel. RMS [m/s²]", lambda m: f"{m['accel_tracking_rms']:.2f}"),
    ("θ error", lambda m: f"{m['theta_error']:.2f}"),
]


def _table(rows: list[tuple[str, dict[str, Any]]], head: str, columns: list[Any]) -> str:
    lines = [f"| {head} | " + " | ".join(c for c, _ in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    lines += [f"| {label} | " + " | ".join(f(m) for _, f in columns) + " |" for label, m in rows]
    return "\n".join(lines)


def main() -> None:
    """Runs both experiments and prints their tables."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, default=Path("renders/quadrotor"))
    p.add_argument("--only", nargs="*", help="labels to run (default: all)")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    def run(label: str, name: str, overrides: dict[str, Any]) -> dict[str, Any]:
        scenario = load_scenario(name, overrides)
        m = simulate(scenario).metrics
        m["controller_u_max"] = scenario.controller.u_max  # the bound the controller flew with
        slug = "".join(c if c.isalnum() else "_" for c in label)
        (args.out / f"{slug}.json").write_text(json.dumps(m, indent=2))
        return m

    plants = [(label, run(label, name, o)) for label, name, o in PLANT_RUNS if not args.only or label in args.only]
    print(_table(plants, "plant", PLANT_COLUMNS), flush=True)
    print()
    cells = []
    for thrust, tau in CAMPAIGN:
        label = f"{thrust:g} ({thrust / HOVER:.2f}) | {tau:g}"
        if args.only and label not in args.only:
            continue
        overrides = {**QUAD, "plant.quadrotor.max_thrust": thrust, "plant.quadrotor.motor_tau": tau}
        cells.append((label, run(f"thrust{thrust}_tau{tau}", "paper", overrides)))
    print(_table(cells, "max thrust [N] (x hover) | motor τ [s]", CAMPAIGN_COLUMNS).replace("|---|", "|---|---|", 1))


if __name__ == "__main__":
    main()
