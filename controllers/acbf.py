r"""ACBF rows (30)-(36) for spherical obstacles, via the closest point of the rod segment.

For obstacle l (centre :math:`o`, radius :math:`r` already inflated by the caller), the point
of the composite object closest to it (30) is :math:`x_\epsilon = \epsilon x_1 + (1-\epsilon)x_2`
with

.. math::

    \epsilon^* = \mathrm{clip}\Big(\frac{(o-x_2)^T x_{12}}{\|x_{12}\|^2}, 0, 1\Big),\quad
    d = x_{\epsilon^*} - o,\quad n = d/\|d\|,\quad h = \|d\| - r

(:math:`\epsilon^* = 0` when the drones are at one point, :math:`x_{12} = 0`: the segment is
that point, and :math:`\epsilon^*` is clamped, so its rate term below is zero).

Because :math:`\epsilon^*` minimises :math:`\|x_\epsilon - o\|`, :math:`\dot h = n^Tv_\epsilon`
exactly. The candidate ACBF (32)/(35) is :math:`h_1 = \dot h + \gamma h`, and with
:math:`P_n = I - nn^T`, :math:`a_k = u_k + d_k(\theta)`, :math:`d_k = -v_k\odot\theta_k/m_k`:

.. math::

    \dot h_1 = \frac{\|P_nv_\epsilon\|^2}{\|d\|} + \gamma n^Tv_\epsilon
    + \dot\epsilon^*\Big(n^Tv_{12} + \frac{(P_nx_{12})^Tv_\epsilon}{\|d\|}\Big)
    + n^T(\epsilon^* a_1 + (1-\epsilon^*)a_2)

so :math:`L_gh_1 = [\epsilon^*n^T, (1-\epsilon^*)n^T]`,
:math:`L_Yh_1 = [-\epsilon^*(n\odot v_1)^T/m_1, -(1-\epsilon^*)(n\odot v_2)^T/m_2]` (with the
force columns of :mod:`controllers.model` also :math:`[\epsilon^*n^T/m_1, (1-\epsilon^*)n^T/m_2]`,
that is :math:`L_gh_1\,W`: :math:`a_k` gains :math:`F_k/m_k`), and
:math:`L_fh_1` holds the rest. The :math:`\dot\epsilon^*` term (zero when
:math:`\epsilon^*` is clamped) depends on velocities only; the paper freezes
:math:`\epsilon^*` (option ``include_eps_rate = False``). The safe constraint (33)/(36) is

.. math::

    L_fh_1 + L_Yh_1\hat\theta_{j^*} + L_gh_1u - \|L_Yh_1\|\varphi \ge -\alpha_c h_1 .
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.kernels import Kernels
from controllers.model import VEL_INDEX, TransportModel

__all__ = ["VECTOR_MIN", "AcbfParams", "BarrierRows", "ObstacleBarriers"]

FloatArray = NDArray[np.float64]


VECTOR_MIN = 20  # from this many obstacles on, the rows are computed as arrays over the obstacles


@dataclass(frozen=True)
class AcbfParams:
    """Settings of the ACBF rows.

    Attributes:
        gamma: gamma of (32) [1/s].
        alpha: slope of the class-K function alpha(h1) = alpha * h1 of (33) [1/s].
        include_eps_rate: include the d(eps*)/dt term in L_f h1.
        margin: safety margin added to every obstacle radius [m].
        slack_penalty: linear (exact) penalty per unit of rod or obstacle slack in the safety QP;
            exact while it exceeds the rows' multipliers (about ``||H (u - u_ref)||`` <= 98 for
            one active row with the paper's box). Larger values cost OSQP iterations: 1e4
            took a median of 45 and a 90th percentile of 580 iterations on ``paper``, 1e2
            took 20 and 35 [-].
    """

    gamma: float = 1.0
    alpha: float = 6.0
    include_eps_rate: bool = False
    margin: float = 0.05
    slack_penalty: float = 1e2

    def __post_init__(self) -> None:
        if self.gamma <= 0 or self.alpha <= 0:
            raise ValueError("gamma and alpha must be positive")
        if self.margin < 0 or self.slack_penalty <= 0:
            raise ValueError("margin must be non-negative and slack_penalty positive")


@dataclass(slots=True)
class BarrierRows:
    """Barrier values and Lie derivatives for every obstacle at one state.

    Not frozen: a frozen dataclass sets each field through ``object.__setattr__`` (six calls,
    about 0.5 to 1 us more per controller step, which builds one); nothing writes to it.

    Attributes:
        eps: closest-point parameter eps*, shape (n,).
        h: clearance h = ||d|| - r, shape (n,) [m].
        h1: candidate ACBF h1 = hdot + gamma h, shape (n,) [m/s].
        Lf: L_f h1, shape (n,).
        Lg: L_g h1, shape (n, 6).
        LY: L_Y h1, shape (n, p).
    """

    eps: FloatArray
    h: FloatArray
    h1: FloatArray
    Lf: FloatArray
    Lg: FloatArray
    LY: FloatArray


class ObstacleBarriers:
    """Closest points, h, h1 and the rows (36) for a set of spherical obstacles."""

    def __init__(
        self,
        model: TransportModel,
        params: AcbfParams,
        centers: FloatArray,
        radii: FloatArray,
        kernels: Kernels | None = None,
    ) -> None:
        """Sets it up.

        Args:
            model: model (24).
            params: ACBF settings.
            centers: obstacle centres, shape (n, 3) [m].
            radii: obstacle radii as the controller must keep clear of them (inflated), (n,) [m].
            kernels: compiled kernels (:mod:`controllers.kernels`): :meth:`constraints_at` runs the
                scalar loop compiled, for any number of obstacles, without the force columns.
        """
        self.model = model
        self.params = params
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 3)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        self.count = self.centers.shape[0]
        self._centers = [tuple(c) for c in self.centers.tolist()]
        self._radii = self.radii.tolist()
        self._inv_m = (1.0 / model.masses[0], 1.0 / model.masses[1])
        self._centers_t = np.ascontiguousarray(self.centers.T)  # (3, n)
        self._neg_inv_m = np.repeat((-self._inv_m[0], -self._inv_m[1]), 3)  # -1/m_k per velocity component
        self._force_weights = np.asarray(model.inv_mass_per_param) if model.disturbance else None
        self._kernel = None if kernels is None or model.disturbance else kernels.barrier_table

    def rows(self, x: FloatArray) -> BarrierRows:
        """Barrier values and Lie derivatives at x (see the module docstring).

        Up to :data:`VECTOR_MIN` - 1 obstacles: scalar arithmetic on Python floats, which for a
        handful of 3-vectors beats numpy, whose cost is per call (CPU time on the 2-core machine:
        4 us plus 1.4 us per obstacle). From :data:`VECTOR_MIN` on: the same formulas on arrays
        over the obstacles (:meth:`rows_vectorised`: 27 us plus 0.1 us per obstacle); the two
        paths agree to rounding (a test checks 1e-12 on random states).
        """
        rows = self.rows_vectorised(x) if self.count >= VECTOR_MIN else self.rows_scalar(x)
        if self._force_weights is not None:  # force columns of Y: L_g h1 / m_k
            rows = dataclasses.replace(rows, LY=np.concatenate((rows.LY, rows.Lg * self._force_weights), axis=1))
        return rows

    def rows_vectorised(self, x: FloatArray) -> BarrierRows:
        """:meth:`rows` as array arithmetic over the obstacles: (3, n) arrays, one numpy call per operation.

        The same formulas as :meth:`rows_scalar`; sums of three products go through BLAS or
        ``einsum``, so the two paths agree to rounding (about 1e-16 relative), not bit for bit.
        """
        x1, v1, x2, v2 = x[0:3], x[3:6], x[6:9], x[9:12]
        a = x1 - x2  # x12
        b = v1 - v2  # v12
        q = float(a @ a)
        gamma = self.params.gamma
        W = self._centers_t - x2[:, None]  # o - x2, (3, n)
        s_ = a @ W
        raw = s_ / q if q > 0.0 else np.zeros_like(s_)  # drones at one point: eps = 0
        eps = np.minimum(np.maximum(raw, 0.0), 1.0)
        D = a[:, None] * eps - W  # x_eps - o
        dist = np.sqrt(np.einsum("ij,ij->j", D, D))
        N = D / dist
        E = v2[:, None] + b[:, None] * eps  # v_eps
        hdot = np.einsum("ij,ij->j", N, E)
        h = dist - self.radii
        lf = (np.einsum("ij,ij->j", E, E) - hdot * hdot) / dist + gamma * hdot
        if self.params.include_eps_rate:
            qdot = 2.0 * float(a @ b)
            sdot = -float(v2 @ a) + b @ W
            eps_dot = (sdot * q - s_ * qdot) / (q * q)
            P = a[:, None] - (a @ N) * N  # P_n x12
            rate = eps_dot * (b @ N + np.einsum("ij,ij->j", P, E) / dist)
            lf = np.where((raw > 0.0) & (raw < 1.0), lf + rate, lf)
        Lg = np.empty((self.count, 6))
        Lg_t = Lg.T  # written through its transpose: no (3, n) temporary to copy
        np.multiply(N, eps, out=Lg_t[0:3])  # drone 1 part, eps n
        np.subtract(N, Lg_t[0:3], out=Lg_t[3:6])  # drone 2 part, (1 - eps) n
        y = x[VEL_INDEX] * self._neg_inv_m  # drag-regressor weights -v_k / m_k
        return BarrierRows(eps, h, hdot + gamma * h, lf, Lg, Lg * y)

    def rows_scalar(self, x: FloatArray) -> BarrierRows:
        """:meth:`rows` in scalar arithmetic on Python floats, obstacle by obstacle."""
        return self._scalar_table(x.tolist(), None, 0.0)[0]

    def constraints_at(
        self,
        x: FloatArray,
        theta_hat: FloatArray,
        phi: float,
        x_list: list[float] | None = None,
        theta_list: list[float] | None = None,
    ) -> tuple[BarrierRows, FloatArray, FloatArray]:
        r""":meth:`rows` at x and their rows (36) ``(G, b)`` of :meth:`constraints`, in one pass.

        Below :data:`VECTOR_MIN` obstacles and without the force columns, :math:`L_Yh_1\hat\theta`
        and :math:`\|L_Yh_1\|` are summed in the scalar loop of :meth:`rows_scalar` (equal to
        :meth:`constraints` of :meth:`rows` to rounding; a test checks 1e-12 on random states);
        otherwise it is that composition. With compiled kernels and without the force columns,
        the scalar loop compiled, for any number of obstacles (the same bits as the loop).
        ``x_list`` and ``theta_list``: ``x.tolist()`` and ``theta_hat.tolist()`` where the caller
        has them (the controller's step converts each once for every scalar path of the step).

        Returns:
            ``(rows, G, b)``, ``G`` of shape (n, 6), ``b`` of shape (n,).
        """
        if self._kernel is not None:
            p, (im1, im2) = self.params, self._inv_m
            t = np.empty((self.count, 23))
            self._kernel(x, self.centers, self.radii, im1, im2, p.gamma, p.alpha, p.include_eps_rate, theta_hat, phi, t)
            return BarrierRows(t[:, 0], t[:, 1], t[:, 2], t[:, 3], t[:, 4:10], t[:, 10:16]), t[:, 17:23], t[:, 16]
        if self.count >= VECTOR_MIN or self._force_weights is not None:
            rows = self.rows(x)
            G, b = self.constraints(rows, theta_hat, phi)
            return rows, G, b
        theta = theta_hat.tolist() if theta_list is None else theta_list
        rows, t = self._scalar_table(x.tolist() if x_list is None else x_list, theta, phi)
        return rows, t[:, 17:23], t.T[16]

    def _scalar_table(self, x: list[float], theta: list[float] | None, phi: float) -> tuple[BarrierRows, FloatArray]:
        """The scalar loop on the state as a list (``x.tolist()``): the rows and, with ``theta``, b
        of (36) in column 16 of the table and G = -L_g h1 in columns 17-22 (negated entry by entry:
        a slice, not a numpy call, per step)."""
        x1x, x1y, x1z, v1x, v1y, v1z, x2x, x2y, x2z, v2x, v2y, v2z = x
        ax, ay, az = x1x - x2x, x1y - x2y, x1z - x2z  # x12
        bx, by, bz = v1x - v2x, v1y - v2y, v1z - v2z  # v12
        q = ax * ax + ay * ay + az * az
        gamma = self.params.gamma
        alpha = self.params.alpha
        with_rate = self.params.include_eps_rate
        qdot = 2.0 * (ax * bx + ay * by + az * bz)
        v2_x12 = v2x * ax + v2y * ay + v2z * az
        # Drag-regressor weights of L_Y h1: -v_k / m_k per component.
        y1x, y1y, y1z = -v1x * self._inv_m[0], -v1y * self._inv_m[0], -v1z * self._inv_m[0]
        y2x, y2y, y2z = -v2x * self._inv_m[1], -v2y * self._inv_m[1], -v2z * self._inv_m[1]
        t1x, t1y, t1z, t2x, t2y, t2z = theta if theta is not None else (0.0,) * 6
        table: list[float] = []  # per obstacle: eps, h, h1, Lf, Lg (6), LY (6) [, b, G (6)], one flat list
        for (cx, cy, cz), r in zip(self._centers, self._radii, strict=True):
            wx, wy, wz = cx - x2x, cy - x2y, cz - x2z  # o - x2
            s_ = wx * ax + wy * ay + wz * az
            raw = s_ / q if q > 0.0 else 0.0  # drones at one point: the segment is that point (eps = 0)
            eps = 0.0 if raw <= 0.0 else (1.0 if raw >= 1.0 else raw)
            dx, dy, dz = eps * ax - wx, eps * ay - wy, eps * az - wz  # x_eps - o
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            nx, ny, nz = dx / dist, dy / dist, dz / dist
            ex, ey, ez = v2x + eps * bx, v2y + eps * by, v2z + eps * bz  # v_eps
            hdot = nx * ex + ny * ey + nz * ez
            h = dist - r
            # ||P_n v_eps||^2 = ||v_eps||^2 - (n^T v_eps)^2
            lf = (ex * ex + ey * ey + ez * ez - hdot * hdot) / dist + gamma * hdot
            if with_rate and 0.0 < raw < 1.0:
                sdot = -v2_x12 + wx * bx + wy * by + wz * bz
                eps_dot = (sdot * q - s_ * qdot) / (q * q)
                n_x12 = nx * ax + ny * ay + nz * az
                px, py, pz = ax - n_x12 * nx, ay - n_x12 * ny, az - n_x12 * nz  # P_n x12
                lf += eps_dot * (nx * bx + ny * by + nz * bz + (px * ex + py * ey + pz * ez) / dist)
            g1x, g1y, g1z = eps * nx, eps * ny, eps * nz  # L_g h1, drone 1 part
            g2x, g2y, g2z = nx - g1x, ny - g1y, nz - g1z  # drone 2 part, (1 - eps) n
            l1x, l1y, l1z, l2x, l2y, l2z = g1x * y1x, g1y * y1y, g1z * y1z, g2x * y2x, g2y * y2y, g2z * y2z  # L_Y h1
            h1 = hdot + gamma * h
            if theta is None:
                table += (eps, h, h1, lf, g1x, g1y, g1z, g2x, g2y, g2z, l1x, l1y, l1z, l2x, l2y, l2z)
                continue
            # b = L_f h1 + L_Y h1 theta - ||L_Y h1|| phi + alpha h1 of (36); the 23 entries in one extend
            ly_theta = l1x * t1x + l1y * t1y + l1z * t1z + l2x * t2x + l2y * t2y + l2z * t2z
            ly_norm = math.sqrt(l1x * l1x + l1y * l1y + l1z * l1z + l2x * l2x + l2y * l2y + l2z * l2z)
            table += (
                eps, h, h1, lf, g1x, g1y, g1z, g2x, g2y, g2z, l1x, l1y, l1z, l2x, l2y, l2z,
                lf + ly_theta - ly_norm * phi + alpha * h1, -g1x, -g1y, -g1z, -g2x, -g2y, -g2z,
            )  # fmt: skip
        # fromiter with the count: a third less than np.array's per-element type discovery
        t = np.fromiter(table, float, len(table)).reshape(self.count, 16 if theta is None else 23)
        c = t.T  # its columns as rows: an integer index is a cheaper view than t[:, k]
        return BarrierRows(c[0], c[1], c[2], c[3], t[:, 4:10], t[:, 10:16]), t

    def constraints(self, rows: BarrierRows, theta_hat: FloatArray, phi: float) -> tuple[FloatArray, FloatArray]:
        r"""Rows (36) as :math:`G u \le b`: :math:`G = -L_gh_1`,
        :math:`b = L_fh_1 + L_Yh_1\hat\theta - \|L_Yh_1\|\varphi + \alpha_c h_1`.

        Returns:
            ``(G, b)`` of shapes (n, 6) and (n,).
        """
        LY_norm = np.sqrt(np.einsum("ij,ij->i", rows.LY, rows.LY))
        b = rows.Lf + rows.LY @ theta_hat - LY_norm * phi + self.params.alpha * rows.h1
        return -rows.Lg, b
