"""What every plant offers the closed loop.

Data flow is one way: the loop hands the plant an input, the plant returns the next
12-vector state ``[x1, v1, x2, v2]`` and, through :meth:`Plant.signals`, the per-step signals
it alone can measure (for example MuJoCo's contacts and rod load) for the log. The plant owns
its :class:`~mj_transport.disturbances.Disturbances` (the true drag of every step, wind and
gusts, input delay and lag, sensor noise); the loop asks it what the controller measures.

A new kind of plant is one module with a class meeting :class:`Plant` and one
:class:`~mj_transport.plants.registry.PlantKind` registered for it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from mj_transport.errors import RunDivergedError

if TYPE_CHECKING:
    from mj_transport.disturbances import Disturbances

__all__ = ["Plant", "PlantDivergedError", "checked_input"]

FloatArray = NDArray[np.float64]


class PlantDivergedError(RunDivergedError):
    """The simulation produced a warning or a non-finite state; the message says when and what."""


def checked_input(u: FloatArray, step: int, dt: float) -> FloatArray:
    """``u`` as a float array when it is six finite accelerations [m/s^2].

    Raises:
        PlantDivergedError: naming the control step's start time ``step * dt``.
    """
    u = np.asarray(u, dtype=float)
    # The sum on Python floats, not finite when a value is not: 0.2 us against 0.4 for the dot
    # product (which also refused finite inputs past 1e154, whose squares overflow).
    if u.shape != (6,) or not math.isfinite(sum(u.tolist())):
        raise PlantDivergedError(f"t = {step * dt:.3f} s: input u must be 6 finite accelerations, got {u!r}")
    return u


class Plant(Protocol):
    """A plant of the transport.

    Attributes:
        kind: the registered kind's name.
        collision_radius: how far the transport's collision geometry reaches beyond the rod
            segment between the drone centres [m] (0 for point masses).
        disturbances: the true parameters and disturbances of every step.

    A plant may also offer ``log_signals() -> dict[str, FloatArray]``, which the loop then calls
    after every step instead of :meth:`signals`: the same signals less those the plant computes
    after the run, in :meth:`run_signals`, from what it kept at each of these calls since
    :meth:`reset` (the MuJoCo plant's rod load: one pass over the run instead of a computation
    per step). Without it the loop logs :meth:`signals`. Likewise ``log_initial_signals()``, where
    a plant has it, replaces :meth:`initial_signals` in the log: the signals of the start less
    those :meth:`run_signals` gives for every state (the MuJoCo plant's ``qpos`` and ``qvel``,
    read after the run from the start of every step it saves anyway).
    """

    kind: str
    collision_radius: float
    disturbances: Disturbances

    def reset(self) -> FloatArray:
        """Puts the plant at the scenario's start and returns the state, shape (12,)."""
        ...

    def step(self, u: FloatArray) -> FloatArray:
        """Holds the command u (shape (6,), [m/s^2]) for one control step; returns the new true state.

        The plant applies ``disturbances.apply(u)`` (delay, lag) and the disturbances of the step.
        """
        ...

    def signals(self) -> dict[str, FloatArray]:
        """Per-control-step signals of the step just taken (name to array), for the log.

        Every step gives the same names. ``contact_steps`` (n_obs,), where a plant logs it, counts
        the plant's own steps in contact with each obstacle: physics steps of ``plant.physics_dt``
        on a kind with ``physics_step`` (the MuJoCo plants), control steps otherwise (0 or 1);
        the metrics' ``contact_time`` multiplies it by that step
        (:attr:`~mj_transport.scenario.Scenario.plant_step`). The arrays may be views of the plant's own buffers,
        valid until the next :meth:`step`: the loop copies each into its log row at once.
        """
        ...

    def initial_signals(self) -> dict[str, FloatArray]:
        """Signals at the initial state (only those logged per state, like ``qpos``)."""
        ...

    def run_signals(self, series: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """Signals measured over the whole recorded run from its series (name to array).

        For example MuJoCo's geometric clearance of every recorded ``qpos``; computed once, after
        the run, so that it costs nothing inside the loop.
        """
        ...

    def close(self) -> None:
        """Releases resources."""
        ...
