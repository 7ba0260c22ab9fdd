r"""The ACLF-QP (27)-(29) solved exactly, slack included, as a root of its dual in one variable.

With :math:`H = hI_6` and the CLF row scaled as in :mod:`controllers.safety_filter`
(:math:`\hat a = L_gV/\|L_gV\|`, :math:`\hat b = b_V/\|L_gV\|`), the ACLF-QP reads

.. math::

    \min_{u,\delta}\ \tfrac h2\|u\|^2 + p\,\delta + \tfrac12\delta^2
    \ \text{s.t.}\ \hat a^Tu - \delta \le \hat b,\ |u_k| \le u_{max},\ \delta \ge 0 .

It has one coupling row. For its multiplier :math:`\lambda \ge 0` the Lagrangian separates, and
its minimiser over the box and :math:`\delta \ge 0` is, component by component,

.. math::

    u_k(\lambda) = \mathrm{clip}\big(-\lambda\hat a_k/h,\ \pm u_{max}\big),\qquad
    \delta(\lambda) = \max(\lambda - p,\ 0).

The row's residual :math:`r(\lambda) = \hat a^Tu(\lambda) - \delta(\lambda) - \hat b = \hat\beta -
F(\lambda)`, with :math:`\hat\beta = -\hat b` and

.. math::

    F(\lambda) = \sum_k \min\big(\lambda\hat a_k^2/h,\ u_{max}|\hat a_k|\big) + \max(\lambda - p, 0),

is continuous and non-increasing, and :math:`F` grows without bound. The optimality conditions
(stationarity as above, :math:`\lambda \ge 0`, :math:`r \le 0`, :math:`\lambda r = 0`) hence
have one solution: :math:`\lambda = 0` (so :math:`u = 0`, :math:`\delta = 0`) when
:math:`\hat b \ge 0`, otherwise the root of :math:`F(\lambda) = \hat\beta`. :math:`F` is
piecewise linear with kinks where component k saturates, :math:`\lambda_k = h\,u_{max}/|\hat a_k|`,
and where the slack starts, :math:`\lambda = p`. Between two kinks, with S the saturated
components and :math:`s \in \{0, 1\}` whether the slack is on,

.. math::

    F(\lambda) = u_{max}\sum_{k\in S}|\hat a_k| + \frac\lambda h\sum_{k\notin S}\hat a_k^2
    + s(\lambda - p),

so the root is one division on the segment that holds it, found by walking the (at most seven)
kinks in order; on a segment where the slack is on, the division gives :math:`\delta` itself,
:math:`\delta = (\hat\beta - c - q\,p)/(q + 1)` with :math:`c = u_{max}\sum_{k\in S}|\hat a_k|`
and :math:`q = \sum_{k\notin S}\hat a_k^2/h` (:math:`\lambda - p` would cancel for a large p).
The QP being strictly convex, this is its unique minimiser, exact to rounding: no iteration
limit, no tolerance, no warm start, whatever the slack (OSQP, which this replaces on the
ACLF-QP, stalls at its iteration limit on some steps where the row and the box are nearly
parallel).
The OSQP duals follow from stationarity: box row k carries
:math:`-h u_k - \lambda\hat a_k` (zero unless saturated), the slack's bound
:math:`\lambda - p` while :math:`\delta = 0` (zero once it is positive).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["OneRowSolution", "solve_one_row"]


@dataclass(slots=True)
class OneRowSolution:
    """The minimiser of the ACLF-QP and its multipliers.

    Attributes:
        u: the input, six numbers [m/s^2]; saturated components are exactly :math:`\\pm u_{max}`.
        slack: :math:`\\delta \\ge 0` [m/s^2] (unit row).
        multiplier: :math:`\\lambda \\ge 0` of the CLF row.
        box_duals: OSQP's duals of the box rows, :math:`-hu_k - \\lambda\\hat a_k` (positive at
            the upper bound, negative at the lower one, zero inside).
        segments: kink segments walked to the root (0 when :math:`\\lambda = 0`).
    """

    u: list[float]
    slack: float
    multiplier: float
    box_duals: list[float]
    segments: int


def solve_one_row(a: list[float], b: float, h: float, p: float, u_max: float) -> OneRowSolution:
    r"""The ACLF-QP's exact minimiser (module docstring) for finite data.

    Args:
        a: the scaled CLF row :math:`\hat a`, six numbers (any norm; the controller's is 1, or
            below 1 for a row shorter than the scaling floor).
        b: its right-hand side :math:`\hat b`.
        h: :math:`H = hI_6`, h > 0.
        p: the slack's linear penalty, p >= 0.
        u_max: the box bound, > 0.
    """
    if b >= 0.0:
        return OneRowSolution([0.0] * 6, 0.0, 0.0, [0.0] * 6, 0)
    beta = -b
    # Kinks in increasing order: (lambda, component) with component -1 for the slack's start.
    kinks = sorted([(h * u_max / abs(ak), k) for k, ak in enumerate(a) if ak != 0.0] + [(p, -1)])
    saturated = [False] * 6
    slack_on = False
    lam_lo = 0.0
    lam = delta = 0.0
    segments = 0
    for lam_hi, k in [*kinks, (float("inf"), -2)]:
        segments += 1
        if lam_hi > lam_lo:  # F on [lam_lo, lam_hi] is linear: F = c + q lam + s (lam - p)
            c = q = 0.0
            for j in range(6):
                if saturated[j]:
                    c += u_max * abs(a[j])
                else:
                    q += a[j] * a[j]
            q /= h
            if slack_on:  # F = c + q (p + delta) + delta: solved for delta, which lam - p would cancel
                delta = (beta - c - q * p) / (q + 1.0)
                lam = p + delta
                if lam <= lam_hi:
                    lam, delta = (lam, delta) if lam >= lam_lo else (lam_lo, lam_lo - p)
                    break
            elif q > 0.0:
                lam = (beta - c) / q
                if lam <= lam_hi:
                    lam = max(lam, lam_lo)
                    break
        lam_lo = lam_hi
        if k == -1:
            slack_on = True
        elif k >= 0:
            saturated[k] = True
    u = [0.0] * 6
    box = [0.0] * 6
    for j in range(6):
        if saturated[j]:
            u[j] = -u_max if a[j] > 0.0 else u_max
            box[j] = -h * u[j] - lam * a[j]
        else:
            u[j] = min(max(-lam * a[j] / h, -u_max), u_max)
    slack = max(delta, 0.0) if slack_on else 0.0
    return OneRowSolution(u, slack, lam, box, segments)
