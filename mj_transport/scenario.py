"""Scenario files (TOML): parsing, validation and the bundled registry.

A scenario is read into frozen dataclasses. Every key is checked: unknown keys, wrong types
or shapes, non-finite numbers and out-of-range values raise :class:`ScenarioError` naming the
field, the value and what is allowed. The controller's settings map one to one onto the
dataclasses of :mod:`controllers` (defaults are the paper's values). See the README for the
list of keys.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import logging
import math
import re
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers import (
    KERNELS,
    ROD_CONSTRAINTS,
    STRUCTURES,
    AcbfParams,
    AclfParams,
    ControllerConfig,
    ControllerSettings,
    DeadlockParams,
    EstimationParams,
    QpSettings,
    RodParams,
    SwitchingParams,
    clf_rate_margin,
)
from mj_transport.disturbances import Gust, SensorNoise
from mj_transport.errors import ScenarioError, UnusedScenarioKeyWarning
from mj_transport.io import folder_name
from mj_transport.plants import registry

__all__ = [
    "ControllerModel",
    "InputBound",
    "Obstacle",
    "PlantConfig",
    "Scenario",
    "Transport",
    "bundled_scenarios",
    "load_scenario",
    "parse_scenario",
    "read_toml",
    "resolve_base",
    "scenario_keys",
    "scenario_to_dict",
    "segment_clearance",
    "segment_clearances",
]

FloatArray = NDArray[np.float64]

SCENARIO_DIR = Path(__file__).parent / "scenarios"

_log = logging.getLogger(__name__)

TOP_KEYS = ("name", "description", "duration", "control_dt", "transport", "obstacles", "plant", "controller", "metrics")
TRANSPORT_KEYS = ("rod_length", "rod_mass", "drone_mass", "start", "goal")
OBSTACLE_KEYS = ("center", "radius")
PLANT_KEYS = (
    "kind",
    "drag",
    "physics_dt",
    "gravity",
    "wind",
    "gust",
    "drag_schedule",
    "sensor_noise",
    "actuator_tau",
    "input_delay",
    "seed",
)
GUST_KEYS = ("intensity", "time_constant")
NOISE_KEYS = ("position", "velocity")
CONTROLLER_KEYS = ("u_max", "rod_constraint", "safety_filter", "h_weight", "structure", "kernels")
CONTROLLER_MODEL_KEYS = ("drone_mass", "rod_mass")
METRICS_KEYS = ("goal_tolerance",)
# controller sub-table -> (params dataclass, fields the table does not set)
CONTROLLER_TABLES: dict[str, tuple[type, tuple[str, ...]]] = {
    "estimation": (EstimationParams, ()),
    "switching": (SwitchingParams, ()),
    "aclf": (AclfParams, ()),
    "acbf": (AcbfParams, ()),
    "rod": (RodParams, ("variant",)),
    "deadlock": (DeadlockParams, ()),
    "qp": (QpSettings, ()),
}


def scenario_keys() -> list[str]:
    """Every key a scenario file accepts, dotted (``obstacles.center`` for the array of tables)."""
    tables = ("transport", "obstacles", "plant", "controller", "metrics")
    keys = [k for k in TOP_KEYS if k not in tables]
    keys += [f"transport.{k}" for k in TRANSPORT_KEYS]
    keys += ["obstacles"] + [f"obstacles.{k}" for k in OBSTACLE_KEYS]
    keys += [f"plant.{k}" for k in PLANT_KEYS if k not in ("gust", "sensor_noise")]
    keys += [f"plant.gust.{k}" for k in GUST_KEYS] + [f"plant.sensor_noise.{k}" for k in NOISE_KEYS]
    for name in registry.names():
        kind = registry.get(name)
        if kind.options_table:
            own = kind.keys or _option_fields(kind)  # a kind that lists no keys: its options' fields
            keys += [f"plant.{kind.options_table}.{k}" for k in own if f"plant.{kind.options_table}.{k}" not in keys]
    keys += [f"controller.{k}" for k in CONTROLLER_KEYS]
    keys += [f"controller.model.{k}" for k in CONTROLLER_MODEL_KEYS]
    for table, (cls, skip) in CONTROLLER_TABLES.items():
        keys += [f"controller.{table}.{f.name}" for f in dataclasses.fields(cls) if f.name not in skip]
    keys += [f"metrics.{k}" for k in METRICS_KEYS]
    return keys


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Obstacle:
    """A sphere.

    Attributes:
        center: centre [m].
        radius: radius [m].
    """

    center: Vec3
    radius: float


@dataclass(frozen=True)
class Transport:
    """The rod and its two drones.

    Attributes:
        rod_length: L [m], more than :data:`ROD_LENGTH_TOL` (1 mm).
        rod_mass: payload mass m [kg].
        drone_mass: (m1, m2) [kg].
        start: start positions of drone 1 and 2 [m].
        goal: goal positions of drone 1 and 2 [m].
    """

    rod_length: float
    rod_mass: float
    drone_mass: tuple[float, float]
    start: tuple[Vec3, Vec3]
    goal: tuple[Vec3, Vec3]


@dataclass(frozen=True)
class PlantConfig:
    """The simulated world (see :mod:`mj_transport.disturbances` for the time-varying parts).

    Attributes:
        kind: a registered plant kind (:mod:`mj_transport.plants.registry`).
        drag: true theta at t = 0, never read by the controller [N s/m].
        physics_dt: physics time step of kinds that have one; divides the control step [s].
        gravity: magnitude of gravity along -z; the force map compensates it [m/s^2].
        wind: constant force on each drone, world frame, unknown to the controller [N].
        gust: Ornstein-Uhlenbeck gust force on each drone.
        drag_schedule: ``(t, theta)`` pairs: the true drag becomes theta at time t [s], [N s/m].
        sensor_noise: Gaussian noise on the state the controller sees.
        actuator_tau: first-order lag between commanded and applied input [s] (0: none).
        input_delay: delay of the applied input, a whole number of control steps [s].
        seed: seed of every random disturbance.
        options: the kind's own options (its ``[plant.<table>]``), or None.
    """

    kind: str
    drag: tuple[float, ...]
    physics_dt: float = 0.001
    gravity: float = 9.81
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust: Gust = field(default_factory=Gust)
    drag_schedule: tuple[tuple[float, tuple[float, ...]], ...] = ()
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    actuator_tau: float = 0.0
    input_delay: float = 0.0
    seed: int = 0
    options: Any = None


@dataclass(frozen=True)
class ControllerModel:
    """What the controller believes of the masses (defaults: the truth), for mass mismatch.

    Attributes:
        drone_mass: believed (m1, m2) [kg].
        rod_mass: believed rod mass [kg].
    """

    drone_mass: tuple[float, float]
    rod_mass: float


@dataclass(frozen=True)
class InputBound:
    """The plant kind lowered ``controller.u_max`` to what its vehicle can realise.

    Attributes:
        requested: the ``controller.u_max`` the scenario asked for [m/s^2].
        bound: the per-axis input bound the plant can realise, now ``controller.u_max`` [m/s^2].
        reason: why, in words (which limits, which key turns it off).
    """

    requested: float
    bound: float
    reason: str


@dataclass(frozen=True)
class Scenario:
    """A whole scenario.

    Attributes:
        name: scenario name.
        duration: simulated time [s].
        control_dt: control step [s].
        transport: rod and drones.
        obstacles: spheres.
        plant: the simulated world.
        controller: controller settings.
        goal_tolerance: arrival radius around each goal [m].
        description: free text.
        controller_model: the masses the controller believes (None: the truth).
        input_bound: set when the plant kind lowered ``controller.u_max`` to what it can realise
            (:attr:`~mj_transport.plants.registry.PlantKind.input_bound`); None otherwise.
    """

    name: str
    duration: float
    control_dt: float
    transport: Transport
    obstacles: tuple[Obstacle, ...]
    plant: PlantConfig
    controller: ControllerSettings
    goal_tolerance: float = 0.05
    description: str = ""
    controller_model: ControllerModel | None = None
    input_bound: InputBound | None = None

    @property
    def steps(self) -> int:
        """Number of control steps."""
        return round(self.duration / self.control_dt)

    @property
    def plant_step(self) -> float:
        """The step of the plant's own per-step counts, such as ``contact_steps`` [s]:
        ``plant.physics_dt`` on a kind with a physics step (the MuJoCo plants count physics steps),
        ``control_dt`` on one without (``pointmass``, or a kind that counts per control step)."""
        return self.plant.physics_dt if registry.get(self.plant.kind).physics_step else self.control_dt

    @property
    def plant_step_name(self) -> str:
        """What one count of :attr:`plant_step` is, in words: ``"physics"`` or ``"control"`` steps."""
        return "physics" if registry.get(self.plant.kind).physics_step else "control"

    @property
    def believed(self) -> ControllerModel:
        """The masses the controller believes (the truth unless ``controller.model`` says otherwise)."""
        if self.controller_model is not None:
            return self.controller_model
        return ControllerModel(self.transport.drone_mass, self.transport.rod_mass)

    def believed_masses(self) -> tuple[float, float]:
        """Model (24)'s masses as the controller believes them, for this scenario's plant kind [kg]."""
        b = self.believed
        return registry.get(self.plant.kind).model_masses(b.drone_mass, b.rod_mass)

    def true_masses(self) -> tuple[float, float]:
        """Model (24)'s masses of the true transport, for this scenario's plant kind [kg]."""
        tr = self.transport
        return registry.get(self.plant.kind).model_masses(tr.drone_mass, tr.rod_mass)

    def controller_config(self, masses: tuple[float, float], collision_radius: float) -> ControllerConfig:
        """What the controller knows, for a plant with these model masses and collision radius.

        Obstacle radii are inflated by ``collision_radius`` and the ACBF margin.

        Raises:
            ScenarioError: start or goal inside an inflated obstacle.
        """
        c = self.controller
        inflate = collision_radius + c.acbf.margin
        _check_free(self, inflate)
        return ControllerConfig(
            masses=masses,
            goal=self.transport.goal,
            rod_length=self.transport.rod_length,
            obstacle_centers=tuple(o.center for o in self.obstacles),
            obstacle_radii=tuple(o.radius + inflate for o in self.obstacles),
            settings=self.controller,
        )


def _option_fields(kind: registry.PlantKind) -> tuple[str, ...]:
    """The keys of a kind that declares an options table but not its ``keys``: the fields of its
    default options (its parser's reading of an empty table); none where that table is refused."""
    try:
        options = registry.attribute(kind, "parse_options")({}, f"plant.{kind.options_table}")
    except ScenarioError:
        return ()
    if dataclasses.is_dataclass(options) and not isinstance(options, type):
        return tuple(f.name for f in dataclasses.fields(options))  # None defaults included
    return tuple(options) if isinstance(options, Mapping) else ()


def segment_clearance(p1: ArrayLike, p2: ArrayLike, center: ArrayLike, radius: ArrayLike) -> Any:
    """Distance from the segment p1-p2 to the surface of a sphere (negative inside) [m].

    Args:
        p1: one end, shape (3,) [m].
        p2: the other end, shape (3,) [m].
        center: sphere centre, shape (3,), or centres, shape (n, 3) [m].
        radius: radius, or radii of shape (n,) [m].

    Returns:
        A float for one sphere, an array of shape (n,) for n spheres (:func:`segment_clearances`
        of the one segment).
    """
    c = np.asarray(center, dtype=float)
    out = segment_clearances(np.reshape(p1, (1, 3)), np.reshape(p2, (1, 3)), c.reshape(-1, 3), radius)[0]
    return float(out[0]) if c.ndim == 1 else out


def segment_clearances(p1: ArrayLike, p2: ArrayLike, centers: ArrayLike, radii: ArrayLike) -> FloatArray:
    r"""Distance from each segment :math:`p_{1,k}p_{2,k}` to the surface of each sphere [m], (K, n).

    With :math:`d = p_1 - p_2`, the closest point of the segment to the centre :math:`o` is
    :math:`p_2 + \epsilon d`, :math:`\epsilon = \mathrm{clip}((o - p_2)^Td / \|d\|^2, 0, 1)`
    (:math:`\epsilon = 0` for a segment of zero length), and the clearance is
    :math:`\|p_2 + \epsilon d - o\| - r`: negative inside.

    Args:
        p1: one end of each segment, shape (K, 3) [m].
        p2: the other end, shape (K, 3) [m].
        centers: sphere centres, shape (n, 3) [m].
        radii: radii, shape (n,) (or one for all) [m].
    """
    a = np.asarray(p1, dtype=float).reshape(-1, 3)
    b = np.asarray(p2, dtype=float).reshape(-1, 3)
    c = np.asarray(centers, dtype=float).reshape(1, -1, 3)
    r = np.asarray(radii, dtype=float)
    d = (a - b)[:, None, :]  # (K, 1, 3)
    w = c - b[:, None, :]  # o - p2, (K, n, 3)
    q = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]  # (K, 1)
    s_ = w[..., 0] * d[..., 0] + w[..., 1] * d[..., 1] + w[..., 2] * d[..., 2]
    eps = np.where(q > 0.0, np.clip(s_ / np.where(q > 0.0, q, 1.0), 0.0, 1.0), 0.0)
    e = eps[..., None] * d - w  # p2 + eps d - o
    return np.sqrt(e[..., 0] * e[..., 0] + e[..., 1] * e[..., 1] + e[..., 2] * e[..., 2]) - r


