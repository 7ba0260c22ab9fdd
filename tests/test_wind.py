"""The wind disturbance (plant.wind): the same constant force on each drone in both plants."""

from __future__ import annotations

import mujoco
import numpy as np

from mj_transport.loop import simulate
from mj_transport.metrics import compute_metrics
from mj_transport.plants import make_plant
from mj_transport.scenario import load_scenario

WIND = [0.6, -0.3, 0.2]  # [N]


def test_pointmass_wind_accelerates_each_drone_by_w_over_m() -> None:
    s = load_scenario("paper", {"plant.kind": "pointmass", "plant.wind": WIND, "transport.drone_mass": [1.0, 2.0]})
    plant = make_plant(s)
    x0 = plant.reset()
    x1 = plant.step(np.zeros(6))
    dt = s.control_dt
    assert np.allclose(x1[3:6] - x0[3:6], dt * np.array(WIND) / 1.0)
    assert np.allclose(x1[9:12] - x0[9:12], dt * np.array(WIND) / 2.0)


def test_mujoco_wind_is_the_actuator_bias_and_moves_the_transport() -> None:
    s = load_scenario("paper", {"plant.wind": WIND, "plant.gravity": 0.0})
    plant = make_plant(s)
    m = plant.model  # type: ignore[attr-defined]
    bias0 = [
        m.actuator_biasprm[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"drone{k}_f{a}")][0]
        for k in (1, 2)
        for a in "xyz"
    ]
    assert np.allclose(bias0, WIND * 2)
    x0 = plant.reset()
    for _ in range(50):
        x = plant.step(np.zeros(6))
    # Both drones drift along the wind: total force 2 w on the whole transport.
    drift = (x[0:3] + x[6:9] - x0[0:3] - x0[6:9]) / 2
    assert np.all(np.sign(drift) == np.sign(WIND))


def test_wind_leaves_a_steady_state_error_but_no_contact_and_no_false_deadlock() -> None:
    """A finding: the method has no integral action, so a constant force is never rejected.

    The transport then rests away from the goal with no barrier near: that is no CBF deadlock, and
    the detector must not perturb it (it did six times before it asked for a barrier).
    """
    calm = compute_metrics(simulate(load_scenario("paper", {"plant.kind": "pointmass"})))
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "plant.wind": [0.5, 0, 0]}))
    windy = compute_metrics(run)
    assert max(calm["final_goal_error"]) < 0.01
    assert max(windy["final_goal_error"]) > 0.1
    assert min(windy["min_clearance"]) > 0.0
    # The premise: at rest and away from the goal for much longer than the detector's window ...
    params = run.scenario.controller.deadlock
    x, goal = run["x"], run["goal"]
    speed = np.maximum(np.linalg.norm(x[:, 3:6], axis=1), np.linalg.norm(x[:, 9:12], axis=1))
    err = np.maximum(np.linalg.norm(x[:, 0:3] - goal[0], axis=1), np.linalg.norm(x[:, 6:9] - goal[1], axis=1))
    resting = ((speed < params.speed_tol) & (err > params.goal_tol))[:-1]  # per step: the state it starts at
    tail = slice(-int(5.0 / run.scenario.control_dt), None)
    assert resting[tail].all()
    # ... with every barrier far and inactive: no perturbation.
    assert run["h"][tail].min() > params.barrier_tol and not run["acbf_active"][tail].any()
    assert windy["deadlock_perturbations"] == 0 and not run["perturbed"].any()
