"""The dm_control environment: specs, finite observations, determinism per seed."""

from __future__ import annotations

import numpy as np
import pytest
from dm_control.rl import control

from mj_transport.env import load
from mj_transport.scenario import load_scenario, segment_clearance

N_STEPS = 50


def _rollout(seed: int, init_noise: float = 0.1) -> np.ndarray:
    env = load("paper", init_noise=init_noise, random=seed)
    ts = env.reset()
    states = [ts.observation["state"]]
    action = np.array([1.0, 0.5, 0.2, 1.0, 0.5, 0.2])
    for _ in range(N_STEPS):
        ts = env.step(action)
        states.append(ts.observation["state"])
    return np.asarray(states)


def test_specs_reset_and_step() -> None:
    s = load_scenario("paper", {"plant.kind": "mujoco"})
    env = load(s)
    assert isinstance(env, control.Environment)
    spec = env.action_spec()
    assert spec.shape == (6,)
    np.testing.assert_allclose(spec.minimum, -s.controller.u_max)
    np.testing.assert_allclose(spec.maximum, s.controller.u_max)
    assert env.control_timestep() == pytest.approx(s.control_dt)
    n_obs = len(s.obstacles)
    obs_spec = env.observation_spec()
    expected = {
        "state": (12,),
        "positions": (2, 3),
        "velocities": (2, 3),
        "goal_error": (2,),
        "clearance": (n_obs,),
        "rod_axial_load": (2,),
    }
    assert {k: v.shape for k, v in obs_spec.items()} == expected
    ts = env.reset()
    assert ts.first()
    for k, v in ts.observation.items():
        obs_spec[k].validate(v)
        assert np.all(np.isfinite(v)), k
    start = np.asarray(s.transport.start)
    np.testing.assert_allclose(ts.observation["positions"], start, atol=1e-9)
    np.testing.assert_allclose(ts.observation["state"][[0, 1, 2, 6, 7, 8]], start.ravel(), atol=1e-9)
    seg = [segment_clearance(start[0], start[1], np.asarray(o.center), o.radius) for o in s.obstacles]
    np.testing.assert_allclose(ts.observation["clearance"], seg)
    goal = np.asarray(s.transport.goal)
    np.testing.assert_allclose(ts.observation["goal_error"], np.linalg.norm(start - goal, axis=1))
    ts = env.step(np.zeros(6))
    assert ts.mid()
    assert ts.reward == pytest.approx(-np.mean(np.linalg.norm(start - goal, axis=1)), abs=1e-6)
    np.testing.assert_allclose(ts.observation["velocities"], 0.0, atol=1e-9)  # hover holds
    for v in ts.observation.values():
        assert np.all(np.isfinite(v))


def test_same_seed_same_trajectory_different_seeds_differ() -> None:
    a, b, c = _rollout(1), _rollout(1), _rollout(2)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-3
    assert np.max(np.abs(a[0, [3, 4, 5]])) > 0  # the perturbation is on


def test_no_noise_starts_at_rest() -> None:
    x = _rollout(5, init_noise=0.0)
    np.testing.assert_allclose(x[0, [3, 4, 5, 9, 10, 11]], 0.0)
    np.testing.assert_array_equal(x, _rollout(6, init_noise=0.0))


@pytest.mark.parametrize(
    ("kind", "duration"),
    [("mujoco", 0.05), ("mujoco", 0.07), ("mujoco", 0.14), ("mujoco", 0.56), ("quadrotor", 0.07)],
)
def test_time_limit_ends_the_episode_after_the_scenarios_steps(kind: str, duration: float) -> None:
    # 0.07 / 0.01 is 7.000000000000001: dm_control's own time limit ran 8 steps (0.14: 15, 0.56: 57)
    s = load_scenario("paper", {"plant.kind": kind, "duration": duration})
    env = load(s)
    for _ in range(2):  # and again after a reset
        ts = env.reset()
        steps = 0
        while not ts.last():
            ts = env.step(np.zeros(6))
            steps += 1
        assert steps == s.steps
        assert env.physics.data.time == pytest.approx(s.duration)


def test_quadrotor_kind_flies_the_quadrotor_scene_as_the_plant_does() -> None:
    from mj_transport.plants.quadrotor import QuadrotorPlant

    s = load_scenario("paper", {"plant.kind": "quadrotor"})
    env = load(s)
    assert env.physics.model.nu == 14 and env.physics.model.na == 8  # 8 rotors with motor lag, 6 drag actuators
    np.testing.assert_allclose(env.action_spec().maximum, s.controller.u_max)  # the lowered bound, 4.06
    assert s.controller.u_max < 5.0
    by_name = load("paper_quadrotor")  # a name keeps its quadrotor kind; a point-mass one becomes MuJoCo
    assert type(by_name.physics).__name__ == "QuadrotorPhysics" and by_name.physics.model.nu == 14
    assert load("deadlock").physics.model.nu == 6
    from mj_transport.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"^plant\.kind: got 'pointmass'; the dm_control environment simulates"):
        load(load_scenario("deadlock"))  # a point-mass scenario object: its masses are not MuJoCo's
    plant = QuadrotorPlant(s)
    ts = env.reset()
    np.testing.assert_array_equal(ts.observation["state"], plant.reset())
    u = np.array([2.0, 0.5, 1.0, 2.0, 0.5, 1.0])
    for _ in range(30):
        ts = env.step(u)
        x = plant.step(u)
    np.testing.assert_array_equal(ts.observation["state"], x)  # same flight stack, same physics
    np.testing.assert_allclose(ts.observation["rod_axial_load"], plant.rod_axial_load(), atol=1e-9)
    R = env.physics.named.data.xmat["drone1"].reshape(3, 3)
    assert R[2, 2] < 0.999  # the drones tilt to push sideways


@pytest.mark.parametrize(
    ("key", "value"),
    [("plant.gust.intensity", 2.0), ("plant.sensor_noise.position", 0.05), ("plant.input_delay", 0.1),
     ("plant.actuator_tau", 0.2), ("plant.drag_schedule", [[1.0, [1.5] * 6]])],
)  # fmt: skip
def test_a_disturbance_the_environment_does_not_model_is_refused(key: str, value: object) -> None:
    from mj_transport.errors import ScenarioError

    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load(load_scenario("paper", {"plant.kind": "mujoco", key: value}))


def test_actions_are_clipped_into_the_spec_and_bad_ones_raise() -> None:
    a, b = load("paper"), load("paper")
    a.reset()
    b.reset()
    big = np.array([100.0, 0, 0, 0, 0, 0])
    inside = np.array([float(np.max(a.action_spec().maximum)), 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(a.step(big).observation["state"], b.step(inside).observation["state"])
    with pytest.raises(ValueError, match="action"):
        a.step(np.zeros(5))
    with pytest.raises(ValueError, match="action"):
        a.step(np.full(6, np.nan))
