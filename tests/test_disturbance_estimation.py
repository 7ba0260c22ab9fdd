"""Beyond the paper: the force columns of Y (estimation.disturbance) and the forgetting index.

The claims: the new Lie derivatives match finite differences, property (9) and Lemma 1 hold on
the point-mass plant with a constant wind inside S, the wind's steady-state error goes away, the
exponentially weighted index is discretised exactly, and a restart at a confirmed jump gives (9)
and Lemma 1 back for the new truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import (
    AcbfParams,
    AclfParams,
    AxisErrorBound,
    ErrorBound,
    EstimationParams,
    IdentificationBank,
    JumpDetector,
    ObstacleBarriers,
    PerformanceIndex,
    QuadraticClf,
    RodConstraint,
    RodParams,
    SwitchingParams,
    TransportController,
    TransportModel,
    initial_estimates,
    max_estimation_error,
)
from controllers.acbf import VECTOR_MIN
from controllers.model import VEL_INDEX
from mj_transport.errors import ScenarioError
from mj_transport.experiment import simulate
from mj_transport.plants.pointmass import PointMassPlant
from mj_transport.scenario import load_scenario

MODEL = TransportModel((1.3, 0.8), disturbance=True)
GOAL = np.array([[3.0, 4.0, 4.0], [4.0, 4.0, 4.0]])
CENTERS = np.array([[0.0, 0.0, 0.0], [-0.5, 1.5, 2.5], [2.0, -1.0, 0.5]])
RADII = np.array([1.0, 0.8, 0.6])
WIND = [0.4, -0.3, 0.2]  # [N], inside the default force box


def random_state(rng: np.random.Generator) -> np.ndarray:
    """A random state with the drones 0.6 to 1.8 m apart (not 1: q = ||x12||^2 = 1 hides q factors)."""
    x = rng.normal(scale=2.0, size=12)
    direction = rng.normal(size=3)
    x[6:9] = x[0:3] - rng.uniform(0.6, 1.8) * direction / np.linalg.norm(direction)
    return x


def random_theta(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate((rng.uniform(0, 2, 6), rng.uniform(-1, 1, 6)))


def directional(fun, x: np.ndarray, xdot: np.ndarray, tau: float = 1e-6) -> float:
    return (fun(x + tau * xdot) - fun(x - tau * xdot)) / (2 * tau)


def test_extended_regressor_is_g_times_w_and_adds_force_over_mass() -> None:
    rng = np.random.default_rng(0)
    x, theta, u = random_state(rng), random_theta(rng), rng.normal(size=6)
    Y = MODEL.Y(x)
    assert Y.shape == (12, 12) and MODEL.n_param == 12
    assert np.allclose(Y[:, 0:6], TransportModel((1.3, 0.8)).Y(x))  # the drag part is (24)
    # Y = g W, so every column acts through an input channel: the uncertainty is matched.
    W = np.linalg.lstsq(MODEL.g(x), Y, rcond=None)[0]
    assert np.allclose(MODEL.g(x) @ W, Y)
    acc = MODEL.xdot(x, theta, u)[[3, 4, 5, 9, 10, 11]]
    m = np.repeat([1.3, 0.8], 3)
    assert np.allclose(acc, u - x[[3, 4, 5, 9, 10, 11]] * theta[0:6] / m + theta[6:12] / m)


@pytest.mark.parametrize("seed", range(6))
def test_clf_force_columns_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    clf = QuadraticClf(MODEL, AclfParams(), GOAL)
    x, theta, u = random_state(rng), random_theta(rng), rng.normal(size=6)
    rows = clf.rows(x)
    assert rows.LYV.shape == (12,)
    fd = directional(clf.value, x, MODEL.xdot(x, theta, u))
    assert rows.LfV + rows.LYV @ theta + rows.LgV @ u == pytest.approx(fd, rel=1e-6, abs=1e-6)
    Y = MODEL.Y(x)
    for c in range(12):
        assert rows.LYV[c] == pytest.approx(directional(clf.value, x, Y[:, c]), rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("many", [False, True])  # the scalar and the vectorised path of the rows
@pytest.mark.parametrize("seed", range(4))
def test_h1_force_columns_match_finite_differences(seed: int, many: bool) -> None:
    rng = np.random.default_rng(300 + seed)
    centers, radii = CENTERS, RADII
    if many:
        n = VECTOR_MIN + 2
        centers, radii = rng.uniform(-4, 4, (n, 3)), rng.uniform(0.3, 0.8, n)
    barriers = ObstacleBarriers(MODEL, AcbfParams(include_eps_rate=True), centers, radii)
    x, theta, u = random_state(rng), random_theta(rng), rng.normal(size=6)
    rows = barriers.rows(x)
    assert rows.LY.shape == (len(radii), 12)
    Y = MODEL.Y(x)
    for i in range(len(radii)):

        def h1(z: np.ndarray, i: int = i) -> float:
            return float(barriers.rows(z).h1[i])

        fd = directional(h1, x, MODEL.xdot(x, theta, u))
        assert rows.Lf[i] + rows.LY[i] @ theta + rows.Lg[i] @ u == pytest.approx(fd, rel=1e-5, abs=1e-5)
        for c in range(6, 12):
            assert rows.LY[i, c] == pytest.approx(directional(h1, x, Y[:, c]), rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_rod_row_with_force_is_the_second_derivative_of_c(seed: int) -> None:
    """exact: a^T u - b = c'' + kd c' + kp c along the model with the estimated force."""
    rng = np.random.default_rng(400 + seed)
    params = RodParams()
    rod = RodConstraint(MODEL, params, 1.0, 0.01)
    x, theta, u = random_state(rng), random_theta(rng), rng.normal(size=6)
    a, b = rod.row(x, theta)

    def cdot(z: np.ndarray) -> float:
        return float((z[0:3] - z[6:9]) @ (z[3:6] - z[9:12]))

    c = 0.5 * (np.sum((x[0:3] - x[6:9]) ** 2) - 1.0)
    cddot = directional(cdot, x, MODEL.xdot(x, theta, u))
    assert a @ u - b == pytest.approx(cddot + params.baumgarte_kd * cdot(x) + params.baumgarte_kp * c, rel=1e-6)


