r"""Deadlock detection and the small perturbation of Sec. IV-C.

A deadlock is an unstable equilibrium where the safety filter cancels the nominal input: the
transport stands still away from its goal. It is declared when, for a window of
:math:`T_w`, every drone speed stays below :math:`v_{tol}` while the largest goal error stays
above :math:`e_{tol}` and a barrier is near: some :math:`h_l < h_{tol}`, or an ACBF row was
active at the last step.

Why the barrier condition: the filter can only cancel the nominal input through an active ACBF
row (its multiplier balances the CLF's pull); where no row is active the filter returns
:math:`u_{ref}` unchanged, so a rest away from the goal is an equilibrium of the nominal
controller itself, for instance a constant wind against a controller without integral action.
A perturbation cannot remove that equilibrium, it only kicks the transport about it again and
again. :math:`h_{tol}` also catches a stall right at a barrier in a step whose row the solver
did not mark active. The perturbation then adds a random acceleration of norm :math:`a_p`
(drawn from the seeded generator, the same to both drones so the rod is not stretched) to the
nominal input for :math:`T_p`, before the safety filter, which keeps it safe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["DeadlockMonitor", "DeadlockParams"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DeadlockParams:
    """Settings of the deadlock detector.

    Attributes:
        enabled: detect and perturb.
        speed_tol: v_tol, speed below which a drone is at rest [m/s].
        goal_tol: e_tol, goal error above which the transport has not arrived [m].
        window: T_w, time at rest before a deadlock is declared [s].
        barrier_tol: h_tol, clearance to an (inflated) obstacle below which a barrier counts as
            near even with its row inactive [m].
        magnitude: a_p, norm of the perturbation [m/s^2].
        duration: T_p, time the perturbation is applied [s].
        seed: seed of the perturbation directions.
    """

    enabled: bool = True
    speed_tol: float = 0.02
    goal_tol: float = 0.1
    window: float = 1.0
    barrier_tol: float = 0.1
    magnitude: float = 1.0
    duration: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        if min(self.speed_tol, self.goal_tol, self.window, self.magnitude, self.duration, self.barrier_tol) <= 0:
            raise ValueError("deadlock tolerances, window, magnitude and duration must be positive")


class DeadlockMonitor:
    """Counts time at rest and hands out perturbations."""

    def __init__(self, params: DeadlockParams, goal: FloatArray, dt: float) -> None:
        self.params = params
        self.goal = np.asarray(goal, dtype=float).reshape(2, 3)
        self.rng = np.random.default_rng(params.seed)
        self.window_steps = max(1, math.ceil(params.window / dt - 1e-9))
        self.duration_steps = max(1, math.ceil(params.duration / dt - 1e-9))
        self._rest = 0
        self._left = 0
        self._zero = np.zeros(6)
        self._zero.flags.writeable = False
        self._push = self._zero
        self.count = 0
        self.active = False  # a perturbation was handed out at the last call

    def barrier_near(self, h: FloatArray, active: NDArray[np.bool_]) -> bool:
        """Whether a barrier is near: some clearance below h_tol or some ACBF row active.

        Args:
            h: clearance to every (inflated) obstacle, shape (n,) [m].
            active: the ACBF rows active at the last step, shape (n,).
        """
        return bool(np.any(h < self.params.barrier_tol) or np.any(active))

    def perturbation(self, x: FloatArray, barrier_near: bool) -> FloatArray:
        """The perturbation to add to the nominal input at x, shape (6,) (zeros when none).

        Args:
            x: state, shape (12,).
            barrier_near: :meth:`barrier_near` at x; time at rest counts only while it holds.
        """
        self.active = False
        if not self.params.enabled:
            return self._zero
        if self._left > 0:
            self._left -= 1
            self.active = True
            return self._push
        p = self.params
        v1, v2 = x[3:6], x[9:12]
        slow = max(float(v1 @ v1), float(v2 @ v2)) < p.speed_tol**2
        if slow:
            e1, e2 = x[0:3] - self.goal[0], x[6:9] - self.goal[1]
            far = max(float(e1 @ e1), float(e2 @ e2)) > p.goal_tol**2
            self._rest = self._rest + 1 if far and barrier_near else 0
        else:
            self._rest = 0
        if self._rest < self.window_steps:
            return self._zero
        direction = self.rng.normal(size=3)
        direction *= p.magnitude / np.linalg.norm(direction)
        self._push = np.concatenate((direction, direction))
        self._left = self.duration_steps - 1
        self._rest = 0
        self.count += 1
        self.active = True
        return self._push
