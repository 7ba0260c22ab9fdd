r"""The QPs of the stack: ACLF-QP (27)-(29) and the safety-filter ACBF-QP (37)-(40).

Both are built here as rows and solved by :mod:`controllers.qp`.

ACLF-QP, variables :math:`z = [u, \delta]`:

.. math::

    \min \tfrac12 u^THu + \tfrac12 p_V\delta^2 \ \text{s.t.}\
    L_gVu - \delta \le b_V,\ u_{min}\le u\le u_{max},\ \delta\ge 0 .

Safety filter, variables :math:`z = [u, \delta_r, \delta_1..\delta_n]`:

.. math::

    \min \tfrac12(u-u_{ref})^TH(u-u_{ref}) + p_h\big(\delta_r + \textstyle\sum_l\delta_l\big)
    + \tfrac12\big(\delta_r^2 + \textstyle\sum_l\delta_l^2\big)

subject to the rod row :math:`b_r - \delta_r \le a_r^Tu \le b_r + \delta_r`, the box (39), the
ACBF rows (40) :math:`G_lu - \delta_l \le b_l`, and :math:`\delta \ge 0`.

Infeasibility policy: the slacks make both QPs always feasible. The linear penalty :math:`p_h`
is exact: whenever the hard QP is feasible and its multipliers are below :math:`p_h` the slacks
are zero. A step with a slack above ``slack_tol`` is counted (``aclf_slack_steps``,
``acbf_slack_steps``). If OSQP still fails (iteration limit), the ACLF falls back to
:math:`u = 0` and the safety filter to the last safe input clipped to the box; both are counted
and reported, never a NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.qp import QpProblem, QpResult, QpSettings

__all__ = ["AclfQp", "SafetyFilterQp", "SLACK_TOL"]

FloatArray = NDArray[np.float64]

SLACK_TOL = 1e-5  # [same unit as the row] a slack above this counts as a relaxed step


@dataclass
class QpOutcome:
    """Input chosen by a QP and what it took.

    Attributes:
        u: input, shape (6,) [m/s^2].
        slack: slack values, shape (k,).
        result: the solver's result.
    """

    u: FloatArray
    slack: FloatArray
    result: QpResult


class AclfQp:
    """ACLF-QP (27)-(29) with one slack."""

    def __init__(self, h_weight: float, slack_penalty: float, u_max: float, settings: QpSettings) -> None:
        n = 7
        P_mask = np.eye(n, dtype=bool)
        A_mask = np.zeros((8, n), dtype=bool)
        A_mask[0, :] = True
        A_mask[1:7, 0:6] = np.eye(6, dtype=bool)
        A_mask[7, 6] = True
        self.qp = QpProblem(P_mask, A_mask, settings)
        self.P = np.diag([h_weight] * 6 + [slack_penalty])
        self.q = np.zeros(n)
        self.A = np.zeros((8, n))
        self.A[1:7, 0:6] = np.eye(6)
        self.A[7, 6] = 1.0
        self.A[0, 6] = -1.0
        self.lower = np.concatenate(([-np.inf], -u_max * np.ones(6), [0.0]))
        self.upper = np.concatenate(([0.0], u_max * np.ones(6), [np.inf]))
        self._fallback = np.zeros(n)

    def solve(self, a: FloatArray, b: float) -> QpOutcome:
        """Minimum-norm input with :math:`a^Tu \\le b` relaxed by the slack, in the box."""
        self.A[0, 0:6] = a
        self.upper[0] = b
        res = self.qp.solve(self.P, self.q, self.A, self.lower, self.upper, self._fallback)
        return QpOutcome(res.x[0:6], res.x[6:7], res)


class SafetyFilterQp:
    """ACBF-QP (37)-(40) with rod and per-obstacle slacks."""

    def __init__(
        self,
        n_obstacles: int,
        h_weight: float,
        slack_penalty: float,
        u_max: float,
        settings: QpSettings,
    ) -> None:
        self.n_obs = n_obstacles
        n = 6 + 1 + n_obstacles
        m = 2 + 6 + n_obstacles + 1 + n_obstacles
        P_mask = np.eye(n, dtype=bool)
        A_mask = np.zeros((m, n), dtype=bool)
        A_mask[0:2, 0:7] = True
        A_mask[2:8, 0:6] = np.eye(6, dtype=bool)
        r0 = 8
        A_mask[r0 : r0 + n_obstacles, 0:6] = True
        A_mask[r0 : r0 + n_obstacles, 7:] = np.eye(n_obstacles, dtype=bool)
        A_mask[r0 + n_obstacles :, 6:] = np.eye(1 + n_obstacles, dtype=bool)
        self.qp = QpProblem(P_mask, A_mask, settings)
        self.h_weight = h_weight
        self.P = np.diag([h_weight] * 6 + [1.0] * (1 + n_obstacles))
        self.q = np.concatenate((np.zeros(6), slack_penalty * np.ones(1 + n_obstacles)))
        self.A = np.zeros((m, n))
        self.A[0, 6] = -1.0
        self.A[1, 6] = 1.0
        self.A[2:8, 0:6] = np.eye(6)
        self.A[r0 : r0 + n_obstacles, 7:] = -np.eye(n_obstacles)
        self.A[r0 + n_obstacles :, 6:] = np.eye(1 + n_obstacles)
        self.lower = np.concatenate(
            ([-np.inf, 0.0], -u_max * np.ones(6), -np.inf * np.ones(n_obstacles), np.zeros(1 + n_obstacles))
        )
        self.upper = np.concatenate(
            ([0.0, np.inf], u_max * np.ones(6), np.zeros(n_obstacles), np.inf * np.ones(1 + n_obstacles))
        )
        self.u_max = u_max
        self._r0 = r0
        self._last = np.zeros(n)

    def solve(
        self, u_ref: FloatArray, rod_a: FloatArray, rod_b: float, G: FloatArray, b: FloatArray
    ) -> QpOutcome:
        """The input closest to ``u_ref`` (in H) meeting the rod row and ACBF rows, relaxed.

        Args:
            u_ref: nominal input, shape (6,).
            rod_a: rod row, shape (6,).
            rod_b: rod right-hand side.
            G: ACBF rows, shape (n, 6).
            b: ACBF right-hand sides, shape (n,).
        """
        self.q[0:6] = -self.h_weight * u_ref
        self.A[0:2, 0:6] = rod_a
        self.upper[0] = rod_b
        self.lower[1] = rod_b
        r0, n_obs = self._r0, self.n_obs
        self.A[r0 : r0 + n_obs, 0:6] = G
        self.upper[r0 : r0 + n_obs] = b
        fallback = self._last.copy()
        fallback[0:6] = np.clip(fallback[0:6], -self.u_max, self.u_max)
        res = self.qp.solve(self.P, self.q, self.A, self.lower, self.upper, fallback)
        if res.found:
            self._last = res.x
        return QpOutcome(res.x[0:6], res.x[6:], res)
