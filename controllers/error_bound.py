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

__all__ = ["ErrorBound", "max_estimation_error"]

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
