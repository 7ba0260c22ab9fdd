r"""The QPs of the stack: ACLF-QP (27)-(29) and the safety-filter ACBF-QP (37)-(40).

Both are built here as rows and solved by :mod:`controllers.qp`.

ACLF-QP, variables :math:`z = [u, \delta]`:

.. math::

    \min \tfrac12 u^THu + p_V\delta + \tfrac12\delta^2 \ \text{s.t.}\
    L_gVu - \delta \le b_V,\ u_{min}\le u\le u_{max},\ \delta\ge 0 .

Safety filter, variables :math:`z = [u, \delta_r, \delta_1..\delta_n]`:

.. math::

    \min \tfrac12(u-u_{ref})^TH(u-u_{ref}) + p_h\big(\delta_r + \textstyle\sum_l\delta_l\big)
    + \tfrac12\big(\delta_r^2 + \textstyle\sum_l\delta_l^2\big)

subject to the rod row :math:`b_r - \delta_r \le a_r^Tu \le b_r + \delta_r`, the box (39), the
ACBF rows (40) :math:`G_lu - \delta_l \le b_l`, and :math:`\delta \ge 0`.

Reduced problems first. With :math:`H = hI`, each QP without its box (and, for the filter,
without its ACBF rows) has a closed-form minimiser: :math:`u = 0` or the projection
:math:`u = \hat b\,\hat a` onto the CLF row; :math:`u = u_{ref} - (\hat a^Tu_{ref} - \hat b)\hat a`
onto the rod row, all slacks zero, valid while the row's multiplier stays below the slack
penalty. A minimiser of a problem with fewer constraints that meets the dropped ones is the
minimiser of the full problem, so when it lies in the box (and meets every ACBF row) it is
returned as is (status ``solved (closed form)``, checked against OSQP in the tests).
Otherwise the ACLF-QP, which has a single row, is solved exactly, slack included, as the root of
its dual in one variable (:mod:`controllers.one_row`, status ``solved (dual root)``): it never
reaches OSQP with finite data. The safety filter's hard QP (every slack zero) is tried by a
verified active set (:mod:`controllers.active_set`), started from the rows active at the
previous step: a point that passes the QP's optimality conditions is its exact minimiser. Only
what neither settles (a slack needed, a degenerate set) goes to OSQP, set up on the first such
step; the filter's OSQP starts from its last answer (whichever path gave it) rather than from
OSQP's own last iterate, which may be many steps old (see :meth:`SafetyFilterQp._start`). On
``paper`` that skips OSQP in every step (the closed forms take about 74 % of the safety
filter's steps, the active set the rest, agreeing with OSQP's polished solutions to 1e-14).

Every row is first divided by the norm of its input part (:func:`unit_rows`), so each slack is
in input units [m/s^2]. Infeasibility policy: the slacks make both QPs always feasible. The
linear penalty :math:`p_h` is exact: whenever the hard QP is feasible and its multipliers are
below :math:`p_h` the slacks are zero. A step with a slack above ``slack_tol`` is counted
(``aclf_slack_steps``, ``acbf_slack_steps``). If OSQP fails (iteration limit; for the ACLF-QP
only non-finite data reach it), the ACLF falls back to :math:`u = 0` (the safety filter then
still acts on it) and the safety filter holds the last input it returned, whatever path produced
it (closed form, OSQP or an earlier hold), clipped to the box, zero before the first step (the
transport starts at rest). At a control step of 0.01 s that input met the rod row and the ACBF
rows at the previous state, and the rows are continuous in the state, so it is the best input at
hand; zero instead would let a moving transport coast into an obstacle. A held step is flagged
(``QpOutcome.fallback``, ``fallback_steps`` in the metrics); neither QP ever returns a NaN.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.active_set import VECTOR_MIN, ActiveSetSolution, solve_hard_qp, unit_list_rows
from controllers.one_row import OneRowSolution, solve_one_row
from controllers.qp import NON_FINITE, ROW_FLOOR, QpProblem, QpResult, QpSettings

__all__ = [
    "ACTIVE_DUAL",
    "ACTIVE_SET",
    "CLOSED_FORM",
    "DUAL_ROOT",
    "SLACK_TOL",
    "AclfQp",
    "SafetyFilterQp",
    "unit_row",
    "unit_rows",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

SLACK_TOL = 1e-5  # [m/s^2] a slack above this counts as a relaxed step
CLOSED_FORM = "solved (closed form)"  # QpResult.status of a closed-form solution (in the box, no row active)
ACTIVE_SET = "solved (active set)"  # QpResult.status of a verified active-set solution (controllers.active_set)
DUAL_ROOT = "solved (dual root)"  # QpResult.status of the ACLF-QP's exact solution (controllers.one_row)
ACTIVE_DUAL = 1e-7  # a multiplier above this marks a row as active (and starts the next step's working set there)


def unit_rows(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Divides rows ``a u <= b`` by the norm of their input part.

    A slack added to a unit row is then in input units [m/s^2] whatever the row's own scale
    (``||L_g V||`` falls to 1e-4 near the goal), so one penalty and one tolerance fit every row,
    and every row OSQP sees has a norm between 1 and sqrt(2).

    Args:
        a: input part of the rows, shape (k, 6).
        b: right-hand sides, shape (k,).

    Returns:
        The scaled ``(a, b)``.
    """
    s = 1.0 / np.maximum(np.sqrt(np.einsum("ij,ij->i", a, a)), ROW_FLOOR)
    return a * s[:, None], b * s