def _check_free(s: Scenario, inflate: float) -> None:
    for label in ("start", "goal"):
        pts = np.asarray(getattr(s.transport, label), dtype=float)
        for i, o in enumerate(s.obstacles):
            with np.errstate(over="ignore", invalid="ignore"):  # a point 1e160 m away: inf, free
                clear = segment_clearance(pts[0], pts[1], np.asarray(o.center), o.radius + inflate)
            if clear <= 0.0:
                raise ScenarioError(
                    f"transport.{label}",
                    [list(p) for p in pts],
                    f"the rod at its {label} lies inside obstacles[{i}] inflated to radius "
                    f"{o.radius + inflate:.3f} m (clearance {clear:.3f} m); move it or the obstacle",
                )


# --- low-level readers -------------------------------------------------------------------------


def _check_keys(table: Mapping[str, Any], allowed: set[str], path: str) -> None:
    for key in table:
        if key not in allowed:
            name = f"{path}.{key}" if path else key
            hint = "; a list is set whole (`obstacles[0].radius` cannot be set alone)" if "[" in key else ""
            raise ScenarioError(name, table[key], f"unknown key; allowed here: {', '.join(sorted(allowed))}{hint}")


def _table(raw: Mapping[str, Any], key: str, path: str, required: bool = False) -> Mapping[str, Any]:
    name = f"{path}.{key}" if path else key
    if key not in raw:
        if required:
            raise ScenarioError(name, None, "missing table")
        return {}
    value = raw[key]
    if not isinstance(value, Mapping):
        raise ScenarioError(name, value, "expected a table")
    return value


