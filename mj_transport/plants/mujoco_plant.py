r"""The transport simulated by MuJoCo: a rigid rod on a free joint, two drones on ball joints.

The controller's input :math:`u = [u_1, u_2]` (accelerations of model (24), [m/s^2]) is held for
one control step (zero-order hold) of :math:`n = \Delta t_c / \Delta t_p` physics steps and becomes
the actuator forces

.. math::

    \mathrm{ctrl}_k = M_k\,(u_k + g\,e_z),\qquad M_k = m_k + m_\mathrm{rod}/2,

gravity being compensated as a known term (:class:`mj_transport.mjcf_model.ForceMap`). The
actuators add the true drag :math:`-\theta_k \odot v_k` inside MuJoCo at every physics step, so
the physics loop runs no Python per step for forces. The state handed back is read from the
sensors ``droneK_pos``/``droneK_vel`` (world frame) and is already in the controller's order
``[x1, v1, x2, v2]``.

The plant's :class:`~mj_transport.disturbances.Disturbances` act per control step: the applied
input is the command after delay and lag; a scheduled drag change rewrites the actuators' bias
(``biasprm[2] = -theta``) before the step; the gust force is added to ``ctrl`` (the constant wind
is already in the bias). With no disturbance configured none of this runs.

Stepping is MuJoCo's split step ``mj_step2`` then ``mj_step1`` (as dm_control does), so after each
physics step positions, velocities and contacts describe the new state. The middle physics steps of
a control step run as one ``mj_step`` call, and MuJoCo's high-water mark of the contact count
(``maxuse_con``, zeroed first) says whether any of them had a contact; if one had, the control step
is redone from its saved start one physics step at a time, reading the contacts of every physics
step (the same calls from the same state give the same numbers, and the step after a touching one
goes that way at once). No contact of any physics step goes unseen. Sensors (the state and the rod
forces) are computed in the last physics step of a control step only: nothing in the dynamics reads
them. Collisions are the explicit pairs of :mod:`mj_transport.mjcf_model` (transport against
obstacles and floor). After each control step, any new MuJoCo warning (a non-finite state warns) raises
:class:`PlantDivergedError` naming the simulated time and the warning: MuJoCo would otherwise reset
the state silently.
"""

from __future__ import annotations

import logging
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from mj_transport.contacts import geometric_clearance, obstacle_geom_ids, transport_geom_ids
from mj_transport.disturbances import Disturbances
from mj_transport.mjcf_model import (
    ACTUATOR_NAMES,
    DRONE_BODIES,
    ForceMap,
    build_model,
    carried_masses,
    collision_radius,
)
from mj_transport.plants.base import PlantDivergedError, checked_input
from mj_transport.scenario import Scenario

__all__ = [  # the geom ids from contacts
    "MujocoPlant",
    "obstacle_geom_ids",
    "rod_axial_load",
    "rod_axial_loads",
    "transport_geom_ids",
]

_log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_STATE_SENSORS = ("drone1_pos", "drone1_vel", "drone2_pos", "drone2_vel")
# What a redone control step restores: all that mj_step writes (time, positions, velocities,
# actuator, history, plugin and plastic state, the solver's warm start). The inputs (ctrl, applied
# forces, mocap, equality activity, userdata: mjSTATE_USER) it only reads, and the step leaves
# them as they were, so saving them too (mjSTATE_INTEGRATION, 82 numbers on paper against 40)
# only cost time: mj_getState 1.36-1.45 against 0.76-0.82 us (timeit).
_SAVED_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS | mujoco.mjtState.mjSTATE_WARMSTART


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        raise KeyError(f"{obj.name[6:].lower()} {name!r} not in the model")
    return i


def _warning_text(counts: NDArray[np.int64]) -> str:
    return ", ".join(f"{mujoco.mjtWarning(i).name} x{int(c)}" for i, c in enumerate(counts) if c > 0)


