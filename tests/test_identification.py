"""Filters (3)-(4), update law (10), Lemma 1's bound (11), and the switching logic."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from controllers import (
    ErrorBound,
    EstimationParams,
    IdentificationBank,
    LogicSwitch,
    PerformanceIndex,
    SwitchingParams,
    TransportController,
    TransportModel,
    initial_estimates,
    max_estimation_error,
)
from controllers.identification import lyapunov
from controllers.model import VEL_INDEX
from mj_transport.plants.pointmass import PointMassPlant
from mj_transport.scenario import load_scenario


def test_grid_estimates_match_the_paper_reading() -> None:
    est = initial_estimates(EstimationParams())
    assert est.shape == (101, 6)
    assert np.all(est[0] == 0.0)  # model 1: the zero estimate of Fig. 5
    assert np.allclose(est[50], 1.0)  # model 51 equals the paper's true drag
    assert np.all(est[-1] == 2.0)


def test_random_estimates_are_seeded_and_inside_s() -> None:
    p = EstimationParams(init="random", seed=4, theta_min=(0.5,) * 6, theta_max=(1.5,) * 6)
    a, b = initial_estimates(p), initial_estimates(p)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, initial_estimates(EstimationParams(init="random", seed=5)))
    assert a.min() >= 0.5 and a.max() <= 1.5


def test_max_estimation_error_of_the_paper_box() -> None:
    assert max_estimation_error(np.zeros(6), 2 * np.ones(6)) == pytest.approx(2 * np.sqrt(6))


def test_lyapunov_solution_matches_the_closed_form_and_the_equation() -> None:
    """P A + A^T P = -Q: P = Q / (-2 a0) for A = a0 I, and the residual vanishes for a general Hurwitz A."""
    for a0 in (-1.0, -1.5, -0.2):
        assert np.array_equal(lyapunov(a0 * np.eye(12), np.eye(12)), np.eye(12) / (-2.0 * a0))
    rng = np.random.default_rng(3)
    B = rng.normal(size=(12, 12))
    A = B - (np.max(np.linalg.eigvals(B).real) + 1.0) * np.eye(12)  # Hurwitz
    Q = np.eye(12) + 0.1 * (B @ B.T)
    P = lyapunov(A, Q)
    assert np.allclose(P @ A + A.T @ P, -Q, atol=1e-10)
    D = np.diag(-rng.random(12) - 0.1)  # diagonal: the entry-by-entry form
    assert np.allclose(lyapunov(D, Q) @ D + D.T @ lyapunov(D, Q), -Q, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(P) > 0)  # Lyapunov: Q > 0 and A Hurwitz give P > 0


def test_filter_matrix_is_the_diagonal_of_the_general_formula() -> None:
    model = TransportModel((1.0, 2.0))
    bank = IdentificationBank(model, EstimationParams(mu=2.0, a0=-1.5), np.zeros(12))
    x = np.random.default_rng(0).normal(size=12)
    Y = model.Y(x)
    M = bank.A0 - bank.params.mu * Y @ Y.T @ bank.P
    assert np.allclose(bank.P @ bank.A0 + bank.A0.T @ bank.P, -np.eye(12))
    assert np.allclose(M, np.diag(bank.M_diagonal(x)))


@pytest.mark.parametrize("init", ["grid", "random"])
def test_filter_error_stays_zero_and_lemma_1_holds_over_a_run(init: str) -> None:
    """(9): the filter error stays at zero on the point-mass plant; (11): every model obeys phi."""
    scenario = load_scenario("paper", {"plant.kind": "pointmass", "duration": 10.0, "controller.estimation.init": init})
    tr = scenario.transport
    plant = PointMassPlant(scenario)
    x = plant.reset()
    ctl = TransportController(scenario.controller_config(tr.drone_mass, 0.0), x, scenario.control_dt)
    theta = np.asarray(scenario.plant.drag)
    worst_filter, worst_ratio, phis = 0.0, 0.0, []
    for k in range(scenario.steps):
        x = plant.step(ctl.step(x).u)
        if k % 50 == 0:  # the structural spectrum equals the general one
            gram = ctl.bank.omega_t.T @ ctl.bank.omega_t
            lam = np.linalg.eigvalsh(gram)
            lo, hi, fro = ctl.bank.gram_spectrum()
            assert np.allclose([lo, hi, fro], [lam[0], lam[-1], np.trace(gram)], rtol=1e-9, atol=1e-12)
        worst_filter = max(worst_filter, float(np.abs(ctl.bank.filter_error(x, theta)).max()))
        err = np.linalg.norm(ctl.bank.theta_hat - theta, axis=1).max()
        worst_ratio = max(worst_ratio, err / ctl.bound.phi)
        phis.append(ctl.bound.phi)
    assert worst_filter < 1e-9
    assert worst_ratio <= 1.0 + 1e-9
    assert np.all(np.diff(phis) <= 0.0)  # phi never grows
    assert phis[-1] < 0.7 * max_estimation_error(np.zeros(6), 2 * np.ones(6))  # and it does shrink


_RNG_THETA = np.random.default_rng(7).random((2, 6)) * 2.0  # random points of S = [0, 2]^6
LEMMA_1_THETAS = {
    "zero": np.zeros(6),  # a corner of S (Assumption 1 allows it): theta_tilde(0) = phi(0) for the grid's last model
    "max": np.full(6, 2.0),  # the opposite corner: the same for the grid's first model
    "mixed": np.array([0.0, 2.0, 0.0, 2.0, 2.0, 0.0]),  # a corner off the grid's diagonal
    "random_a": _RNG_THETA[0],
    "random_b": _RNG_THETA[1],
}


def lemma_1_worst_ratio(theta: np.ndarray, init: str, duration: float = 2.0, rho: float = 0.0) -> float:
    """max over steps and models of ||theta_hat_j - theta|| / phi on the point-mass plant, step 0 included.

    Two seconds suffice: phi advanced with Omega_k+1 exceeds the bound by 1.3e-6 within the first.
    """
    scenario = load_scenario(
        "paper",
        {
            "plant.kind": "pointmass",
            "duration": duration,
            "plant.drag": [float(v) for v in theta],
            "controller.estimation.init": init,
            "controller.estimation.rho": rho,
        },
    )
    tr = scenario.transport
    plant = PointMassPlant(scenario)
    x = plant.reset()
    ctl = TransportController(scenario.controller_config(tr.drone_mass, 0.0), x, scenario.control_dt)
    worst = 0.0
    for _ in range(scenario.steps + 1):
        err = float(np.linalg.norm(ctl.bank.theta_hat - theta, axis=1).max())
        worst = max(worst, err / ctl.bound.phi)
        x = plant.step(ctl.step(x).u)
    return worst


@pytest.mark.parametrize("init", ["grid", "random"])
@pytest.mark.parametrize("name", list(LEMMA_1_THETAS))
def test_lemma_1_bound_holds_with_theta_at_corners_and_random_points(name: str, init: str) -> None:
    """(11) with no margin: ||theta_tilde_j(t)|| <= phi(t) for every model, to 1e-9 (round-off).

    At a corner the grid puts one model at the opposite corner, where ||theta_tilde_j(0)|| = phi(0):
    a phi advanced with the next step's Omega (1.0000013 here) or decaying faster fails.
    """
    ratio = lemma_1_worst_ratio(LEMMA_1_THETAS[name], init)
    assert ratio <= 1.0 + 1e-9
    if init == "grid" and name in ("zero", "max"):
        assert ratio == pytest.approx(1.0, abs=1e-9)  # the bound is tight there: the test has no slack


def test_error_bound_uses_discrete_factor_when_euler_overshoots() -> None:
    bound = ErrorBound(np.zeros(6), np.ones(6), rho=0.0)
    phi0 = bound.phi
    bound.advance(400.0, 400.0, 2400.0, 0.01)  # lambda = 400, dt * lambda = 4 > 1
    assert bound.discrete_corrections == 1
    assert bound.phi == pytest.approx(phi0 * 3.0)  # |1 - 4| = 3: the Euler update expands


def test_max_estimation_error_is_the_diagonal_of_any_box() -> None:
    lo, hi = np.array([0.5, 0.0, 1.0, 0.2, 0.0, 0.0]), np.array([1.5, 2.0, 1.0, 0.2, 3.0, 0.5])
    assert max_estimation_error(lo, hi) == pytest.approx(np.sqrt(1 + 4 + 0 + 0 + 9 + 0.25))


@pytest.mark.parametrize("rho", [0.0, 0.001, 0.3])
def test_error_bound_factor_is_the_euler_contraction_of_the_update_law(rho: float) -> None:
    """One step of (11) against max_i |1 - dt lambda_i / c|, c = 1 + rho ||Omega||_F^2, and exp(-dt lambda_min / c)."""
    dt = 0.01
    for lam_min, lam_max, fro in (
        (3.0, 40.0, 60.0),
        (150.0, 190.0, 900.0),
        (150.0, 150.0, 900.0),
        (10.0, 500.0, 600.0),
    ):
        bound = ErrorBound(np.zeros(6), np.full(6, 2.0), rho)
        c = 1.0 + rho * fro
        a, b = dt * lam_min / c, dt * lam_max / c
        exact = max(abs(1 - a), abs(1 - b))  # the Euler step's largest contraction factor
        paper = np.exp(-a)
        expected = max(exact, paper) if b > 1.0 else paper
        phi0 = bound.phi
        bound.advance(lam_min, lam_max, fro, dt)
        assert bound.phi == pytest.approx(phi0 * expected, rel=1e-12)
        assert bound.phi >= phi0 * exact * (1 - 1e-12)  # never below what the update law gives
        assert bound.discrete_corrections == int(b > 1.0 and exact > paper)
        bound.advance(lam_min, lam_max, fro, dt)  # corrections count steps
        assert bound.discrete_corrections == 2 * int(b > 1.0 and exact > paper)


@pytest.mark.parametrize("init", ["grid", "random"])
def test_lemma_1_bound_holds_with_normalisation_rho(init: str) -> None:
    """(10)-(11) with rho > 0: the normalisation c = 1 + rho ||Omega||_F^2 enters both, the bound still holds."""
    ratio = lemma_1_worst_ratio(np.zeros(6), init, rho=0.05)
    assert ratio <= 1.0 + 1e-9
    if init == "grid":
        assert ratio == pytest.approx(1.0, abs=1e-9)


def test_update_law_contracts_the_error_as_lemma_1_says() -> None:
    model = TransportModel((1.0, 1.0))
    bank = IdentificationBank(model, EstimationParams(models=3), np.zeros(12))
    theta = np.full(6, 0.7)
    x = np.zeros(12)
    rng = np.random.default_rng(1)
    for _ in range(200):
        u = rng.normal(size=6)
        errors = bank.errors(x)
        bank.advance(x, u, 0.01, errors[:, VEL_INDEX].T)
        x = x + 0.01 * model.xdot(x, theta, u)
    e0 = np.linalg.norm(initial_estimates(bank.params) - theta, axis=1)
    e1 = np.linalg.norm(bank.theta_hat - theta, axis=1)
    assert np.all(e1 < e0)


HAND_DT = 0.05  # [s] a coarse step: the filters move far in three steps


def hand_case(
    disturbance: bool, rho: float
) -> tuple[TransportModel, EstimationParams, list[np.ndarray], list[np.ndarray]]:
    """A model (p = 6 or 12), a bank of 4 random estimates and 4 random states with 3 random inputs."""
    rng = np.random.default_rng(21)
    model = TransportModel((1.3, 0.8), disturbance)
    params = EstimationParams(models=4, init="random", seed=3, rho=rho, mu=1.7, a0=-1.3, disturbance=disturbance)
    xs = [rng.normal(scale=2.0, size=12) for _ in range(4)]
    us = [rng.normal(scale=3.0, size=6) for _ in range(3)]
    return model, params, xs, us


def filters_by_hand(
    model: TransportModel, params: EstimationParams, x0: np.ndarray, xs: list[np.ndarray], us: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Omega_0 and Omega^T after forward-Euler steps of (3)-(4) at the states xs with the inputs us.

    Full matrices, nothing of the bank's structure: Omega_0(0) = x_0, Omega^T(0) = 0, and per step
    M = A0 - mu Y Y^T P with A0 = a0 I, P = I / (-2 a0) (P A0 + A0^T P = -I), then
    Omega_0 += dt (M (Omega_0 - x) + f(x) + g(x) u) and Omega^T += dt (M Omega^T + Y(x)).
    """
    A0 = params.a0 * np.eye(12)
    P = np.eye(12) / (-2.0 * params.a0)
    omega0, omega_t = x0.copy(), np.zeros((12, model.n_param))
    for x, u in zip(xs, us, strict=True):
        Y = model.Y(x)
        M = A0 - params.mu * Y @ Y.T @ P
        omega0, omega_t = (
            omega0 + HAND_DT * (M @ (omega0 - x) + model.f(x) + model.g(x) @ u),
            omega_t + HAND_DT * (M @ omega_t + Y),
        )
    return omega0, omega_t


