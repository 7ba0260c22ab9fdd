"""The closed loop on the paper's scenario, point-mass plant: the paper's claims as run properties."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mj_transport.cli import main
from mj_transport.loop import simulate
from mj_transport.metrics import arrival_time, compute_metrics, quantile
from mj_transport.scenario import load_scenario


def test_safe_and_arrives_with_exact_rod(paper_pointmass) -> None:
    run, m = paper_pointmass
    assert min(m["min_clearance"]) > 0.0  # every clearance positive (Fig. 8)
    assert np.all(run["clearance"] > 0.0)
    assert m["arrival_time"] is not None and m["arrival_time"] < m["duration"]  # Fig. 7
    assert max(m["final_goal_error"]) < 0.05
    assert abs(m["rod_length_max"] - 1.0) < 0.02 and abs(m["rod_length_min"] - 1.0) < 0.02
    assert m["aclf_failed_steps"] == 0 and m["acbf_failed_steps"] == 0
    assert np.all(np.abs(run["u"]) <= 20.0 + 1e-9)  # input box (25)
    assert np.all(np.isfinite(run["x"]))


def test_barrier_h_stays_positive_against_inflated_obstacles(paper_pointmass) -> None:
    run, m = paper_pointmass
    # Theorem 3 in discrete time: h (with the margin) stays non-negative.
    assert run["h"].min() > 0.0
    assert m["acbf_active_steps"] > 0  # the filter did act: the test is not vacuous


def test_switching_arrives_no_later(paper_pointmass, paper_pointmass_no_switching) -> None:
    _, on = paper_pointmass
    _, off = paper_pointmass_no_switching
    assert off["switch_count"] == 0 and off["selected_model"] == 1
    assert on["arrival_time"] <= off["arrival_time"]
    assert on["theta_error"] < 0.05


def test_same_seed_same_run() -> None:
    s = load_scenario("paper", {"plant.kind": "pointmass", "duration": 3.0, "controller.estimation.init": "random"})
    a, b = simulate(s), simulate(s)
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["theta_hat"], b["theta_hat"])


def test_quantile_is_numpys_linear_quantile() -> None:
    """The timing figures' quantile (written out to spare every run numpy.ma's import) against
    np.percentile's default method, on sizes and quantiles that hit every branch."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 10, 3000):
        x = rng.lognormal(3.0, 1.0, n)
        for q in (0.0, 0.25, 0.5, 0.75, 0.99, 1.0):
            assert quantile(x, q) == pytest.approx(float(np.percentile(x, 100 * q)), rel=1e-14, abs=0), (n, q)
    assert quantile(np.array([4.0, 1.0, 3.0]), 0.5) == 3.0 and quantile(np.array([1.0, 2.0]), 0.5) == 1.5
    assert quantile(np.zeros(0), 0.5) is None


def test_arrival_time_definition() -> None:
    t = np.arange(5.0)
    goal = np.zeros((2, 3))
    x = np.zeros((5, 12))
    x[:, 0] = [1.0, 0.0, 0.2, 0.0, 0.0]  # leaves the ball at t = 2 and comes back
    assert arrival_time(t, x, goal, 0.05) == 3.0
    x[-1, 0] = 1.0
    assert arrival_time(t, x, goal, 0.05) is None


def _short_run_with(**arrays: np.ndarray) -> dict[str, Any]:
    """The metrics of a 2.5 s point-mass run of ``paper`` whose recorded series are replaced by these."""
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 2.5}))
    run.arrays.update(arrays)
    return compute_metrics(run)


def test_deadlock_time_counts_a_rest_with_an_active_row_and_no_clearance_below_h_tol() -> None:
    """A state at rest 7 m off the goal with every barrier far (h > h_tol) is stalled exactly when
    an ACBF row is active: the metric's barrier test is the detector's (some h < h_tol or a row
    active). Held over the whole run: deadlock_time is the run's length, and it is deadlocked."""
    from mj_transport.metrics import true_barrier_h

    base = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 2.5}))
    x = np.tile(base["x"][0], (base["x"].shape[0], 1))  # the start, at rest
    assert true_barrier_h({**base.arrays, "x": x}).min() > 0.1  # no barrier near by clearance
    K, n_obs = base["acbf_active"].shape
    on = _short_run_with(x=x, acbf_active=np.ones((K, n_obs), dtype=bool))
    assert on["arrival_time"] is None
    assert on["deadlock_time"] == pytest.approx(2.5) and on["deadlocked"]
    off = _short_run_with(x=x, acbf_active=np.zeros((K, n_obs), dtype=bool))
    assert off["deadlock_time"] == 0.0 and not off["deadlocked"]


