r"""The paper's own plant: model (24) with the true drag, forward Euler at the control step.

.. math::

    x_{k+1} = x_k + \Delta t\,\big(f(x_k) + Y(x_k)\theta(t_k) + g(x_k)(G\,u^a_k + d_k)\big)

exactly as the paper's MATLAB simulation, where :math:`\theta(t_k)` is the true drag of the step
and :math:`d_k = [F_{1,k}/m_1, F_{2,k}/m_2]` the disturbance force of the step (wind and gusts)
per unit mass, :math:`u^a_k` the applied input (the command after delay and lag), all from
:class:`~mj_transport.disturbances.Disturbances`. :math:`G = \mathrm{diag}(\hat m_k/m_k)` is the
mass mismatch: the controller's force command :math:`\hat m_k u_k` (with the mass it believes)
accelerates the true mass :math:`m_k`; :math:`G = I` unless ``controller.model`` says otherwise.
The rod exists only through the controller's rod constraint, so its length is free to drift (the
point of Fig. 11).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from controllers.model import TransportModel
from mj_transport.disturbances import Disturbances
from mj_transport.plants.base import PlantDivergedError, checked_input
from mj_transport.scenario import Scenario

__all__ = ["PointMassPlant"]

FloatArray = NDArray[np.float64]


class PointMassPlant:
    """Model (24) integrated with forward Euler (implements :class:`~mj_transport.plants.base.Plant`)."""

    kind = "pointmass"
    collision_radius = 0.0

    def __init__(self, scenario: Scenario) -> None:
        """Sets it up at the scenario's start.

        Args:
            scenario: the scenario (transport, true drag, disturbances, control step).
        """
        tr = scenario.transport
        masses = scenario.true_masses()
        self.model = TransportModel(masses)
        self.masses = np.repeat(np.asarray(masses, dtype=float), 3)
        self.start = np.asarray(tr.start, dtype=float).reshape(2, 3)
        self.dt = scenario.control_dt
        self.disturbances = Disturbances.from_plant_config(scenario.plant, self.dt, scenario.steps)
        believed = np.repeat(np.asarray(scenario.believed_masses(), dtype=float), 3)
        self.gain: FloatArray | None = None if np.array_equal(believed, self.masses) else believed / self.masses
        self.x = self.reset()

    def reset(self) -> FloatArray:
        """Start positions at rest."""
        self.x = np.zeros(12)
        self.x[0:3] = self.start[0]
        self.x[6:9] = self.start[1]
        self.k = 0
        self.disturbances.reset()
        return self.x.copy()

    def step(self, u: FloatArray) -> FloatArray:
        """One forward-Euler step of model (24) with the step's truth and disturbances.

        Raises:
            PlantDivergedError: ``u`` is not six finite accelerations, or the state is not finite.
        """
        u = checked_input(u, self.k, self.dt)
        d = self.disturbances
        u = d.apply(u)
        if self.gain is not None:
            u = self.gain * u
        self.x = self.x + self.dt * self.model.xdot(self.x, d.theta(self.k), u + d.force(self.k) / self.masses)
        self.k += 1
        if not math.isfinite(self.x.dot(self.x)):
            t0 = (self.k - 1) * self.dt
            raise PlantDivergedError(f"non-finite state after the control step from t = {t0:.3f} s")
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