@pytest.mark.parametrize("disturbance", [False, True])
@pytest.mark.parametrize("rho", [0.0, 0.8])
def test_update_law_step_is_10_written_out_on_hand_built_filters(disturbance: bool, rho: float) -> None:
    r"""Three Euler steps of (10): theta_j += dt Omega omega_j / (1 + rho ||Omega||_F^2), all by hand.

    Omega and omega_j of every step are built by hand (:func:`filters_by_hand`, (5) written out)
    and advance gets those velocity errors, so the update law alone is under test (the bank's
    filters must also equal the hand-built ones, or the later steps differ). ||Omega||_F^2, the
    sum of all squared entries, is well above lambda_max(Omega Omega^T) here: a normalisation by
    lambda_max fails with rho > 0.
    """
    model, params, xs, us = hand_case(disturbance, rho)
    bank = IdentificationBank(model, params, xs[0])
    moved = 0.0
    for k in range(3):
        omega0, omega_t = filters_by_hand(model, params, xs[0], xs[:k], us[:k])
        theta = bank.theta_hat.copy()
        omega = xs[k][None, :] - omega0[None, :] - theta @ omega_t.T  # (5), model by model
        bank.advance(xs[k], us[k], HAND_DT, omega[:, VEL_INDEX].T)
        fro = float(np.sum(omega_t * omega_t))
        expected = theta + HAND_DT * (omega @ omega_t) / (1.0 + rho * fro)  # row j: (Omega omega_j)^T
        np.testing.assert_allclose(bank.theta_hat, expected, rtol=1e-12, atol=1e-13)
        if k > 0:
            assert fro > 2.0 * np.linalg.eigvalsh(omega_t.T @ omega_t)[-1]
        moved = max(moved, float(np.abs(bank.theta_hat - theta).max()))
    assert moved > 0.01  # the steps moved the estimates


