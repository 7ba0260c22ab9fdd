r"""Deadlock detection (Sec. IV-C) and the two ways out: the paper's perturbation, and escape.

A deadlock is an equilibrium where the safety filter cancels the nominal input: the transport
stands still away from its goal. It is declared when, for a window of :math:`T_w`, every drone
speed stays below :math:`v_{tol}`, the largest goal error stays above :math:`e_{tol}`, and a
barrier is near: some :math:`h_l < h_{tol}`, or an ACBF row was active at the last step.

Why the barrier condition: the filter can only cancel the nominal input through an active ACBF
row (its multiplier balances the CLF's pull); where no row is active the filter returns
:math:`u_{ref}` unchanged, so a rest away from the goal is an equilibrium of the nominal
controller itself, for instance a constant wind against a controller without integral action.
Neither policy can remove that equilibrium (a perturbation only kicks the transport about it
again and again), so it is not a deadlock. :math:`h_{tol}` also catches a stall right at a
barrier in a step whose row the solver did not mark active.

Policies (``policy``):

* ``"perturb"`` (the paper): add a random acceleration of norm :math:`a_p` (drawn from the
  seeded generator, the same to both drones so the rod is not stretched) to the nominal input
  for :math:`T_p`, before the safety filter, which keeps it safe. The paper treats the deadlock
  as an *unstable* equilibrium, which this breaks.
* ``"escape"``: the rest point may be a *stable* equilibrium of the filtered loop (Reis, Aguiar,
  Tabuada 2021), which a small push does not leave. The ACLF is pointed at intermediate goals
  along a route around the inflated spheres instead (:mod:`controllers.escape`, where the
  route, its release and the argument that it cannot make the filter unsafe are written out);
  where the planner finds no route the perturbation is applied instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.escape import EscapeParams, EscapePlanner, Route

__all__ = ["POLICIES", "DeadlockMonitor", "DeadlockParams"]

FloatArray = NDArray[np.float64]

POLICIES = ("perturb", "escape")


@dataclass(frozen=True)
class DeadlockParams:
    """Settings of the deadlock detector and its policy.

    Attributes:
        enabled: detect deadlocks and apply the policy.
        policy: ``"perturb"`` (the paper's small random perturbation) or ``"escape"``
            (intermediate CLF goals along a route around the spheres).
        speed_tol: v_tol, speed below which a drone is at rest [m/s].
        goal_tol: e_tol, goal error above which the transport has not arrived [m].
        window: T_w, time at rest before a deadlock is declared [s].
        barrier_tol: h_tol, clearance to an (inflated) obstacle below which a barrier counts as
            near even with its row inactive [m].
        magnitude: a_p, norm of the perturbation [m/s^2].
        duration: T_p, time the perturbation is applied [s].
        seed: seed of the perturbation directions.
        escape_cell: grid spacing of the escape planner [m].
        escape_clearance: clearance of the rod beyond the inflated spheres along the route [m].
        escape_lookahead: arc length from the closest route point to the CLF's carrot, at most: the
            carrot is held nearer where the midpoint would not see it (:mod:`controllers.escape`) [m].
    """

    enabled: bool = True
    policy: str = "perturb"
    speed_tol: float = 0.02
    goal_tol: float = 0.1
    window: float = 1.0
    barrier_tol: float = 0.1
    magnitude: float = 1.0
    duration: float = 0.2
    seed: int = 0
    escape_cell: float = EscapeParams.cell  # the planner's own defaults, written once there
    escape_clearance: float = EscapeParams.clearance
    escape_lookahead: float = EscapeParams.lookahead

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {self.policy!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed}")
        for name in ("speed_tol", "goal_tol", "window", "barrier_tol", "magnitude", "duration", "escape_cell"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.escape_lookahead > 0:
            raise ValueError(f"escape_lookahead must be positive, got {self.escape_lookahead}")
        if not self.escape_clearance >= 0:
            raise ValueError(f"escape_clearance must be non-negative, got {self.escape_clearance}")
        self.escape()  # the planner's own checks

    def escape(self) -> EscapeParams:
        """The planner's settings."""
        return EscapeParams(cell=self.escape_cell, clearance=self.escape_clearance, lookahead=self.escape_lookahead)


class DeadlockMonitor:
    """Counts time at rest next to a barrier and applies the policy.

    Per step the controller calls :meth:`perturbation` (the push to add to the nominal input)
    and :meth:`target` (the goal the ACLF is pointed at: an escape carrot, or None for the
    final goal).
    """

    def __init__(
        self,
        params: DeadlockParams,
        goal: FloatArray,
        dt: float,
        centers: FloatArray | None = None,
        radii: FloatArray | None = None,
        rod_length: float = 1.0,
        start: FloatArray | None = None,
    ) -> None:
        """Sets it up.

        Args:
            params: settings.
            goal: goal positions of drone 1 and 2, shape (2, 3) [m].
            dt: control step [s].
            centers: obstacle centres, shape (n, 3) [m] (the escape planner's spheres).
            radii: inflated obstacle radii, shape (n,) [m].
            rod_length: L [m].
            start: initial state, shape (12,) (sizes the planner's grid).
        """
        self.params = params
        self.goal = np.asarray(goal, dtype=float).reshape(2, 3)
        self._goal_list = self.goal.reshape(6).tolist()
        self._rng: np.random.Generator | None = None  # made at the first perturbation (see rng)
        self.window_steps = max(1, math.ceil(params.window / dt - 1e-9))
        self.duration_steps = max(1, math.ceil(params.duration / dt - 1e-9))
        self._rest = 0
        self._left = 0
        self._zero = np.zeros(6)
        self._zero.flags.writeable = False
        self._push = self._zero
        self.count = 0  # perturbations handed out
        self.escapes = 0  # escape routes started
        self.active = False  # a perturbation was handed out at the last call
        self.stalled = False  # at rest, off the goal, a barrier near, at the last call
        self.route: Route | None = None
        goal_mid = self.goal.mean(axis=0)
        self._offset = self.goal - goal_mid
        self.planner: EscapePlanner | None = None
        if params.policy == "escape":
            x0 = np.zeros(12) if start is None else np.asarray(start, dtype=float)
            self.planner = EscapePlanner(
                params.escape(),
                np.zeros((0, 3)) if centers is None else np.asarray(centers, dtype=float),
                np.zeros(0) if radii is None else np.asarray(radii, dtype=float),
                rod_length,
                goal_mid,
                0.5 * (x0[0:3] + x0[6:9]),
            )

    def rng(self) -> np.random.Generator:
        """The perturbations' generator, ``numpy.random.default_rng(seed)``, made at its first use
        (the same stream as one made at start; numpy.random is imported only by a run that
        perturbs)."""
        if self._rng is None:
            self._rng = np.random.default_rng(self.params.seed)
        return self._rng

    @property
    def escaping(self) -> bool:
        """An escape route is being followed."""
        return self.route is not None

    def barrier_near(self, h: FloatArray, active: NDArray[np.bool_]) -> bool:
        """Whether a barrier is near: some clearance below h_tol or some ACBF row active.

        Args:
            h: clearance to every (inflated) obstacle, shape (n,) [m].
            active: the ACBF rows active at the last step, shape (n,).
        """
        return bool((h < self.params.barrier_tol).any() or active.any())

    def perturbation(
        self, x: FloatArray, barrier_near: bool | Callable[[], bool], x_list: list[float] | None = None
    ) -> FloatArray:
        """The perturbation to add to the nominal input at x, shape (6,) (zeros when none).

        With the ``escape`` policy a declared deadlock starts (or, while one is followed,
        replaces) an escape route instead, and the push stays zero unless no route exists.

        Args:
            x: state, shape (12,).
            barrier_near: :meth:`barrier_near` at x, or a function returning it (called only when the
                transport is at rest off its goal, the one case that reads it); time at rest counts
                only while it holds.
            x_list: ``x.tolist()`` where the caller has it (the controller's step converts x once).
        """
        self.active = False
        self.stalled = False
        if not self.params.enabled:
            return self._zero
        if self._left > 0:
            self._left -= 1
            self.active = True
            return self._push
        p = self.params
        x1x, x1y, x1z, v1x, v1y, v1z, x2x, x2y, x2z, v2x, v2y, v2z = x.tolist() if x_list is None else x_list
        slow = max(v1x * v1x + v1y * v1y + v1z * v1z, v2x * v2x + v2y * v2y + v2z * v2z) < p.speed_tol**2
        if slow:
            g1x, g1y, g1z, g2x, g2y, g2z = self._goal_list
            e1x, e1y, e1z, e2x, e2y, e2z = x1x - g1x, x1y - g1y, x1z - g1z, x2x - g2x, x2y - g2y, x2z - g2z
            far = max(e1x * e1x + e1y * e1y + e1z * e1z, e2x * e2x + e2y * e2y + e2z * e2z) > p.goal_tol**2
            near = far and (barrier_near() if callable(barrier_near) else barrier_near)
            self._rest = self._rest + 1 if near else 0
        else:
            self._rest = 0
        self.stalled = self._rest > 0
        if self._rest < self.window_steps:
            return self._zero
        self._rest = 0
        if self.planner is not None and self._start_route(x):
            return self._zero
        direction = self.rng().normal(size=3)
        direction *= p.magnitude / np.linalg.norm(direction)
        self._push = np.concatenate((direction, direction))
        self._left = self.duration_steps - 1
        self.count += 1
        self.active = True
        return self._push

    def _start_route(self, x: FloatArray) -> bool:
        assert self.planner is not None
        mid = 0.5 * (x[0:3] + x[6:9])
        if self.route is not None:  # stuck again on the way: avoid this place next time
            self.planner.block(mid)
        self.route = self.planner.plan(mid)
        if self.route is None:
            return False
        self.escapes += 1
        return True

    def target(self, x: FloatArray) -> FloatArray | None:
        """The goals the ACLF is pointed at, shape (2, 3) [m], or None for the final goal.

        While a route is followed: the carrot with the final goal's rod offset, until the goal
        midpoint is reachable again (see :mod:`controllers.escape`), when the route is dropped.
        """
        if self.route is None:
            return None
        assert self.planner is not None
        mid = 0.5 * (x[0:3] + x[6:9])
        carrot = self.route.carrot(mid)
        if self.route.carrot_at_end or self.planner.sees(mid, self.planner.goal):
            self.route = None
            return None
        return carrot + self._offset