def rod_axial_load(state: FloatArray, f_int1: FloatArray, f_int2: FloatArray, f_act: FloatArray) -> FloatArray:
    r"""Axial force the rod transmits at each end [N], tension positive, shape (2,).

    The force the rod exerts on drone k is the drone's joint interaction force ``cfrc_int`` (what
    its parent applies; MuJoCo leaves actuator forces out of it, since they enter as generalised
    forces) minus the drone's actuator force:
    :math:`f_k = f_{\mathrm{int},k} - (\mathrm{ctrl}_k - \theta_k \odot v_k)`. Tension pulls each
    drone toward the rod's centre: :math:`T_1 = f_1\cdot a`, :math:`T_2 = -f_2\cdot a`, with
    :math:`a` the unit vector from drone 1 to drone 2.

    Args:
        state: ``[x1, v1, x2, v2]``, shape (12,) [m, m/s].
        f_int1: force part of ``cfrc_int`` of body ``drone1`` (world frame), shape (3,) [N].
        f_int2: the same for ``drone2``, shape (3,) [N].
        f_act: ``actuator_force`` of the six drone actuators, shape (6,) [N].
    """
    # Python floats: a handful of 3-vectors, where numpy's cost is per call.
    x1x, x1y, x1z, _, _, _, x2x, x2y, x2z = state[0:9].tolist()
    ax, ay, az = x2x - x1x, x2y - x1y, x2z - x1z
    g1x, g1y, g1z = f_int1.tolist()
    g2x, g2y, g2z = f_int2.tolist()
    a1x, a1y, a1z, a2x, a2y, a2z = f_act[0:6].tolist()
    t1 = ax * (g1x - a1x) + ay * (g1y - a1y) + az * (g1z - a1z)
    t2 = -(ax * (g2x - a2x) + ay * (g2y - a2y) + az * (g2z - a2z))
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    return np.array((t1 / norm, t2 / norm))


def rod_axial_loads(states: FloatArray, f_int: FloatArray, f_act: FloatArray) -> FloatArray:
    """:func:`rod_axial_load` of n steps at once, the same operations in the same order on
    arrays, so the same bits (each is one IEEE operation per element), shape (n, 2) [N].

    Args:
        states: ``[x1, v1, x2, v2]`` of each step, shape (n, 12) [m, m/s].
        f_int: force part of ``cfrc_int`` of ``drone1`` and ``drone2``, shape (n, 2, 3) [N].
        f_act: ``actuator_force`` of the six drone actuators, shape (n, 6) [N].
    """
    ax, ay, az = states[:, 6] - states[:, 0], states[:, 7] - states[:, 1], states[:, 8] - states[:, 2]
    g1, g2 = f_int[:, 0], f_int[:, 1]
    t1 = ax * (g1[:, 0] - f_act[:, 0]) + ay * (g1[:, 1] - f_act[:, 1]) + az * (g1[:, 2] - f_act[:, 2])
    t2 = -(ax * (g2[:, 0] - f_act[:, 3]) + ay * (g2[:, 1] - f_act[:, 4]) + az * (g2[:, 2] - f_act[:, 5]))
    norm = np.sqrt(ax * ax + ay * ay + az * az)
    return np.stack((t1 / norm, t2 / norm), axis=1)