def test_initial_estimates_cover_the_larger_box() -> None:
    grid = initial_estimates(EstimationParams(disturbance=True))
    assert grid.shape == (101, 12)
    assert np.all(grid[0] == [0.0] * 6 + [-1.0] * 6) and np.all(grid[-1] == [2.0] * 6 + [1.0] * 6)
    assert np.allclose(grid[50], [1.0] * 6 + [0.0] * 6)
    p = EstimationParams(disturbance=True, init="random", disturbance_min=(-0.5,) * 6, disturbance_max=(0.2,) * 6)
    rnd = initial_estimates(p)
    assert rnd.shape == (101, 12)
    assert rnd[:, 6:].min() >= -0.5 and rnd[:, 6:].max() <= 0.2 and rnd[:, 6:].max() > 0.0
    lo, hi = p.box()
    assert max_estimation_error(lo, hi) == pytest.approx(math.sqrt(6 * 4 + 6 * 0.7**2))


def test_extended_filter_matrix_and_spectrum() -> None:
    model = TransportModel((1.0, 2.0), disturbance=True)
    bank = IdentificationBank(model, EstimationParams(disturbance=True, mu=2.0, a0=-1.5), np.zeros(12))
    rng = np.random.default_rng(1)
    for _ in range(30):
        x = rng.normal(size=12)
        Y = model.Y(x)
        M = bank.A0 - bank.params.mu * Y @ Y.T @ bank.P
        assert np.allclose(M, np.diag(bank.M_diagonal(x)))
        bank.advance(x, rng.normal(size=6), 0.01, bank.errors(x)[:, VEL_INDEX].T)
    gram = bank.omega_t.T @ bank.omega_t
    lam = np.linalg.eigvalsh(gram)
    lo, hi, fro = bank.gram_spectrum()
    assert lo == 0.0 and abs(lam[0]) < 1e-12  # rank 6 of 12: drag and force of one axis share a row
    assert hi == pytest.approx(lam[-1], rel=1e-9) and fro == pytest.approx(np.trace(gram), rel=1e-9)


