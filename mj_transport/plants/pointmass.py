r"""The paper's own plant: model (24) with the true drag, forward Euler at the control step.

.. math::

    x_{k+1} = x_k + \Delta t\,\big(f(x_k) + Y(x_k)\theta + g(x_k)(u_k + d)\big)

exactly as the paper's MATLAB simulation, with the disturbance :math:`d = [w/m_1, w/m_2]` of a
constant wind force :math:`w` on each drone (zero unless the scenario sets ``plant.wind``). The
rod exists only through the controller's rod constraint, so its length is free to drift (the
point of Fig. 11).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.model import TransportModel

__all__ = ["PointMassPlant"]

FloatArray = NDArray[np.float64]


class PointMassPlant:
    """Model (24) integrated with forward Euler."""

    kind = "pointmass"
    collision_radius = 0.0

    def __init__(
        self,
        masses: tuple[float, float],
        drag: ArrayLike,
        start: ArrayLike,
        dt: float,
        wind: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        """Sets it up.

        Args:
            masses: drone masses [kg].
            drag: true theta, shape (6,) [N s/m].
            start: start positions, shape (2, 3) [m].
            dt: control step [s].
            wind: constant force on each drone, shape (3,) [N].
        """
        self.model = TransportModel(masses)
        self.model_masses = masses
        self.theta = np.asarray(drag, dtype=float)
        self.start = np.asarray(start, dtype=float).reshape(2, 3)
        self.dt = dt
        w = np.asarray(wind, dtype=float)
        self.disturbance = np.concatenate((w / masses[0], w / masses[1]))  # [m/s^2]
        self.x = self.reset()

    def reset(self) -> FloatArray:
        """Start positions at rest."""
        self.x = np.zeros(12)
        self.x[0:3] = self.start[0]
        self.x[6:9] = self.start[1]
        return self.x.copy()

    def step(self, u: FloatArray) -> FloatArray:
        """One forward-Euler step of model (24)."""
        self.x = self.x + self.dt * self.model.xdot(self.x, self.theta, u + self.disturbance)
        return self.x.copy()

    def signals(self) -> dict[str, FloatArray]:
        """The point-mass plant measures nothing beyond the state."""
        return {}

    def initial_signals(self) -> dict[str, FloatArray]:
        """Nothing beyond the state."""
        return {}

    def run_signals(self, series: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """Nothing beyond the state."""
        return {}

    def close(self) -> None:
        """Nothing to release."""