class MujocoPlant:
    """The MuJoCo plant of a scenario (implements :class:`mj_transport.plants.base.Plant`).

    Attributes:
        kind: ``"mujoco"``.
        model_masses: carried masses :math:`M_k = m_k + m_\\mathrm{rod}/2` [kg], the masses model
            (24) must use for this plant.
        collision_radius: reach of the collision geoms beyond the drone-drone segment [m].
        model: the compiled MuJoCo model.
        data: its data.
        n_sub: physics steps per control step.
    """

    kind = "mujoco"
    # Whether step() saves every control step's start, so that the log's qpos and qvel are read
    # from those rows (run_signals). None: where step() is this class's own (a subclass with a
    # step() of its own, which may save none, logs them from signals(); one that saves them may
    # say True).
    _keeps_starts: bool | None = None
    # Whether log_signals keeps the rod load's forces, one row a step of both drones' interaction
    # forces (2, 3) and the actuator forces (6,). A subclass whose log keeps its own rows (the
    # quadrotor plant) says False: it holds no rows of them (its log_signals is not this class's).
    _keeps_load_forces = True

    def __init__(self, scenario: Scenario, model: mujoco.MjModel | None = None) -> None:
        """Sets it up.

        Args:
            scenario: the scenario; ``plant.physics_dt`` must divide ``control_dt``.
            model: the compiled model to simulate (default: :func:`build_model` of the scenario,
                without what only the renderer uses);
                it must hold the transport's named bodies, sensors, actuators and keyframe.
        """
        self.scenario = scenario
        if self._keeps_starts is None:
            self._keeps_starts = type(self).step is MujocoPlant.step
        self.model = build_model(scenario, drawn=False) if model is None else model
        self.data = mujoco.MjData(self.model)
        self.model_masses = carried_masses(scenario)
        self.collision_radius = collision_radius(self.model)
        self.force_map = ForceMap.from_scenario(scenario)
        self.n_sub = round(scenario.control_dt / scenario.plant.physics_dt)
        self.disturbances = Disturbances.from_plant_config(scenario.plant, scenario.control_dt, scenario.steps)
        m = self.model

        self._opt = m.opt  # a view of the model's options, made once (each m.opt makes a new one)
        self._flags = int(self._opt.disableflags)
        self._flags_no_sensors = self._flags | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._key = _id(m, mujoco.mjtObj.mjOBJ_KEY, "rest")
        adr = [int(m.sensor_adr[_id(m, mujoco.mjtObj.mjOBJ_SENSOR, s)]) for s in _STATE_SENSORS]
        if adr != list(range(adr[0], adr[0] + 12, 3)):
            raise ValueError(f"state sensors {_STATE_SENSORS} must be consecutive in the model")
        self._state_slice = slice(adr[0], adr[0] + 12)
        act = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in ACTUATOR_NAMES]
        if act != list(range(act[0], act[0] + 6)):
            raise ValueError(f"actuators {ACTUATOR_NAMES} must be consecutive in the model")
        self._act_slice = slice(act[0], act[0] + 6)
        dist = self.disturbances
        self._control_dt = scenario.control_dt
        self._gust = dist.force_steps - np.tile(dist.wind, 2) if dist.gusty else None
        self._drone_bodies = np.asarray([_id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in DRONE_BODIES])

        self.obstacle_geoms = obstacle_geom_ids(m)
        self.transport_geoms = transport_geom_ids(m)
        self.n_obs = len(self.obstacle_geoms)
        # Per geom: obstacle index or -1; transport membership.
        self._obs_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        self._obs_of_geom[self.obstacle_geoms] = np.arange(self.n_obs)
        self._is_transport = np.zeros(m.ngeom, dtype=bool)
        self._is_transport[self.transport_geoms] = True

        # The per-step contact signals, as logged (float counts), written in place.
        self._contact_steps = np.zeros(self.n_obs)
        self._penetration = np.zeros(self.n_obs)
        self._other_steps = np.zeros(())
        # Views into MjData, made once: MjData's buffers do not move.
        d = self.data
        self._warning_view = d.warning.number
        self._warning_counts = self._warning_view.copy()
        self._warning_bytes = b""
        self._take_warnings()
        self._dirty = True
        self._ctrl_view = d.ctrl[self._act_slice]
        self._state_view = d.sensordata[self._state_slice]
        b1, b2 = (int(b) for b in self._drone_bodies)
        self._cfrc_drones = (d.cfrc_int[b1, 3:6], d.cfrc_int[b2, 3:6])
        # Both drones' forces as one (2, 3) view where the bodies are consecutive: one row copy.
        self._cfrc_pair = d.cfrc_int[b1 : b1 + 2, 3:6] if b2 == b1 + 1 else None
        self._act_force = d.actuator_force[self._act_slice]
        # What log_signals keeps of each step (rows grown as needed): for the rod load
        # (rod_axial_loads after the run) both drones' interaction forces and the actuator forces
        # (none where _keeps_load_forces is False); the contact signals, rows of zeros written
        # only after a step with a contact.
        load_rows = scenario.steps if self._keeps_load_forces else 0
        self._load_f_int = np.empty((load_rows, 2, 3))
        self._load_f_act = np.empty((load_rows, 6))
        self._contact_rows = np.zeros((scenario.steps, self.n_obs))
        self._penetration_rows = np.zeros((scenario.steps, self.n_obs))
        self._other_rows = np.zeros(scenario.steps)
        self._load_rows = 0
        self._qpos, self._qvel = d.qpos, d.qvel
        # The saved start of every control step since the reset, row k the state after k steps
        # (the last written by run_signals): what a redone step restores, and where the log's
        # qpos and qvel of every state are read after the run, so the loop copies no row of them.
        # Where step() saves none (_keeps_starts False), the start's row alone, saved at reset.
        start = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)  # the state is time, qpos, qvel, ...
        self._qpos_cols = slice(start, start + m.nq)
        self._qvel_cols = slice(start + m.nq, start + m.nq + m.nv)
        starts = scenario.steps + 1 if self._keeps_starts else 1
        self._starts = np.empty((starts, mujoco.mj_stateSize(m, _SAVED_STATE)))
        self.reset()

    # --- Plant protocol ------------------------------------------------------------------------

    def reset(self) -> FloatArray:
        """Drones at ``transport.start`` at rest, hover thrust; returns the state, shape (12,)."""
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._key)
        mujoco.mj_step1(m, d)  # positions, velocities, sensors and contacts of the start state
        self._take_warnings()
        self._reset_step_signals()
        self._step_index = 0  # control steps taken; MuJoCo's own clock restarts when it resets
        n = self._load_rows
        self._contact_rows[:n] = 0.0  # the rows a run before the reset wrote: zeros again
        self._penetration_rows[:n] = 0.0
        self._other_rows[:n] = 0.0
        self._load_rows = 0
        # The start, saved as every step's start is: the first state of run_signals also where a
        # subclass's step() saves none.
        mujoco.mj_getState(m, d, self._starts[0], _SAVED_STATE)
        self.disturbances.reset()
        self._set_drag(np.asarray(self.scenario.plant.drag, dtype=float))
        return self._state()

    def _set_drag(self, theta: FloatArray) -> None:
        """The true drag of the actuators' affine bias: force = ctrl + wind - theta * v."""
        self.model.actuator_biasprm[self._act_slice, 2] = -theta

    def step(self, u: FloatArray) -> FloatArray:
        """Holds ``u`` (shape (6,), [m/s^2]) for one control step; returns the new state, shape (12,).

        Raises:
            PlantDivergedError: ``u`` is not finite, MuJoCo warned, or the state is not finite.
        """
        m, d = self.model, self.data
        touched = self._dirty  # the last control step had a contact: this one likely too
        u = self._begin_step(u)
        self.force_map(u, self._ctrl_view)
        if self._gust is not None:
            self._ctrl_view += self._gust[min(self._step_index, len(self._gust) - 1)]
        k = self._step_index
        if k == len(self._starts):  # more steps than the scenario's (the loop takes exactly those)
            self._starts = np.concatenate((self._starts, np.empty_like(self._starts)))
        saved = self._starts[k]
        mujoco.mj_getState(m, d, saved, _SAVED_STATE)
        if self.n_sub > 2 and not touched:
            # Every physics step in C, at once; MuJoCo's high-water mark of the contact count
            # (maxuse_con, raised by the collision of each physics step) says whether any of
            # them had a contact. None had (the rule): done. One had: back to the start of the
            # control step and again one physics step at a time, reading every step's contacts
            # (the same calls from the same state: the same numbers).
            d.maxuse_con = 0
            self._physics(m, d, record=False)
            if d.maxuse_con == 0:
                return self._end_step(u)
            mujoco.mj_setState(m, d, saved, _SAVED_STATE)
            # The warnings as they were (a new one raises in _end_step, so they were the counts
            # last checked): the redo's warnings are then counted once.
            self._warning_view[:] = self._warning_counts
            mujoco.mj_step1(m, d)  # what the control step started from (its contacts were read then)
        self._physics(m, d, record=True)
        return self._end_step(u)

    def _physics(self, m: mujoco.MjModel, d: mujoco.MjData, record: bool) -> None:
        """The control step's physics steps, after step1 of its start state; ``record`` reads
        the contacts of every physics step (otherwise :meth:`step` watches ``maxuse_con``)."""
        step1, step2, step = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_step
        opt = self._opt
        # The split steps (step2, step1) x n regrouped as step2, (step1 + step2) x (n - 1), step1:
        # mj_step is step1 then step2, so the same calls run in the same order with half the
        # Python round trips (without ``record``, the n - 2 middle ones are one call). Contacts
        # are computed in step1 and left alone by step2, so after each mj_step they are those of
        # the state after the previous physics step: every physics step's contacts are read, and
        # no contact between control steps goes unseen. Sensors feed nothing back into the
        # dynamics and are read only after the control step, so they (and the rod forces behind
        # them) are computed in the last physics step alone.
        if self.n_sub > 1:
            opt.disableflags = self._flags_no_sensors
            step2(m, d)
            if record:
                for _ in range(self.n_sub - 2):
                    step(m, d)
                    if d.ncon:
                        self._record_contacts()
            elif self.n_sub > 2:
                step(m, d, self.n_sub - 2)
            opt.disableflags = self._flags
            step(m, d)  # ends with the last physics step's step2: acceleration sensors, rod forces
            if record and d.ncon:
                self._record_contacts()
        else:
            step2(m, d)
        step1(m, d)
        if record and d.ncon:
            self._record_contacts()

    def signals(self) -> dict[str, FloatArray]:
        """Signals of the control step just taken: views of the plant's buffers, valid until the
        next :meth:`step` (copy what you keep; the loop copies each into its log row at once).

        Returns:
            ``qpos`` (nq,), ``qvel`` (nv,) at the end of the step; ``rod_axial_load`` (2,) [N] axial
            force the rod transmits at drone 1's and drone 2's end in the last physics step,
            tension positive; ``contact_steps`` (n_obs,) physics steps of this control step in which
            a transport collision geom touched obstacle i; ``penetration`` (n_obs,) deepest
            penetration into obstacle i [m] (0 when none); ``other_contact_steps`` (scalar) physics
            steps with any other contact of the transport (the floor).
        """
        return {
            "qpos": self._qpos,
            "qvel": self._qvel,
            "rod_axial_load": self.rod_axial_load(),
            "contact_steps": self._contact_steps,
            "penetration": self._penetration,
            "other_contact_steps": self._other_steps,
        }

    def log_signals(self) -> dict[str, FloatArray]:
        """:meth:`signals` for the loop's log, less what :meth:`run_signals` gives after the run
        from what is kept here: ``rod_axial_load`` (its forces are kept, two row copies, and
        every step's load is computed in one pass, the same bits) and the contact signals
        (``contact_steps``, ``penetration``, ``other_contact_steps``: rows of zeros, written only
        after a step with a contact, as they are zero otherwise). Computed here, on Python floats,
        the load cost 2-2.4 us a step, the copies about 0.6 us (timeit, in a slow hour); the
        loop's three contact rows cost about 1 us a step.
        """
        i = self._load_rows
        if i == len(self._load_f_act):  # more steps than the scenario's (the loop takes exactly those)
            self._grow_log_rows(max(i, 1))
        if self._cfrc_pair is not None:
            self._load_f_int[i] = self._cfrc_pair
        else:
            self._load_f_int[i, 0] = self._cfrc_drones[0]
            self._load_f_int[i, 1] = self._cfrc_drones[1]
        self._load_f_act[i] = self._act_force
        if self._dirty:  # a transport contact in this step (a step without one leaves them all zero)
            self._log_contacts(i)
        self._load_rows = i + 1
        return {} if self._keeps_starts else {"qpos": self._qpos, "qvel": self._qvel}

    def _grow_log_rows(self, more: int) -> None:
        """``more`` rows more of everything :meth:`log_signals` keeps per step."""
        if self._keeps_load_forces:
            self._load_f_int = np.concatenate((self._load_f_int, np.empty((more, 2, 3))))
            self._load_f_act = np.concatenate((self._load_f_act, np.empty((more, 6))))
        self._contact_rows = np.concatenate((self._contact_rows, np.zeros((more, self.n_obs))))
        self._penetration_rows = np.concatenate((self._penetration_rows, np.zeros((more, self.n_obs))))
        self._other_rows = np.concatenate((self._other_rows, np.zeros(more)))

    def _log_contacts(self, i: int) -> None:
        """Row ``i`` of the contact signals, after a step with a transport contact."""
        self._contact_rows[i] = self._contact_steps
        self._penetration_rows[i] = self._penetration
        self._other_rows[i] = self._other_steps

    def initial_signals(self) -> dict[str, FloatArray]:
        """``qpos`` (nq,) and ``qvel`` (nv,) at the start."""
        return {"qpos": self.data.qpos.copy(), "qvel": self.data.qvel.copy()}

    def log_initial_signals(self) -> dict[str, FloatArray]:
        """:meth:`initial_signals` for the loop's log, less ``qpos`` and ``qvel``: :meth:`run_signals`
        gives them for every state, from the saved start of every step."""
        return {} if self._keeps_starts else self.initial_signals()

    def run_signals(self, series: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """``qpos`` (K + 1, nq) and ``qvel`` (K + 1, nv) of the start and of every step since
        :meth:`reset` (from the saved starts of the steps and the state now; with
        ``_keeps_starts`` False, the ``series["qpos"]`` logged from :meth:`signals` instead);
        ``geometric_clearance`` (K + 1, n_obs) [m]: for every ``qpos``, the least distance
        ``mj_geomDistance`` measures between the transport's collision geoms and each obstacle;
        with the steps since :meth:`reset` logged through :meth:`log_signals`, their
        ``rod_axial_load`` (K, 2) [N] (see :meth:`signals`), from the states ``x`` (K + 1, 12)
        after each step and the forces kept, and their ``contact_steps`` (K, n_obs),
        ``penetration`` (K, n_obs) and ``other_contact_steps`` (K,), as :meth:`signals` gave them.
        """
        out: dict[str, FloatArray] = {}
        if self._keeps_starts:
            n = self._step_index
            if n == len(self._starts):
                self._starts = np.concatenate((self._starts, np.empty((1, self._starts.shape[1]))))
            mujoco.mj_getState(self.model, self.data, self._starts[n], _SAVED_STATE)  # the state now
            states = self._starts[: n + 1]
            out["qpos"] = states[:, self._qpos_cols].copy()
            out["qvel"] = states[:, self._qvel_cols].copy()
        qpos = out["qpos"] if self._keeps_starts else series["qpos"]
        out["geometric_clearance"] = geometric_clearance(self.model, qpos, self.obstacle_geoms, self.transport_geoms)
        n = self._load_rows
        if n:
            out["rod_axial_load"] = self._rod_axial_loads(series["x"][1 : n + 1])
            out["contact_steps"] = self._contact_rows[:n].copy()
            out["penetration"] = self._penetration_rows[:n].copy()
            out["other_contact_steps"] = self._other_rows[:n].copy()
        return out

    def _rod_axial_loads(self, states: FloatArray) -> FloatArray:
        """The rod load (n, 2) [N] of the first n steps :meth:`log_signals` kept, from the states
        ``x`` (n, 12) after each: :func:`rod_axial_loads` of the forces kept."""
        n = len(states)
        return rod_axial_loads(states, self._load_f_int[:n], self._load_f_act[:n])

    def close(self) -> None:
        """Nothing to release (MuJoCo's memory goes with the objects)."""

    # --- measurements --------------------------------------------------------------------------

    def rod_axial_load(self) -> FloatArray:
        """Axial force of the rod at drone 1's and drone 2's end in the last physics step [N], (2,).

        See :func:`rod_axial_load`; tension positive.
        """
        return rod_axial_load(self._state_view, self._cfrc_drones[0], self._cfrc_drones[1], self._act_force)

    # --- internals -----------------------------------------------------------------------------

    def _begin_step(self, u: FloatArray) -> FloatArray:
        """Checks the command, applies the step's disturbances (delay, lag, drag schedule) and clears
        the per-step signals; returns the input to apply."""
        k = self._step_index
        u = checked_input(u, k, self._control_dt)
        dist = self.disturbances
        u = dist.apply(u)
        if k in dist.drag_changes:  # the schedule rewrites the actuators' bias
            self._set_drag(dist.theta(k))
        if self._dirty:
            self._reset_step_signals()
        return u

    def _end_step(self, u: FloatArray) -> FloatArray:
        """Raises on new MuJoCo warnings, advances the clock, returns the state.

        A non-finite state warns: the step's last call, ``mj_step1``, begins by checking qpos and
        qvel (``mjWARN_BADQPOS``/``BADQVEL`` for NaN, infinity or beyond 1e10), and the state
        sensors are computed from those numbers after it, so they are finite when no warning came
        (the dot product of the state that checked it again cost 0.3-0.4 us a step).
        """
        if self._warning_view.tobytes() != self._warning_bytes:
            self._raise_diverged(u)
        self._step_index += 1
        return self._state_view.copy()

    def _state(self) -> FloatArray:
        return self._state_view.copy()

    def _reset_step_signals(self) -> None:
        self._contact_steps[:] = 0.0
        self._penetration[:] = 0.0
        self._other_steps[()] = 0.0
        self._dirty = False

    def _record_contacts(self) -> None:
        d = self.data
        con = d.contact
        geom = con.geom[: d.ncon]
        is_tr = self._is_transport[geom]
        touching = is_tr.any(axis=1)
        if not touching.any():
            return
        self._dirty = True
        obs = self._obs_of_geom[geom]
        # Obstacle index of the other geom of each transport contact, -1 when it is not an obstacle.
        other = np.where(is_tr[:, 0], obs[:, 1], obs[:, 0])[touching]
        depth = -con.dist[: d.ncon][touching]
        hit = other >= 0
        if hit.any():
            idx = other[hit]
            self._contact_steps[np.unique(idx)] += 1
            np.maximum.at(self._penetration, idx, np.maximum(depth[hit], 0.0))
        if not hit.all():
            self._other_steps += 1

    def _take_warnings(self) -> None:
        """MuJoCo's warning counts as they are now become those checked against, also as bytes: a
        new warning changes them (comparing 32 bytes costs a quarter of the dot product of the
        counts that it replaced, about 0.2 against 0.8 us a step)."""
        self._warning_counts[:] = self._warning_view
        self._warning_bytes = self._warning_counts.tobytes()

    def _raise_diverged(self, u: FloatArray) -> None:
        """Raises for new MuJoCo warnings (they also flag non-finite qpos, qvel, qacc) or a bad state."""
        d = self.data
        dt = self.scenario.control_dt
        t0 = self._step_index * dt
        when = f"the control step from t = {t0:.3f} s to {t0 + dt:.3f} s"
        new = self._warning_view - self._warning_counts
        self._take_warnings()
        if new.any():
            raise PlantDivergedError(
                f"MuJoCo warned during {when} "
                f"({_warning_text(new)}); input u = {np.array2string(u, precision=3)}; MuJoCo "
                "resets a diverged state, so the run stops here (lower plant.physics_dt or the input)"
            )
        bad = [n for n, a in (("qpos", d.qpos), ("qvel", d.qvel)) if not np.isfinite(a).all()]
        raise PlantDivergedError(f"non-finite state after {when} ({', '.join(bad) or 'sensors'})")