def _number(value: Any, name: str, unit: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(name, value, f"expected a number{unit}")
    if not math.isfinite(float(value)):
        raise ScenarioError(name, value, f"expected a finite number{unit}")
    return float(value)


def _float(
    raw: Mapping[str, Any],
    key: str,
    path: str,
    default: float | None = None,
    *,
    positive: bool = False,
    nonneg: bool = False,
    unit: str = "",
) -> float:
    name = f"{path}.{key}" if path else key
    if key not in raw:
        if default is None:
            raise ScenarioError(name, None, f"missing; expected a number{unit}")
        return default
    v = _number(raw[key], name, unit)
    if positive and v <= 0:
        raise ScenarioError(name, raw[key], f"expected a positive number{unit}")
    if nonneg and v < 0:
        raise ScenarioError(name, raw[key], f"expected a non-negative number{unit}")
    return v


def _vector(
    raw: Mapping[str, Any], key: str, path: str, n: int, default: Any = None, unit: str = ""
) -> tuple[float, ...]:
    name = f"{path}.{key}" if path else key
    if key not in raw:
        if default is None:
            raise ScenarioError(name, None, f"missing; expected a list of {n} numbers{unit}")
        return tuple(default)
    value = raw[key]
    if not isinstance(value, list) or len(value) != n:
        raise ScenarioError(name, value, f"expected a list of {n} numbers{unit}")
    return tuple(_number(v, f"{name}[{i}]", unit) for i, v in enumerate(value))


POSE_KEYS = ("center", "direction")
ROD_LENGTH_TOL = 1e-3  # [m] start and goal points this close to one rod length apart are accepted


MAX_PHYSICS_STEPS = 10_000  # physics steps per control step: about 0.1 s of MuJoCo per control step
EXACT_GAP = 1e-9  # [m] two points this close to one rod length apart are taken as they are


def _points(raw: Mapping[str, Any], key: str, path: str, rod_length: float) -> tuple[Vec3, Vec3]:
    """Drone 1 and 2 positions, exactly one rod length apart, from either form of the key.

    ``[[x, y, z], [x, y, z]]``: two points within :data:`ROD_LENGTH_TOL` of one rod length
    apart, placed exactly one rod length apart about their midpoint (one logged line when that
    moves them). ``{ center = [x, y, z], direction = [dx, dy, dz] }``: the rod's centre and the
    direction from drone 1 to drone 2 (normalised).
    """
    name = f"{path}.{key}"
    value = raw.get(key)
    if isinstance(value, Mapping):
        _check_keys(value, set(POSE_KEYS), name)
        center = np.array(_vector(value, "center", name, 3, unit=" [m]"))
        direction = np.array(_vector(value, "direction", name, 3))
        norm = float(np.linalg.norm(direction))
        if norm == 0.0:
            raise ScenarioError(f"{name}.direction", list(direction), "expected a non-zero direction (drone 1 to 2)")
        half = 0.5 * rod_length * direction / norm
        return _vec3(center - half), _vec3(center + half)
    if not isinstance(value, list) or len(value) != 2 or not all(isinstance(p, list) and len(p) == 3 for p in value):
        raise ScenarioError(
            name,
            value,
            "expected two points [[x, y, z], [x, y, z]] (drone 1, drone 2) [m] "
            "or a pose { center = [x, y, z], direction = [dx, dy, dz] }",
        )
    p1, p2 = (np.array([_number(c, f"{name}[{i}][{j}]", " [m]") for j, c in enumerate(p)]) for i, p in enumerate(value))
    gap = float(np.linalg.norm(p2 - p1))
    if abs(gap - rod_length) > ROD_LENGTH_TOL:
        raise ScenarioError(
            name,
            value,
            f"the two drones must be one rod length ({rod_length} m) apart, to {ROD_LENGTH_TOL * 1e3:g} mm; "
            f"they are {gap:.6f} m apart",
        )
    if abs(gap - rod_length) <= EXACT_GAP:
        # Already one rod length apart to rounding (a saved scenario, a pose): kept as they are, so
        # that reading a written scenario gives the same numbers (re-centring moves them by ulps).
        return _vec3(p1), _vec3(p2)
    mid, half = 0.5 * (p1 + p2), 0.5 * rod_length * (p2 - p1) / gap
    q1, q2 = mid - half, mid + half
    moved = float(np.linalg.norm(q1 - p1))
    if moved > 1e-12:
        _log.warning(
            "%s: the drones are %.6f m apart; placed %g m apart about their midpoint (each moved %.3g mm)",
            name,
            gap,
            rod_length,
            moved * 1e3,
        )
    return _vec3(q1), _vec3(q2)


def _vec3(p: np.ndarray) -> Vec3:
    return (float(p[0]), float(p[1]), float(p[2]))


def _params(cls: type, raw: Mapping[str, Any], path: str, skip: tuple[str, ...] = ()) -> Any:
    """Reads a table into a frozen params dataclass, typed by the defaults of its fields."""
    defaults = cls()
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in skip}
    _check_keys(raw, set(fields), path)
    kwargs: dict[str, Any] = {}
    for key, value in raw.items():
        name = f"{path}.{key}"
        default = getattr(defaults, key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ScenarioError(name, value, "expected true or false")
            kwargs[key] = value
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ScenarioError(name, value, "expected an integer")
            kwargs[key] = value
        elif isinstance(default, float):
            kwargs[key] = _number(value, name)
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise ScenarioError(name, value, "expected a string")
            kwargs[key] = value
        elif isinstance(default, tuple) and default and isinstance(default[0], tuple):
            shape = (len(default), len(default[0]))
            if (
                not isinstance(value, list)
                or len(value) != shape[0]
                or not all(isinstance(r, list) and len(r) == shape[1] for r in value)
            ):
                raise ScenarioError(name, value, f"expected a {shape[0]}x{shape[1]} list of lists of numbers")
            kwargs[key] = tuple(tuple(_number(c, name) for c in r) for r in value)
        elif isinstance(default, tuple):
            kwargs[key] = _vector(raw, key, path, len(default))
        else:  # pragma: no cover - every params field has one of the types above
            raise TypeError(f"unsupported field type for {name}")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        # The params classes name the fields they reject in their messages ("mu must be positive
        # and rho non-negative"): name the dotted key when one field the table sets is mentioned.
        text = str(exc)
        words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text))
        named = [k for k in raw if k in words]
        if len(named) > 1:  # several mentioned: the one set away from its default is the suspect
            named = [k for k in named if kwargs.get(k) != getattr(defaults, k)]
        if len(named) == 1:
            raise ScenarioError(f"{path}.{named[0]}", _plain(raw[named[0]]), text) from exc
        raise ScenarioError(path, dict(raw), text) from exc


