r"""The rigid-rod constraint (26)/(38), in three readings chosen by name.

With :math:`x_{12} = x_1 - x_2`, :math:`v_{12} = v_1 - v_2`, :math:`c = \tfrac12(\|x_{12}\|^2-L^2)`
and the estimated drag accelerations :math:`d_k = -v_k\odot\hat\theta_k/m_k` (plus
:math:`\hat F_k/m_k` with the force columns of :mod:`controllers.model`), each variant is one
equality row :math:`a^T u = b` with :math:`a = [x_{12}^T, -x_{12}^T]`:

``literal``
    (38) as printed, :math:`F^Tu = 0` with :math:`F = [x_{12}; -x_{12}]\,dt`: :math:`b = 0`.
    It ignores the centripetal term :math:`\|v_{12}\|^2` of :math:`\ddot c`, so the rod only
    ever stretches.
``velocity``
    The discrete velocity-level reading of (26), :math:`x_{12}(k)^T v_{12}(k+1) = 0` with
    :math:`v_{12}(k+1) = v_{12} + \Delta t(u_1-u_2+d_1-d_2)`:
    :math:`\Delta t\,a^Tu = -x_{12}^Tv_{12} - \Delta t\,x_{12}^T(d_1-d_2)`.
``exact``
    The second-order condition :math:`\ddot c = -k_d\dot c - k_p c` (Baumgarte stabilisation),
    with :math:`\ddot c = \|v_{12}\|^2 + x_{12}^T(u_1-u_2+d_1-d_2)`:
    :math:`a^Tu = -\|v_{12}\|^2 - x_{12}^T(d_1-d_2) - k_d x_{12}^Tv_{12} - k_p c`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.model import TransportModel

__all__ = ["ROD_CONSTRAINTS", "RodConstraint", "RodParams"]

FloatArray = NDArray[np.float64]

ROD_CONSTRAINTS = ("literal", "velocity", "exact")


@dataclass(frozen=True)
class RodParams:
    """Settings of the rigid-rod constraint.

    Attributes:
        variant: ``"literal"``, ``"velocity"`` or ``"exact"``.
        baumgarte_kp: position gain k_p of the ``exact`` variant [1/s^2].
        baumgarte_kd: velocity gain k_d of the ``exact`` variant [1/s].
    """

    variant: str = "exact"
    baumgarte_kp: float = 100.0
    baumgarte_kd: float = 20.0

    def __post_init__(self) -> None:
        if self.variant not in ROD_CONSTRAINTS:
            raise ValueError(f"rod constraint must be one of {ROD_CONSTRAINTS}, got {self.variant!r}")
        for name in ("baumgarte_kp", "baumgarte_kd"):
            if getattr(self, name) < 0:
                raise ValueError(f"the Baumgarte gain {name} must be non-negative, got {getattr(self, name)}")


class RodConstraint:
    """Builds the rod's equality row for the safety-filter QP."""

    def __init__(self, model: TransportModel, params: RodParams, length: float, dt: float) -> None:
        """Sets it up.

        Args:
            model: model (24), for the estimated drag terms.
            params: variant and gains.
            length: rod length L [m].
            dt: control step [s], used by ``literal`` and ``velocity``.
        """
        self.model = model
        self.params = params
        self.length = length
        self.dt = dt
        self._inv_m = (1.0 / model.masses[0], 1.0 / model.masses[1])
        self._force = model.disturbance

    def row(
        self,
        x: FloatArray,
        theta_hat: FloatArray,
        x_list: list[float] | None = None,
        theta_list: list[float] | None = None,
    ) -> tuple[FloatArray, float]:
        """The equality :math:`a^Tu = b` at x, for the estimate ``theta_hat`` (shape (p,)).

        ``x_list`` and ``theta_list``: ``x.tolist()`` and ``theta_hat.tolist()`` where the caller
        has them (the controller's step converts each once for every scalar path of the step).

        Returns:
            ``(a, b)``, ``a`` of shape (6,).
        """
        a, b = self.row_list(x, theta_hat, x_list, theta_list)
        return np.array(a), b

    def row_list(
        self,
        x: FloatArray,
        theta_hat: FloatArray,
        x_list: list[float] | None = None,
        theta_list: list[float] | None = None,
    ) -> tuple[list[float], float]:
        """:meth:`row` with ``a`` as the list of six Python floats it is computed in (the safety
        filter works on them: no array made and converted back, about 0.8 us a step)."""
        x1x, x1y, x1z, v1x, v1y, v1z, x2x, x2y, x2z, v2x, v2y, v2z = x.tolist() if x_list is None else x_list
        ax, ay, az = x1x - x2x, x1y - x2y, x1z - x2z  # x12
        a = [ax, ay, az, -ax, -ay, -az]
        variant = self.params.variant
        if variant == "literal":
            return [c * self.dt for c in a], 0.0
        theta = theta_hat.tolist() if theta_list is None else theta_list
        t1x, t1y, t1z, t2x, t2y, t2z = theta[0:6]
        im1, im2 = self._inv_m
        # x12^T (d1 - d2) with d_k = -v_k * theta_k / m_k
        d12 = -(
            ax * (v1x * t1x * im1 - v2x * t2x * im2)
            + ay * (v1y * t1y * im1 - v2y * t2y * im2)
            + az * (v1z * t1z * im1 - v2z * t2z * im2)
        )
        if self._force:  # d_k also holds F_k / m_k
            f1x, f1y, f1z, f2x, f2y, f2z = theta[6:12]
            d12 += ax * (f1x * im1 - f2x * im2) + ay * (f1y * im1 - f2y * im2) + az * (f1z * im1 - f2z * im2)
        bx, by, bz = v1x - v2x, v1y - v2y, v1z - v2z  # v12
        xv = ax * bx + ay * by + az * bz
        if variant == "velocity":
            return [c * self.dt for c in a], -xv - self.dt * d12
        c = 0.5 * (ax * ax + ay * ay + az * az - self.length**2)
        b = -(bx * bx + by * by + bz * bz) - d12 - self.params.baumgarte_kd * xv - self.params.baumgarte_kp * c
        return a, b
