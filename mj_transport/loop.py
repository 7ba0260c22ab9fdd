"""The closed loop: scenario -> plant -> state -> controller -> input -> plant.

:func:`simulate` runs one scenario and returns a :class:`RunLog`. The log holds per-state
arrays (K + 1 rows: ``t``, ``x``, ``rod_length``, ``clearance`` and the plant's per-state
signals such as ``qpos``, and what the plant measures over the whole run, such as MuJoCo's
``geometric_clearance``) and per-step arrays (K rows, row k for the step from ``t[k]`` to
``t[k+1]``: inputs, selection, estimates, barriers, QP outcomes, timings and the plant's
per-step signals). Nothing reaches into the controller mid-run; what is logged is what each
step returned.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from controllers import (
    ClfOverflowError,
    ControllerConfig,
    ControlStep,
    EscapeGridError,
    IdentificationDivergedError,
    TransportController,
    initial_estimates,
)
from mj_transport.disturbances import Disturbances
from mj_transport.errors import ControllerError, RunDivergedError, ScenarioError
from mj_transport.plants import Plant, make_plant
from mj_transport.scenario import Scenario, segment_clearances

__all__ = [
    "LOG_BYTES_PER_STEP",
    "PAPER_CONTROLLER",
    "STEP_FIELDS",
    "Controller",
    "ControllerFactory",
    "RunLog",
    "check_memory",
    "controller_name",
    "parameter_truth",
    "parameter_truths",
    "simulate",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


@dataclass
class RunLog:
    """Recorded run.

    Attributes:
        scenario: the scenario that was run.
        arrays: named time series (see the module docstring).
        collision_radius: the plant's collision radius the obstacles were inflated by [m].
        wall_time: wall-clock time of the loop [s].
    """

    scenario: Scenario
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    collision_radius: float = 0.0
    wall_time: float = 0.0

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    def __contains__(self, key: str) -> bool:
        return key in self.arrays

    def save(self, path: Path) -> None:
        """Writes the arrays to an ``.npz`` file (what ``numpy.savez_compressed`` writes, read by
        ``numpy.load``), deflated at level 1: on a 30 s MuJoCo log (4.0 MB of arrays) 0.09 s
        instead of 0.13 s for a file 1 % larger (2.22 MB against 2.19 MB); float series barely
        compress at any level."""
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
            for name, value in self.arrays.items():
                with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)

    @classmethod
    def load(cls, path: Path, scenario: Scenario) -> RunLog:
        """Reads the arrays of an ``.npz`` file written by :meth:`save`, for its scenario."""
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        radius = float(arrays["collision_radius"]) if "collision_radius" in arrays else 0.0
        wall = float(arrays["wall_time"]) if "wall_time" in arrays else 0.0
        return cls(scenario, arrays, radius, wall)


class Controller(Protocol):
    """What the loop needs of a controller: one step at the measured state.

    ``step(x)`` returns the input, either as an array of shape (6,) [m/s^2] or as an object with
    an attribute ``u`` and any of the other fields of :class:`controllers.ControlStep` (``u_ref``,
    ``j_star``, ``theta_hat``, ``phi``, ``h``, slacks, QP outcomes, ...), each of which is logged
    when present. The paper's :class:`controllers.TransportController` is the default. The loop
    keeps the returned objects until the run ends and logs their fields then, so a step must
    return a new object (with new arrays) every step and not modify an earlier step's output
    afterwards (a bare array is copied); a logged field must be given at every step or never, and
    the per-obstacle fields (``h``, ``h1``, ``eps``, ``acbf_active``; ``acbf_slack`` with the
    rod's slack first) with one value per obstacle of the scenario.
    """

    def step(self, x: FloatArray) -> Any:
        """One control step at the measured state x, shape (12,)."""
        ...


ControllerFactory = Callable[[ControllerConfig, FloatArray, float], Controller]
"""``factory(config, x0, dt) -> Controller``: builds a controller for what it may know."""

PAPER_CONTROLLER = "paper"  # the log's ``controller`` for the paper's TransportController


def controller_name(factory: ControllerFactory) -> str:
    """What the log names the controller by: ``"paper"`` for the paper's stack, else the
    factory's ``module:qualified name`` (a ``functools.partial`` by its function)."""
    if factory is TransportController:
        return PAPER_CONTROLLER
    target = getattr(factory, "func", factory)
    module = getattr(target, "__module__", None) or type(target).__module__
    name = getattr(target, "__qualname__", None) or type(target).__qualname__
    return f"{module}:{name}"


# ControlStep fields logged per step: name -> dtype of the log array.
STEP_FIELDS: dict[str, Any] = {
    "u_ref": float,
    "u": float,
    "j_star": np.int32,
    "switched": bool,
    "theta_hat": float,
    "phi": float,
    "J": np.float32,
    "h": float,
    "h1": float,
    "eps": float,
    "aclf_found": bool,
    "acbf_found": bool,
    "aclf_slack": float,
    "acbf_slack": float,
    "acbf_active": bool,
    "fallback": bool,
    "perturbed": bool,
    "restarted": bool,
    "stalled": bool,
    "escaping": bool,
    "aclf_us": float,
    "acbf_us": float,
    "bank_us": float,
    "rows_us": float,
    "advance_us": float,
    "setup_us": float,
}


def simulate(
    scenario: Scenario,
    progress: Callable[[int, int], None] | None = None,
    controller: ControllerFactory | None = None,
    warn: Callable[[str], None] | None = None,
    *,
    memory_checked: bool = False,
) -> RunLog:
    """Runs the scenario to its duration and returns the recording.

    Args:
        scenario: what to run.
        progress: called as ``progress(step, total)`` now and then.
        controller: builds the controller (default: the paper's :class:`TransportController`).
        warn: called with each warning about the scenario (a rod shorter than the drones'
            geometry), one line each; None: logged here (``mj_transport.loop``). A campaign's
            worker collects them, and the campaign logs each once.
        memory_checked: the caller ran :func:`check_memory` on this scenario just before (the
            command line does, before it makes the output folder): not checked again.

    Returns:
        The recorded run.

    Raises:
        PlantDivergedError: the plant diverged (the message says when).
        RunDivergedError: the controller's identification diverged (the message says when and why).
        ScenarioError: the start or goal lies in an obstacle inflated by the plant's size, or the
            recording would not fit in memory (:func:`check_memory`).
    """
    if not memory_checked:
        check_memory(scenario)
    plant = make_plant(scenario)
    # With the paper's controller numpy's overflow and invalid-value warnings would only precede
    # the error that names the cause: a non-finite estimate or bound stops the run
    # (IdentificationDivergedError), the plants check the input and the state, and the QPs never
    # receive non-finite data (controllers.qp.NON_FINITE). A custom controller keeps the caller's
    # numpy error state.
    quiet = np.errstate(over="ignore", invalid="ignore") if controller is None else contextlib.nullcontext()
    try:
        with quiet:
            return _run(scenario, plant, progress, controller or TransportController, warn or log.warning)
    finally:
        plant.close()


LOG_BYTES_PER_STEP = (3500, 16, 80)
"""[B] what a run keeps of each control step, fixed, per model, per obstacle: an upper estimate
(measured with tracemalloc: 3.2 kB with 11 models and no obstacle, 4.2 kB with 101 and 4,
6.5 kB with 11 and 40, 14.7 kB with 1001 and 4)."""


def check_memory(scenario: Scenario) -> None:
    """Refuses a run whose recording would not fit in the memory available now.

    The loop keeps every step (the log is the contract), so a tiny ``control_dt`` (1e-9 s) or a
    long ``duration`` asks for gigabytes, and the machine would kill the process before any
    message. The estimate is :data:`LOG_BYTES_PER_STEP`; where the available memory cannot be
    read, nothing is checked.

    Raises:
        ScenarioError: naming ``control_dt``, with the steps, the estimate and what is available.
    """
    available = _available_memory()
    if available is None:
        return
    fixed, per_model, per_obstacle = LOG_BYTES_PER_STEP
    per_step = fixed + per_model * scenario.controller.estimation.models + per_obstacle * len(scenario.obstacles)
    need = scenario.steps * per_step
    if need > available:
        raise ScenarioError(
            "control_dt",
            scenario.control_dt,
            f"the run keeps each of its {scenario.steps:,} steps (duration {scenario.duration:g} s / control_dt) in "
            f"memory, about {need / 1e9:.3g} GB, more than the {available / 1e9:.3g} GB available here: lengthen "
            "control_dt or shorten duration",
        )


def _available_memory() -> int | None:
    """Memory available to a new allocation [B]: Linux's MemAvailable, else the free pages, else None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def _run(
    scenario: Scenario,
    plant: Plant,
    progress: Callable[[int, int], None] | None,
    factory: ControllerFactory,
    warn: Callable[[str], None],
) -> RunLog:
    dt = scenario.control_dt
    K = scenario.steps
    dist = plant.disturbances
    x = plant.reset()
    config = scenario.controller_config(scenario.believed_masses(), plant.collision_radius)
    reach = 2.0 * float(plant.collision_radius)
    if scenario.transport.rod_length < reach:  # drone-drone pairs are never tested for contact
        warn(
            f"{scenario.name}: rod_length {scenario.transport.rod_length:g} m is less than twice the drones' "
            f"collision radius, {reach:.3f} m: the two drones' geometry overlaps, and contact between the drones "
            f"is not simulated; use a rod of at least {reach:.3f} m"
        )
    y = dist.measure(x, 0)
    try:
        ctl = factory(config, y, dt)
    except EscapeGridError as exc:  # known before the first step: the scene, the spacing
        raise ScenarioError(
            "controller.deadlock.escape_cell", scenario.controller.deadlock.escape_cell, str(exc)
        ) from exc
    centers = np.array([o.center for o in scenario.obstacles], dtype=float).reshape(-1, 3)
    radii = np.array([o.radius for o in scenario.obstacles], dtype=float)

    xs = np.empty((K + 1, 12))
    xs[0] = x
    ys = np.empty((K + 1, 12)) if dist.noisy else None
    if ys is not None:
        ys[0] = y
    applied = np.empty((K, 6)) if dist.shapes_input else None
    steps: list[Any] = []  # what each step returned; turned into arrays after the loop
    bound = _BoundRatio(dist, K)
    # The clock at each step's start, after the controller and after the plant, one tuple a step
    # (an append: 0.08 us against 0.22 for three array writes), turned into timings after the run.
    stamps: list[tuple[float, float, float]] = []
    stamp = stamps.append
    # The plant's signals go straight into arrays allocated when a name is first seen (K + 1 rows
    # for those it also has at the start, K rows otherwise); a plant may hand out views of its
    # buffers, since each value is copied into its row at once.
    plant_series = _Series(K)
    initial_signals = getattr(plant, "log_initial_signals", plant.initial_signals)  # optional, as log_signals
    for name, value in initial_signals().items():
        plant_series.add(name, value, per_state=True)
    step_signals = getattr(plant, "log_signals", plant.signals)  # the optional method of the Plant protocol
    report_every = max(1, K // 100)
    clock = time.perf_counter
    wall0 = clock()
    for k in range(K):
        t0 = clock()
        try:
            s = ctl.step(y)
        except (IdentificationDivergedError, ClfOverflowError) as exc:
            raise RunDivergedError(f"t = {k * dt:.3f} s: {exc}") from exc
        t1 = clock()
        if type(s) is ControlStep:
            u = s.u
        else:  # a custom controller's: checked here, before the plant sees it
            u = _custom_input(s, k * dt)
            if type(s) in (list, tuple):  # a plain sequence of six numbers (not a NamedTuple) is logged as u
                s = u
        x = plant.step(u)
        t2 = clock()
        xs[k + 1] = x
        y = dist.measure(x, k + 1)
        if ys is not None:
            ys[k + 1] = y
        if applied is not None:
            applied[k] = dist.last_applied
        plant_series.write(step_signals())
        if getattr(s, "theta_models", None) is not None and getattr(s, "phi", None) is not None:
            bound.add(k, s.theta_models, s.phi)
            if isinstance(s, ControlStep):  # copied into the chunk; the N x p estimates of every step are not kept
                s.theta_models = None
        steps.append(s.copy() if isinstance(s, np.ndarray) else s)  # a bare array may be a reused buffer
        stamp((t0, t1, t2))
        if progress is not None and (k % report_every == 0 or k == K - 1):
            progress(k + 1, K)
    end = clock()
    wall = end - wall0
    clocks = np.array(stamps).reshape(K, 3)
    starts, after_controller, after_plant = clocks[:, 0], clocks[:, 1], clocks[:, 2]
    timing = {
        "controller_us": (after_controller - starts) * 1e6,
        "plant_us": (after_plant - after_controller) * 1e6,
        # disturbance, signals, log rows (and progress): from the plant's return to the next step
        "log_us": (np.append(starts[1:], end) - after_plant) * 1e6,
    }

    arrays: dict[str, np.ndarray] = {"t": np.arange(K + 1) * dt, "x": xs}
    if ys is not None:
        arrays["x_measured"] = ys
    arrays["rod_length"] = np.linalg.norm(xs[:, 0:3] - xs[:, 6:9], axis=1)
    arrays["clearance"] = segment_clearances(xs[:, 0:3], xs[:, 6:9], centers, radii)
    arrays.update(_step_arrays(steps, len(radii)))
    steps.clear()  # the steps' objects are arrays now: freed before the plant's run signals are made
    arrays.update(timing)
    ratio = bound.ratios()
    if len(ratio):
        arrays["bound_ratio"] = ratio
    arrays.update(_new_series(arrays, plant_series.arrays(), "signals"))
    arrays.update(_new_series(arrays, plant.run_signals(arrays), "run_signals"))
    arrays["theta_true"] = dist.theta_steps.copy()
    if dist.gusty or np.any(dist.wind):
        arrays["disturbance_force"] = dist.force_steps.copy()
    if applied is not None:
        arrays["u_applied"] = applied
    est = config.settings.estimation
    arrays["theta_initial"] = initial_estimates(est)
    arrays["obstacle_centers"] = centers
    arrays["obstacle_radii"] = radii
    arrays["obstacle_radii_controller"] = np.asarray(config.obstacle_radii, dtype=float)
    arrays["goal"] = np.asarray(scenario.transport.goal, dtype=float)
    arrays["collision_radius"] = np.asarray(plant.collision_radius)
    arrays["wall_time"] = np.asarray(wall)
    arrays["controller"] = np.asarray(controller_name(factory))
    for name, value in _controller_totals(ctl).items():
        arrays[name] = value
    log.info("ran %s on %s: %d steps in %.2f s", scenario.name, scenario.plant.kind, K, wall)
    return RunLog(scenario, arrays, plant.collision_radius, wall)


def _new_series(arrays: dict[str, np.ndarray], added: dict[str, np.ndarray], source: str) -> dict[str, np.ndarray]:
    """``added``, refused where a name is a series the loop or the controller already logged."""
    taken = sorted(set(added) & set(arrays))
    if taken:
        raise ValueError(f"the plant's {source}() name series the run already logs: {', '.join(taken)}; rename them")
    return added


class _Series:
    """Per-step (or per-state) signals written into preallocated rows, one array per name."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self._rows: dict[str, list[Any]] = {}  # name -> [array, rows written]

    def add(self, name: str, value: Any, per_state: bool = False) -> None:
        """Copies ``value`` into the next row of ``name`` (its array made on first sight)."""
        entry = self._rows.get(name)
        if entry is None:
            v = np.asarray(value)
            entry = self._rows[name] = [np.empty((self.steps + int(per_state), *v.shape), dtype=v.dtype), 0]
        entry[0][entry[1]] = value
        entry[1] += 1

    def write(self, values: dict[str, Any]) -> None:
        """:meth:`add` of every per-step value of one step (a value may be a view: it is copied)."""
        rows = self._rows
        for name, value in values.items():
            entry = rows.get(name)
            if entry is None:
                self.add(name, value)
                continue
            entry[0][entry[1]] = value
            entry[1] += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The rows written, per name."""
        return {name: data[:count] for name, (data, count) in self._rows.items()}


class _BoundRatio:
    r"""Lemma 1 measured: :math:`\max_j \|\hat\theta_j - \theta(t_k)\| / \phi_k` at every step.

    Each step's estimates (``theta_models``, (N, p)) are copied into a buffer of :attr:`CHUNK`
    steps, measured together when it is full: a few array operations per chunk rather than per
    step (per step, the same operations cost 12 us of the 150 us MuJoCo paper step; by chunk,
    about 2 us). The squares are summed over the p parameters in their order.
    """

    CHUNK = 64

    def __init__(self, dist: Disturbances, steps: int) -> None:
        self._dist = dist
        self._steps = steps
        self._truth = np.zeros((0, 0))  # the truth of every step, (K, p), made for the first p seen
        self._buf = np.zeros((0, 0, 0))  # (CHUNK, p, N)
        self._phi = np.zeros(self.CHUNK)
        self._step = np.zeros(self.CHUNK, dtype=np.intp)
        self._held = 0
        self._out: list[FloatArray] = []

    def add(self, k: int, theta_models: FloatArray, phi: float) -> None:
        """Copies the estimates (N, p) and the bound phi of step k into the chunk."""
        est = theta_models.T
        if self._buf.shape[1:] != est.shape:
            if self._held:
                self._measure()
            self._buf = np.empty((self.CHUNK, *est.shape))
            self._truth = parameter_truths(self._dist, est.shape[0])
        self._buf[self._held] = est
        self._phi[self._held] = phi
        self._step[self._held] = k
        self._held += 1
        if self._held == self.CHUNK:
            self._measure()

    def ratios(self) -> FloatArray:
        """The ratio of every step added, shape (steps added,)."""
        if self._held:
            self._measure()
        return np.concatenate(self._out) if self._out else np.zeros(0)

    def _measure(self) -> None:
        b = self._held
        err = self._buf[:b]
        err -= self._truth[self._step[:b], :, None]
        err *= err
        sq = err[:, 0].copy()
        for i in range(1, err.shape[1]):
            sq += err[:, i]
        error, phi = np.sqrt(sq.max(axis=1)), self._phi[:b]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = error / phi
        ratio[(phi == 0.0) & (error == 0.0)] = 0.0  # a point S (phi = 0) and the exact estimate: the bound holds
        self._out.append(ratio)
        self._held = 0


def _custom_input(s: Any, t: float) -> FloatArray:
    """The input in what a custom controller's step returned at time ``t``: the result itself
    (an array, list or tuple of six numbers) or its attribute ``u``.

    Raises:
        ControllerError: no input, not six numbers, or not finite (the controller's fault, so
            not a plant divergence).
    """
    value = s if type(s) in (list, tuple) or isinstance(s, np.ndarray) else getattr(s, "u", None)
    if value is None:
        raise ControllerError(
            f"t = {t:.3f} s: the controller's step returned a {type(s).__name__}: expected an input (six numbers) "
            "or an object with the input as attribute u"
        )
    try:
        u = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControllerError(f"t = {t:.3f} s: the controller's input is not six numbers ({exc})") from None
    if u.shape != (6,) or not np.all(np.isfinite(u)):
        raise ControllerError(
            f"t = {t:.3f} s: the controller's input must be six finite accelerations [m/s^2], got "
            f"{np.array2string(u, precision=3, threshold=12)} (shape {u.shape})"
        )
    return u


def parameter_truth(dist: Disturbances, k: int, n_param: int) -> FloatArray:
    """The truth a bank of ``n_param`` parameters estimates at step k, shape (n_param,).

    6: the drag. 12 (``estimation.disturbance``): the drag, then the constant part of the
    disturbance force on drone 1 and 2, the wind [N]. Gusts are zero-mean and outside the model,
    so they are not part of the truth.
    """
    if n_param == 6:
        return dist.theta(k)
    return np.concatenate((dist.theta(k), dist.wind, dist.wind))


def parameter_truths(dist: Disturbances, n_param: int) -> FloatArray:
    """:func:`parameter_truth` of every step, shape (K, n_param)."""
    theta = dist.theta_steps
    if n_param == 6:
        return theta
    force = np.concatenate((dist.wind, dist.wind))
    return np.hstack((theta, np.broadcast_to(force, (len(theta), force.size))))


# Step fields with one column per obstacle (the columns the metrics and plots name obstacle by
# obstacle), and how many more: the slacks start with the rod's.
_PER_OBSTACLE: dict[str, int] = {"h": 0, "h1": 0, "eps": 0, "acbf_active": 0, "acbf_slack": 1}


def _step_arrays(steps: list[Any], n_obs: int) -> dict[str, np.ndarray]:
    """The per-step log arrays of the fields the controller's steps returned (see STEP_FIELDS).

    Raises:
        ControllerError: a field is given at some steps only, changes shape, or a per-obstacle
            field (``h``, ``h1``, ``eps``, ``acbf_active``; ``acbf_slack`` with the rod's first)
            does not have one column per obstacle of the scenario.
    """
    if not steps:
        return {}
    if all(isinstance(s, np.ndarray) for s in steps):
        return {"u": np.array(steps, dtype=float)}
    out: dict[str, np.ndarray] = {}
    for name, dtype in STEP_FIELDS.items():  # a bare input (an array) among objects is their u
        values = [s if name == "u" and isinstance(s, np.ndarray) else getattr(s, name, None) for s in steps]
        given = [v is not None for v in values]
        if not any(given):
            continue
        if not all(given):
            k = given.index(not given[0])
            raise ControllerError(
                f"controller step field {name!r} is {'set' if given[0] else 'None'} at step 0 but "
                f"{'None' if given[0] else 'set'} at step {k}: return each logged field at every step or never"
            )
        try:
            out[name] = np.array(values, dtype=dtype)
        except ValueError as exc:
            raise ControllerError(f"controller step field {name!r} changes shape between steps ({exc})") from exc
        extra = _PER_OBSTACLE.get(name)
        if extra is not None and out[name].shape[1:] != (n_obs + extra,):
            rod = " (the rod's slack first)" if extra else ""
            raise ControllerError(
                f"controller step field {name!r} has shape {out[name].shape[1:]} per step: expected "
                f"({n_obs + extra},), one value per obstacle of the scenario{rod}"
            )
    return out


def _controller_totals(ctl: Any) -> dict[str, np.ndarray]:
    """Run totals the paper's controller keeps (discrete phi corrections, deadlock perturbations)."""
    out: dict[str, np.ndarray] = {}
    bound = getattr(ctl, "bound", None)
    if bound is not None and hasattr(bound, "discrete_corrections"):
        out["phi_discrete_corrections"] = np.asarray(bound.discrete_corrections)
    deadlock = getattr(ctl, "deadlock", None)
    if deadlock is not None and hasattr(deadlock, "count"):
        out["deadlock_count"] = np.asarray(deadlock.count)
    if deadlock is not None and hasattr(deadlock, "escapes"):
        out["deadlock_escape_count"] = np.asarray(deadlock.escapes)
    return out