@pytest.mark.parametrize(("init", "bound"), [("grid", "paper"), ("random", "paper"), ("random", "per_axis")])
def test_filter_error_and_lemma_1_with_a_constant_wind(init: str, bound: str) -> None:
    """(9) and Lemma 1 for the extended truth [theta, wind, wind] on the point-mass plant."""
    s = load_scenario(
        "paper",
        {
            "plant.kind": "pointmass",
            "duration": 8.0,
            "plant.wind": WIND,
            "plant.drag": [0.7, 1.2, 1.0, 1.4, 0.9, 0.5],
            "controller.estimation.disturbance": True,
            "controller.estimation.init": init,
            "controller.estimation.bound": bound,
        },
    )
    plant = PointMassPlant(s)
    x = plant.reset()
    ctl = TransportController(s.controller_config(s.true_masses(), 0.0), x, s.control_dt)
    truth = np.concatenate((s.plant.drag, WIND, WIND))
    worst_filter, worst_ratio, start_err = 0.0, 0.0, np.linalg.norm(ctl.bank.theta_hat - truth, axis=1)
    for _ in range(s.steps):
        x = plant.step(ctl.step(x).u)
        worst_filter = max(worst_filter, float(np.abs(ctl.bank.filter_error(x, truth)).max()))
        err = np.linalg.norm(ctl.bank.theta_hat - truth, axis=1)
        worst_ratio = max(worst_ratio, float(err.max()) / ctl.bound.phi)
    assert worst_filter < 1e-9
    assert worst_ratio <= 1.0 + 1e-9
    assert np.all(err <= start_err + 1e-12)  # no estimate moves away from the truth
    assert err.min() < 0.75 * start_err.min()  # and the bank did learn (not a vacuous bound)


def test_loop_bound_ratio_uses_the_extended_truth_and_the_wind_error_vanishes() -> None:
    on = load_scenario(
        "paper", {"plant.kind": "pointmass", "plant.wind": [0.5, 0.0, 0.0], "controller.estimation.disturbance": True}
    )
    run = simulate(on)
    m = run.metrics
    assert run["theta_hat"].shape[1] == 12
    assert m["bound_ratio_max"] <= 1.0 + 1e-9
    assert max(m["final_goal_error"]) < 0.01  # off, the same wind leaves > 0.1 m (test_wind.py)
    assert m["arrival_time"] is not None and m["contacts"] == 0 and min(m["min_clearance"]) > 0.0
    assert m["disturbance_error"] < 0.01 and m["disturbance_true"] == [0.5, 0.0, 0.0] * 2


def test_wind_outside_the_force_box_is_rejected_when_the_wind_is_estimated() -> None:
    with pytest.raises(ScenarioError, match=r"plant\.wind"):
        load_scenario("wind", {"plant.wind": [1.5, 0.0, 0.0]})
    load_scenario("paper", {"plant.wind": [1.5, 0.0, 0.0]})  # outside the model when the option is off


def test_forgetting_integral_is_the_exact_discretisation() -> None:
    lam, dt, steps = 0.7, 0.01, 500
    index = PerformanceIndex(3, SwitchingParams(forgetting=lam))
    rng = np.random.default_rng(2)
    s_seq = rng.uniform(0, 1, (steps, 3))
    for s in s_seq:
        index.evaluate(np.sqrt(s)[:, None] * np.eye(3, 12)[0])
        index.advance(dt)
    # The integral of e^{-lam (t - tau)} s(tau) with s piecewise constant, summed interval by interval.
    t_end = steps * dt
    k = np.arange(steps)
    weights = (np.exp(-lam * (t_end - (k + 1) * dt)) - np.exp(-lam * (t_end - k * dt))) / lam
    assert np.allclose(index.integral, weights @ s_seq, rtol=1e-12)
    assert np.allclose(index.mean_square(), weights @ s_seq / weights.sum(), rtol=1e-12)
    paper = PerformanceIndex(3, SwitchingParams())
    total = np.zeros(3)
    for s in s_seq:  # lambda = 0 is the rectangle rule of (16), bit for bit
        paper.evaluate(np.sqrt(s)[:, None] * np.eye(3, 12)[0])
        paper.advance(dt)
        total += s * dt
    assert np.array_equal(paper.integral, total)


