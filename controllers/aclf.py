r"""The adaptive CLF and the nominal controller ACLF-QP (27)-(29).

CLF (not given by the paper; our choice). With :math:`e_k = x_k - x_k^{goal}`,

.. math::

    V(x) = \sum_{k=1}^{2} \begin{bmatrix} e_k \\ v_k \end{bmatrix}^T (P_c\otimes I_3)
           \begin{bmatrix} e_k \\ v_k \end{bmatrix},\qquad
    P_c = \begin{bmatrix} p_{11} & p_{12} \\ p_{12} & p_{22}\end{bmatrix} \succ 0 .

Condition (17) holds in the error coordinates with :math:`c_1, c_2` the extreme eigenvalues of
:math:`P_c`. Its Lie derivatives along (24) are

.. math::

    L_fV = \sum_k 2(p_{11}e_k + p_{12}v_k)^T v_k,\quad
    L_gV = [\,2(p_{12}e_1+p_{22}v_1)^T,\ 2(p_{12}e_2+p_{22}v_2)^T\,],\quad
    L_YV = [\,-2(p_{12}e_1+p_{22}v_1)^T\mathrm{diag}(v_1)/m_1,\ \ldots\,].

With the force columns (:mod:`controllers.model`, :math:`L_YV = L_gV\,W`) :math:`L_YV` gains
:math:`[\,2(p_{12}e_1+p_{22}v_1)^T/m_1,\ 2(p_{12}e_2+p_{22}v_2)^T/m_2\,]`. These do not vanish
with the velocity, so near the goal the robust term :math:`\|L_YV\|\varphi` is of the order
of :math:`\|L_gV\|\varphi/m`: the row then asks for an input of about :math:`\varphi/m` against
:math:`L_gV` (a sliding-mode-like margin against the unknown part of the force).

Condition (18) with unbounded input: the infimum over u is :math:`-\infty` unless
:math:`L_gV = 0`, that is :math:`v_k = -(p_{12}/p_{22})e_k`; there :math:`L_YV = 0` and
:math:`L_fV = -2(p_{12}/p_{22})V`, so (18) holds if and only if :math:`2p_{12}/p_{22} \ge c_3`
(see :func:`clf_rate_margin`; the input box (25) limits this to a region around the goal). The
default :math:`P_c = [[1.5, .5], [.5, .5]]` is the Lyapunov matrix of the PD gains kp = 1, kd = 2
and gives margin 1.0 at :math:`c_3 = 1`.

ACLF-QP with a slack :math:`\delta\ge 0` (penalty :math:`p_\delta`) so that it is always
feasible; :math:`\delta > 0` is counted:

.. math::

    \min_{u,\delta} \tfrac12 u^T H u + p_\delta\delta + \tfrac12\delta^2 \quad\text{s.t.}\quad
    L_fV + L_YV\hat\theta_{j^*} + \|L_YV\|\varphi + L_gV u \le -c_3V + \delta,\quad
    u_{min}\le u\le u_{max}.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.kernels import Kernels
from controllers.model import TransportModel

__all__ = ["AclfParams", "ClfOverflowError", "ClfRows", "QuadraticClf", "clf_overflow_message", "clf_rate_margin"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AclfParams:
    """Settings of the CLF and of the ACLF-QP.

    Attributes:
        c3: decay rate c3 of (18) and (28) [1/s].
        clf_matrix: P_c as ((p11, p12), (p12, p22)) [-].
        slack_penalty: linear (exact) penalty on the CLF slack, per unit of the unit-scaled
            row; exact while it exceeds the row's multiplier, which is at most
            ``||u|| <= u_max*sqrt(6)`` ~ 49 here [-].
        combined_slack_penalty: linear penalty p_c on the CLF slack in the combined CLF-CBF-QP
            (``structure = "combined"``); below the barrier slack penalty, so a barrier row wins
            a conflict (see :mod:`controllers.combined_qp`) [-].
    """

    c3: float = 1.0
    clf_matrix: tuple[tuple[float, float], tuple[float, float]] = ((1.5, 0.5), (0.5, 0.5))
    slack_penalty: float = 1e2
    combined_slack_penalty: float = 10.0

    def __post_init__(self) -> None:
        Pc = np.asarray(self.clf_matrix, dtype=float)
        if Pc.shape != (2, 2) or not np.allclose(Pc, Pc.T) or np.linalg.eigvalsh(Pc)[0] <= 0:
            raise ValueError("clf_matrix must be a symmetric positive-definite 2x2 matrix")
        if self.c3 <= 0 or self.slack_penalty <= 0 or self.combined_slack_penalty <= 0:
            raise ValueError("c3, slack_penalty and combined_slack_penalty must be positive")


class ClfOverflowError(RuntimeError):
    r"""The CLF row (28) is not finite at the state: :math:`V = e^T P e` overflowed.

    Double precision holds squares up to about :math:`10^{308}`, so a position error or a
    velocity beyond about :math:`10^{154}` (in metres, metres per second) makes :math:`V`, and
    with it the row's bound :math:`b`, infinite or NaN. The QP would refuse such a row (status
    ``non-finite data``) at every step and the input fall back to zero without a word; the
    controller raises this instead, naming the error and the velocity.
    """


def clf_overflow_message(x: FloatArray, goal: FloatArray) -> str:
    """What :class:`ClfOverflowError` says at state ``x`` (shape (12,)) for ``goal`` (shape (2, 3))."""
    x = np.asarray(x, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        e = np.abs(np.concatenate((x[0:3], x[6:9])) - np.asarray(goal, dtype=float).reshape(6))
    v = np.abs(np.concatenate((x[3:6], x[9:12])))
    return (
        f"the CLF row (28) is not finite: V = e^T P e overflows at the largest position error {e.max():.3g} m "
        f"and velocity {v.max():.3g} m/s (beyond about 1e154 their squares overflow double precision); "
        "the goal (transport.goal) or the state is out of range"
    )


def clf_rate_margin(params: AclfParams) -> float:
    r"""Margin :math:`2p_{12}/p_{22} - c_3` of the sufficient condition for (18); >= 0 passes."""
    (_, p12), (_, p22) = params.clf_matrix
    return 2.0 * p12 / p22 - params.c3


@dataclass(frozen=True, slots=True)
class ClfRows:
    """Value and Lie derivatives of V at one state.

    Attributes:
        V: the CLF value.
        LfV: drift derivative.
        LgV: input derivative, shape (6,).
        LYV: parameter derivative, shape (p,).
    """

    V: float
    LfV: float
    LgV: FloatArray
    LYV: FloatArray


class QuadraticClf:
    """The quadratic CLF V above for fixed goals."""

    def __init__(
        self, model: TransportModel, params: AclfParams, goal: FloatArray, kernels: Kernels | None = None
    ) -> None:
        """Sets it up.

        Args:
            model: model (24).
            params: CLF settings.
            goal: goal positions of drone 1 and 2, shape (2, 3) [m].
            kernels: compiled kernels (:mod:`controllers.kernels`): :meth:`constraint` compiled.
        """
        self.model = model
        self.params = params
        self.goal = np.asarray(goal, dtype=float).reshape(2, 3)
        (self.p11, self.p12), (_, self.p22) = params.clf_matrix
        self._goal_list = self.goal.reshape(6).tolist()
        self._inv_m_list = model.inv_mass_per_param.tolist()
        self._force = model.disturbance
        self._kernel = None if kernels is None else kernels.clf_row
        if self._kernel is not None:  # built once per goal (a new goal, a new CLF: escape routes)
            self._goal_flat = self.goal.reshape(6).copy()
            self._inv_m = model.inv_mass_per_param

    def value(self, x: FloatArray) -> float:
        """V(x)."""
        return self.rows(x).V

    def rows(self, x: FloatArray) -> ClfRows:
        """V and its Lie derivatives along (24) at x (scalar arithmetic, as in the ACBF rows)."""
        V, LfV, LgV, LYV = self._terms(x)
        return ClfRows(V, LfV, np.array(LgV), np.array(LYV))

    def _terms(self, x: FloatArray) -> tuple[float, float, list[float], list[float]]:
        """V, L_fV, L_gV and L_YV as Python floats."""
        xs = x.tolist()
        p11, p12, p22 = self.p11, self.p12, self.p22
        V = LfV = 0.0
        LgV = []
        LYV = []
        # axis by axis: drone 1 x y z, then drone 2 (position, velocity, goal, 1 / m)
        for pos, v, goal, im in zip(
            xs[0:3] + xs[6:9], xs[3:6] + xs[9:12], self._goal_list, self._inv_m_list, strict=True
        ):
            e = pos - goal
            ge = p11 * e + p12 * v  # half the gradient in e
            gv = p12 * e + p22 * v  # half the gradient in v
            V += e * ge + v * gv
            LfV += 2.0 * ge * v
            LgV.append(2.0 * gv)
            LYV.append(-2.0 * gv * v * im)
        if self._force:  # force columns: L_gV / m_k
            LYV += [g * im for g, im in zip(LgV, self._inv_m_list, strict=True)]
        return V, LfV, LgV, LYV

    def constraint(self, x: FloatArray, theta_hat: FloatArray, phi: float) -> tuple[FloatArray, float]:
        r"""Row (28) as :math:`a^T u \le b`: :math:`a = L_gV`,
        :math:`b = -c_3V - L_fV - L_YV\hat\theta - \|L_YV\|\varphi`.

        Returns:
            ``(a, b)`` with ``a`` shape (6,).
        """
        a, b = self.constraint_row(x, theta_hat, phi)
        return np.asarray(a), b

    def constraint_row(
        self,
        x: FloatArray,
        theta_hat: FloatArray,
        phi: float,
        x_list: list[float] | None = None,
        theta_list: list[float] | None = None,
    ) -> tuple[FloatArray | list[float], float]:
        """:meth:`constraint` with ``a`` as the list of six Python floats the scalar path without
        the force columns computes it in (:meth:`AclfQp.solve` works on them: no array made and
        converted back, about 0.8 us a step); an array from the compiled kernel and with the force
        columns. ``x_list`` and ``theta_list``: ``x.tolist()`` and ``theta_hat.tolist()`` where the
        caller has them (the controller's step converts each once for every scalar path)."""
        if self._kernel is not None:
            a = np.empty(6)
            p = self.params
            b = self._kernel(x, self._goal_flat, self._inv_m, self.p11, self.p12, self.p22, p.c3, theta_hat, phi, a)
            return a, b
        if not self._force:
            return self._drag_constraint(
                x.tolist() if x_list is None else x_list, theta_hat.tolist() if theta_list is None else theta_list, phi
            )
        V, LfV, LgV, LYV = self._terms(x)
        ly_theta = ly_sq = 0.0
        for c, t in zip(LYV, theta_hat.tolist(), strict=True):
            ly_theta += c * t
            ly_sq += c * c
        b = -self.params.c3 * V - LfV - ly_theta - math.sqrt(ly_sq) * phi
        return np.array(LgV), b

    def _drag_constraint(self, x: list[float], theta_hat: list[float], phi: float) -> tuple[list[float], float]:
        """:meth:`constraint` without the force columns, on the state and the estimate as lists
        (``tolist()``), the loops of :meth:`_terms` and of the sums written out axis by axis: the
        same operations in the same order (each sum starts from 0.0 and adds the axes left to
        right), so the same bits, without the loop's lists."""
        p11, p12, p22 = self.p11, self.p12, self.p22
        x1, x2, x3, v1, v2, v3, x4, x5, x6, v4, v5, v6 = x
        o1, o2, o3, o4, o5, o6 = self._goal_list
        m1, m2, m3, m4, m5, m6 = self._inv_m_list
        t1, t2, t3, t4, t5, t6 = theta_hat
        e1, e2, e3, e4, e5, e6 = x1 - o1, x2 - o2, x3 - o3, x4 - o4, x5 - o5, x6 - o6
        f1, f2, f3 = p11 * e1 + p12 * v1, p11 * e2 + p12 * v2, p11 * e3 + p12 * v3  # half the gradient in e
        f4, f5, f6 = p11 * e4 + p12 * v4, p11 * e5 + p12 * v5, p11 * e6 + p12 * v6
        g1, g2, g3 = p12 * e1 + p22 * v1, p12 * e2 + p22 * v2, p12 * e3 + p22 * v3  # half the gradient in v
        g4, g5, g6 = p12 * e4 + p22 * v4, p12 * e5 + p22 * v5, p12 * e6 + p22 * v6
        V = (
            0.0 + (e1 * f1 + v1 * g1) + (e2 * f2 + v2 * g2) + (e3 * f3 + v3 * g3)
            + (e4 * f4 + v4 * g4) + (e5 * f5 + v5 * g5) + (e6 * f6 + v6 * g6)
        )  # fmt: skip
        LfV = 0.0 + 2.0 * f1 * v1 + 2.0 * f2 * v2 + 2.0 * f3 * v3 + 2.0 * f4 * v4 + 2.0 * f5 * v5 + 2.0 * f6 * v6
        y1, y2, y3 = -2.0 * g1 * v1 * m1, -2.0 * g2 * v2 * m2, -2.0 * g3 * v3 * m3  # L_YV
        y4, y5, y6 = -2.0 * g4 * v4 * m4, -2.0 * g5 * v5 * m5, -2.0 * g6 * v6 * m6
        ly_theta = 0.0 + y1 * t1 + y2 * t2 + y3 * t3 + y4 * t4 + y5 * t5 + y6 * t6
        ly_sq = 0.0 + y1 * y1 + y2 * y2 + y3 * y3 + y4 * y4 + y5 * y5 + y6 * y6
        b = -self.params.c3 * V - LfV - ly_theta - math.sqrt(ly_sq) * phi
        return [2.0 * g1, 2.0 * g2, 2.0 * g3, 2.0 * g4, 2.0 * g5, 2.0 * g6], b
