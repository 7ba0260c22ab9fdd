"""Contacts and clearances of the transport with the obstacles, measured by MuJoCo.

:func:`geometric_clearance` replays recorded ``qpos`` and asks MuJoCo's narrow phase
(``mj_geomDistance``) for the least distance between the transport's collision geoms and each
obstacle: the clearance of the real geometry, to compare with the controller's segment clearance
minus the collision radius. :func:`summarize_contacts` turns the plant's per-control-step contact
signals into run metrics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mj_transport.mjcf_model import TRANSPORT_COLLISION_GEOMS

__all__ = [
    "geom_ids",
    "geometric_clearance",
    "obstacle_geom_ids",
    "summarize_contacts",
    "transport_geom_ids",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def geom_ids(model: mujoco.MjModel, names: Sequence[str]) -> IntArray:
    """Geom ids by name, shape (len(names),).

    Raises:
        KeyError: a name is not a geom of the model.
    """
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    missing = [n for n, i in zip(names, ids, strict=True) if i < 0]
    if missing:
        raise KeyError(f"geoms not in the model: {missing}")
    return np.asarray(ids, dtype=np.int64)


def obstacle_geom_ids(model: mujoco.MjModel) -> IntArray:
    """Ids of the geoms ``obstacle_0, obstacle_1, ...`` in order, shape (n_obs,)."""
    ids: list[int] = []
    while (i := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_{len(ids)}")) >= 0:
        ids.append(i)
    return np.asarray(ids, dtype=np.int64)


def transport_geom_ids(model: mujoco.MjModel) -> IntArray:
    """Ids of the transport's collision geoms (rod, drone 1, drone 2), shape (3,)."""
    return np.asarray([int(i) for i in geom_ids(model, TRANSPORT_COLLISION_GEOMS)], dtype=np.int64)


def geometric_clearance(
    model: mujoco.MjModel,
    qpos_log: ArrayLike,
    obstacle_geom_ids: ArrayLike,
    transport_geom_ids: ArrayLike,
) -> FloatArray:
    """Least distance between the transport's collision geoms and each obstacle, per state [m].

    For each recorded state, ``mj_kinematics`` places the geoms and ``mj_geomDistance`` measures
    each (transport geom, obstacle) pair; the row holds the minimum over the transport geoms.
    Negative values are penetration depths.

    Args:
        model: the compiled model the states were recorded with.
        qpos_log: recorded positions, shape (K, nq).
        obstacle_geom_ids: obstacle geom ids, shape (n_obs,).
        transport_geom_ids: transport collision geom ids, shape (n_geoms,).

    Returns:
        Clearances, shape (K, n_obs) [m].
    """
    qpos = np.atleast_2d(np.asarray(qpos_log, dtype=float))
    if qpos.shape[1] != model.nq:
        raise ValueError(f"qpos_log must have shape (K, {model.nq}), got {qpos.shape}")
    obs = np.asarray(obstacle_geom_ids, dtype=np.int64)
    tr = np.asarray(transport_geom_ids, dtype=np.int64)
    data = mujoco.MjData(model)
    # distmax beyond any distance in the model's world, so the distance is never clipped.
    distmax = 10.0 * float(model.stat.extent) + 2.0 * float(np.max(model.geom_rbound)) + 1e3
    fromto = np.zeros(6)
    pairs = [(int(tg), int(og)) for og in obs for tg in tr]  # obstacle by obstacle
    distance, kinematics, qpos_now = mujoco.mj_geomDistance, mujoco.mj_kinematics, data.qpos
    flat: list[float] = []
    for q in qpos:
        qpos_now[:] = q
        kinematics(model, data)
        flat.extend([distance(model, data, g1, g2, distmax, fromto) for g1, g2 in pairs])
    return np.array(flat).reshape(qpos.shape[0], len(obs), len(tr)).min(axis=2)


def summarize_contacts(
    contact_steps: ArrayLike,
    penetration: ArrayLike,
    control_dt: float,
    step_dt: float,
) -> dict[str, Any]:
    """Run metrics of the transport's contacts with the obstacles.

    Args:
        contact_steps: the plant's steps in contact per control step and obstacle, shape (K, n_obs).
        penetration: deepest penetration per control step and obstacle [m], shape (K, n_obs).
        control_dt: control step [s].
        step_dt: the duration of one counted step [s]
            (:attr:`~mj_transport.scenario.Scenario.plant_step`): ``plant.physics_dt`` where the
            plant counts physics steps (MuJoCo), ``control_dt`` where it counts control steps.

    Returns:
        ``contacts`` (int, total counted steps in contact over all obstacles),
        ``contact_steps_per_obstacle`` (list of int), ``max_penetration`` (list of float [m]),
        ``first_contact_time`` (list of float [s] or None per obstacle: the start of the first
        control step with a contact), ``contact_time`` (list of float [s]: time in contact, the counted
        steps times ``step_dt``).
    """
    steps = np.atleast_2d(np.asarray(contact_steps, dtype=float))
    pen = np.atleast_2d(np.asarray(penetration, dtype=float))
    if steps.shape != pen.shape:
        raise ValueError(f"contact_steps {steps.shape} and penetration {pen.shape} must have one shape")
    per_obs = steps.sum(axis=0).astype(int)
    first: list[float | None] = []
    for i in range(steps.shape[1]):
        hit = np.flatnonzero(steps[:, i] > 0)
        first.append(float(hit[0] * control_dt) if hit.size else None)
    return {
        "contacts": int(per_obs.sum()),
        "contact_steps_per_obstacle": [int(c) for c in per_obs],
        "max_penetration": [float(v) for v in (pen.max(axis=0) if pen.shape[0] else np.zeros(pen.shape[1]))],
        "first_contact_time": first,
        "contact_time": [float(c * step_dt) for c in per_obs],
    }
