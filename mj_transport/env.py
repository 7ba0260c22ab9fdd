"""The transport as a dm_control environment.

``load(scenario)`` returns a :class:`dm_control.rl.control.Environment`: the physics is the scene
of :func:`mj_transport.mjcf_model.scene_xml`, the task :class:`TransportTask` owns the episode
(start pose, optional seeded velocity perturbation, accelerations to forces through the same
:class:`~mj_transport.mjcf_model.ForceMap` as the plant, observations, reward) and the environment
owns the loop with ``n_sub_steps = control_dt / physics_dt``. dm_control raises ``PhysicsError`` on
MuJoCo warnings.

Actions: the six accelerations ``u = [u1, u2]`` of model (24) [m/s^2], bounded by
``controller.u_max``. Observations (an ``OrderedDict``): ``state`` (12,) ``[x1, v1, x2, v2]``,
``positions`` (2, 3) [m], ``velocities`` (2, 3) [m/s], ``goal_error`` (2,) distance of each drone
to its goal [m], ``clearance`` (n_obs,) segment clearance to each obstacle surface [m],
``rod_axial_load`` (2,) [N] (tension positive). Reward: minus the mean goal distance [m].
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs
from numpy.typing import NDArray

from mj_transport.mjcf_model import DRONE_BODIES, ForceMap, scene_xml
from mj_transport.plants.mujoco_plant import rod_axial_load
from mj_transport.scenario import Scenario, load_scenario, segment_clearance

__all__ = ["TransportPhysics", "TransportTask", "load"]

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
        if self.init_noise > 0.0:
            physics.data.qvel[0:6] += self.init_noise * self.random.standard_normal(6)
        super().initialize_episode(physics)

    def action_spec(self, physics: TransportPhysics) -> specs.BoundedArray:
        """Six accelerations [m/s^2] in ``[-u_max, u_max]``."""
        return specs.BoundedArray(
            shape=(6,), dtype=np.float64, minimum=-self._u_max, maximum=self._u_max, name="acceleration"
        )

    def before_step(self, action: FloatArray, physics: TransportPhysics) -> None:
        """Accelerations to actuator forces (zero-order hold over the sub-steps)."""
        physics.data.ctrl[:6] = self.force_map(np.asarray(action, dtype=float))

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


def load(scenario: Scenario | str, init_noise: float = 0.0, random: Any = None) -> control.Environment:
    """The dm_control environment of a scenario (a bundled name, a ``.toml`` path or a Scenario).

    Args:
        scenario: the scenario or its name/path.
        init_noise: see :class:`TransportTask` [m/s, rad/s].
        random: seed or ``numpy.random.RandomState`` of the task.
    """
    if isinstance(scenario, str):
        scenario = load_scenario(scenario, {"plant.kind": "mujoco"})
    physics = TransportPhysics.from_xml_string(scene_xml(scenario))
    task = TransportTask(scenario, init_noise=init_noise, random=random)
    n_sub = round(scenario.control_dt / scenario.plant.physics_dt)
    return control.Environment(physics, task, time_limit=scenario.duration, n_sub_steps=n_sub)