def unit_row(a: FloatArray, b: float) -> tuple[FloatArray, float]:
    """:func:`unit_rows` for one row ``a^T u <= b`` (``a`` of shape (6,))."""
    s = 1.0 / max(math.sqrt(float(a @ a)), ROW_FLOOR)
    return a * s, b * s


def _closed_form(x: FloatArray, zero_duals: FloatArray, start: float) -> QpResult:
    """The result record of a closed-form solution ``x`` (slacks zero, no active inequality).

    ``zero_duals`` is the caller's read-only zero array (no allocation per step).
    """
    return QpResult(True, x, CLOSED_FORM, 0, (time.perf_counter() - start) * 1e6, zero_duals)


def _working_set(row_duals: FloatArray, box_duals: FloatArray) -> list[int]:
    """The rows OSQP found active, numbered as :class:`~controllers.active_set.ActiveSetSolution`
    does: ACBF (or CLF) rows with a multiplier above ``ACTIVE_DUAL``, then each box row at its
    upper (positive multiplier) or lower bound (negative)."""
    n = len(row_duals)
    work = [int(i) for i in np.flatnonzero(row_duals > ACTIVE_DUAL)]
    work += [n + int(k) for k in np.flatnonzero(box_duals > ACTIVE_DUAL)]
    work += [n + 6 + int(k) for k in np.flatnonzero(box_duals < -ACTIVE_DUAL)]
    return work


def _box_duals(sol: ActiveSetSolution, n_rows: int) -> tuple[list[float], list[float]]:
    """The multipliers of the first ``n_rows`` inequality rows of the hard QP and OSQP's box-row
    duals :math:`\\lambda_k^+ - \\lambda_k^-` (k = 0..5), zero outside the working set."""
    lam = [0.0] * (n_rows + 12)
    for w, v in zip(sol.working_set, sol.multipliers, strict=True):
        lam[w] = v
    return lam[:n_rows], [lam[n_rows + k] - lam[n_rows + 6 + k] for k in range(6)]


def _read_only_zeros(n: int) -> FloatArray:
    z = np.zeros(n)
    z.flags.writeable = False
    return z


@dataclass(slots=True)
class QpOutcome:
    """Input chosen by a QP and what it took.

    Attributes:
        u: input, shape (6,) [m/s^2].
        slack: slack values, shape (k,).
        result: the solver's result.
        fallback: OSQP failed and ``u`` is the held input (see the module docstring).
    """

    u: FloatArray
    slack: FloatArray
    result: QpResult
    fallback: bool = False