@pytest.mark.parametrize("bound", ["paper", "per_axis"])
def test_restart_at_a_confirmed_jump_restores_9_and_lemma_1(bound: str) -> None:
    s = load_scenario("drag_jump", {"plant.kind": "pointmass", "duration": 10.0, "controller.estimation.bound": bound})
    run = simulate(s)
    m = run.metrics
    restarts = m["restart_times"]
    assert len(restarts) == 1 and 5.0 < restarts[0] < 6.0  # confirmed within a second of the jump
    k_r = round(restarts[0] / s.control_dt)
    assert np.all(run["bound_ratio"][:500] <= 1.0 + 1e-9)  # the bound holds before the jump,
    assert np.all(run["bound_ratio"][k_r:] <= 1.0 + 1e-9)  # and again from the restart on
    assert m["theta_reconvergence_time"][0] is not None and m["theta_reconvergence_time"][0] < 2.0
    assert m["contacts"] == 0 and min(m["min_clearance"]) > 0.0
    plain = simulate(
        load_scenario("paper", {"plant.kind": "pointmass", "duration": 10.0, "plant.drag_schedule": [[5.0, [1.6] * 6]]})
    )
    assert plain.metrics["theta_reconvergence_time"] == [None]  # the paper's index keeps the old model


def test_jump_detector_needs_a_rise_above_both_the_threshold_and_its_own_floor() -> None:
    params = SwitchingParams(forgetting=1.0, reseed=True, jump_threshold=0.1, jump_ratio=1.5, jump_confirm=0.05)
    dt = 0.01

    def first_alarm(levels: list[float]) -> int | None:
        det = JumpDetector(params, dt)
        for k, rms in enumerate(levels):
            if det.update(rms * rms):
                return k
        return None

    hold = JumpDetector(params, dt).holdoff_steps
    assert first_alarm([0.3] * (hold + 500)) is None  # a large but steady error is no jump
    assert first_alarm([0.3] * (hold + 100) + [0.44] * 100) is None  # a rise of less than 1.5x
    assert first_alarm([0.01] * (hold + 100) + [0.09] * 100) is None  # 9x, but below the threshold
    k = first_alarm([0.3] * (hold + 100) + [0.5] * 100)
    assert k == hold + 100 + JumpDetector(params, dt).confirm_steps - 1  # confirmed after jump_confirm
    assert first_alarm([0.5] * 10 + [0.01] * hold) is None  # nothing during the hold-off


@pytest.mark.parametrize("disturbance", [False, True])
def test_per_axis_bound_holds_and_never_exceeds_the_papers(disturbance: bool) -> None:
    """AxisErrorBound along a run: above every model's error, below (11) advanced with the same Omega_k."""
    s = load_scenario(
        "paper_random",
        {
            "plant.kind": "pointmass",
            "duration": 8.0,
            "plant.wind": WIND if disturbance else [0.0, 0.0, 0.0],
            "controller.estimation.disturbance": disturbance,
        },
    )
    plant = PointMassPlant(s)
    x = plant.reset()
    ctl = TransportController(s.controller_config(s.true_masses(), 0.0), x, s.control_dt)
    lo, hi = s.controller.estimation.box()
    axis, paper = AxisErrorBound(lo, hi, 0.0), ErrorBound(lo, hi, 0.0)
    truth = np.concatenate((s.plant.drag, WIND, WIND)) if disturbance else np.asarray(s.plant.drag)
    worst = 0.0
    for _ in range(s.steps):
        a, spectrum = ctl.bank.axis_entries(), ctl.bank.gram_spectrum()  # Omega_k, before the step
        x = plant.step(ctl.step(x).u)
        axis.advance(a, spectrum[2], s.control_dt)
        paper.advance(*spectrum, s.control_dt)
        worst = max(worst, float(np.linalg.norm(ctl.bank.theta_hat - truth, axis=1).max()) / axis.phi)
        assert axis.phi <= paper.phi * (1 + 1e-12)
    assert worst <= 1.0 + 1e-9
    assert axis.phi < 0.9 * max_estimation_error(lo, hi)  # it does shrink, with the force columns too


def test_restart_with_switching_off_keeps_model_1() -> None:
    over = {
        "plant.kind": "pointmass",
        "duration": 8.0,
        "controller.switching.enabled": False,
        "controller.estimation.theta_min": [1.0] * 6,  # model 1 is then the truth before the jump
    }
    s = load_scenario("drag_jump", over)
    run = simulate(s)
    assert len(run.metrics["restart_times"]) == 1
    assert np.all(run["j_star"] == 1) and run.metrics["switch_count"] == 0
