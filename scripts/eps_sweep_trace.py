"""Why h1 leaves its safe set early near a sphere much larger than the rod (REPRODUCTION.md,
"Obstacles much larger than the rod").

Runs ``paper`` on the point mass with one sphere of radius ``--radius`` at (0, -0.5, -0.5) for
0.5 s and prints, per control step around the sweep of the closest point: eps*, h1, the rod's
angular rate, the rate of h1 that the frozen-eps* row (33)-(36) predicts for the applied input
and the true drag, the exact rate (with the d(eps*)/dt term), the finite difference of the
logged h1, and the constraint's bound -alpha h1. Usage:
``python scripts/eps_sweep_trace.py [--radius 4] [--first 0.24] [--last 0.35]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from controllers.acbf import AcbfParams, ObstacleBarriers
from controllers.model import TransportModel
from mj_transport.experiment import simulate
from mj_transport.scenario import load_scenario


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--radius", type=float, default=4.0)
    p.add_argument("--first", type=float, default=0.24)
    p.add_argument("--last", type=float, default=0.35)
    args = p.parse_args()
    sphere = [{"center": [0.0, -0.5, -0.5], "radius": args.radius}]
    scenario = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.5, "obstacles": sphere})
    a = simulate(scenario).log.arrays
    x, u, theta = a["x"], a["u"], a["theta_true"]
    model = TransportModel(scenario.believed_masses())
    centers, radii = a["obstacle_centers"], a["obstacle_radii_controller"]
    params = scenario.controller.acbf
    frozen = ObstacleBarriers(model, AcbfParams(**{**vars(params), "include_eps_rate": False}), centers, radii)
    exact = ObstacleBarriers(model, AcbfParams(**{**vars(params), "include_eps_rate": True}), centers, radii)
    dt = scenario.control_dt
    print("   t    eps*     h1  |rod rate|  dh1/dt frozen  dh1/dt exact  finite diff  -alpha h1")
    for k in range(round(args.first / dt), round(args.last / dt) + 1):
        rf, re = frozen.rows(x[k]), exact.rows(x[k])
        x12, v12 = x[k, 0:3] - x[k, 6:9], x[k, 3:6] - x[k, 9:12]
        rate = np.linalg.norm(np.cross(x12, v12)) / float(x12 @ x12)
        pf = rf.Lf[0] + rf.LY[0] @ theta[k] + rf.Lg[0] @ u[k]
        pe = re.Lf[0] + re.LY[0] @ theta[k] + re.Lg[0] @ u[k]
        fd = (a["h1"][k + 1, 0] - a["h1"][k, 0]) / dt
        print(
            f"{a['t'][k]:5.2f} {rf.eps[0]:6.3f} {rf.h1[0]:+6.3f} {rate:9.2f} {pf:+13.2f} {pe:+13.2f} {fd:+12.2f}"
            f" {-params.alpha * rf.h1[0]:+10.2f}"
        )


if __name__ == "__main__":
    main()