class _FixedCost:
    """Sets OSQP up on the first solve that needs it, and hands it the (fixed) cost matrix then.

    OSQP's matrix constructor imports ``scipy.sparse`` (about 0.2 s of start-up on the 2-core
    machine), so a run whose every step the closed forms and the active set answer, such as
    ``paper``, neither sets OSQP up nor pays that import.
    """

    P: FloatArray
    q: FloatArray
    A: FloatArray
    lower: FloatArray
    upper: FloatArray
    _P_sent: bool = False
    _qp: QpProblem | None = None
    _structure: tuple[BoolArray, BoolArray, QpSettings]

    def _set_structure(self, P_mask: BoolArray, A_mask: BoolArray, settings: QpSettings) -> None:
        """The QP's sparsity pattern and settings, for :attr:`qp`; rows come unit-scaled."""
        self._structure = (P_mask, A_mask, settings)

    @property
    def qp(self) -> QpProblem:
        """The OSQP problem, set up on first use (its rows come unit-scaled)."""
        if self._qp is None:
            self._qp = QpProblem(*self._structure, normalize_rows=False)
        return self._qp

    def _osqp(self, fallback: FloatArray, warm: tuple[FloatArray, FloatArray] | None = None) -> QpResult:
        """OSQP on the QP's current numbers (``q``, ``A``, ``lower``, ``upper``), the cost matrix
        handed over until a solve has taken it (a call refused for non-finite data has not).
        OSQP's set-up, where this call does it, is timed on its own (:attr:`QpResult.setup_us`)."""
        setup_us = 0.0
        if self._qp is None:
            start = time.perf_counter()
            self._qp = self.qp
            setup_us = (time.perf_counter() - start) * 1e6
        res = self._qp.solve(self.q, self.A, self.lower, self.upper, fallback, None if self._P_sent else self.P, warm)
        res.setup_us = setup_us
        if res.status != NON_FINITE:
            self._P_sent = True
        return res