@pytest.mark.parametrize("disturbance", [False, True])
def test_squared_errors_are_the_norms_of_5_written_out(disturbance: bool) -> None:
    r""":meth:`squared_errors` against (5), :math:`\|x - \Omega_0 - \Omega^T\hat\theta_j\|^2` of hand-built filters.

    The position part of x - Omega_0 is far from zero here (x jumps to a random state), so a wrong
    component in it changes the norms; the velocity part (6, N) is checked as well.
    """
    model, params, xs, us = hand_case(disturbance, 0.3)
    bank = IdentificationBank(model, params, xs[0])
    for k in range(3):
        bank.advance(xs[k], us[k], HAND_DT, bank.errors(xs[k])[:, VEL_INDEX].T)
    omega0, omega_t = filters_by_hand(model, params, xs[0], xs[:3], us)
    x = xs[3]
    omega = x[None, :] - omega0[None, :] - bank.theta_hat @ omega_t.T  # (5), (N, 12)
    sq, ev = bank.squared_errors(x)
    np.testing.assert_allclose(sq, np.sum(omega * omega, axis=1), rtol=1e-12)
    np.testing.assert_allclose(ev, omega[:, VEL_INDEX].T, rtol=1e-12, atol=1e-12)
    position = np.r_[0:3, 6:9]
    assert np.sum((x - omega0)[position] ** 2) > 1.0  # the position part weighs in


