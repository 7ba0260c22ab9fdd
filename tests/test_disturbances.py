"""Disturbances owned by the plant: each changes the run as it should, on both plants."""

from __future__ import annotations

import numpy as np
import pytest

from mj_transport.disturbances import Disturbances, Gust, SensorNoise
from mj_transport.experiment import simulate
from mj_transport.scenario import load_scenario

PM = {"plant.kind": "pointmass"}


def _dist(**kw: object) -> Disturbances:
    base: dict[str, object] = {
        "drag": (1.0,) * 6,
        "drag_schedule": (),
        "wind": (0.0, 0.0, 0.0),
        "gust": Gust(),
        "sensor_noise": SensorNoise(),
        "actuator_tau": 0.0,
        "input_delay": 0.0,
        "seed": 0,
        "dt": 0.01,
        "steps": 100,
    }
    base.update(kw)
    return Disturbances(**base)  # type: ignore[arg-type]


def test_gust_is_stationary_with_the_given_intensity_and_correlation_time() -> None:
    d = _dist(gust=Gust(intensity=0.5, time_constant=0.2), steps=200_000)
    g = d.force_steps
    assert np.std(g, axis=0) == pytest.approx(np.full(6, 0.5), rel=0.03)
    # lag-one autocorrelation of the exact discretisation: exp(-dt / tau)
    r = np.mean(g[1:] * g[:-1], axis=0) / np.var(g, axis=0)
    assert r == pytest.approx(np.full(6, np.exp(-0.01 / 0.2)), abs=0.01)
    # independent per drone and axis
    c = np.corrcoef(g.T)
    assert np.max(np.abs(c - np.eye(6))) < 0.05


def test_gust_is_stationary_from_its_first_sample() -> None:
    """g_0 ~ N(0, sigma^2 I): the first sample already has the stationary spread (over 12000
    draws, six axes of 2000 seeds), as the second one has."""
    first = np.array([_dist(gust=Gust(0.8, 0.5), seed=s, steps=2).force_steps for s in range(2000)])
    assert np.std(first[:, 0]) == pytest.approx(0.8, rel=0.03)
    assert np.std(first[:, 1]) == pytest.approx(0.8, rel=0.03)
    assert abs(np.mean(first[:, 0])) < 0.05


def test_same_seed_same_gusts_and_streams_are_independent() -> None:
    a = _dist(gust=Gust(0.3, 0.5), seed=4)
    b = _dist(gust=Gust(0.3, 0.5), seed=4, sensor_noise=SensorNoise(0.1, 0.1))
    c = _dist(gust=Gust(0.3, 0.5), seed=5)
    assert np.array_equal(a.force_steps, b.force_steps)  # noise on does not move the gusts
    assert not np.array_equal(a.force_steps, c.force_steps)


def test_delay_shifts_the_applied_input_by_exactly_the_delay() -> None:
    s = load_scenario("paper", {**PM, "duration": 2.0, "plant.input_delay": 0.05})
    run = simulate(s)
    u, ua = run["u"], run["u_applied"]
    assert np.array_equal(ua[5:], u[:-5])
    assert np.array_equal(ua[:5], np.zeros((5, 6)))


def test_actuator_lag_is_the_exact_first_order_response() -> None:
    d = _dist(actuator_tau=0.1)
    step = np.ones(6)
    out = np.array([d.apply(step)[0] for _ in range(50)])
    k = np.arange(1, 51)
    assert out == pytest.approx(1.0 - np.exp(-0.01 * k / 0.1), abs=1e-12)


def test_sensor_noise_reaches_the_controller_and_not_the_metrics() -> None:
    base = {**PM, "duration": 3.0}
    clean = simulate(load_scenario("paper", base))
    noisy = simulate(load_scenario("paper", {**base, "plant.sensor_noise.position": 0.02, "plant.seed": 3}))
    err = noisy["x_measured"] - noisy["x"]
    assert np.std(err[:, [0, 1, 2, 6, 7, 8]]) == pytest.approx(0.02, rel=0.05)
    assert np.all(err[:, [3, 4, 5, 9, 10, 11]] == 0.0)
    # the controller acted on the noisy state: its inputs differ from the clean run's
    assert not np.allclose(noisy["u"], clean["u"])
    # metrics read the true state: the clearance series is the segment clearance of x, not of y
    from mj_transport.scenario import segment_clearance

    s = noisy.scenario
    centers = np.array([o.center for o in s.obstacles])
    radii = np.array([o.radius for o in s.obstacles])
    k = 150
    assert noisy["clearance"][k] == pytest.approx(
        segment_clearance(noisy["x"][k, :3], noisy["x"][k, 6:9], centers, radii)
    )
    assert "x_measured" not in clean.log.arrays
    # the barrier metrics too: h of the true states, with the controller's inflated radii, not the
    # logged h (the controller's, at the measured state), which is the same bits without noise
    inflated = np.asarray(s.controller_config(s.believed_masses(), noisy.log.collision_radius).obstacle_radii)
    h_true = np.array(
        [[segment_clearance(x[:3], x[6:9], c, r) for c, r in zip(centers, inflated, strict=True)] for x in noisy["x"]]
    )
    m = noisy.metrics
    assert m["min_barrier_h"] == pytest.approx(list(h_true.min(axis=0)), abs=1e-12)
    assert m["min_h"] == pytest.approx(h_true.min(), abs=1e-12) != pytest.approx(noisy["h"].min(), abs=1e-3)
    assert m["sensor_noise_rms"]["position"] == pytest.approx(0.02, rel=0.05) and m["sensor_noise_rms"]["velocity"] == 0
    from mj_transport.metrics import true_barrier_h

    clean_h = true_barrier_h(clean.log.arrays)  # every state, the last included (this 3 s run ends nearer)
    assert np.array_equal(clean_h[:-1], clean["h"]) and clean.metrics["min_barrier_h"] == list(clean_h.min(axis=0))