def test_slack_step_counts_keep_the_rod_slack_apart_from_the_obstacle_slacks() -> None:
    """acbf_slack holds the rod slack first, then one column per obstacle: a rod slack on every step
    counts in rod_slack_steps only; obstacle slacks on 3 steps make acbf_slack_steps 3."""
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 2.5}))
    slack = np.zeros_like(run["acbf_slack"])
    slack[:, 0] = 1.0
    slack[[3, 10, 11], 2] = 2e-5  # above SLACK_TOL = 1e-5
    slack[20, 1] = 5e-6  # below it
    m = _short_run_with(acbf_slack=slack)
    assert m["rod_slack_steps"] == slack.shape[0] and m["acbf_slack_steps"] == 3


def test_reconvergence_time_is_from_the_jump_to_where_the_error_stays_below_the_tolerance() -> None:
    """A drag jump at t = 0.5 s (step 50) and a selected estimate that reaches the new truth to 0.05
    at step 80 and stays: the error is >= 0.1 through step 79 and below from step 80, so the
    reconvergence time is t_80 - t_50 = 0.3 s (README: the time until the error falls below
    0.1 N s/m and stays below)."""
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 2.5}))
    K = run["theta_hat"].shape[0]
    truth = np.ones((K, 6))
    truth[50:] = 1.5
    theta_hat = np.ones((K, 6))
    theta_hat[80:] = 1.45
    m = _short_run_with(theta_true=truth, theta_hat=theta_hat)
    assert m["drag_jump_times"] == [pytest.approx(0.5)]
    assert m["theta_reconvergence_time"] == [pytest.approx(0.3)]
    theta_hat[K - 1] = 1.0  # off again at the last step: never reconverged
    assert _short_run_with(theta_true=truth, theta_hat=theta_hat)["theta_reconvergence_time"] == [None]


def test_run_command_writes_metrics_and_log(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = main(
        ["run", "paper", "--plant", "pointmass", "--duration", "2", "--out", str(out), "--no-video", "--no-plots"]
    )
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    required = {
        "scenario",
        "plant",
        "switching",
        "rod_constraint",
        "control_dt",
        "duration",
        "arrival_time",
        "final_goal_error",
        "min_clearance",
        "contacts",
        "rod_length_min",
        "rod_length_max",
        "switch_count",
        "switch_times",
        "selected_model",
        "theta_true",
        "theta_hat",
        "theta_error",
        "phi_final",
        "aclf_slack_steps",
        "acbf_slack_steps",
        "deadlock_perturbations",
        "controller_step_us_median",
        "wall_time",
    }
    assert required <= set(m)
    assert m["plant"] == "pointmass" and m["duration"] == 2.0 and m["contacts"] == 0
    log = np.load(out / "log.npz")
    for key in ("t", "x", "u_ref", "u", "j_star", "theta_hat", "phi", "J", "h", "h1", "rod_length", "acbf_slack"):
        assert key in log.files
    assert log["x"].shape == (201, 12) and log["J"].shape == (200, 101)


def test_deadlock_is_detected_and_broken() -> None:
    """Sec. IV-C: a symmetric head-on approach stalls; the perturbation gets the transport through."""
    stuck = compute_metrics(simulate(load_scenario("deadlock", {"controller.deadlock.enabled": False})))
    freed_run = simulate(load_scenario("deadlock"))
    freed = compute_metrics(freed_run)
    assert stuck["arrival_time"] is None and stuck["deadlock_perturbations"] == 0
    assert max(stuck["final_goal_error"]) > 4.0  # stopped in front of the sphere
    assert freed["deadlock_perturbations"] >= 1
    assert freed["arrival_time"] is not None
    assert min(freed["min_clearance"]) > 0.0  # the perturbation went through the filter: still safe
    assert freed_run["perturbed"].any()


@pytest.mark.parametrize("variant", ["literal", "velocity"])
def test_other_rod_variants_run(variant: str) -> None:
    m = compute_metrics(
        simulate(
            load_scenario("paper", {"plant.kind": "pointmass", "duration": 5.0, "controller.rod_constraint": variant})
        )
    )
    assert m["rod_constraint"] == variant
    assert m["rod_length_max"] > 1.0  # both let the rod stretch (Fig. 11, Remark 4)


@pytest.mark.parametrize("n_param", [6, 12])
def test_bound_ratio_chunks_equal_the_definition(n_param: int) -> None:
    # Lemma 1's ratio max_j ||theta_j - theta(t_k)|| / phi_k, measured a chunk at a time, row by row
    # against its definition: across chunk boundaries, with steps skipped, with a drag schedule.
    from mj_transport.disturbances import Disturbances
    from mj_transport.loop import _BoundRatio, parameter_truth

    s = load_scenario("paper", {"plant.drag_schedule": [[0.5, [2.0] * 6]], "plant.wind": [0.3, -0.2, 0.1]})
    dist = Disturbances.from_plant_config(s.plant, s.control_dt, 150)
    rng = np.random.default_rng(3)
    bound = _BoundRatio(dist, 150)
    want = []
    steps = [k for k in range(150) if k % 7 != 3]
    for k in steps:
        theta = rng.normal(1.0, 0.5, (n_param, 21)).T  # (N, p), a view of (p, N) as the bank's
        phi = float(rng.uniform(0.1, 2.0))
        bound.add(k, theta, phi)
        want.append(np.linalg.norm(theta - parameter_truth(dist, k, n_param), axis=1).max() / phi)
    got = bound.ratios()
    assert len(steps) > 2 * _BoundRatio.CHUNK and got.shape == (len(steps),)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)
    assert np.ptp(dist.theta_steps[:, 0]) > 0  # the truth does change within the run