# --- switching -----------------------------------------------------------------------------------


def feed(switch: LogicSwitch, sequence: list[list[float]]) -> list[int]:
    out = []
    for J in sequence:
        switch.update(np.asarray(J))
        out.append(switch.current)
    return out


def test_switch_needs_confirmation_over_t_min() -> None:
    sw = LogicSwitch(SwitchingParams(t_min=0.03, xi=0.1), dt=0.01)  # three steps
    # Model 2 is better from the second step on; the switch comes after 3 confirming steps.
    seq = [[1.0, 1.0]] + [[1.0, 0.5]] * 5
    assert feed(sw, seq) == [0, 0, 0, 0, 1, 1]


def test_switch_is_cancelled_when_the_inequality_breaks() -> None:
    sw = LogicSwitch(SwitchingParams(t_min=0.03, xi=0.1), dt=0.01)
    seq = [[1.0, 1.0], [1.0, 0.5], [1.0, 0.5], [1.0, 0.95], [1.0, 0.5], [1.0, 0.5], [1.0, 0.5], [1.0, 0.5]]
    assert feed(sw, seq) == [0, 0, 0, 0, 0, 0, 0, 1]


def test_hysteresis_blocks_small_improvements() -> None:
    sw = LogicSwitch(SwitchingParams(t_min=0.01, xi=0.2), dt=0.01)
    assert feed(sw, [[1.0, 0.85]] * 10) == [0] * 10  # better by 0.15 < xi
    sw = LogicSwitch(SwitchingParams(t_min=0.01, xi=0.2), dt=0.01)
    assert feed(sw, [[1.0, 0.75]] * 4)[-1] == 1  # better by 0.25 > xi


