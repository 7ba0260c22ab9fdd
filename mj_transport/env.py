"""The transport as a dm_control environment.

``load(scenario)`` returns a :class:`dm_control.rl.control.Environment`: the physics is the scene
of :func:`mj_transport.mjcf_model.scene_xml`, the task :class:`TransportTask` owns the episode
(start pose, optional seeded velocity perturbation, accelerations to forces through the same
:class:`~mj_transport.mjcf_model.ForceMap` as the plant, observations, reward) and the environment
owns the loop with ``n_sub_steps = control_dt / physics_dt``. dm_control raises ``PhysicsError`` on
MuJoCo warnings.

For plant kind ``quadrotor`` the physics is the quadrotor scene
(:func:`~mj_transport.mjcf_model.build_quadrotor_spec`) and :class:`QuadrotorPhysics` runs the
flight stack of the quadrotor plant inside its step (the geometric attitude loop of
:mod:`controllers.attitude` every ``plant.quadrotor.attitude_rate``, rotor allocation, motor lag
in MuJoCo): the action is still the six accelerations, bounded by the (possibly lowered, see
``plant.quadrotor.limit_u_max``) ``controller.u_max``.

Actions: the six accelerations ``u = [u1, u2]`` of model (24) [m/s^2], bounded by
``controller.u_max`` (clipped into that box; a wrong shape or a NaN is a ``ValueError``). Of the
plant's disturbances the environment models the wind and the static drag; a scenario with gusts,
sensor noise, input delay or lag, or a drag schedule is refused (:func:`load` raises a
``ScenarioError`` naming the key): those run through :func:`mj_transport.experiment.simulate`.

Observations (an ``OrderedDict``): ``state`` (12,) ``[x1, v1, x2, v2]``,
``positions`` (2, 3) [m], ``velocities`` (2, 3) [m/s], ``goal_error`` (2,) distance of each drone
to its goal [m], ``clearance`` (n_obs,) segment clearance to each obstacle surface [m],
``rod_axial_load`` (2,) [N] (tension positive). Reward: minus the mean goal distance [m].
"""

from __future__ import annotations

import collections
from typing import Any

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs
from numpy.typing import NDArray

from mj_transport.errors import ScenarioError
from mj_transport.mjcf_model import DRONE_BODIES, ROTORS, ForceMap, build_quadrotor_spec, compile_spec, scene_xml
from mj_transport.plants.mujoco_plant import rod_axial_load
from mj_transport.scenario import Scenario, load_scenario, segment_clearance

__all__ = ["MUJOCO_KINDS", "QuadrotorPhysics", "TransportPhysics", "TransportTask", "load"]

MUJOCO_KINDS = ("mujoco", "quadrotor")  # the plant kinds this environment simulates

FloatArray = NDArray[np.float64]

_STATE_SENSORS = ("drone1_pos", "drone1_vel", "drone2_pos", "drone2_vel")


class TransportPhysics(dm_mujoco.Physics):
    """Physics with named accessors for the transport."""

    def state12(self) -> FloatArray:
        """``[x1, v1, x2, v2]`` from the drone sensors (world frame), shape (12,)."""
        sd = self.named.data.sensordata
        return np.concatenate([sd[s] for s in _STATE_SENSORS])

    def rod_axial_load(self) -> FloatArray:
        """Axial rod force at drone 1's and drone 2's end [N], tension positive, shape (2,)."""
        cfrc = self.named.data.cfrc_int
        return rod_axial_load(
            self.state12(),
            np.asarray(cfrc[DRONE_BODIES[0]][3:6]),
            np.asarray(cfrc[DRONE_BODIES[1]][3:6]),
            np.asarray(self.data.actuator_force[:6]),
        )