# --- the scenario ------------------------------------------------------------------------------


def parse_scenario(raw: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validates a scenario given as the dictionary read from TOML.

    Raises:
        ScenarioError: the first problem found, naming the field.
    """
    _check_keys(raw, set(TOP_KEYS), "")
    name = folder_name(raw.get("name", Path(source).stem))  # renders/<name>/: a path would write elsewhere
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError("description", description, "expected a string")
    duration = _float(raw, "duration", "", positive=True, unit=" [s]")
    control_dt = _float(raw, "control_dt", "", 0.01, positive=True, unit=" [s]")
    if control_dt > duration:
        raise ScenarioError("control_dt", control_dt, f"expected at most duration ({duration} s)")
    steps = duration / control_dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError("duration", duration, f"expected a whole number of control steps of {control_dt} s")

    tr = _table(raw, "transport", "", required=True)
    _check_keys(tr, set(TRANSPORT_KEYS), "transport")
    rod_length = _float(tr, "rod_length", "transport", unit=" [m]")
    if rod_length <= ROD_LENGTH_TOL:
        # Start and goal are checked one rod length apart to ROD_LENGTH_TOL: a shorter rod admits
        # two drones at one point, whose zero drone-drone vector the ACBF rows divide by.
        raise ScenarioError(
            "transport.rod_length",
            tr["rod_length"],
            f"expected more than {ROD_LENGTH_TOL:g} m: start and goal are checked one rod length apart to "
            f"{ROD_LENGTH_TOL * 1e3:g} mm, so a shorter rod would let the two drones be at one point",
        )
    rod_mass = _float(tr, "rod_mass", "transport", nonneg=True, unit=" [kg]")
    masses = _vector(tr, "drone_mass", "transport", 2, unit=" [kg]")
    if min(masses) <= 0:
        raise ScenarioError("transport.drone_mass", list(masses), "expected two positive masses [kg]")
    start = _points(tr, "start", "transport", rod_length)
    goal = _points(tr, "goal", "transport", rod_length)
    transport = Transport(rod_length, rod_mass, (masses[0], masses[1]), start, goal)

    obs_raw = raw.get("obstacles", [])
    if not isinstance(obs_raw, list) or not all(isinstance(o, Mapping) for o in obs_raw):
        raise ScenarioError("obstacles", obs_raw, "expected an array of tables [[obstacles]]")
    obstacles = []
    for i, o in enumerate(obs_raw):
        path = f"obstacles[{i}]"
        _check_keys(o, set(OBSTACLE_KEYS), path)
        center = _vector(o, "center", path, 3, unit=" [m]")
        radius = _float(o, "radius", path, positive=True, unit=" [m]")
        obstacles.append(Obstacle((center[0], center[1], center[2]), radius))

    plant = _parse_plant(_table(raw, "plant", "", required=True), control_dt, duration)

    ctl = _table(raw, "controller", "")
    _check_keys(ctl, {*CONTROLLER_KEYS, *CONTROLLER_TABLES, "model"}, "controller")
    u_max = _float(ctl, "u_max", "controller", 20.0, positive=True, unit=" [m/s^2]")
    h_weight = _float(ctl, "h_weight", "controller", 1.0, positive=True)
    safety = ctl.get("safety_filter", True)
    if not isinstance(safety, bool):
        raise ScenarioError("controller.safety_filter", safety, "expected true or false")
    structure = ctl.get("structure", "split")
    if structure not in STRUCTURES:
        raise ScenarioError("controller.structure", structure, f"expected one of {', '.join(STRUCTURES)}")
    if structure == "combined" and not safety:
        raise ScenarioError(
            "controller.structure",
            structure,
            "the combined QP holds the safety rows: it needs controller.safety_filter = true",
        )
    kernels = ctl.get("kernels", "python")
    if kernels not in KERNELS:
        raise ScenarioError("controller.kernels", kernels, f"expected one of {', '.join(KERNELS)}")
    if kernels == "numba" and importlib.util.find_spec("numba") is None:
        raise ScenarioError("controller.kernels", kernels, "numba is not installed here (pip install numba)")
    variant = ctl.get("rod_constraint", "exact")
    if variant not in ROD_CONSTRAINTS:
        raise ScenarioError("controller.rod_constraint", variant, f"expected one of {', '.join(ROD_CONSTRAINTS)}")
    tables = {
        name: _params(cls, _table(ctl, name, "controller"), f"controller.{name}", skip)
        for name, (cls, skip) in CONTROLLER_TABLES.items()
    }
    aclf = tables["aclf"]
    if clf_rate_margin(aclf) < 0:  # V is then no CLF: (18) fails where L_gV = 0, whatever the input
        (_, p12), (_, p22) = aclf.clf_matrix
        c3_alone = "clf_matrix" not in _table(ctl, "aclf", "controller")  # name the key the file changed
        raise ScenarioError(
            "controller.aclf.c3" if c3_alone else "controller.aclf.clf_matrix",
            aclf.c3 if c3_alone else [list(r) for r in aclf.clf_matrix],
            f"expected 2 p12 / p22 >= c3 (condition (18) of a CLF); here 2 p12 / p22 = {2 * p12 / p22:.4g} "
            f"< c3 = {aclf.c3:g}",
        )
    estimation = tables["estimation"]
    lo, hi = np.asarray(estimation.theta_min), np.asarray(estimation.theta_max)
    truths = [("plant.drag", plant.drag)]
    truths += [(f"plant.drag_schedule[{i}]", th) for i, (_, th) in enumerate(plant.drag_schedule)]
    for field_name, drag in truths:
        theta = np.asarray(drag)
        if np.any(theta < lo) or np.any(theta > hi):
            raise ScenarioError(
                field_name,
                list(drag),
                f"the true drag must lie in S = [theta_min, theta_max] (Assumption 1): [{lo.tolist()}, {hi.tolist()}]",
            )
    if estimation.disturbance:
        wind = np.tile(np.asarray(plant.wind, dtype=float), 2)
        dlo, dhi = np.asarray(estimation.disturbance_min), np.asarray(estimation.disturbance_max)
        if np.any(wind < dlo) or np.any(wind > dhi):
            raise ScenarioError(
                "plant.wind",
                list(plant.wind),
                "with controller.estimation.disturbance the wind on each drone must lie in the force box "
                f"(Assumption 1): [{dlo.tolist()}, {dhi.tolist()}] [N]",
            )
    controller = ControllerSettings(
        u_max=u_max,
        safety_filter=safety,
        structure=structure,
        kernels=kernels,
        h_weight=h_weight,
        estimation=estimation,
        switching=tables["switching"],
        aclf=tables["aclf"],
        acbf=tables["acbf"],
        rod=dataclasses.replace(tables["rod"], variant=variant),
        deadlock=tables["deadlock"],
        qp=tables["qp"],
    )
    controller_model = _parse_controller_model(_table(ctl, "model", "controller"), transport)
    met = _table(raw, "metrics", "")
    _check_keys(met, set(METRICS_KEYS), "metrics")
    goal_tol = _float(met, "goal_tolerance", "metrics", 0.05, positive=True, unit=" [m]")
    scenario = Scenario(
        name,
        duration,
        control_dt,
        transport,
        tuple(obstacles),
        plant,
        controller,
        goal_tol,
        description,
        controller_model,
    )
    _check_free(scenario, controller.acbf.margin)
    kind = registry.get(plant.kind)
    if kind.check is not None:
        registry.attribute(kind, "check")(scenario)
    if kind.input_bound is not None:
        found = registry.attribute(kind, "input_bound")(scenario)
        if found is not None and found[0] < u_max:
            bound = InputBound(u_max, found[0], found[1])
            lowered = dataclasses.replace(controller, u_max=bound.bound)
            scenario = dataclasses.replace(scenario, controller=lowered, input_bound=bound)
    return scenario


def _warn_unused(message: str) -> None:
    """Gives ``message`` as an :class:`~mj_transport.errors.UnusedScenarioKeyWarning`.

    Not an error, as an unknown key is: the value is valid and only idle under this kind. A
    scenario switched to another kind (``--plant``, ``--set plant.kind``, a campaign's
    ``plant.kind``, a file whose ``base`` is ``paper_quadrotor``, which cannot remove the table it
    inherits) runs, and the user is told which values do nothing. Python's warning filters, not
    state of this module, decide how often a message shows (by default once per message in a
    process: a campaign parsing its scenario for every run shows it once).
    """
    warnings.warn(message, UnusedScenarioKeyWarning, stacklevel=2)


def _warn_unused_options(table: str, owner: str, kind: str) -> None:
    """``[plant.<table>]`` is checked, but plant kind ``kind`` does not read it (:func:`_warn_unused`)."""
    _warn_unused(
        f"plant.{table}: checked but unused: it holds the options of plant kind {owner!r}, and plant.kind is "
        f'{kind!r} (remove the table, or set plant.kind = "{owner}")'
    )


def _warn_unused_physics_dt(physics_dt: float, kind: str) -> None:
    """``plant.physics_dt`` was given, but plant kind ``kind`` has no physics step (it integrates at
    ``control_dt``) (:func:`_warn_unused`).

    Only a value other than the default warns: the default (which every saved ``scenario.toml``
    writes out, and which ``paper.toml`` states for its MuJoCo plant) changes nothing on any kind.
    """
    with_step = ", ".join(n for n in registry.names() if registry.get(n).physics_step)
    _warn_unused(
        f"plant.physics_dt: given ({physics_dt:g} s) but unused: plant kind {kind!r} has no physics step (it "
        f"integrates at control_dt); remove the key, or set plant.kind to a kind with one ({with_step})"
    )


def _parse_plant(pl: Mapping[str, Any], control_dt: float, duration: float) -> PlantConfig:
    tables: dict[str, list[str]] = {}  # each table and the kinds that own it (a wrapper kind may share one)
    for n in registry.names():
        table = registry.get(n).options_table
        if table:
            tables.setdefault(table, []).append(n)
    _check_keys(pl, {*PLANT_KEYS, *tables}, "plant")
    kind = pl.get("kind", "pointmass")
    if kind not in registry.names():
        raise ScenarioError(
            "plant.kind",
            kind,
            f"expected one of {', '.join(registry.names())}, or a kind its module registers "
            "(mj_transport.plants.registry.register; for mj-transport, name the module in "
            f"{registry.PLUGINS_VARIABLE})",
        )
    spec = registry.get(kind)
    drag = _vector(pl, "drag", "plant", 6, unit=" [N s/m]")
    physics_dt = _float(pl, "physics_dt", "plant", PlantConfig.physics_dt, positive=True, unit=" [s]")
    if not spec.physics_step and "physics_dt" in pl and physics_dt != PlantConfig.physics_dt:
        _warn_unused_physics_dt(physics_dt, kind)
    ratio = control_dt / physics_dt
    if spec.physics_step and (ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio):
        raise ScenarioError(
            "plant.physics_dt",
            physics_dt,
            f"expected a value that divides control_dt ({control_dt} s) a whole number of times",
        )
    if spec.physics_step and ratio > MAX_PHYSICS_STEPS:
        raise ScenarioError(
            "plant.physics_dt",
            physics_dt,
            f"expected at most {MAX_PHYSICS_STEPS:,} physics steps per control step of {control_dt} s "
            f"(at least {control_dt / MAX_PHYSICS_STEPS:g} s)",
        )
    gravity = _float(pl, "gravity", "plant", 9.81, nonneg=True, unit=" [m/s^2]")
    w = _vector(pl, "wind", "plant", 3, (0.0, 0.0, 0.0), unit=" [N]")
    gust_raw = _table(pl, "gust", "plant")
    _check_keys(gust_raw, set(GUST_KEYS), "plant.gust")
    gust = Gust(
        _float(gust_raw, "intensity", "plant.gust", 0.0, nonneg=True, unit=" [N]"),
        _float(gust_raw, "time_constant", "plant.gust", 1.0, positive=True, unit=" [s]"),
    )
    noise_raw = _table(pl, "sensor_noise", "plant")
    _check_keys(noise_raw, set(NOISE_KEYS), "plant.sensor_noise")
    noise = SensorNoise(
        _float(noise_raw, "position", "plant.sensor_noise", 0.0, nonneg=True, unit=" [m]"),
        _float(noise_raw, "velocity", "plant.sensor_noise", 0.0, nonneg=True, unit=" [m/s]"),
    )
    schedule = _drag_schedule(pl.get("drag_schedule", []))
    tau = _float(pl, "actuator_tau", "plant", 0.0, nonneg=True, unit=" [s]")
    delay = _float(pl, "input_delay", "plant", 0.0, nonneg=True, unit=" [s]")
    steps = delay / control_dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError("plant.input_delay", delay, f"expected a whole number of control steps of {control_dt} s")
    seed = pl.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError("plant.seed", seed, "expected a non-negative integer")
    options = None
    for table, owners in tables.items():
        if table in pl:
            sub = _table(pl, table, "plant")
            owner = kind if kind in owners else owners[0]  # checked by the kind's own parser where it owns it
            parsed = registry.attribute(registry.get(owner), "parse_options")(sub, f"plant.{table}")
            if owner == kind:
                options = parsed
            else:
                _warn_unused_options(table, owner, kind)
    if options is None and spec.parse_options is not None:
        options = registry.attribute(spec, "parse_options")({}, f"plant.{spec.options_table}")
    if spec.options_table is not None:
        _check_options_written(spec, options)
    return PlantConfig(
        kind, drag, physics_dt, gravity, (w[0], w[1], w[2]), gust, schedule, noise, tau, delay, seed, options
    )


def _drag_schedule(value: Any) -> tuple[tuple[float, tuple[float, ...]], ...]:
    name = "plant.drag_schedule"
    allowed = "expected a list of [t, [6 drag values]] pairs with increasing t >= 0 [s], [N s/m]"
    if not isinstance(value, list):
        raise ScenarioError(name, value, allowed)
    out: list[tuple[float, tuple[float, ...]]] = []
    last = -math.inf
    for i, entry in enumerate(value):
        if not isinstance(entry, list) or len(entry) != 2 or not isinstance(entry[1], list) or len(entry[1]) != 6:
            raise ScenarioError(f"{name}[{i}]", entry, allowed)
        t = _number(entry[0], f"{name}[{i}][0]", " [s]")
        if t <= last or t < 0:  # a jump at or after the end (a shortened run) never acts
            raise ScenarioError(f"{name}[{i}][0]", entry[0], allowed)
        last = t
        out.append((t, tuple(_number(v, f"{name}[{i}][1][{j}]", " [N s/m]") for j, v in enumerate(entry[1]))))
    return tuple(out)


def _parse_controller_model(raw: Mapping[str, Any], transport: Transport) -> ControllerModel | None:
    _check_keys(raw, set(CONTROLLER_MODEL_KEYS), "controller.model")
    if not raw:
        return None
    masses = _vector(raw, "drone_mass", "controller.model", 2, transport.drone_mass, unit=" [kg]")
    if min(masses) <= 0:
        raise ScenarioError("controller.model.drone_mass", list(masses), "expected two positive masses [kg]")
    rod = _float(raw, "rod_mass", "controller.model", transport.rod_mass, nonneg=True, unit=" [kg]")
    if (masses[0], masses[1]) == transport.drone_mass and rod == transport.rod_mass:
        return None  # the truth: the same scenario as without the table
    return ControllerModel((masses[0], masses[1]), rod)


def bundled_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _set_path(raw: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = raw
    for p in parts[:-1]:
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ScenarioError(".".join(parts[:-1]), child, "expected a table")
        node = child
    node[parts[-1]] = value


def _scenario_path(name_or_path: str, field: str = "SCENARIO", folder: Path | None = None) -> Path:
    """A bundled scenario's file, or a ``.toml`` path (relative to ``folder`` when given)."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        if name_or_path in bundled_scenarios():
            return SCENARIO_DIR / f"{name_or_path}.toml"
        raise ScenarioError(
            field,
            name_or_path,
            f"expected a bundled name ({', '.join(bundled_scenarios())}) or a path to a .toml file",
        )
    if folder is not None and not path.is_absolute():
        path = folder / path
    if not path.is_file():
        raise ScenarioError(field, str(path), "no such file")
    return path


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file's table; malformed TOML is a ScenarioError naming the file."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "malformed TOML", str(exc)) from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(str(path), "bytes that are not UTF-8", f"a TOML file must be UTF-8 text ({exc})") from exc


def _merged(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``: tables merge key by key, anything else (arrays of tables included) replaces."""
    out = copy.deepcopy(dict(base))
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def resolve_base(raw: Mapping[str, Any], path: Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A scenario table with its ``base`` (a bundled name or a ``.toml`` path relative to ``path``'s
    folder) merged under it, recursively; without ``base``, a copy of ``raw``.

    The file's own tables override the base's key by key; arrays, such as ``[[obstacles]]``,
    replace the base's whole. ``name`` is the file's (its stem unless given); ``description`` says
    what it is based on unless given.

    Raises:
        ScenarioError: ``base`` is not a string, names nothing, or the bases form a cycle.
    """
    if "base" not in raw:
        return dict(raw)
    base = raw["base"]
    if not isinstance(base, str) or not base:
        raise ScenarioError("base", base, "expected a bundled scenario name or a path to a .toml file")
    chain = (*_chain, path.resolve())
    base_path = _scenario_path(base, "base", path.parent)
    if base_path.resolve() in chain:
        names = " -> ".join(p.name for p in (*chain, base_path))
        raise ScenarioError("base", base, f"expected no cycle of bases, got {names}")
    base_raw = resolve_base(read_toml(base_path), base_path, chain)
    top = {k: v for k, v in raw.items() if k != "base"}
    merged = _merged(base_raw, top)
    merged["name"] = top.get("name", path.stem)
    if "description" not in top:
        merged["description"] = f"based on {base}" + (
            f": {base_raw['description']}" if base_raw.get("description") else ""
        )
    return merged


def read_scenario_toml(name_or_path: str) -> tuple[dict[str, Any], str]:
    """Reads a bundled scenario by name, or a ``.toml`` file by path, with its ``base`` merged
    under it (:func:`resolve_base`), without validating it."""
    path = _scenario_path(name_or_path)
    return resolve_base(read_toml(path), path), str(path)


def load_scenario(name_or_path: str, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Loads and validates a scenario; ``overrides`` maps dotted keys to values set before checking.

    Example: ``load_scenario("paper", {"plant.kind": "pointmass", "controller.switching.enabled": False})``.

    A value may hold numpy arrays and scalars and tuples: they are read as the lists, numbers and
    booleans they hold (:func:`_override_value`). A table (a mapping) given for a key replaces the
    file's table there whole: keys it leaves out take their defaults, not the file's values (give
    dotted keys, ``"plant.gust.intensity"``, to change one value and keep the rest).
    """
    raw, source = read_scenario_toml(name_or_path)
    for key, value in (overrides or {}).items():
        _set_path(raw, key, _override_value(value))
    return parse_scenario(raw, source)


def _override_value(value: Any) -> Any:
    """An override as TOML would give it: numpy arrays and tuples to lists, numpy scalars to Python
    numbers and booleans, recursively through lists and mappings (a mapping stays a table)."""
    if isinstance(value, np.ndarray):
        return _override_value(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {k: _override_value(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_override_value(v) for v in value]
    return value


def _plain(value: Any) -> Any:
    """Tuples to lists, dataclasses and mappings to tables, recursively (TOML-ready).

    A table leaves out its None values: TOML has no null, and a key left out reads back as its
    default (a plant kind's options that read a missing key as None round-trip; the parser
    refuses the others, see :func:`_check_options_written`).
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _check_options_written(kind: registry.PlantKind, options: Any) -> None:
    """Refuses a plant kind's options that a saved ``scenario.toml`` would not give back.

    The options are written as :func:`scenario_to_dict` writes them (None values left out), read
    back as TOML and parsed again by the kind; each key must come back as it was, so that a run's
    scenario can be saved after the run and rerun from the file.

    Raises:
        ScenarioError: naming the first key TOML cannot write or that reads back otherwise.
    """
    import tomli_w

    path = f"plant.{kind.options_table}"
    written = _plain(options)
    if not isinstance(written, dict):
        raise ScenarioError(
            path,
            type(options).__name__,
            f"plant kind {kind.name!r} must read its table into a dataclass or a table (scenario.toml writes it back)",
        )
    text: dict[str, str] = {}
    for key, value in written.items():
        try:
            text[key] = tomli_w.dumps({key: value})
        except (TypeError, ValueError) as exc:
            raise ScenarioError(
                f"{path}.{key}",
                value,
                f"plant kind {kind.name!r} reads this key into a value TOML cannot write ({exc}), so the run's "
                "scenario.toml could not hold it: have the kind read it into numbers, strings, booleans, lists "
                "or tables",
            ) from exc
    try:
        again = _plain(registry.attribute(kind, "parse_options")(tomllib.loads(tomli_w.dumps(written)), path))
    except ScenarioError as exc:
        raise ScenarioError(
            exc.field, exc.value, f"{exc.allowed} (reading back the {path} table plant kind {kind.name!r} wrote)"
        ) from exc
    original = options if isinstance(options, Mapping) else None
    for key in sorted(set(written) | set(again)):
        back = tomli_w.dumps({key: again[key]}) if key in again else None
        if text.get(key) == back:
            continue
        if key not in written:  # None, left out of the written table
            raise ScenarioError(
                f"{path}.{key}",
                None,
                f"plant kind {kind.name!r} reads this key as None, which TOML cannot write (it has no null): a "
                f"saved scenario.toml leaves it out, and without it the key reads as {again[key]!r}; have the kind "
                "read a missing key as None, or give the key a value",
            )
        value = original[key] if original is not None else getattr(options, key, written[key])
        raise ScenarioError(
            f"{path}.{key}",
            value,
            f"plant kind {kind.name!r} does not read its own written table back: this key, written as "
            f"{written[key]!r}, reads back as {again.get(key)!r}",
        )


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The fully resolved scenario as a TOML-ready dictionary, every default written out.

    ``parse_scenario(scenario_to_dict(s)) == s`` for every valid scenario ``s`` (tested), so a
    saved ``scenario.toml`` reruns the same experiment.
    """
    s = scenario
    tr, pl, c = s.transport, s.plant, s.controller
    plant: dict[str, Any] = {
        "kind": pl.kind,
        "drag": _plain(pl.drag),
        "physics_dt": pl.physics_dt,
        "gravity": pl.gravity,
        "wind": _plain(pl.wind),
        "gust": _plain(pl.gust),
        "drag_schedule": [[t, list(th)] for t, th in pl.drag_schedule],
        "sensor_noise": _plain(pl.sensor_noise),
        "actuator_tau": pl.actuator_tau,
        "input_delay": pl.input_delay,
        "seed": pl.seed,
    }
    kind = registry.get(pl.kind)
    if kind.options_table and pl.options is not None:
        plant[kind.options_table] = _plain(pl.options)
    controller: dict[str, Any] = {}
    for key in CONTROLLER_KEYS:
        controller[key] = c.rod.variant if key == "rod_constraint" else _plain(getattr(c, key))
    if s.input_bound is not None:  # what the scenario asked for: parsing lowers it again
        controller["u_max"] = s.input_bound.requested
    for table, (_, skip) in CONTROLLER_TABLES.items():
        params = _plain(getattr(c, table))
        controller[table] = {k: v for k, v in params.items() if k not in skip}
    believed = s.believed
    controller["model"] = {"drone_mass": list(believed.drone_mass), "rod_mass": believed.rod_mass}
    return {
        "name": s.name,
        "description": s.description,
        "duration": s.duration,
        "control_dt": s.control_dt,
        "transport": {
            "rod_length": tr.rod_length,
            "rod_mass": tr.rod_mass,
            "drone_mass": list(tr.drone_mass),
            "start": _plain(tr.start),
            "goal": _plain(tr.goal),
        },
        "obstacles": [{"center": list(o.center), "radius": o.radius} for o in s.obstacles],
        "plant": plant,
        "controller": controller,
        "metrics": {"goal_tolerance": s.goal_tolerance},
    }