def test_dwell_after_a_switch() -> None:
    sw = LogicSwitch(SwitchingParams(t_min=0.05, xi=0.0), dt=0.01)  # five steps
    seq = [[1.0, 0.5, 0.9]] * 6 + [[1.0, 0.5, 0.1]] * 8
    out = feed(sw, seq)
    first = out.index(1)
    second = out.index(2)
    assert first == 5  # initial dwell and confirmation
    assert second - first >= 5  # no switch within T_min of the last one


def test_disabled_switching_keeps_model_1() -> None:
    sw = LogicSwitch(SwitchingParams(enabled=False), dt=0.01)
    assert feed(sw, [[1.0, 0.0]] * 5) == [0] * 5


def test_switch_selects_the_true_model_on_paper(paper_pointmass) -> None:
    run, m = paper_pointmass
    assert m["selected_model"] == 51  # its initial estimate equals the true drag
    assert np.allclose(run["theta_initial"][50], run["theta_true"])
    assert m["switch_count"] >= 1
    assert m["theta_error"] < 1e-9


def feed_flags(switch: LogicSwitch, sequence: list[list[float]]) -> tuple[list[int], list[bool]]:
    current, flags = [], []
    for J in sequence:
        flags.append(switch.update(np.asarray(J)))
        current.append(switch.current)
    return current, flags


def test_switched_flag_is_true_exactly_at_the_switches() -> None:
    sw = LogicSwitch(SwitchingParams(t_min=0.02, xi=0.0), dt=0.01)  # two steps
    seq = [[1.0, 0.9, 0.9]] * 2 + [[1.0, 0.5, 0.9]] * 4 + [[1.0, 0.5, 0.2]] * 5 + [[1.0, 0.5, 0.2]] * 3
    current, flags = feed_flags(sw, seq)
    changed = [k > 0 and current[k] != current[k - 1] for k in range(len(seq))]
    assert any(changed) and flags == changed


def test_paper_t_min_confirms_over_one_step() -> None:
    """T_min = 1 ms < dt = 10 ms: one step, the least; a candidate at step 1 takes over at step 2."""
    sw = LogicSwitch(SwitchingParams(), dt=0.01)
    assert sw.steps_min == 1
    current, flags = feed_flags(sw, [[1.0, 1.0], [1.0, 0.5], [1.0, 0.5], [1.0, 0.5]])
    assert current == [0, 0, 1, 1] and flags == [False, False, True, False]


def test_switch_condition_includes_equality() -> None:
    """J_j* <= J_c - xi, with equality, both for a new candidate and while confirming."""
    sw = LogicSwitch(SwitchingParams(t_min=0.02, xi=0.25), dt=0.01)
    assert feed(sw, [[1.0, 0.75]] * 4) == [0, 0, 1, 1]  # 0.75 == 1.0 - 0.25 exactly in binary


