r"""The referee of a saved run: its verdict from the plant and the recorded inputs alone.

:func:`audit` replays a saved run (:meth:`mj_transport.experiment.Run.load`) without its
controller. A fresh plant of the run's resolved scenario (``scenario.toml``) is reset and handed,
at control step :math:`k`, the input the log says the plant was handed there,

.. math::

    x_{k+1}^\mathrm{replay} = P(x_k^\mathrm{replay}, u_k^\mathrm{log}),\qquad k = 0, \dots, K - 1,

through the same loop as any run (:func:`mj_transport.loop.simulate`), so the plant's own
disturbances (delay, lag, gusts, drag schedule, sensor noise: seeded functions of time) act
again as they did. Nothing the controller computed enters: not its barrier values, its QP
outcomes, its estimates or its ``metrics.json``.

The replay then answers two questions.

1. **Does the recording come from this plant with these inputs?** Every series both recordings
   hold, apart from the inputs themselves, the controller's name, the wall time and the timings
   (``*_us``), is compared element by element: the states :math:`x`, ``qpos``, ``qvel``, the
   contact counts of every physics step, penetrations, clearances, rod loads. The same code on
   the same machine gives the same bits; the largest difference of each series that differs is
   reported with the first step where it appears (another MuJoCo version, another machine's
   floating point, an edited log or scenario).
2. **Did anything touch an obstacle?** :func:`mj_transport.experiment.violations` of the
   replay's metrics: contacts with obstacles or the floor in any physics step, MuJoCo's
   geometric clearance of every recorded state, the segment's clearance, and, on a plant without
   geometry, the straight-line sweep between states and the collision radius. The saved
   ``metrics.json``'s own verdict is compared with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers import ControllerConfig
from mj_transport.errors import MjTransportError
from mj_transport.experiment import Run, simulate, violations
from mj_transport.plants.base import PlantDivergedError

__all__ = ["Audit", "SeriesDifference", "audit"]

FloatArray = NDArray[np.float64]

NOT_COMPARED = frozenset({"u", "controller", "wall_time"})
"""Series of a recording the replay does not compare: the inputs (handed to the plant as logged),
the controller's name and the wall time; the timings ``*_us`` are left out too."""


@dataclass(frozen=True)
class SeriesDifference:
    """Where a replayed series departs from the saved one.

    Attributes:
        name: the series (``x``, ``qpos``, ``contact_steps``, ...).
        max_abs: the largest absolute difference (inf where one side is not finite and the other
            is, or where the shapes differ).
        first_row: the first row (control step, or recorded state) that differs, or None when the
            shapes differ or the series is a single value.
        shapes: the saved and the replayed shape, where they differ (else None).
    """

    name: str
    max_abs: float
    first_row: int | None
    shapes: tuple[tuple[int, ...], tuple[int, ...]] | None = None


@dataclass(frozen=True)
class Audit:
    """A saved run, replayed.

    Attributes:
        replay: the replayed run (its recording and metrics come from the plant and the logged
            inputs alone).
        compared: the series compared, in the order of the saved log.
        differences: those that differ, with where.
        violations: the replay's verdict (:func:`~mj_transport.experiment.violations`), empty
            when nothing touched and every clearance is positive.
        saved_violations: the verdict of the saved ``metrics.json``.
    """

    replay: Run
    compared: tuple[str, ...]
    differences: tuple[SeriesDifference, ...]
    violations: tuple[str, ...]
    saved_violations: tuple[str, ...]

    @property
    def reproduced(self) -> bool:
        """Whether every compared series is equal to the saved one, element by element."""
        return not self.differences


class _Inputs:
    """A controller that hands the plant the logged inputs, one row per control step."""

    def __init__(self, u: FloatArray) -> None:
        self._u = u
        self._k = 0

    def step(self, x: FloatArray) -> FloatArray:  # the state is not read
        u = self._u[self._k]
        self._k += 1
        return u.copy()


