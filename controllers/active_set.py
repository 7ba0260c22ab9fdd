r"""Exact solutions of the safety filter's QP by a verified active set, before OSQP.

The QPs of :mod:`controllers.safety_filter` have the form, with :math:`H = hI_6` and the
constraint rows scaled to unit input norm,

.. math::

    \min_{u,\delta}\ \tfrac h2\|u - u_{ref}\|^2 + \sum_i \big(p\,\delta_i + \tfrac12\delta_i^2\big)
    \ \text{s.t.}\ |a_e^Tu - b_e| \le \delta_e,\ c_i^Tu - \delta_i \le d_i,\ \delta \ge 0,\
    u_{min} \le u \le u_{max}

(the safety filter: the rod row as :math:`a_e`, the ACBF rows as :math:`c_i`; the ACLF-QP: no
equality row, the CLF row as :math:`c_1`, :math:`u_{ref} = 0`, which
:mod:`controllers.one_row` solves exactly, slack included, so this module serves the filter,
and any caller with a hard QP of this form). The slack penalty is exact: the
point with all slacks zero is optimal exactly when it is the minimiser :math:`u^*` of the *hard*
QP

.. math::

    \min_u \tfrac h2\|u - u_{ref}\|^2\ \text{s.t.}\ a_e^Tu = b_e,\ c_i^Tu \le d_i,\
    \pm u_k \le u_{max}

with multipliers :math:`|\lambda_e| \le p` and :math:`\lambda_i \le p` (the stationarity of
:math:`\delta_i` at zero reads :math:`p - \lambda_i - \mu_i = 0` with :math:`\mu_i \ge 0` the
multiplier of :math:`\delta_i \ge 0`; the box rows carry no slack and no cap).

For a working set :math:`W` of inequality rows taken as equalities, stacked under
:math:`a_e^T` as :math:`E` with right-hand side :math:`e`, the equality-constrained minimiser is

.. math::

    y = (EE^T)^{-1}(Eu_{ref} - e),\qquad u = u_{ref} - E^Ty,\qquad \lambda = h\,y,

from :math:`h(u - u_{ref}) + E^T\lambda = 0`, :math:`Eu = e`. The working set is grown by the
most violated row and shrunk by the most negative multiplier (a primal-dual active-set
iteration, started from the previous step's set, which the rows of the next step mostly share),
at most :data:`MAX_ITERATIONS` times. A point is returned only when it passes the
Karush-Kuhn-Tucker conditions of the hard QP: every row outside :math:`W` met exactly
(:math:`c_i^Tu \le d_i` in floating point), every multiplier of :math:`W` non-negative, the rows of
:math:`W` met to :data:`RESIDUAL_TOL` (its box rows then set exactly: :math:`u_k = \pm u_{max}`,
so the input never leaves the box), and the caps above. The QP being strictly convex, such a
point is its unique minimiser, whatever the path to it: this is an exact solution with its
certificate, not an approximation. Otherwise (a slack needed, a degenerate or dependent set,
the iteration limit) the caller hands the QP to OSQP. On the recorded OSQP steps of ``paper``
(775 on the point mass, 759 in MuJoCo) every one was solved here, and agreed with OSQP's
polished solution to 1.3e-14.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_ITERATIONS",
    "RESIDUAL_TOL",
    "VECTOR_MIN",
    "ActiveSetSolution",
    "dot6",
    "solve_hard_qp",
    "unit_list_rows",
]

FloatArray = NDArray[np.float64]

MAX_ITERATIONS = 8  # working-set changes before giving the QP to OSQP
RESIDUAL_TOL = 1e-9  # [m/s^2] the rows of the working set met to this (unit rows), else OSQP
VECTOR_MIN = 20  # from this many rows on, the rows outside the set are checked as one matrix product


@dataclass(slots=True)
class ActiveSetSolution:
    """The verified minimiser of the hard QP.

    Attributes:
        u: the input, six numbers [m/s^2].
        eq_multiplier: :math:`\\lambda_e` of the equality row (0.0 without one).
        working_set: the inequality rows held as equalities at the solution, in the order added:
            row i of ``rows`` as i, the box rows :math:`u_k \\le u_{max}` as n + k and
            :math:`-u_k \\le u_{max}` as n + 6 + k (n rows given, k = 0..5).
        multipliers: :math:`\\lambda` of the rows of the working set, in its order (all >= 0).
        iterations: working-set changes made.
    """

    u: list[float]
    eq_multiplier: float
    working_set: list[int]
    multipliers: list[float]
    iterations: int


def dot6(a: list[float], b: list[float]) -> float:
    """:math:`a^Tb` of six numbers, summed in order."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