def test_custom_controllers_that_break_the_protocol_get_a_message_naming_what() -> None:
    """A NaN or a wrong shape from a controller stops the run as the controller's error (not the
    plant's divergence); a field logged at some steps only is named; a plain list is an input; a
    frozen step object is not written to."""
    import dataclasses

    from mj_transport.errors import ControllerError

    scenario = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.2})

    class Constant:
        def __init__(self, out: object) -> None:
            self.out, self.k = out, 0

        def step(self, x: np.ndarray) -> object:
            self.k += 1
            return self.out(self.k) if callable(self.out) else self.out

    def factory(out: object):  # type: ignore[no-untyped-def]
        return lambda config, x0, dt: Constant(out)

    with pytest.raises(ControllerError, match="six finite accelerations"):
        simulate(scenario, controller=factory(lambda k: np.full(6, np.nan if k > 5 else 0.0)))
    with pytest.raises(ControllerError, match="six finite accelerations"):
        simulate(scenario, controller=factory(np.ones(1)))

    @dataclasses.dataclass(frozen=True)
    class Step:
        u: np.ndarray
        phi: float | None = None
        theta_models: np.ndarray | None = None

    log = simulate(scenario, controller=factory([0.0] * 6))
    assert log["u"].shape == (20, 6)
    log = simulate(scenario, controller=factory(lambda k: Step(np.zeros(6), 1.0, np.ones((3, 6)))))
    assert log["phi"].shape == (20,) and "bound_ratio" in log
    with pytest.raises(ValueError, match="field 'phi' is set at step 0 but None at step 1"):
        simulate(scenario, controller=factory(lambda k: Step(np.zeros(6), 1.0 if k == 1 else None)))


def test_a_custom_controllers_per_obstacle_fields_must_have_a_column_per_obstacle() -> None:
    """h (and the other per-obstacle fields) of the wrong width would give metrics and plots
    naming obstacles that do not exist, or missing some: the run says so instead."""
    import dataclasses

    from mj_transport.errors import ControllerError

    scenario = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.1})
    n = len(scenario.obstacles)
    assert n == 4

    @dataclasses.dataclass
    class Step:
        u: np.ndarray
        h: np.ndarray
        acbf_slack: np.ndarray

    class Fixed:
        def __init__(self, h_width: int, slack_width: int) -> None:
            self.widths = h_width, slack_width

        def step(self, x: np.ndarray) -> Step:
            return Step(np.zeros(6), np.ones(self.widths[0]), np.zeros(self.widths[1]))

    def run(h_width: int, slack_width: int) -> dict[str, np.ndarray]:
        return simulate(scenario, controller=lambda c, x0, dt: Fixed(h_width, slack_width)).arrays

    log = run(n, n + 1)
    assert log["h"].shape == (10, n) and log["acbf_slack"].shape == (10, n + 1)
    with pytest.raises(ControllerError, match=r"field 'h' has shape \(2,\) per step: expected \(4,\)"):
        run(2, n + 1)
    with pytest.raises(ControllerError, match=r"'acbf_slack' .* expected \(5,\).*rod's slack first"):
        run(n, n)


@pytest.mark.filterwarnings("error::RuntimeWarning")  # the parser's clearance of a goal that far: no warning
@pytest.mark.parametrize(("kernels", "structure"), [("python", "split"), ("numba", "split"), ("python", "combined")])
def test_a_state_error_that_overflows_the_clf_stops_the_run_naming_it(kernels: str, structure: str) -> None:
    """A goal 1e200 m away: V = e^T P e overflowed, the QP refused the non-finite row at every
    step and the input fell back to zero for the whole run, with no error and no NaN in the log."""
    from mj_transport.errors import RunDivergedError

    pytest.importorskip("numba") if kernels == "numba" else None
    far = {"center": [1e200, 0.0, 0.0], "direction": [0.0, 1.0, 0.0]}
    o = {"plant.kind": "pointmass", "duration": 0.05, "transport.goal": far}
    with pytest.raises(RunDivergedError, match=r"^t = 0\.000 s: the CLF row \(28\) is not finite") as err:
        simulate(load_scenario("paper", {**o, "controller.kernels": kernels, "controller.structure": structure}))
    assert "position error 1e+200 m" in str(err.value) and "transport.goal" in str(err.value)
    near = simulate(load_scenario("paper", {**o, "transport.goal": {**far, "center": [1e100, 0.0, 0.0]}}))
    assert np.abs(near.arrays["u"]).max() > 1.0  # V finite: the run flies toward the goal