def test_drag_schedule_is_the_truth_of_each_step() -> None:
    sched = [[1.0, [0.5] * 6], [2.0, [1.5, 1.5, 1.5, 0.2, 0.2, 0.2]]]
    run = simulate(load_scenario("paper", {**PM, "duration": 3.0, "plant.drag_schedule": sched}))
    th, t = run["theta_true"], run["t"][:-1]
    assert np.all(th[t < 1.0 - 1e-9] == 1.0)
    assert np.all(th[(t >= 1.0 - 1e-9) & (t < 2.0 - 1e-9)] == 0.5)
    assert np.array_equal(th[-1], [1.5, 1.5, 1.5, 0.2, 0.2, 0.2])
    # theta error is measured against the truth of the last step
    assert run.metrics["theta_true"] == [1.5, 1.5, 1.5, 0.2, 0.2, 0.2]
    # a run shortened to before a jump (`--duration`) is valid, and the jump never acts
    short = simulate(load_scenario("paper", {**PM, "duration": 1.5, "plant.drag_schedule": sched}))
    assert np.array_equal(short["theta_true"][-1], [0.5] * 6) and len(short["theta_true"]) == 150


@pytest.mark.parametrize("kind", ["pointmass", "mujoco"])
def test_drag_schedule_changes_the_dynamics(kind: str) -> None:
    base = {"plant.kind": kind, "duration": 2.0}
    a = simulate(load_scenario("paper", base))
    b = simulate(load_scenario("paper", {**base, "plant.drag_schedule": [[1.0, [2.0] * 6]]}))
    k = 100  # up to t = 1 s both runs are the same, bit for bit
    assert np.array_equal(a["x"][: k + 1], b["x"][: k + 1])
    assert not np.allclose(a["x"][-1], b["x"][-1])


@pytest.mark.parametrize("kind", ["pointmass", "mujoco"])
def test_gusts_push_both_plants_and_the_same_seed_repeats_the_run(kind: str) -> None:
    over = {"plant.kind": kind, "duration": 1.0, "plant.gust.intensity": 0.5, "plant.seed": 7}
    a, b = (simulate(load_scenario("paper", over)) for _ in range(2))
    calm = simulate(load_scenario("paper", {"plant.kind": kind, "duration": 1.0}))
    assert np.array_equal(a["x"], b["x"])
    assert not np.allclose(a["x"], calm["x"])
    assert a["disturbance_force"].shape == (100, 6)


def test_mass_mismatch_scales_the_realised_acceleration() -> None:
    """The believed mass turns u into a force; the true mass turns it back: a = (m_hat / m) u."""
    over = {**PM, "duration": 0.5, "controller.safety_filter": False, "plant.drag": [0.0] * 6}
    right = simulate(load_scenario("paper", over))
    wrong = simulate(load_scenario("paper", {**over, "controller.model.drone_mass": [1.2, 1.2]}))
    # first step: same state, the controller's input differs only through its model; compare realised accel
    a_wrong = (wrong["x"][1, 3:6] - wrong["x"][0, 3:6]) / 0.01
    assert a_wrong == pytest.approx(1.2 * wrong["u"][0, 0:3], rel=1e-12)
    a_right = (right["x"][1, 3:6] - right["x"][0, 3:6]) / 0.01
    assert a_right == pytest.approx(right["u"][0, 0:3], rel=1e-12)


def test_defaults_add_no_disturbance_series() -> None:
    run = simulate(load_scenario("paper", {**PM, "duration": 0.2}))
    for name in ("x_measured", "u_applied", "disturbance_force"):
        assert name not in run.log.arrays