def test_performance_index_is_alpha_error_plus_beta_integral() -> None:
    """(16): J_j(t_k) = alpha ||omega_j(t_k)||^2 + beta sum_{i<k} ||omega_j(t_i)||^2 dt (rectangle rule)."""
    params = SwitchingParams(alpha=3.0, beta=7.0)
    index = PerformanceIndex(2, params)
    rng = np.random.default_rng(2)
    dt, integral = 0.02, np.zeros(2)
    for _ in range(6):
        errors = rng.normal(size=(2, 12))
        sq = (errors**2).sum(axis=1)
        assert np.allclose(index.evaluate(errors), 3.0 * sq + 7.0 * integral, rtol=1e-12)
        index.advance(dt)
        integral += sq * dt


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha": 0.0}, "alpha and beta must be positive"),
        ({"beta": 0.0}, "alpha and beta must be positive"),
        ({"alpha": 0.0, "beta": 1.0}, "alpha and beta must be positive"),
        ({"t_min": -0.001}, "t_min and xi must be non-negative"),
        ({"xi": -0.1}, "t_min and xi must be non-negative"),
    ],
)
def test_switching_params_are_checked(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SwitchingParams(**kwargs)


def test_switching_params_accept_the_edges() -> None:
    p = SwitchingParams(alpha=0.5, beta=0.5, t_min=0.0, xi=0.0)
    assert LogicSwitch(p, dt=0.01).steps_min == 1


@pytest.mark.parametrize("disturbance", [False, True])
def test_filter_euler_factors_are_one_plus_dt_times_the_general_M(disturbance: bool) -> None:
    """The factors the metrics and the divergence message report are those of the filters'
    forward-Euler step, 1 + dt M_ii with M = A0 - mu Y Y^T P written out in full."""
    from controllers.identification import filter_euler_factors

    model = TransportModel((1.3, 0.7), disturbance=disturbance)
    params = EstimationParams(mu=2.0, a0=-1.5, disturbance=disturbance)
    bank = IdentificationBank(model, params, np.zeros(12))
    rng = np.random.default_rng(3)
    xs = rng.normal(scale=8.0, size=(5, 12))
    dt = 0.01
    got = filter_euler_factors(xs[:, VEL_INDEX], model.inv_mass_per_param, params, dt)
    for x, row in zip(xs, got, strict=True):
        Y = model.Y(x)
        M = bank.A0 - params.mu * Y @ Y.T @ bank.P
        np.testing.assert_allclose(row, 1.0 + dt * np.diag(M)[VEL_INDEX], rtol=1e-12)
    assert got.min() < -1.0  # speeds of 8 m/s-ish at this mu: some rows are past the stability limit


def test_a_transport_too_fast_for_the_euler_filters_stops_with_the_reason() -> None:
    """Past the filters' stability limit (factor below -1) the estimates blow up; the run stops
    with the factor named instead of feeding NaN to the QPs and the log."""
    from mj_transport.errors import RunDivergedError
    from mj_transport.loop import simulate

    far = {"plant.kind": "pointmass", "duration": 6.0, "obstacles": []}
    far |= {"transport.start": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "transport.goal": [[60.0, 0, 0], [60.0, 1.0, 0]]}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(RunDivergedError, match=r"1 \+ dt M = -\d+\.\d+ on drone \d's [xyz] velocity") as exc:
            simulate(load_scenario("paper", far))
    assert "lower control_dt" in str(exc.value) and str(exc.value).startswith("t = ")
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]  # numpy's overflow is not echoed
    # at half the step the same transport is inside the limit and arrives
    log = simulate(load_scenario("paper", {**far, "control_dt": 0.002, "duration": 3.0}))
    assert np.isfinite(log["theta_hat"]).all()


def test_a_bound_grown_past_the_width_of_s_stops_the_run_as_diverged() -> None:
    """At a control step of 0.5 s the Euler step of (10) expands the estimation error
    (dt lambda_max / c > 2): phi grows past its initial value, the width of S, while the
    estimates stay finite (theta error 5e68, the rod 45 m long after 5 s; before, the run ended
    normally). The run stops there, naming the bound; every paper step keeps phi <= phi(0)."""
    from mj_transport.errors import RunDivergedError
    from mj_transport.loop import simulate

    coarse = {"plant.kind": "pointmass", "control_dt": 0.5, "duration": 5.0}
    with pytest.raises(RunDivergedError, match=r"error bound phi = [\d.e+]+ grew past its initial value 4\.9"):
        simulate(load_scenario("paper", coarse))
    log = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 5.0}))
    assert log["phi"].max() <= log["phi"][0]