def _solve_spd(M: list[list[float]], r: list[float]) -> list[float] | None:
    """:math:`M^{-1}r` for a small symmetric positive definite M (k <= 6) by Cholesky; None when
    a pivot is not positive (dependent rows)."""
    k = len(r)
    if k == 1:
        return [r[0] / M[0][0]] if M[0][0] > 0.0 else None
    if k == 2:
        a, b, d = M[0][0], M[0][1], M[1][1]
        det = a * d - b * b
        if not (a > 0.0 and det > 0.0):
            return None
        return [(d * r[0] - b * r[1]) / det, (a * r[1] - b * r[0]) / det]
    if k == 3:  # the adjugate; positive definite by Sylvester's criterion (leading minors > 0)
        (a, b, c), (_, d, e), (_, _, f) = M
        A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
        det = a * A + b * B + c * C
        if not (a > 0.0 and a * d - b * b > 0.0 and det > 0.0):
            return None
        D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
        r0, r1, r2 = r
        return [(A * r0 + B * r1 + C * r2) / det, (B * r0 + D * r1 + E * r2) / det, (C * r0 + E * r1 + F * r2) / det]
    L = [[0.0] * k for _ in range(k)]
    for i in range(k):
        Li = L[i]
        for j in range(i + 1):
            Lj = L[j]
            acc = M[i][j]
            for c in range(j):
                acc -= Li[c] * Lj[c]
            if i == j:
                if not acc > 0.0:
                    return None
                Li[i] = math.sqrt(acc)
            else:
                Li[j] = acc / Lj[j]
    z = [0.0] * k
    for i in range(k):
        acc = r[i]
        for c in range(i):
            acc -= L[i][c] * z[c]
        z[i] = acc / L[i][i]
    y = [0.0] * k
    for i in range(k - 1, -1, -1):
        acc = z[i]
        for c in range(i + 1, k):
            acc -= L[c][i] * y[c]
        y[i] = acc / L[i][i]
    return y


def unit_list_rows(a: list[list[float]], b: list[float], floor: float) -> tuple[list[list[float]], list[float]]:
    """Rows ``a u <= b`` (n rows of six numbers, n numbers) divided by the norm of their input
    part, at least ``floor`` (:func:`controllers.safety_filter.unit_rows` on Python floats)."""
    rows, rhs = [], []
    for r, d in zip(a, b, strict=True):
        s = 1.0 / max(math.sqrt(dot6(r, r)), floor)
        rows.append([c * s for c in r])
        rhs.append(d * s)
    return rows, rhs


def _box_row(j: int) -> list[float]:
    """Box row j: :math:`e_j` for j < 6 (:math:`u_j \\le u_{max}`), :math:`-e_{j-6}` otherwise."""
    row = [0.0] * 6
    if j < 6:
        row[j] = 1.0
    else:
        row[j - 6] = -1.0
    return row


