r"""The combined CLF-CBF-QP: the baseline the paper's split structure (contribution 3) argues against.

One QP takes the ACLF row (28), the rod row (26)/(38) and the ACBF rows (36) together, in the
style of the usual CLF-CBF-QP: the CLF row is softened by a slack, the safety rows keep the
(exact, larger) slacks of the safety filter. Variables :math:`z = [u, \delta_V, \delta_r,
\delta_1..\delta_n]`:

.. math::

    \min\ \tfrac12(u-u_p)^TH(u-u_p) + p_c\delta_V + \tfrac12\delta_V^2
    + p_h\big(\delta_r + \textstyle\sum_l\delta_l\big)
    + \tfrac12\big(\delta_r^2 + \textstyle\sum_l\delta_l^2\big)

subject to the CLF row :math:`a_V^Tu - \delta_V \le b_V`, the rod row
:math:`b_r - \delta_r \le a_r^Tu \le b_r + \delta_r`, the box (39), the ACBF rows
:math:`G_lu - \delta_l \le b_l` and :math:`\delta \ge 0`, every row divided by the norm of its
input part (:func:`~controllers.safety_filter.unit_rows`). :math:`u_p` is the deadlock
perturbation (zero unless one is due): with no nominal input to add it to, it becomes the point
the cost pulls towards.

Priorities. The multiplier of the CLF row is :math:`p_c + \delta_V`; a safety row stays exact
(zero slack) while its multiplier is below :math:`p_h`. When the CLF row and a barrier row
conflict, their multipliers balance, so :math:`p_c < p_h` is what lets the barrier win: the CLF
slack opens and the barrier holds while :math:`\delta_V < p_h - p_c`. The CLF slack is opened
whenever the requested decrease needs more than :math:`p_c` along the row, obstacles or not, so
:math:`p_c` also sets how far the combined controller gives up convergence speed.

There is no closed form here: OSQP solves every step. If it fails, the last input returned is
held, clipped to the box, as in the safety filter.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controllers.qp import QpSettings
from controllers.safety_filter import QpOutcome, _FixedCost, unit_row, unit_rows

__all__ = ["CombinedQp"]

FloatArray = NDArray[np.float64]


class CombinedQp(_FixedCost):
    """The CLF row, the rod row and the ACBF rows in one QP (see the module docstring)."""

    def __init__(
        self,
        n_obstacles: int,
        h_weight: float,
        clf_slack_penalty: float,
        slack_penalty: float,
        u_max: float,
        settings: QpSettings,
    ) -> None:
        """Sets OSQP up for the combined QP.

        Args:
            n_obstacles: number of ACBF rows.
            h_weight: H = h_weight * I_6 [-].
            clf_slack_penalty: linear penalty p_c of the CLF slack [-].
            slack_penalty: linear penalty p_h of the rod and obstacle slacks [-].
            u_max: box bound [m/s^2].
            settings: OSQP settings.
        """
        n_obs = n_obstacles
        self.n_obs = n_obs
        n = 6 + 2 + n_obs  # u, delta_V, delta_r, delta_l
        m = 1 + 2 + 6 + n_obs + 2 + n_obs
        P_mask = np.eye(n, dtype=bool)
        A_mask = np.zeros((m, n), dtype=bool)
        A_mask[0, 0:7] = True  # CLF row with its slack
        A_mask[1:3, 0:6] = True
        A_mask[1:3, 7] = True  # rod rows with the rod slack
        A_mask[3:9, 0:6] = np.eye(6, dtype=bool)  # box
        r0 = 9
        A_mask[r0 : r0 + n_obs, 0:6] = True
        A_mask[r0 : r0 + n_obs, 8:] = np.eye(n_obs, dtype=bool)
        A_mask[r0 + n_obs :, 6:] = np.eye(2 + n_obs, dtype=bool)  # slacks >= 0
        self._set_structure(P_mask, A_mask, settings)
        self.h_weight = h_weight
        self.P = np.diag([h_weight] * 6 + [1.0] * (2 + n_obs))
        self.q = np.concatenate((np.zeros(6), [clf_slack_penalty], slack_penalty * np.ones(1 + n_obs)))
        self.A = np.zeros((m, n))
        self.A[0, 6] = -1.0
        self.A[1, 7] = -1.0
        self.A[2, 7] = 1.0
        self.A[3:9, 0:6] = np.eye(6)
        self.A[r0 : r0 + n_obs, 8:] = -np.eye(n_obs)
        self.A[r0 + n_obs :, 6:] = np.eye(2 + n_obs)
        self.lower = np.concatenate(
            ([-np.inf, -np.inf, 0.0], -u_max * np.ones(6), -np.inf * np.ones(n_obs), np.zeros(2 + n_obs))
        )
        self.upper = np.concatenate(
            ([0.0, 0.0, np.inf], u_max * np.ones(6), np.zeros(n_obs), np.inf * np.ones(2 + n_obs))
        )
        self.u_max = u_max
        self._r0 = r0
        self.obstacle_rows = np.arange(r0, r0 + n_obs)  # ACBF rows in the QP
        self._last = np.zeros(n)
        self._held = np.zeros(6)
        self._zero_slack = np.zeros(2 + n_obs)

    def solve(
        self,
        clf_a: FloatArray,
        clf_b: float,
        rod_a: FloatArray,
        rod_b: float,
        G: FloatArray,
        b: FloatArray,
        u_push: FloatArray,
    ) -> QpOutcome:
        """The least-norm input (about ``u_push``) meeting the rows, each relaxed by its slack.

        Args:
            clf_a: CLF row (28) ``a^T u <= b``, shape (6,).
            clf_b: its right-hand side.
            rod_a: rod row, shape (6,).
            rod_b: rod right-hand side.
            G: ACBF rows, shape (n, 6).
            b: ACBF right-hand sides, shape (n,).
            u_push: deadlock perturbation, shape (6,) (zeros when none).

        Returns:
            The outcome; ``slack`` is ``[delta_V, delta_r, delta_1..delta_n]``.
        """
        self.q[0:6] = -self.h_weight * u_push
        a_unit, b_unit = unit_row(clf_a, clf_b)
        rod_unit, rod_b_unit = unit_row(rod_a, rod_b)
        G, b = unit_rows(G, b)
        self.A[0, 0:6] = a_unit
        self.upper[0] = b_unit
        self.A[1:3, 0:6] = rod_unit
        self.upper[1] = rod_b_unit
        self.lower[2] = rod_b_unit
        r0, n_obs = self._r0, self.n_obs
        self.A[r0 : r0 + n_obs, 0:6] = G
        self.upper[r0 : r0 + n_obs] = b
        res = self._osqp(self._last)
        if not res.found:  # hold the last input returned, as the safety filter does
            return QpOutcome(self._held.copy(), self._zero_slack, res, fallback=True)
        self._last = res.x
        self._held = np.minimum(np.maximum(res.x[0:6], -self.u_max), self.u_max)
        return QpOutcome(res.x[0:6], res.x[6:], res)
