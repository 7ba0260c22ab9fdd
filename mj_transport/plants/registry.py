"""The registry of plant kinds: each kind names its factory, its scenario keys and its checks.

A kind is declared once, here or by a third party with :func:`register`; the scenario parser,
the command line and the documentation read the registry, so adding a kind is one new module and
one :class:`PlantKind`. Factories and option parsers may be given as ``"module:attribute"``
strings so that declaring a kind imports nothing heavy (MuJoCo is imported only when a MuJoCo
plant is built).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mj_transport.plants.base import Plant
    from mj_transport.scenario import Scenario

__all__ = ["PLUGINS_VARIABLE", "PlantKind", "added_kinds", "attribute", "get", "names", "register", "resolve"]

PLUGINS_VARIABLE = "MJ_TRANSPORT_PLUGINS"
"""The environment variable whose modules (comma separated) the command line imports before any
command, so a kind they register can be used from ``mj-transport`` (the library never reads it)."""


@dataclass(frozen=True)
class PlantKind:
    """A kind of plant.

    Attributes:
        name: the value of ``plant.kind``.
        factory: ``factory(scenario) -> Plant``, or its ``"module:attribute"`` path.
        description: one line for ``mj-transport list`` and the README.
        options_table: the ``[plant.<table>]`` sub-table this kind owns, or None; kinds may share
            one (a wrapper kind reading the quadrotor's), each reading it with its own parser.
        parse_options: ``parse_options(table, path) -> options`` reads that table (``path`` is the
            dotted prefix for error messages) into a frozen dataclass whose fields are the table's
            keys; or its ``"module:attribute"`` path. Its result is ``scenario.plant.options``. The
            scenario parser writes that result as the saved ``scenario.toml`` does (None values left
            out: TOML has no null), reads it back through ``parse_options`` and refuses the scenario,
            naming the key, unless the same options come back: read a missing key as None.
        check: ``check(scenario)`` raises :class:`~mj_transport.errors.ScenarioError` on a bad
            combination of keys; or its path.
        keys: the keys of ``options_table`` (without the prefix), for the README's key table and
            the keys a campaign may set, sample or grid; left empty, the fields of the kind's
            default options (``parse_options({}, path)``) stand for them.
        physics_step: the plant integrates at ``plant.physics_dt``, which must divide ``control_dt``,
            and counts its per-step signals (``contact_steps``) in those physics steps; without
            it, ``plant.physics_dt`` is unused and the counts are of control steps.
        carries_rod: the controller's model (24) uses the carried masses
            :math:`M_k = m_k + m_\\mathrm{rod}/2` (the rod is simulated); otherwise :math:`m_k`.
        input_bound: ``input_bound(scenario) -> (bound [m/s^2], reason) | None``: the largest
            per-axis input bound the plant can realise, or None for none; where it is below
            ``controller.u_max`` the parser lowers ``controller.u_max`` to it and records both in
            ``scenario.input_bound`` (metrics, summary and the saved scenario say so); or its path.
        scene: ``scene(scenario) -> mujoco.MjModel``: the compiled scene that videos and stills
            replay this kind's logged ``qpos`` in, or its path; None: the rod and point drones of
            :func:`mj_transport.mjcf_model.build_model`. A kind that wraps the quadrotor plant
            gives ``"mj_transport.mjcf_model:build_quadrotor_scene"``, as ``quadrotor`` does.
    """

    name: str
    factory: str | Callable[[Scenario], Plant]
    description: str = ""
    options_table: str | None = None
    parse_options: str | Callable[[Mapping[str, Any], str], Any] | None = None
    check: str | Callable[[Scenario], None] | None = None
    keys: tuple[str, ...] = ()
    physics_step: bool = False
    carries_rod: bool = False
    input_bound: str | Callable[[Scenario], tuple[float, str] | None] | None = None
    scene: str | Callable[[Scenario], Any] | None = None

    def model_masses(self, drone_mass: tuple[float, float], rod_mass: float) -> tuple[float, float]:
        """The masses model (24) uses on this kind of plant [kg]."""
        half = 0.5 * rod_mass if self.carries_rod else 0.0
        return (drone_mass[0] + half, drone_mass[1] + half)


_KINDS: dict[str, PlantKind] = {}


def resolve(obj: Any) -> Any:
    """``obj`` itself, or the attribute a ``"module:attribute"`` string names."""
    if not isinstance(obj, str):
        return obj
    module, _, attr = obj.partition(":")
    return getattr(importlib.import_module(module), attr)


def attribute(kind: PlantKind, field: str) -> Any:
    """The kind's ``field`` (``factory``, ``parse_options``, ``check``, ``input_bound``, ``scene``),
    resolved (:func:`resolve`).

    Raises:
        ScenarioError: naming ``plant.kind`` and the field, when its ``"module:attribute"`` path
            cannot be imported or lacks the attribute (one line for the command line, not a
            traceback from the import machinery).
    """
    from mj_transport.errors import ScenarioError

    value = getattr(kind, field)
    try:
        return resolve(value)
    except (ImportError, AttributeError) as exc:
        if _interrupted(exc):  # Ctrl-C inside an extension module's import (see _interrupted)
            raise KeyboardInterrupt from exc
        raise ScenarioError(
            "plant.kind",
            kind.name,
            f"its PlantKind.{field} {value!r} cannot be resolved ({type(exc).__name__}: {exc}); expected "
            '"module:attribute" naming an importable attribute',
        ) from exc


def _interrupted(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is behind ``exc``, through its causes and contexts.

    A Ctrl-C while an extension module initialises (MuJoCo's pybind11 module imports numpy) comes
    out of the import as an ``ImportError`` caused by the KeyboardInterrupt: that is an
    interrupted command, not a plant kind whose path cannot be resolved.
    """
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


def register(kind: PlantKind) -> None:
    """Adds (or replaces) a plant kind.

    Raises:
        ValueError: an options table without the parser that reads it.
    """
    if (kind.options_table is None) != (kind.parse_options is None):
        raise ValueError(f"plant kind {kind.name!r}: options_table and parse_options go together (one is missing)")
    _KINDS[kind.name] = kind


def get(name: str) -> PlantKind:
    """The kind called ``name``.

    Raises:
        KeyError: no such kind.
    """
    return _KINDS[name]


def names() -> tuple[str, ...]:
    """The registered kinds, in registration order."""
    return tuple(_KINDS)


register(
    PlantKind(
        name="pointmass",
        factory="mj_transport.plants.pointmass:PointMassPlant",
        description="the paper's model (24), forward Euler at the control step",
    )
)
register(
    PlantKind(
        name="mujoco",
        factory="mj_transport.plants.mujoco_plant:MujocoPlant",
        description="MuJoCo: rigid rod on a free joint, drones on ball joints, world-frame forces",
        check="mj_transport.plants.extent:check_extent",
        physics_step=True,
        carries_rod=True,
    )
)
register(
    PlantKind(
        name="quadrotor",
        factory="mj_transport.plants.quadrotor:QuadrotorPlant",
        description="MuJoCo with thrust-level quadrotors: geometric attitude loop, rotor limits, motor lag",
        options_table="quadrotor",
        parse_options="mj_transport.plants.quadrotor:parse_quadrotor_options",
        check="mj_transport.plants.quadrotor:check_quadrotor",
        keys=(
            "arm_length",
            "inertia",
            "max_thrust",
            "motor_tau",
            "yaw_moment_coefficient",
            "hook_offset",
            "attitude_gains",
            "attitude_rate",
            "max_tilt",
            "limit_u_max",
        ),
        physics_step=True,
        carries_rod=True,
        input_bound="mj_transport.plants.quadrotor:input_bound",
        scene="mj_transport.mjcf_model:build_quadrotor_scene",
    )
)


_BUILT_IN = dict(_KINDS)  # the kinds this module declares, as declared


def added_kinds() -> tuple[PlantKind, ...]:
    """The kinds registered beyond (or in place of) the built-in ones, in registration order: what
    a campaign hands its workers, which start with the built-in kinds alone."""
    return tuple(k for name, k in _KINDS.items() if _BUILT_IN.get(name) is not k)
