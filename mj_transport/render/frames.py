"""What each frame shows, read from the recorded run and its scenario (computed once, in the parent).

A :class:`Panel` holds one run's arrays sampled at the frame times: the nearest recorded state,
and per-step signals (selected model, estimate, :math:`\\phi`, barrier activity, contacts with the
obstacles and the floor) from the step that starts there. Where the bodies go is decided in the
worker against the model rebuilt from the scenario (:func:`frame_qpos`; the plant kind's
``scene``, quadrotors for ``quadrotor``): the logged ``qpos`` when the log has one of the model's
width (MuJoCo runs), else the bodies placed from the logged drone positions
(:func:`qpos_from_positions`, point-mass runs). Nothing here imports MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mj_transport.plants import registry

if TYPE_CHECKING:
    from mj_transport.scenario import Scenario

__all__ = [
    "TRAIL_SAMPLES",
    "TRAIL_SECONDS",
    "Job",
    "Panel",
    "frame_qpos",
    "frame_times",
    "panel",
    "qpos_from_positions",
]

FloatArray = NDArray[np.float64]

TRAIL_SECONDS = 4.0  # [s] length of the drone trails
TRAIL_SAMPLES = 40  # segments per trail
ROD_JOINT, DRONE_JOINTS = "rod_free", ("drone1_ball", "drone2_ball")


@dataclass
class Panel:
    """Everything a worker needs to draw one run (arrays sampled at the frame times)."""

    scenario: Scenario
    label: str
    qpos: FloatArray | None  # (F, nq) logged qpos, None for runs without one
    positions: FloatArray  # (F, 12) states [m, m/s]
    time: FloatArray  # (F,) [s] run time of each frame
    trails: FloatArray  # (F, 2, TRAIL_SAMPLES + 1, 3) [m]
    clearance: FloatArray  # (F, n_obs) [m]
    active: NDArray[np.bool_] | None  # (F, n_obs); None when the controller logged no ACBF activity
    contact: NDArray[np.bool_]  # (F, n_obs)
    j_star: NDArray[np.int32] | None  # (F,); None when the controller logged no selection (a custom one)
    theta: FloatArray | None  # (F, 6), or None as j_star
    phi: FloatArray | None  # (F,), or None as j_star
    margin: float  # [m] collision radius plus the ACBF margin
    tilt: FloatArray | None = None  # (F, 2) [deg] largest tilt of each drone in the step (quadrotors)
    saturated: NDArray[np.bool_] | None = None  # (F, 2) a rotor allocation desaturated in the step
    floor: NDArray[np.bool_] | None = None  # (F,) the transport touched the floor (a non-obstacle geom) in the step


@dataclass
class Job:
    """A render job: panels side by side, frame size, camera, look and how many frames.

    ``plant_kinds`` are the plant kinds registered in the parent beyond the built-in ones
    (:func:`~mj_transport.plants.registry.added_kinds`, taken when the job is made): the spawned
    workers start with the built-in kinds alone and register these before they rebuild a panel's
    model, which reads the scenario's kind (its masses).
    """

    panels: list[Panel]
    width: int
    height: int
    camera: str
    quality: str
    frames: int
    show_labels: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
    plant_kinds: tuple[registry.PlantKind, ...] = field(default_factory=registry.added_kinds)


def frame_times(duration: float, fps: float) -> FloatArray:
    """Frame times [s]: ``round(duration * fps)`` of them (at least one) from 0 at ``1 / fps``."""
    n = max(1, round(duration * fps))
    return np.arange(n) / fps


def _trails(t: FloatArray, x: FloatArray, at: FloatArray) -> FloatArray:
    """Drone positions over the last TRAIL_SECONDS before each time, shape (F, 2, TRAIL_SAMPLES + 1, 3)."""
    s = np.linspace(0.0, 1.0, TRAIL_SAMPLES + 1)
    start = np.maximum(at - TRAIL_SECONDS, 0.0)
    tt = start[:, None] + (at - start)[:, None] * s[None, :]  # (F, S+1)
    out = np.empty((len(at), 2, TRAIL_SAMPLES + 1, 3))
    for d, off in enumerate((0, 6)):
        for c in range(3):
            out[:, d, :, c] = np.interp(tt, t, x[:, off + c])
    return out


def panel(run: Any, times: FloatArray, label: str) -> Panel:
    """The panel of a recorded run (``run.scenario``, ``run.arrays``, ``run.collision_radius``) at ``times``."""
    a = run.arrays
    t = np.asarray(a["t"], dtype=float)
    K = len(t) - 1
    # nearest state; per-step signals from the step that starts there (the last step at the end)
    dt = float(t[1] - t[0]) if K else 1.0
    k = np.clip(np.rint((np.asarray(times, dtype=float) - t[0]) / dt).astype(int), 0, K)
    s = np.clip(k, 0, max(K - 1, 0))
    qpos = np.asarray(a["qpos"], dtype=float)[k] if "qpos" in a and len(a["qpos"]) == K + 1 else None
    x = np.asarray(a["x"], dtype=float)
    clearance = np.asarray(a["clearance"], dtype=float)[k]
    n_obs = clearance.shape[1]
    if "contact_steps" in a:
        contact = np.asarray(a["contact_steps"])[s] > 0
    else:
        contact = clearance <= run.collision_radius
    sc = run.scenario
    F = len(times)
    return Panel(
        scenario=sc,
        label=label,
        qpos=qpos,
        positions=x[k],
        time=t[k],
        trails=_trails(t, x, t[k]),
        clearance=clearance,
        active=np.asarray(a["acbf_active"], dtype=bool)[s].reshape(F, n_obs) if "acbf_active" in a else None,
        contact=np.asarray(contact, dtype=bool).reshape(F, n_obs),
        j_star=np.asarray(a["j_star"])[s].astype(np.int32) if "j_star" in a else None,
        theta=np.asarray(a["theta_hat"], dtype=float)[s][:, 0:6] if "theta_hat" in a else None,  # the drag part
        phi=np.asarray(a["phi"], dtype=float)[s] if "phi" in a else None,
        margin=float(run.collision_radius + sc.controller.acbf.margin),
        tilt=np.degrees(np.asarray(a["tilt_max"], dtype=float)[s]) if "tilt_max" in a else None,
        saturated=(np.asarray(a["rotor_saturation"])[s] > 0.0) if "rotor_saturation" in a else None,
        floor=(np.asarray(a["other_contact_steps"])[s] > 0) if "other_contact_steps" in a else None,
    )


def _rod_quaternions(p1: FloatArray, p2: FloatArray) -> FloatArray:
    """Per row, the shortest rotation turning the rod's x axis onto p1 -> p2 (w, x, y, z), shape (F, 4).

    The same rotation as :func:`mj_transport.mjcf_model.rod_quaternion`, for many rows at once.
    """
    a = p2 - p1
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    q = np.stack((1.0 + a[:, 0], np.zeros(len(a)), -a[:, 2], a[:, 1]), axis=1)  # [1 + c, e_x x a]
    flipped = a[:, 0] < -1.0 + 1e-12
    q[flipped] = (0.0, 0.0, 0.0, 1.0)  # a half turn about z
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def qpos_from_positions(model: Any, x: FloatArray) -> FloatArray:
    """``qpos`` of ``model`` placing its bodies at logged drone positions (point-mass runs), (F, nq).

    The rod's free joint sits at the drones' midpoint with its x axis turned from drone 1 onto
    drone 2 (the convention of :mod:`mj_transport.mjcf_model`); each drone's ball joint undoes the
    rod's rotation so the drones stay level. Joints the log says nothing about keep ``qpos0``.

    Args:
        model: the compiled model of the run's scenario (``mujoco.MjModel``).
        x: states, shape (F, 12) [m, m/s].
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    p1, p2 = x[:, 0:3], x[:, 6:9]
    q = _rod_quaternions(p1, p2)
    qpos = np.tile(np.asarray(model.qpos0, dtype=float), (len(x), 1))
    rod = int(model.joint(ROD_JOINT).qposadr[0])
    qpos[:, rod : rod + 3] = 0.5 * (p1 + p2)
    qpos[:, rod + 3 : rod + 7] = q
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    for name in DRONE_JOINTS:
        adr = int(model.joint(name).qposadr[0])
        qpos[:, adr : adr + 4] = conj
    return qpos


def frame_qpos(model: Any, p: Panel) -> FloatArray:
    """The ``qpos`` of every frame for ``model`` (rebuilt from the panel's scenario), (F, nq).

    The logged ``qpos`` when it has the model's width, else :func:`qpos_from_positions`.
    """
    if p.qpos is not None and p.qpos.shape[1] == model.nq:
        return p.qpos
    return qpos_from_positions(model, p.positions)
