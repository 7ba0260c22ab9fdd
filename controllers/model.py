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

Beyond the paper: a constant disturbance force (``disturbance=True``). A constant force
:math:`F_k \in \mathbb{R}^3` on drone k (wind, a payload offset) adds :math:`F_k/m_k` to
:math:`\dot v_k`. It is linear in :math:`F`, so it joins the unknown parameters:

.. math::

    \theta = [\theta_1, \theta_2, F_1, F_2] \in \mathbb{R}^{12},\qquad
    Y(x) = \begin{bmatrix} 0 & 0 & 0 & 0\\ -\mathrm{diag}(v_1)/m_1 & 0 & I_3/m_1 & 0\\
    0 & 0 & 0 & 0\\ 0 & -\mathrm{diag}(v_2)/m_2 & 0 & I_3/m_2\end{bmatrix},

column :math:`6 + 3(k-1) + i` being :math:`e_{v_{k,i}}/m_k`, and
:math:`\dot v_k = u_k - v_k\odot\theta_k/m_k + F_k/m_k`. Every column of either regressor
lies in the range of :math:`g`: :math:`Y(x) = g(x)W(x)` with
:math:`W(x) = [-\mathrm{diag}(v)/m,\ \mathrm{diag}(1/m)]` (6 x p; its second block only with the
force), :math:`p = 6` or 12. So for any function :math:`W_0(x)` of the state,
:math:`L_YW_0 = (L_gW_0)\,W(x)`: column c of :math:`L_YW_0` is the entry of :math:`L_gW_0` of the
input channel :math:`i(c) = c \bmod 6` times :math:`W_{i(c),c}`, which is how the CLF, ACBF and
rod rows get the force columns (:math:`L_gW_0[i]/m_{k(i)}`). Each velocity row of :math:`Y` still
touches its own columns only, so :math:`YY^T` stays diagonal, with entries
:math:`(v_i^2 + 1)/m_i^2` with the force and :math:`v_i^2/m_i^2` without.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["N_INPUT", "N_PARAM", "N_PARAM_DISTURBANCE", "N_STATE", "VEL_INDEX", "TransportModel"]

N_STATE = 12
N_INPUT = 6
N_PARAM = 6  # drag only, the paper's theta
N_PARAM_DISTURBANCE = 12  # drag and a constant force per drone and axis

FloatArray = NDArray[np.float64]

VEL_INDEX = np.r_[3:6, 9:12]  # drone velocities in the 12-vector state


@dataclass(frozen=True)
class TransportModel:
    r"""Model (24): two double integrators with unknown linear drag per axis.

    Attributes:
        masses: known drone masses :math:`(m_1, m_2)` [kg], shape (2,).
        disturbance: theta also holds a constant force per drone and axis (p = 12, see the
            module docstring); False is the paper's model (p = 6).
    """

    masses: tuple[float, float]
    disturbance: bool = False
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

    @property
    def n_param(self) -> int:
        """Number p of unknown parameters: 6 (drag) or 12 (drag and force)."""
        return N_PARAM_DISTURBANCE if self.disturbance else N_PARAM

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
        r"""Regressor :math:`Y(x)`, shape (12, p): :math:`-\mathrm{diag}(v_k)/m_k` blocks, then
        :math:`I_3/m_k` blocks with the force."""
        out = np.zeros((N_STATE, self.n_param))
        m1, m2 = self.masses
        out[3:6, 0:3] = np.diag(-x[3:6] / m1)
        out[9:12, 3:6] = np.diag(-x[9:12] / m2)
        if self.disturbance:
            out[3:6, 6:9] = np.eye(3) / m1
            out[9:12, 9:12] = np.eye(3) / m2
        return out

    def drag_acceleration(self, x: FloatArray, theta: FloatArray) -> FloatArray:
        r"""The velocity rows of :math:`Y(x)\theta`: :math:`-v_k\odot\theta_k/m_k`
        (:math:`+F_k/m_k` with the force), shape (6,)."""
        acc = -x[VEL_INDEX] * theta[0:N_PARAM] * self._inv_m
        if self.disturbance:
            acc = acc + theta[N_PARAM:] * self._inv_m
        return acc

    def xdot(self, x: FloatArray, theta: FloatArray, u: FloatArray) -> FloatArray:
        r""":math:`\dot x = f(x) + Y(x)\theta + g(x)u`, shape (12,); theta of shape (p,)."""
        out = self.f(x)
        acc = u + self.drag_acceleration(x, theta)
        out[3:6] = acc[0:3]
        out[9:12] = acc[3:6]
        return out