class AclfQp(_FixedCost):
    """ACLF-QP (27)-(29) with one slack: the closed form, else the exact dual root
    (:mod:`controllers.one_row`); OSQP only for non-finite data or with ``closed_form`` off."""

    def __init__(
        self, h_weight: float, slack_penalty: float, u_max: float, settings: QpSettings, closed_form: bool = True
    ) -> None:
        """Sets OSQP up for the ACLF-QP.

        Args:
            h_weight: H = h_weight * I_6 [-].
            slack_penalty: linear penalty of the slack [-].
            u_max: box bound [m/s^2].
            settings: OSQP settings.
            closed_form: solve by the closed form and the dual root; False: OSQP alone (the
                tests' reference).
        """
        n = 7
        P_mask = np.eye(n, dtype=bool)
        A_mask = np.zeros((8, n), dtype=bool)
        A_mask[0, :] = True
        A_mask[1:7, 0:6] = np.eye(6, dtype=bool)
        A_mask[7, 6] = True
        self._set_structure(P_mask, A_mask, settings)
        self.P = np.diag([h_weight] * 6 + [1.0])
        self.q = np.zeros(n)
        self.q[6] = slack_penalty
        self.A = np.zeros((8, n))
        self.A[1:7, 0:6] = np.eye(6)
        self.A[7, 6] = 1.0
        self.A[0, 6] = -1.0
        self.lower = np.concatenate(([-np.inf], -u_max * np.ones(6), [0.0]))
        self.upper = np.concatenate(([0.0], u_max * np.ones(6), [np.inf]))
        self._fallback = np.zeros(n)
        self.h_weight, self.slack_penalty, self.u_max, self.m = float(h_weight), float(slack_penalty), float(u_max), 8
        self.closed_form = closed_form
        self._zero_slack = _read_only_zeros(1)
        self._zero_slack_list = [0.0]
        self._zero_duals = _read_only_zeros(self.m)

    def solve(self, a: FloatArray | list[float], b: float) -> QpOutcome:
        """Minimum-norm input with :math:`a^Tu \\le b` relaxed by the slack, in the box (``a``: six
        numbers, an array or the list :meth:`~controllers.aclf.QuadraticClf.constraint_row` gives)."""
        start = time.perf_counter()
        # The unit row and the closed form in Python floats (six numbers; numpy's cost is per call).
        c1, c2, c3, c4, c5, c6 = a if isinstance(a, list) else a.tolist()
        norm = math.sqrt(c1 * c1 + c2 * c2 + c3 * c3 + c4 * c4 + c5 * c5 + c6 * c6)
        s = 1.0 / max(norm, ROW_FLOOR)
        b_unit = b * s
        # Closed form without the box: u = 0 if b >= 0, else the projection b a (multiplier -h b),
        # which needs the scaled row to be a unit one (a row shorter than ROW_FLOOR is not: OSQP).
        projects = norm >= ROW_FLOOR and -self.h_weight * b_unit <= self.slack_penalty
        # Non-finite data (b_unit too: a row shorter than the floor scales b by up to 1e9) go to
        # OSQP's path, which reports them.
        shortcut = self.closed_form and math.isfinite(norm + b_unit)
        if shortcut and (b_unit >= 0.0 or projects):
            c = min(b_unit, 0.0)
            u_list = [c1 * s * c, c2 * s * c, c3 * s * c, c4 * s * c, c5 * s * c, c6 * s * c]
            if max(map(abs, u_list)) <= self.u_max:
                x = np.array(u_list + self._zero_slack_list)  # [u, slack]
                return QpOutcome(x[0:6], self._zero_slack, _closed_form(x, self._zero_duals, start))
        if shortcut:  # the box (or the slack) is active: the exact root of the dual
            row = [c1 * s, c2 * s, c3 * s, c4 * s, c5 * s, c6 * s]
            return self._exact(solve_one_row(row, b_unit, self.h_weight, self.slack_penalty, self.u_max), start)
        self.A[0, 0:6] = np.multiply(a, s)
        self.upper[0] = b_unit
        res = self._osqp(self._fallback)
        res.solve_time_us = (time.perf_counter() - start) * 1e6 - res.setup_us  # the shortcuts tried included
        return QpOutcome(res.x[0:6], res.x[6:7], res)

    def _exact(self, sol: OneRowSolution, start: float) -> QpOutcome:
        r"""The outcome of the exact solution (:mod:`controllers.one_row`) in OSQP's layout:
        multipliers :math:`\lambda_V` (CLF row), the box rows' and :math:`\lambda_V - p_V` (the
        slack's lower bound, while the slack is zero; zero once it is positive)."""
        lam = sol.multiplier
        bound = 0.0 if sol.slack > 0.0 else lam - self.slack_penalty  # the slack's bound: inactive once positive
        duals = np.array([lam, *sol.box_duals, bound])
        x = np.array([*sol.u, sol.slack])
        elapsed = (time.perf_counter() - start) * 1e6
        slack = self._zero_slack if sol.slack == 0.0 else x[6:7]
        return QpOutcome(x[0:6], slack, QpResult(True, x, DUAL_ROOT, sol.segments, elapsed, duals))


