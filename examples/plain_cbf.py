"""Bring your own controller: a plain, non-adaptive CBF-QP through the same plants and referee.

The controller below is the textbook baseline the paper improves on: a PD law toward the goal,
filtered by one QP with the same ACBF rows (36) and rod row as the paper's safety filter but
with a fixed drag guess and no robust term (phi = 0), no identification, no switching:

.. math::

    \\min_u \\|u - u_{PD}\\|^2 \\;\\text{s.t.}\\; L_fh_1 + L_Yh_1\\theta_0 + L_gh_1u \\ge -\\alpha h_1,
    \\quad \\text{rod row},\\quad |u_i| \\le u_{max}.

It is handed to :func:`mj_transport.experiment.simulate` as a factory ``(config, x0, dt)``, and
from there meets the same plants, disturbances, metrics and contact checks as the paper's stack.

Run it: ``python examples/plain_cbf.py [--plant mujoco] [--guess 0.0]``. The same factory goes
into a campaign by its import path (see ``examples/plain_cbf_campaign.py``).
"""

from __future__ import annotations

import argparse

import numpy as np
from numpy.typing import NDArray

from controllers import ControllerConfig, ObstacleBarriers, RodConstraint, SafetyFilterQp, TransportModel
from mj_transport.experiment import Run, simulate
from mj_transport.scenario import load_scenario

FloatArray = NDArray[np.float64]


class PlainCbf:
    """PD nominal input, then a non-adaptive CBF-QP on the paper's rows (fixed theta guess, phi = 0)."""

    def __init__(
        self, config: ControllerConfig, x0: FloatArray, dt: float, guess: float = 1.0, kp: float = 1.0, kd: float = 2.0
    ) -> None:
        st = config.settings
        self.model = TransportModel(config.masses)
        self.goal = np.asarray(config.goal, dtype=float).reshape(2, 3)
        self.theta = np.full(6, guess)  # a fixed drag guess [N s/m]
        self.kp, self.kd, self.u_max = kp, kd, st.u_max
        self.barriers = ObstacleBarriers(
            self.model, st.acbf, np.asarray(config.obstacle_centers).reshape(-1, 3), np.asarray(config.obstacle_radii)
        )
        self.rod = RodConstraint(self.model, st.rod, config.rod_length, dt)
        self.qp = SafetyFilterQp(self.barriers.count, st.h_weight, st.acbf.slack_penalty, st.u_max, st.qp)

    def step(self, x: FloatArray) -> FloatArray:
        """The filtered input at state x, shape (6,) [m/s^2]."""
        e = np.concatenate((x[0:3] - self.goal[0], x[6:9] - self.goal[1]))
        v = np.concatenate((x[3:6], x[9:12]))
        u_pd = np.clip(-self.kp * e - self.kd * v, -self.u_max, self.u_max)
        rows = self.barriers.rows(x)
        G, b = self.barriers.constraints(rows, self.theta, 0.0)  # phi = 0: no robust term
        rod_a, rod_b = self.rod.row(x, self.theta)
        out = self.qp.solve(u_pd, rod_a, rod_b, G, b)
        return np.clip(out.u, -self.u_max, self.u_max)


def main() -> None:
    """Runs `paper` with the plain CBF-QP and with the paper's stack; prints both verdicts."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="mujoco")
    ap.add_argument("--guess", type=float, default=1.0, help="fixed drag guess theta_0 [N s/m]")
    args = ap.parse_args()
    scenario = load_scenario("paper", {"plant.kind": args.plant})
    runs: dict[str, Run] = {
        "plain CBF-QP": simulate(scenario, controller=lambda c, x0, dt: PlainCbf(c, x0, dt, guess=args.guess)),
        "paper (ACLF + ACBF, switching)": simulate(scenario),
    }
    for label, run in runs.items():
        m = run.metrics
        arr = m["arrival_time"]
        print(
            f"{label:32s} arrival {'none' if arr is None else f'{arr:.2f} s'}, "
            f"min clearance {min(m['min_clearance']):.3f} m, contacts {m['contacts']}"
        )


if __name__ == "__main__":
    main()
