r"""The uncertain control-affine model (1) of the two-drone transport, written out as in (24).

State, input and parameters:

.. math::

    x = [x_1, v_1, x_2, v_2] \in \mathbb{R}^{12},\quad
    u = [u_1, u_2] \in \mathbb{R}^6,\quad
    \theta = [\theta_1, \theta_2] \in \mathbb{R}^6

and the dynamics :math:`\dot x = f(x) + Y(x)\theta + g(x)u` with

.. math::

    f(x) = [v_1, 0, v_2, 0],\qquad
    g(x) = \begin{bmatrix} 0 & 0\\ I_3 & 0\\ 0 & 0\\ 0 & I_3\end{bmatrix},\qquad
    Y(x) = \begin{bmatrix} 0 & 0\\ -\mathrm{diag}(v_1)/m_1 & 0\\ 0 & 0\\
    0 & -\mathrm{diag}(v_2)/m_2\end{bmatrix}

so that :math:`\dot v_k = u_k - v_k \odot \theta_k / m_k` (element-wise), model (24).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["N_INPUT", "N_PARAM", "N_STATE", "VEL_INDEX", "TransportModel"]

N_STATE = 12
N_INPUT = 6
N_PARAM = 6

FloatArray = NDArray[np.float64]

VEL_INDEX = np.r_[3:6, 9:12]  # drone velocities in the 12-vector state


@dataclass(frozen=True)
class TransportModel:
    r"""Model (24): two double integrators with unknown linear drag per axis.

    Attributes:
        masses: known drone masses :math:`(m_1, m_2)` [kg], shape (2,).
    """

    masses: tuple[float, float]
    _inv_m: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.masses) != 2 or min(self.masses) <= 0.0:
            raise ValueError(f"masses must be two positive numbers [kg], got {self.masses}")
        object.__setattr__(self, "_inv_m", self.inv_mass_per_param)

    @property
    def inv_mass_per_param(self) -> FloatArray:
        """:math:`1/m_k` repeated per parameter component, shape (6,) (a fresh array)."""
        m1, m2 = self.masses
        return np.array([1 / m1] * 3 + [1 / m2] * 3)

    def f(self, x: FloatArray) -> FloatArray:
        """Drift :math:`f(x) = [v_1, 0, v_2, 0]`, shape (12,)."""
        out = np.zeros(N_STATE)
        out[0:3] = x[3:6]
        out[6:9] = x[9:12]
        return out

    def g(self, x: FloatArray) -> FloatArray:
        """Input matrix :math:`g(x)`, shape (12, 6): identities in the velocity rows."""
        out = np.zeros((N_STATE, N_INPUT))
        out[3:6, 0:3] = np.eye(3)
        out[9:12, 3:6] = np.eye(3)
        return out

    def Y(self, x: FloatArray) -> FloatArray:
        r"""Regressor :math:`Y(x)`, shape (12, 6): :math:`-\mathrm{diag}(v_k)/m_k` blocks."""
        out = np.zeros((N_STATE, N_PARAM))
        m1, m2 = self.masses
        out[3:6, 0:3] = np.diag(-x[3:6] / m1)
        out[9:12, 3:6] = np.diag(-x[9:12] / m2)
        return out

    def drag_acceleration(self, x: FloatArray, theta: FloatArray) -> FloatArray:
        r"""The velocity rows of :math:`Y(x)\theta`: :math:`-v_k\odot\theta_k/m_k`, shape (6,)."""
        return -x[VEL_INDEX] * theta * self._inv_m

    def xdot(self, x: FloatArray, theta: FloatArray, u: FloatArray) -> FloatArray:
        r""":math:`\dot x = f(x) + Y(x)\theta + g(x)u`, shape (12,)."""
        out = self.f(x)
        acc = u + self.drag_acceleration(x, theta)
        out[3:6] = acc[0:3]
        out[9:12] = acc[3:6]
        return out