class QuadrotorPhysics(TransportPhysics):
    """Physics of the quadrotor scene with the quadrotor plant's flight stack in its step.

    :meth:`set_command` holds the accelerations; :meth:`step` runs the attitude update of both
    drones every ``n_att`` physics steps (the split step ``mj_step2``, ``mj_step1`` as dm_control's
    own, so the update reads the current attitude and angular velocity).
    """

    def setup(self, scenario: Scenario) -> None:
        """Builds the flight stack of ``scenario`` for this model (call once, after loading)."""
        from mj_transport.plants.quadrotor import _options, attitude_loop

        options = _options(scenario)
        m, d = self.model.ptr, self.data.ptr
        self._loop, self._rotors = attitude_loop(m, scenario, options)
        self._n_att = round(1.0 / (options.attitude_rate * scenario.plant.physics_dt))
        b1 = int(m.body(DRONE_BODIES[0]).id)
        self._R = d.xmat[b1 : b1 + 2].reshape(18)
        self._omega = d.cvel[b1 : b1 + 2, 0:3]
        self._phase = 0
        self.set_command(np.zeros(6))

    def set_command(self, u: FloatArray) -> None:
        """Holds the accelerations ``u`` (6,) [m/s^2]: desired force and attitude of both drones."""
        F, Rd, _ = self._loop.controller.desired(np.asarray(u, dtype=float).reshape(2, 3))
        self._F, self._Rd = F.ravel().tolist(), Rd.ravel().tolist()

    def step(self, nstep: int = 1) -> None:
        """``nstep`` physics steps, the attitude loop at its rate."""
        m, d = self.model.ptr, self.data.ptr
        ctrl = d.ctrl[self._rotors]
        with self.check_invalid_state():
            for _ in range(nstep):
                if self._phase % self._n_att == 0:
                    ctrl[:] = self._loop.update(self._F, self._Rd, self._R.tolist(), self._omega.ravel().tolist())[0]
                self._phase += 1
                mujoco.mj_step2(m, d)
                mujoco.mj_step1(m, d)

    def rod_axial_load(self) -> FloatArray:
        """Axial rod force at each end [N], tension positive: the drag actuators' force plus each
        drone's rotor thrust along its body z axis (as the quadrotor plant)."""
        d = self.data.ptr
        b = [int(self.model.ptr.body(n).id) for n in DRONE_BODIES]
        thrust = d.xmat[b][:, [2, 5, 8]] * d.actuator_force[self._rotors].reshape(2, ROTORS).sum(axis=1)[:, None]
        drag = d.actuator_force[self._rotors.stop : self._rotors.stop + 6]
        return rod_axial_load(self.state12(), d.cfrc_int[b[0], 3:6], d.cfrc_int[b[1], 3:6], drag + thrust.ravel())


class TransportTask(base.Task):
    """Carry the rod from the scenario's start to its goal."""

    def __init__(self, scenario: Scenario, init_noise: float = 0.0, random: Any = None) -> None:
        """Sets it up.

        Args:
            scenario: the scenario.
            init_noise: standard deviation of the rod's initial linear and angular velocity
                perturbation [m/s, rad/s]; 0 starts at rest.
            random: seed or ``numpy.random.RandomState`` for the perturbation.
        """
        super().__init__(random=random)
        self.scenario = scenario
        self.init_noise = float(init_noise)
        self.force_map = ForceMap.from_scenario(scenario)
        self._goal = np.asarray(scenario.transport.goal, dtype=float)
        self._centers = np.array([o.center for o in scenario.obstacles], dtype=float).reshape(-1, 3)
        self._radii = np.array([o.radius for o in scenario.obstacles], dtype=float)
        self._u_max = scenario.controller.u_max

    def initialize_episode(self, physics: TransportPhysics) -> None:
        """Start pose at rest (keyframe ``rest``), hover thrust, optional velocity perturbation."""
        key = physics.model.key("rest")
        physics.data.qpos[:] = key.qpos
        physics.data.qvel[:] = key.qvel
        physics.data.ctrl[:] = key.ctrl
        physics.data.act[:] = key.act  # the quadrotors' motors at hover thrust (no states otherwise)
        if isinstance(physics, QuadrotorPhysics):
            physics.set_command(np.zeros(6))
        if self.init_noise > 0.0:
            physics.data.qvel[0:6] += self.init_noise * self.random.standard_normal(6)
        super().initialize_episode(physics)

    def action_spec(self, physics: TransportPhysics) -> specs.BoundedArray:
        """Six accelerations [m/s^2] in ``[-u_max, u_max]``."""
        return specs.BoundedArray(
            shape=(6,), dtype=np.float64, minimum=-self._u_max, maximum=self._u_max, name="acceleration"
        )

    def before_step(self, action: FloatArray, physics: TransportPhysics) -> None:
        """Accelerations to actuator forces (zero-order hold over the sub-steps); on quadrotors, the
        command the flight stack holds over them. The action is clipped into the action spec's
        box, ``[-u_max, u_max]``, as the paper's controller clips its own input.

        Raises:
            ValueError: the action is not six finite numbers.
        """
        u = np.asarray(action, dtype=float)
        if u.shape != (6,) or not np.isfinite(u).all():
            raise ValueError(f"action: got {action!r}; expected six finite accelerations [m/s^2], shape (6,)")
        u = np.clip(u, -self._u_max, self._u_max)
        if isinstance(physics, QuadrotorPhysics):
            physics.set_command(u)
        else:
            physics.data.ctrl[:6] = self.force_map(u)

    def get_observation(self, physics: TransportPhysics) -> collections.OrderedDict[str, FloatArray]:
        """The observations listed in the module docstring."""
        x = physics.state12()
        pos = np.stack((x[0:3], x[6:9]))
        vel = np.stack((x[3:6], x[9:12]))
        obs: collections.OrderedDict[str, FloatArray] = collections.OrderedDict()
        obs["state"] = x
        obs["positions"] = pos
        obs["velocities"] = vel
        obs["goal_error"] = np.linalg.norm(pos - self._goal, axis=1)
        obs["clearance"] = np.atleast_1d(segment_clearance(pos[0], pos[1], self._centers, self._radii))
        obs["rod_axial_load"] = physics.rod_axial_load()
        return obs

    def get_reward(self, physics: TransportPhysics) -> float:
        """Minus the mean distance of the drones to their goals [m]."""
        x = physics.state12()
        pos = np.stack((x[0:3], x[6:9]))
        return -float(np.mean(np.linalg.norm(pos - self._goal, axis=1)))