def solve_hard_qp(
    u_ref: list[float],
    h: float,
    eq_row: list[float] | None,
    eq_rhs: float,
    rows: list[list[float]] | FloatArray,
    rhs: list[float] | FloatArray,
    cap: float,
    u_max: float,
    start: list[int],
) -> ActiveSetSolution | None:
    r"""The minimiser of the hard QP (module docstring) with its certificate, or None.

    Six numbers per row: everything runs on Python floats (numpy's cost is per call, and inside
    the loop, after the plant's step, a call costs several microseconds), but for the check of
    the rows outside the set, one matrix product from :data:`VECTOR_MIN` rows on.

    Args:
        u_ref: the input to stay close to, six numbers [m/s^2].
        h: the cost weight :math:`H = hI` [-].
        eq_row: the unit equality row :math:`a_e`, six numbers, or None.
        eq_rhs: its right-hand side :math:`b_e`.
        rows: the unit inequality rows :math:`c_i`, n rows of six numbers (the box rows are
            implicit), or from :data:`VECTOR_MIN` rows on, the (n, 6) array of them (the matrix
            of the check, as is: no list to convert back; a row of the set is read from it).
        rhs: their right-hand sides :math:`d_i`, n numbers (an (n,) array with an array ``rows``).
        cap: the largest multiplier a row of ``rows`` (and :math:`|\lambda_e|`) may carry with a
            zero slack, the slack penalty :math:`p`; the box rows carry no cap.
        u_max: the box bound [m/s^2].
        start: the working set to start from (see :class:`ActiveSetSolution`; not modified).

    Returns:
        The solution, or None where the hard QP's minimiser needs a slack or the set could not be
        settled (the caller solves the soft QP by other means).
    """
    n = len(rhs)
    n_eq = 0 if eq_row is None else 1
    work = list(start)
    matrix: FloatArray | None = None
    rhs_array: FloatArray | None = None
    if isinstance(rows, np.ndarray):
        matrix, rhs_array = rows, np.asarray(rhs)
    elif n >= VECTOR_MIN:
        matrix, rhs_array = np.array(rows).reshape(n, 6), np.array(rhs)
    for it in range(MAX_ITERATIONS + 1):
        if n_eq + len(work) > 6:  # more than six rows in six unknowns: dependent
            return None
        E = [] if eq_row is None else [eq_row]
        e = [] if eq_row is None else [eq_rhs]
        for w in work:
            if w < n:
                E.append(rows[w] if matrix is None else matrix[w].tolist())
                e.append(rhs[w] if rhs_array is None else float(rhs_array[w]))
            else:
                E.append(_box_row(w - n))
                e.append(u_max)
        k = len(E)
        u = u_ref
        y: list[float] = []
        if k:
            M = [[dot6(Ei, Ej) for Ej in E] for Ei in E]
            solved = _solve_spd(M, [dot6(Ei, u_ref) - ei for Ei, ei in zip(E, e, strict=True)])
            if solved is None:
                return None
            y = solved
            for yi, Ei in zip(y, E, strict=True):
                u = [a - yi * c for a, c in zip(u, Ei, strict=True)]
            if not max(abs(dot6(Ei, u) - ei) for Ei, ei in zip(E, e, strict=True)) <= RESIDUAL_TOL:
                return None  # ill-conditioned (or NaN)
            for w in work:  # a box row of the set holds exactly (rounding left it within the tolerance)
                if w >= n:
                    u[(w - n) % 6] = u_max if w < n + 6 else -u_max
        lam = y[n_eq:]
        if lam and min(lam) < 0.0:  # a row held as an equality pulls the wrong way: release it
            if it == MAX_ITERATIONS:
                return None
            work.pop(lam.index(min(lam)))
            continue
        worst, j = 0.0, -1  # the most violated row outside the set
        if matrix is not None and rhs_array is not None:
            violation = (matrix @ np.array(u) - rhs_array).tolist()
        else:
            violation = [dot6(c, u) - d for c, d in zip(rows, rhs, strict=True)]
        for i, v in enumerate(violation):
            if v > worst and i not in work:
                worst, j = v, i
        for i, ui in enumerate(u):
            if ui - u_max > worst and n + i not in work:
                worst, j = ui - u_max, n + i
            if -ui - u_max > worst and n + 6 + i not in work:
                worst, j = -ui - u_max, n + 6 + i
        if j >= 0:
            if it == MAX_ITERATIONS:
                return None
            work.append(j)
            continue
        if not math.isfinite(sum(u) + sum(violation)):  # NaN compares false: data that was not finite
            return None
        lam_eq = h * y[0] if n_eq else 0.0
        multipliers = [h * v for v in lam]
        if abs(lam_eq) > cap or any(w < n and v > cap for w, v in zip(work, multipliers, strict=True)):
            return None  # a slack would be positive
        return ActiveSetSolution(list(u), lam_eq, work, multipliers, it)
    return None  # pragma: no cover - every pass returns or continues below the limit
