r"""The estimation-error bound :math:`\varphi` of Lemma 1, eq. (11).

.. math::

    \|\tilde\theta_j(t)\| \le \varphi(t) := \|\tilde\vartheta\|
    \exp\Big(-\int_0^t \frac{\lambda_{min}(\Omega\Omega^T)}{1+\rho\|\Omega\|_F^2}\,d\tau\Big)

with :math:`\tilde\vartheta_i = \theta_{max,i} - \theta_{min,i}` for the box S (Remark 1).

In discrete time the update law (10) with forward Euler gives
:math:`\tilde\theta_{k+1} = (I - \Delta t\,\Omega\Omega^T/c)\,\tilde\theta_k`,
:math:`c = 1 + \rho\|\Omega\|_F^2`, whose contraction factor is
:math:`\max_i |1 - \Delta t\lambda_i/c|`. That equals :math:`1 - \Delta t\lambda_{min}/c \le
e^{-\Delta t\lambda_{min}/c}` while :math:`\Delta t\lambda_{max}/c \le 1`, so the paper's factor
is used then; otherwise the larger discrete factor is used, so the bound never fails.

With the force columns (p = 12, :mod:`controllers.identification`) the box is the larger S
(:math:`\|\tilde\vartheta\|` over drag and force widths) and
:math:`\lambda_{min}(\Omega\Omega^T) = 0` at every instant, so :math:`\varphi` keeps its
initial value: still a bound (the contraction factor is at most 1), but the robust terms of (28)
and (36) then carry the whole width of S throughout.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["AxisErrorBound", "ErrorBound", "max_estimation_error"]

FloatArray = NDArray[np.float64]


def max_estimation_error(theta_min: FloatArray, theta_max: FloatArray) -> float:
    r""":math:`\|\tilde\vartheta\|` of Remark 1 for the box :math:`S=[\theta_{min},\theta_{max}]`."""
    return float(np.linalg.norm(np.asarray(theta_max) - np.asarray(theta_min)))


class ErrorBound:
    r"""Keeps :math:`\varphi` of (11) and advances it one control step at a time."""

    def __init__(self, theta_min: FloatArray, theta_max: FloatArray, rho: float) -> None:
        self.phi = max_estimation_error(theta_min, theta_max)
        self.initial = self.phi
        self.rho = rho
        self.discrete_corrections = 0  # steps where dt*lambda_max/c > 1

    def reset(self) -> None:
        r"""Back to :math:`\varphi = \|\tilde\vartheta\|` (a restart of the identification)."""
        self.phi = self.initial

    def advance(self, lam_min: float, lam_max: float, frobenius_sq: float, dt: float) -> float:
        r"""Advances :math:`\varphi` over one step.

        Args:
            lam_min: least eigenvalue of :math:`\Omega_k\Omega_k^T`, the Gram matrix at the start
                of the step, the one the Euler step of (10) contracts :math:`\tilde\theta_k` with
                (read it before the filters advance; :math:`\Omega_{k+1}` breaks the bound).
            lam_max: largest eigenvalue of :math:`\Omega_k\Omega_k^T`.
            frobenius_sq: :math:`\|\Omega_k\|_F^2`.
            dt: control step [s].

        Returns:
            The new :math:`\varphi`.
        """
        c = 1.0 + self.rho * frobenius_sq
        factor = math.exp(-dt * max(lam_min, 0.0) / c)
        if dt * lam_max / c > 1.0:
            discrete = max(abs(1.0 - dt * lam_min / c), abs(1.0 - dt * lam_max / c))
            if discrete > factor:
                factor = discrete
                self.discrete_corrections += 1
        self.phi *= factor
        return self.phi


class AxisErrorBound:
    r"""A tighter bound than (11), per velocity axis, exact for the discrete update law.

    Beyond the paper (``estimation.bound = "per_axis"``). With :math:`A_0 = a_0 I` the columns of
    :math:`\Omega^T` that live in velocity row i (the drag column i and, with the force, column
    6 + i; :mod:`controllers.identification`) form the vector :math:`a_i` (length q = 1 or 2), and
    :math:`\Omega\Omega^T` is block diagonal with the blocks :math:`a_ia_i^T`. The Euler step of
    (10) then moves each block of the error on its own (the filter error being zero, (9)):

    .. math::

        \tilde\theta_{i,k+1} = \Big(I - \frac{\Delta t}{c_k} a_{i,k}a_{i,k}^T\Big)\tilde\theta_{i,k}
        \;\Rightarrow\; \tilde\theta_{i,k} = \Phi_{i,k}\tilde\theta_{i,0},\qquad
        \|\tilde\theta_k\|^2 \le \sum_i \sigma_{max}(\Phi_{i,k})^2\,\|\tilde\vartheta_i\|^2 =: \varphi_k^2

    with :math:`\tilde\vartheta_i` the widths of S in block i. At k = 0 this is
    :math:`\|\tilde\vartheta\|`, the bound of (11), and it never exceeds the discrete version of
    (11) (each block's contraction is at most the whole matrix's). With the force columns
    :math:`\lambda_{min}(\Omega\Omega^T) = 0` keeps (11) at its initial value, while each 2 x 2
    product contracts as the direction of :math:`a_i` turns with the velocity. The same
    hypotheses as Lemma 1: constant truth in S, zero filter error, every estimate in S at the start.
    """

    def __init__(self, theta_min: FloatArray, theta_max: FloatArray, rho: float) -> None:
        """Sets it up for S = [theta_min, theta_max] of 6 (q = 1) or 12 (q = 2) components."""
        width = np.asarray(theta_max, dtype=float) - np.asarray(theta_min, dtype=float)
        self.q = width.size // 6
        self._width_sq = (width.reshape(self.q, 6).T ** 2).sum(axis=1)  # ||vartheta_i||^2, (6,)
        self.rho = rho
        self.discrete_corrections = 0  # kept for the loop's totals; the product needs none
        self.reset()

    def reset(self) -> None:
        r""":math:`\Phi_i = I` (a restart of the identification): :math:`\varphi = \|\tilde\vartheta\|`."""
        self.Phi = np.tile(np.eye(self.q), (6, 1, 1))
        self.phi = math.sqrt(float(self._width_sq.sum()))

    def advance(self, a: FloatArray, frobenius_sq: float, dt: float) -> float:
        r"""Advances :math:`\Phi_i` by the step the update law takes with :math:`\Omega_k`.

        Args:
            a: the entries :math:`a_i` of :math:`\Omega_k^T` per velocity row, shape (6, q), read
                before the filters advance (the update law uses :math:`\Omega_k`).
            frobenius_sq: :math:`\|\Omega_k\|_F^2`.
            dt: control step [s].

        Returns:
            The new :math:`\varphi`.
        """
        c = 1.0 + self.rho * frobenius_sq
        step = np.eye(self.q)[None] - (dt / c) * a[:, :, None] * a[:, None, :]
        self.Phi = step @ self.Phi
        if self.q == 1:
            sigma_sq = self.Phi[:, 0, 0] ** 2
        else:  # the larger singular value of each 2 x 2, in closed form
            fro = np.einsum("ijk,ijk->i", self.Phi, self.Phi)
            det = self.Phi[:, 0, 0] * self.Phi[:, 1, 1] - self.Phi[:, 0, 1] * self.Phi[:, 1, 0]
            sigma_sq = 0.5 * (fro + np.sqrt(np.maximum(fro * fro - 4.0 * det * det, 0.0)))
        self.phi = math.sqrt(float(sigma_sq @ self._width_sq))
        return self.phi