def _check_modelled(scenario: Scenario) -> None:
    """Refuses the disturbances the environment does not reproduce (it models the wind and the
    static drag, through the actuators' bias, and nothing else of ``plant``): a silently
    undisturbed episode would be mistaken for a disturbed one.

    Raises:
        ScenarioError: naming the first such key.
    """
    pl = scenario.plant
    unmodelled = (
        ("plant.gust.intensity", pl.gust.intensity, pl.gust.intensity > 0.0),
        ("plant.sensor_noise.position", pl.sensor_noise.position, pl.sensor_noise.position > 0.0),
        ("plant.sensor_noise.velocity", pl.sensor_noise.velocity, pl.sensor_noise.velocity > 0.0),
        ("plant.input_delay", pl.input_delay, pl.input_delay > 0.0),
        ("plant.actuator_tau", pl.actuator_tau, pl.actuator_tau > 0.0),
        ("plant.drag_schedule", [[t, list(th)] for t, th in pl.drag_schedule], bool(pl.drag_schedule)),
    )
    for key, value, present in unmodelled:
        if present:
            raise ScenarioError(
                key,
                value,
                "the dm_control environment models the wind and the static drag only; run this "
                "disturbance with mj_transport.experiment.simulate (or set it to 0 here)",
            )


def load(scenario: Scenario | str, init_noise: float = 0.0, random: Any = None) -> control.Environment:
    """The dm_control environment of a scenario (a bundled name, a ``.toml`` path or a Scenario).

    An episode is ``scenario.steps`` control steps (``duration / control_dt``), as a run of the plant.

    Args:
        scenario: the scenario or its name/path.
        init_noise: see :class:`TransportTask` [m/s, rad/s].
        random: seed or ``numpy.random.RandomState`` of the task.
    """
    if isinstance(scenario, str):  # its own MuJoCo kind (a quadrotor scenario stays one), else MuJoCo
        name = scenario
        scenario = load_scenario(name)
        if scenario.plant.kind not in MUJOCO_KINDS:
            scenario = load_scenario(name, {"plant.kind": "mujoco"})
    if scenario.plant.kind not in MUJOCO_KINDS:  # its masses and input bound are another plant's
        raise ScenarioError(
            "plant.kind",
            scenario.plant.kind,
            f"the dm_control environment simulates {' or '.join(MUJOCO_KINDS)}: load the scenario with "
            'plant.kind = "mujoco" (a name or path given here is loaded so)',
        )
    _check_modelled(scenario)
    physics: TransportPhysics
    if scenario.plant.kind == "quadrotor":
        from mj_transport.plants.quadrotor import _options

        spec = build_quadrotor_spec(scenario, _options(scenario))
        compile_spec(spec)
        physics = QuadrotorPhysics.from_xml_string(str(spec.to_xml()))
        physics.setup(scenario)
    else:
        physics = TransportPhysics.from_xml_string(scene_xml(scenario))
    task = TransportTask(scenario, init_noise=init_noise, random=random)
    n_sub = round(scenario.control_dt / scenario.plant.physics_dt)
    # dm_control ends the episode once step_count >= time_limit / (timestep * n_sub); the duration
    # itself can give 7.000000000000001 for 7 steps (one step too many): half a step below
    # ``scenario.steps`` ends it after exactly that many steps, as the plant runs.
    time_limit = (scenario.steps - 0.5) * physics.timestep() * n_sub
    return control.Environment(physics, task, time_limit=time_limit, n_sub_steps=n_sub)