def audit(run: Run) -> Audit:
    """Replays ``run``'s logged inputs through a fresh plant of its scenario and compares.

    Args:
        run: a saved run (:meth:`~mj_transport.experiment.Run.load`) or a finished one.

    Returns:
        The audit: the replayed run, the series that differ, and both verdicts.

    Raises:
        MjTransportError: the log has no inputs ``u`` of shape (K, 6), K the scenario's steps, or
            no states ``x`` (nothing of the recording could be compared); an
            input is not finite (an edited log), or the plant diverged in the replay (the message
            says when): both "NOT REPRODUCED", since the recording went on to its end.
    """
    u = np.asarray(run["u"], dtype=float) if "u" in run.log else None
    steps = run.scenario.steps
    if u is None or u.shape != (steps, 6):
        got = "none" if u is None else f"shape {u.shape}"
        raise MjTransportError(
            f"the log holds no inputs to replay: expected u of shape ({steps}, 6), the scenario's "
            f"{steps} control steps, got {got}"
        )

    bad = np.flatnonzero(~np.isfinite(u).all(axis=1))
    if bad.size:  # no plant is handed such an input: the loop stops the run first
        k = int(bad[0])
        raise MjTransportError(
            f"NOT REPRODUCED: the log's input u is not finite at row {k} (t = {k * run.scenario.control_dt:.3f} s), "
            "which no run hands a plant (it stops first): the log was edited"
        )

    def factory(config: ControllerConfig, x0: FloatArray, dt: float) -> _Inputs:
        return _Inputs(u)

    try:
        replay = simulate(run.scenario, controller=factory)
    except PlantDivergedError as exc:  # the recording went on where this plant, given its inputs, stops
        raise MjTransportError(
            f"NOT REPRODUCED: the plant diverged in the replay of the logged inputs, where the recording went on "
            f"to its end ({exc})"
        ) from exc
    saved, again = run.log.arrays, replay.log.arrays
    compared = tuple(n for n in saved if n in again and n not in NOT_COMPARED and not n.endswith("_us"))
    if "x" not in compared:  # every run logs its states: without them nothing of the recording is checked
        raise MjTransportError(
            f"the log holds no states x to compare the replay with (it holds {', '.join(saved) or 'nothing'}), so "
            "nothing of the recording can be checked"
        )
    differences = tuple(d for d in (_difference(n, saved[n], again[n]) for n in compared) if d is not None)
    # Both verdicts read the metrics as written, with NaN where JSON holds null.
    found = tuple(violations(replay.metrics, run.scenario))
    try:
        before = tuple(violations(run.metrics, run.scenario))
    except (KeyError, TypeError, IndexError) as exc:  # a metrics.json without the figures check reads
        before = (f"the saved metrics.json has no verdict ({type(exc).__name__}: {exc})",)
    return Audit(replay, compared, differences, found, before)


def _difference(name: str, saved: np.ndarray, again: np.ndarray) -> SeriesDifference | None:
    """How ``again`` departs from ``saved``, or None when they are equal element by element
    (NaN equal to NaN: a series that is not defined at a step is not defined in both)."""
    if saved.shape != again.shape:
        return SeriesDifference(name, float("inf"), None, (saved.shape, again.shape))
    if saved.dtype.kind not in "biuf" or again.dtype.kind not in "biuf":
        return None if np.array_equal(saved, again) else SeriesDifference(name, float("inf"), 0 if saved.ndim else None)
    a, b = saved.astype(float), again.astype(float)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    if same.all():
        return None
    with np.errstate(invalid="ignore"):
        gap = np.abs(a - b)
    gap = np.where(same, 0.0, np.where(np.isfinite(gap), gap, np.inf))
    if not a.ndim:  # a run total
        return SeriesDifference(name, float(gap.max()), None)
    rows = np.nonzero(~same.reshape(len(a), -1).all(axis=1))[0]
    return SeriesDifference(name, float(gap.max()), int(rows[0]))