class SafetyFilterQp(_FixedCost):
    """ACBF-QP (37)-(40) with rod and per-obstacle slacks."""

    def __init__(
        self,
        n_obstacles: int,
        h_weight: float,
        slack_penalty: float,
        u_max: float,
        settings: QpSettings,
        closed_form: bool = True,
    ) -> None:
        """Sets OSQP up for the safety filter.

        Args:
            n_obstacles: number of ACBF rows.
            h_weight: H = h_weight * I_6 [-].
            slack_penalty: linear penalty of the rod and obstacle slacks [-].
            u_max: box bound [m/s^2].
            settings: OSQP settings.
            closed_form: try the closed-form minimiser of the reduced problem first.
        """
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
        self._set_structure(P_mask, A_mask, settings)
        self.h_weight = float(h_weight)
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
        self.u_max = float(u_max)
        self.slack_penalty = float(slack_penalty)
        self.closed_form = closed_form
        self._zero_slack = _read_only_zeros(1 + n_obstacles)
        self._zero_slack_list = [0.0] * (1 + n_obstacles)
        self._zero_duals = _read_only_zeros(m)
        self._r0 = r0
        self.obstacle_rows = np.arange(r0, r0 + n_obstacles)  # ACBF rows (40) in the QP
        self._last = np.zeros(n)
        self._held = np.zeros(6)  # the last input returned, in the box: the fallback
        # OSQP's start when the last answer was not OSQP's: the primal point and the duals, or a
        # closed form's multiplier of the rod row (the duals made from it when OSQP is needed)
        self._warm: tuple[FloatArray, FloatArray | float] | None = None
        self._working: list[int] = []  # the rows active at the last step (see _working_set)

    def solve(
        self, u_ref: FloatArray, rod_a: FloatArray | list[float], rod_b: float, G: FloatArray, b: FloatArray
    ) -> QpOutcome:
        """The input closest to ``u_ref`` (in H) meeting the rod row and ACBF rows, relaxed.

        Args:
            u_ref: nominal input, shape (6,).
            rod_a: rod row, six numbers: an array or the list
                :meth:`~controllers.rod.RodConstraint.row_list` gives.
            rod_b: rod right-hand side.
            G: ACBF rows, shape (n, 6).
            b: ACBF right-hand sides, shape (n,).
        """
        start = time.perf_counter()
        # The unit rod row and the closed form in Python floats (six numbers; numpy's cost is per
        # call); the ACBF rows are checked unscaled (a positive row scale keeps the sign).
        c1, c2, c3, c4, c5, c6 = rod_a if isinstance(rod_a, list) else rod_a.tolist()
        norm = math.sqrt(c1 * c1 + c2 * c2 + c3 * c3 + c4 * c4 + c5 * c5 + c6 * c6)
        s = 1.0 / max(norm, ROW_FLOOR)
        rod_b_unit = rod_b * s
        G_rows: list[list[float]] | None = None
        b_list: list[float] = []
        shortcut = self.closed_form and norm >= ROW_FLOOR and math.isfinite(norm + rod_b)
        # Closed form without the box and the ACBF rows: project u_ref on the (unit) rod row.
        if shortcut:
            rod_list = [c1 * s, c2 * s, c3 * s, c4 * s, c5 * s, c6 * s]  # the unit rod row
            r1, r2, r3, r4, r5, r6 = rod_list
            u_ref_list = u_ref.tolist()
            v1, v2, v3, v4, v5, v6 = u_ref_list
            d0 = r1 * v1 + r2 * v2 + r3 * v3 + r4 * v4 + r5 * v5 + r6 * v6 - rod_b_unit
            if self.h_weight * abs(d0) <= self.slack_penalty:
                u_list = [v1 - d0 * r1, v2 - d0 * r2, v3 - d0 * r3, v4 - d0 * r4, v5 - d0 * r5, v6 - d0 * r6]
                if max(map(abs, u_list)) <= self.u_max:
                    if self.n_obs < VECTOR_MIN:  # the ACBF rows as Python floats, kept for the active set
                        G_rows, b_list = G.tolist(), b.tolist()
                        u1, u2, u3, u4, u5, u6 = u_list
                        meets = True
                        for (g1, g2, g3, g4, g5, g6), bi in zip(G_rows, b_list, strict=True):  # dot6, inlined
                            if not g1 * u1 + g2 * u2 + g3 * u3 + g4 * u4 + g5 * u5 + g6 * u6 <= bi:
                                meets = False
                                break
                    else:
                        meets = bool((G @ np.array(u_list) <= b).all())
                    if meets:
                        x = np.array(u_list + self._zero_slack_list)  # [u, slacks]
                        u = x[0:6]
                        self._held = u
                        self._working = []  # no row held: the next active set starts from none
                        self._warm = (x, float(self.h_weight * d0))  # h (u_ref - u) = lambda_e r
                        return QpOutcome(u, self._zero_slack, _closed_form(x, self._zero_duals, start))
            # Then the hard QP by the active set.
            h, p = self.h_weight, self.slack_penalty
            if self.n_obs < VECTOR_MIN:
                if G_rows is None:
                    G_rows, b_list = G.tolist(), b.tolist()
                rows, rhs = unit_list_rows(G_rows, b_list, ROW_FLOOR)
                sol = solve_hard_qp(u_ref_list, h, rod_list, rod_b_unit, rows, rhs, p, self.u_max, self._working)
            else:  # many rows: numpy's per-call cost is spread over them; the arrays as they are
                G_unit, b_unit = unit_rows(G, b)
                sol = solve_hard_qp(u_ref_list, h, rod_list, rod_b_unit, G_unit, b_unit, p, self.u_max, self._working)
            if sol is not None:
                return self._exact(sol, start)
        rod_unit = np.multiply(rod_a, s)
        G, b = unit_rows(G, b)
        r0, n_obs = self._r0, self.n_obs
        # OSQP's numbers are written only when OSQP is needed.
        self.q[0:6] = -self.h_weight * u_ref
        self.A[0:2, 0:6] = rod_unit
        self.upper[0] = rod_b_unit
        self.lower[1] = rod_b_unit
        self.A[r0 : r0 + n_obs, 0:6] = G
        self.upper[r0 : r0 + n_obs] = b
        res = self._osqp(self._last, self._start())
        res.solve_time_us = (time.perf_counter() - start) * 1e6 - res.setup_us  # the shortcuts tried included
        self._warm = None
        if not res.found:  # hold the last input returned (module docstring), slacks unknown: zero
            self._working = []
            return QpOutcome(self._held.copy(), self._zero_slack, res, fallback=True)
        y = res.duals
        self._working = _working_set(y[r0 : r0 + n_obs], y[2:8])
        self._last = res.x
        self._held = np.minimum(np.maximum(res.x[0:6], -self.u_max), self.u_max)
        return QpOutcome(res.x[0:6], res.x[6:], res)

    def _start(self) -> tuple[FloatArray, FloatArray] | None:
        """OSQP's warm start from the last answer: a closed form's duals are the rod row's
        multiplier :math:`\\lambda_e` on its two rows (:meth:`_exact`'s layout), zero on the box and
        the ACBF rows, :math:`|\\lambda_e| - p_h` and :math:`-p_h` on the slacks' bounds.

        The ACLF-QP keeps OSQP's own iterate. On 600 runs of the ``hard`` campaign, OSQP reached
        its iteration limit twice without the active set, never with it and this warm start of
        the filter alone, once when the ACLF-QP was warm-started from its last answer too."""
        if self._warm is None:
            return None
        x, y = self._warm
        if isinstance(y, float):
            p, n = self.slack_penalty, self.n_obs
            y = np.array([max(y, 0.0), min(y, 0.0), *[0.0] * (6 + n), abs(y) - p, *[-p] * n])
        return x, y

    def _exact(self, sol: ActiveSetSolution, start: float) -> QpOutcome:
        r"""The outcome of a verified active-set solution: slacks zero, OSQP's layout of the
        multipliers (its sign convention: positive at an upper bound, negative at a lower one).

        With :math:`\lambda_e` the rod row's multiplier and :math:`\lambda_l` the ACBF rows':
        rod rows :math:`\max(\lambda_e, 0)`, :math:`\min(\lambda_e, 0)`; box row k
        :math:`\lambda_{k}^{+} - \lambda_{k}^{-}`; ACBF row l :math:`\lambda_l`; the slack rows
        (lower bound 0) :math:`|\lambda_e| - p_h` and :math:`\lambda_l - p_h`, from the
        stationarity of each slack at zero.
        """
        n_obs, p = self.n_obs, self.slack_penalty
        lam, box = _box_duals(sol, n_obs)
        eq = sol.eq_multiplier
        duals = np.array([max(eq, 0.0), min(eq, 0.0), *box, *lam, abs(eq) - p, *(v - p for v in lam)])
        x = np.array(sol.u + self._zero_slack_list)
        self._working = sol.working_set
        self._last = x
        self._warm = (x, duals)
        self._held = u = x[0:6]  # in the box: the box rows were checked
        elapsed = (time.perf_counter() - start) * 1e6
        return QpOutcome(u, self._zero_slack, QpResult(True, x, ACTIVE_SET, sol.iterations, elapsed, duals))
