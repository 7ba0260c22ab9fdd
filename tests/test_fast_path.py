"""The controller step's shortcuts against the plain computation they replace, on random states.

Every shortcut of the step (the bank's errors and filters from the structure of Omega^T on Python
floats, the ACBF rows (36) summed in the scalar loop, the CLF row and both QP closed forms on
Python floats, the deadlock rest test, the loop's preallocated log rows) has a plain reference
here: the math as written, dense matrices and numpy, slow. Each is compared with its shortcut on
random inputs, and the whole step built from the references with the step itself (issue 9,
acceptance 4)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import controllers.transport_controller as tc
from controllers import (
    AcbfParams,
    AclfParams,
    AclfQp,
    ControllerConfig,
    DeadlockMonitor,
    DeadlockParams,
    EstimationParams,
    IdentificationBank,
    ObstacleBarriers,
    QpSettings,
    QuadraticClf,
    SafetyFilterQp,
    TransportController,
    TransportModel,
    initial_estimates,
)
from controllers.acbf import VECTOR_MIN, BarrierRows
from controllers.identification import lyapunov
from controllers.model import VEL_INDEX
from controllers.qp import QpResult
from controllers.safety_filter import CLOSED_FORM, QpOutcome, unit_row, unit_rows
from mj_transport.loop import simulate
from mj_transport.scenario import Scenario, load_scenario


def _recorded(overrides: dict[str, Any]) -> tuple[Scenario, np.ndarray, ControllerConfig]:
    """``paper`` on the point mass with ``overrides``: its scenario, recorded states and controller config."""
    sc = load_scenario("paper", {"plant.kind": "pointmass", **overrides})
    return sc, np.asarray(simulate(sc)["x"]), sc.controller_config(sc.believed_masses(), 0.0)


def test_closed_form_shortcut_equals_the_clip_slack_and_dual_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """A closed-form or active-set safety-filter solution taken as is gives the step the clip,
    slack floor and dual test would: two controllers, one with the shortcut switched off, stay
    equal bit for bit on recorded states with random perturbations (both kinds of step occur)."""
    sc, xs, config = _recorded({"duration": 8.0})
    fast = TransportController(config, xs[0], sc.control_dt)
    plain = TransportController(config, xs[0], sc.control_dt)
    rng = np.random.default_rng(11)
    closed = exact = 0
    for k, x in enumerate(xs[:-1]):
        x = x + rng.normal(scale=0.02, size=12) * (k % 3 == 0)
        a = fast.step(x)
        monkeypatch.setattr(tc, "CLOSED_FORM", "never matches")
        monkeypatch.setattr(tc, "ACTIVE_SET", "never matches")
        b = plain.step(x)
        monkeypatch.undo()
        closed += a.acbf_active is fast._no_row_active  # the shortcut was taken
        exact += bool(a.acbf_active.any())  # a row held: the active set answered (paper needs no OSQP)
        for name in ("u", "u_ref", "acbf_slack", "acbf_active", "h", "h1", "eps", "J", "theta_hat"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at step {k}")
        assert (a.j_star, a.phi, a.aclf_slack, a.fallback) == (b.j_star, b.phi, b.aclf_slack, b.fallback)
    assert 0 < closed < len(xs) - 1 and exact > 0  # both shortcuts ran


# --- plain references: the math as written, full matrices, numpy throughout -------------------


class PlainBank:
    r"""Filters (3)-(4) and update law (10) in matrix form: :math:`M = A_0 - \mu YY^TP` from the
    model's :math:`Y(x)`, :math:`\Omega^T` a dense 12 x p matrix, forward Euler, no structure used."""

    def __init__(self, model: TransportModel, params: EstimationParams, x0: np.ndarray) -> None:
        self.model, self.params = model, params
        self.A0 = params.a0 * np.eye(12)
        self.P = lyapunov(self.A0, np.eye(12))
        self.restart(x0, initial_estimates(params))

    def restart(self, x: np.ndarray, theta_hat: np.ndarray) -> None:
        self.omega0 = np.array(x, dtype=float)
        self.omega_t = np.zeros((12, self.params.n_param))
        self.theta_hat = np.array(theta_hat, dtype=float)

    def errors(self, x: np.ndarray) -> np.ndarray:
        return np.stack([x - self.omega0 - self.omega_t @ th for th in self.theta_hat])

    def squared_errors(self, x: np.ndarray, x_list: list[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        e = self.errors(x)  # x_list (the step's x.tolist()) unused: numpy throughout
        return np.array([float(row @ row) for row in e]), e

    def gram_spectrum(self) -> tuple[float, float, float]:
        lam = np.linalg.eigvalsh(self.omega_t.T @ self.omega_t)
        return float(lam[0]), float(lam[-1]), float(np.sum(self.omega_t**2))

    def axis_entries(self) -> np.ndarray:
        q = self.params.n_param // 6
        return np.array([[self.omega_t[VEL_INDEX[i], i + 6 * c] for c in range(q)] for i in range(6)])

    def advance(
        self, x: np.ndarray, u: np.ndarray, dt: float, errors: np.ndarray, x_list: list[float] | None = None
    ) -> None:
        m = self.model
        Y = m.Y(x)
        M = self.A0 - self.params.mu * Y @ Y.T @ self.P
        c = 1.0 + self.params.rho * float(np.sum(self.omega_t**2))
        self.theta_hat = self.theta_hat + dt / c * np.stack([self.omega_t.T @ e for e in errors])
        self.omega0 = self.omega0 + dt * (M @ (self.omega0 - x) + m.f(x) + m.g(x) @ u)
        self.omega_t = self.omega_t + dt * (M @ self.omega_t + Y)


def plain_clf_constraint(clf: QuadraticClf, x: np.ndarray, theta: np.ndarray, phi: float) -> tuple[np.ndarray, float]:
    r"""Row (28) from :math:`\nabla V` and the model's f, g, Y: :math:`V = \sum_k z_k^T(P_c\otimes I_3)z_k`,
    :math:`z_k = [x_k - x_k^{goal}, v_k]`."""
    Q = np.kron(np.asarray(clf.params.clf_matrix), np.eye(3))
    z = [np.concatenate((x[0:3] - clf.goal[0], x[3:6])), np.concatenate((x[6:9] - clf.goal[1], x[9:12]))]
    V = sum(float(zk @ Q @ zk) for zk in z)
    grad = np.concatenate([2.0 * Q @ zk for zk in z])  # ordered as x = [x1, v1, x2, v2]
    m = clf.model
    LfV, LgV, LYV = float(grad @ m.f(x)), grad @ m.g(x), grad @ m.Y(x)
    return LgV, -clf.params.c3 * V - LfV - float(LYV @ theta) - float(np.linalg.norm(LYV)) * phi


def plain_aclf_solve(qp: AclfQp, a: np.ndarray, b: float) -> QpOutcome:
    """ACLF-QP: the closed form of the reduced problem with numpy's unit row, else OSQP."""
    a_unit, b_unit = unit_row(a, b)
    if b_unit >= 0.0 or -qp.h_weight * b_unit <= qp.slack_penalty:
        u = a_unit * min(b_unit, 0.0)
        if np.abs(u).max() <= qp.u_max:
            return QpOutcome(u, np.zeros(1), QpResult(True, np.append(u, 0.0), CLOSED_FORM, 0, 0.0, np.zeros(qp.m)))
    qp.closed_form = False
    try:
        return AclfQp.solve(qp, a, b)
    finally:
        qp.closed_form = True


def plain_safety_solve(
    qp: SafetyFilterQp, u_ref: np.ndarray, rod_a: np.ndarray | list[float], rod_b: float, G: np.ndarray, b: np.ndarray
) -> QpOutcome:
    """Safety filter: the projection on the unit rod row, checked against the unit ACBF rows, else OSQP."""
    rod_unit, rod_b_unit = unit_row(np.asarray(rod_a), rod_b)
    G_unit, b_unit = unit_rows(G, b)
    d0 = float(rod_unit @ u_ref) - rod_b_unit
    if qp.h_weight * abs(d0) <= qp.slack_penalty:
        u = u_ref - d0 * rod_unit
        if np.abs(u).max() <= qp.u_max and np.all(G_unit @ u <= b_unit):
            qp._held = u
            n = qp.n_obs
            return QpOutcome(
                u, np.zeros(n + 1), QpResult(True, np.concatenate((u, np.zeros(n + 1))), CLOSED_FORM, 0, 0.0)
            )
    qp.closed_form = False
    try:
        return SafetyFilterQp.solve(qp, u_ref, rod_a, rod_b, G, b)
    finally:
        qp.closed_form = True


def plain_controller(config: ControllerConfig, x0: np.ndarray, dt: float) -> TransportController:
    """The paper's controller with every shortcut replaced by its plain reference above."""
    ctl = TransportController(config, x0, dt)
    ctl.bank = PlainBank(ctl.model, config.settings.estimation, x0)  # type: ignore[assignment]
    barriers, clf, aclf_qp, safety_qp = ctl.barriers, ctl.clf, ctl.aclf_qp, ctl.safety_qp

    def constraints_at(
        x: np.ndarray, theta: np.ndarray, phi: float, *lists: list[float]
    ) -> tuple[BarrierRows, np.ndarray, np.ndarray]:
        rows = barriers.rows(x)  # the step's lists of x and theta unused: numpy throughout
        return (rows, *barriers.constraints(rows, theta, phi))

    barriers.constraints_at = constraints_at  # type: ignore[method-assign]
    clf.constraint_row = lambda x, theta, phi, *lists: plain_clf_constraint(clf, x, theta, phi)  # type: ignore[method-assign]
    aclf_qp.solve = lambda a, b: plain_aclf_solve(aclf_qp, a, b)  # type: ignore[method-assign]
    safety_qp.solve = lambda *args: plain_safety_solve(safety_qp, *args)  # type: ignore[method-assign]
    return ctl


STEP_COMPARED = ("u", "u_ref", "theta_hat", "J", "h", "h1", "eps", "acbf_slack", "acbf_active")

VARIANTS = {
    "paper": {},
    "force columns": {"controller.estimation.disturbance": True},
    "per-axis bound, rho": {"controller.estimation.bound": "per_axis", "controller.estimation.rho": 0.3},
    "combined QP": {"controller.structure": "combined"},
    "no safety filter, random init": {"controller.safety_filter": False, "controller.estimation.init": "random"},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_fast_step_equals_the_plain_reference_step(variant: str) -> None:
    """Issue 9, acceptance 4: the controller step (structured bank, fused rows, closed forms on Python
    floats) and the same step built from the plain references agree to 1e-9 on recorded states with
    random perturbations, field by field, both QP paths taken."""
    sc, xs, config = _recorded({"duration": 4.0, **VARIANTS[variant]})
    fast = TransportController(config, xs[0], sc.control_dt)
    plain = plain_controller(config, xs[0], sc.control_dt)
    rng = np.random.default_rng(3)
    osqp_steps = 0
    for k, x in enumerate(xs[:-1]):
        x = x + rng.normal(scale=0.05, size=12) * (k % 2 == 0)
        a, b = fast.step(x), plain.step(x)
        for name in STEP_COMPARED:
            np.testing.assert_allclose(
                getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=f"{name} at step {k}"
            )
        assert (a.j_star, a.switched, a.perturbed, a.fallback, a.aclf_found, a.acbf_found) == (
            b.j_star,
            b.switched,
            b.perturbed,
            b.fallback,
            b.aclf_found,
            b.acbf_found,
        )
        assert a.phi == pytest.approx(b.phi, rel=1e-9) and a.aclf_slack == pytest.approx(b.aclf_slack, abs=1e-9)
        osqp_steps += a.acbf_active is not fast._no_row_active
    assert osqp_steps > 0 or not config.settings.safety_filter  # the OSQP path ran too


@pytest.mark.parametrize(("disturbance", "rho"), [(False, 0.0), (True, 0.0), (False, 0.4), (True, 0.4)])
def test_structured_bank_equals_the_matrix_form(disturbance: bool, rho: float) -> None:
    """The bank's filters on Python floats and its (6, N) errors equal the dense matrix form of
    (3)-(5), (10) over random states and inputs (1e-12 relative): the structure of Omega^T is
    exact, not an approximation."""
    rng = np.random.default_rng(4)
    model = TransportModel((1.3, 0.8), disturbance)
    params = EstimationParams(models=17, disturbance=disturbance, rho=rho, init="random", mu=1.7, a0=-0.7)
    x0 = rng.normal(size=12)
    bank, plain = IdentificationBank(model, params, x0), PlainBank(model, params, x0)
    for _ in range(60):
        x, u = rng.normal(scale=2.0, size=12), rng.normal(scale=5.0, size=6)
        sq, ev = bank.squared_errors(x)
        sq_plain, e_plain = plain.squared_errors(x)
        np.testing.assert_allclose(sq, sq_plain, rtol=1e-12)
        np.testing.assert_allclose(ev, e_plain[:, VEL_INDEX].T, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bank.errors(x), e_plain, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bank.gram_spectrum(), plain.gram_spectrum(), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(bank.axis_entries(), plain.axis_entries(), rtol=1e-12)
        bank.advance(x, u, 0.01, ev)
        plain.advance(x, u, 0.01, e_plain)
        np.testing.assert_allclose(bank.theta_hat, plain.theta_hat, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bank.omega0, plain.omega0, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bank.omega_t, plain.omega_t, rtol=1e-12, atol=1e-12)
    assert np.abs(bank.omega_t).max() > 0.01  # the filters moved


@pytest.mark.parametrize(("n_obstacles", "disturbance"), [(4, False), (4, True), (VECTOR_MIN + 5, False)])
def test_fused_acbf_rows_equal_rows_then_constraints(n_obstacles: int, disturbance: bool) -> None:
    """``constraints_at`` (b of (36) summed in the scalar loop) equals ``constraints(rows(x))``."""
    rng = np.random.default_rng(5)
    model = TransportModel((1.3, 0.8), disturbance)
    barriers = ObstacleBarriers(
        model, AcbfParams(), rng.normal(scale=3.0, size=(n_obstacles, 3)), rng.uniform(0.2, 1.0, n_obstacles)
    )
    for _ in range(50):
        x, theta, phi = rng.normal(scale=2.0, size=12), rng.normal(size=model.n_param), rng.uniform(0.0, 3.0)
        rows, G, b = barriers.constraints_at(x, theta, phi)
        ref = barriers.rows(x)
        G_ref, b_ref = barriers.constraints(ref, theta, phi)
        for name in ("eps", "h", "h1", "Lf", "Lg", "LY"):
            np.testing.assert_allclose(getattr(rows, name), getattr(ref, name), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(G, G_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b, b_ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("disturbance", [False, True])
def test_clf_row_equals_the_gradient_form(disturbance: bool) -> None:
    """Row (28) on Python floats equals :math:`\\nabla V` times the model's f, g and Y."""
    rng = np.random.default_rng(6)
    model = TransportModel((1.3, 0.8), disturbance)
    clf = QuadraticClf(model, AclfParams(c3=1.3, clf_matrix=((2.0, 0.4), (0.4, 0.7))), rng.normal(size=(2, 3)))
    for _ in range(50):
        x, theta, phi = rng.normal(scale=2.0, size=12), rng.normal(size=model.n_param), rng.uniform(0.0, 3.0)
        a, b = clf.constraint(x, theta, phi)
        a_ref, b_ref = plain_clf_constraint(clf, x, theta, phi)
        np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-12)
        assert b == pytest.approx(b_ref, rel=1e-12, abs=1e-12)


def test_qp_closed_forms_equal_the_numpy_forms() -> None:
    """The closed forms on Python floats take the same branch and give the same input as the numpy
    unit rows and projections (random rows, both branches hit)."""
    rng = np.random.default_rng(7)
    settings = QpSettings()
    pairs = [(AclfQp(1.0, 100.0, 20.0, settings), AclfQp(1.0, 100.0, 20.0, settings))]
    safety = (SafetyFilterQp(3, 1.0, 100.0, 20.0, settings), SafetyFilterQp(3, 1.0, 100.0, 20.0, settings))
    closed = [0, 0]
    for _ in range(200):
        a, b = rng.normal(scale=3.0, size=6), float(rng.normal(scale=150.0))
        fast, plain = pairs[0][0].solve(a, b), plain_aclf_solve(pairs[0][1], a, b)
        assert (fast.result.status == CLOSED_FORM) == (plain.result.status == CLOSED_FORM)
        closed[0] += fast.result.status == CLOSED_FORM
        np.testing.assert_allclose(fast.u, plain.u, rtol=1e-9, atol=1e-9)
        u_ref, rod_a, rod_b = rng.normal(scale=8.0, size=6), rng.normal(size=6), float(rng.normal(scale=5.0))
        G, bh = rng.normal(size=(3, 6)), rng.normal(scale=20.0, size=3) + 10.0
        fs, ps = safety[0].solve(u_ref, rod_a, rod_b, G, bh), plain_safety_solve(safety[1], u_ref, rod_a, rod_b, G, bh)
        assert (fs.result.status == CLOSED_FORM) == (ps.result.status == CLOSED_FORM)
        closed[1] += fs.result.status == CLOSED_FORM
        np.testing.assert_allclose(fs.u, ps.u, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fs.slack, ps.slack, atol=1e-9)
    assert 0 < closed[0] < 200 and 0 < closed[1] < 200


def test_deadlock_rest_check_equals_the_vector_form() -> None:
    """The at-rest / off-goal test on Python floats marks the same steps as the vector norms."""
    rng = np.random.default_rng(8)
    params = DeadlockParams(window=1e3)  # never declared: each step's test is seen alone
    goal = rng.normal(size=(2, 3))
    monitor = DeadlockMonitor(params, goal, 0.01)
    marked = 0
    for _ in range(400):
        x = np.concatenate([goal[0], np.zeros(3), goal[1], np.zeros(3)]) + rng.normal(scale=0.08, size=12)
        x[[3, 4, 5, 9, 10, 11]] *= rng.choice([0.1, 1.0])
        slow = max(np.linalg.norm(x[3:6]), np.linalg.norm(x[9:12])) < params.speed_tol
        far = max(np.linalg.norm(x[0:3] - goal[0]), np.linalg.norm(x[6:9] - goal[1])) > params.goal_tol
        monitor.perturbation(x, True)
        assert monitor.stalled == (slow and far)
        marked += monitor.stalled
    assert 0 < marked < 400


def test_rod_axial_load_equals_the_vector_form() -> None:
    """:func:`rod_axial_load` on Python floats equals the projections written with numpy."""
    from mj_transport.plants.mujoco_plant import rod_axial_load

    rng = np.random.default_rng(9)
    for _ in range(50):
        state, f1, f2, act = rng.normal(size=12), rng.normal(size=3), rng.normal(size=3), rng.normal(size=6)
        axis = state[6:9] - state[0:3]
        axis /= np.linalg.norm(axis)
        expected = np.array([axis @ (f1 - act[0:3]), -axis @ (f2 - act[3:6])])
        np.testing.assert_allclose(rod_axial_load(state, f1, f2, act), expected, rtol=1e-12, atol=1e-12)


def test_rod_axial_loads_equal_the_per_step_form_bit_for_bit() -> None:
    """:func:`rod_axial_loads` (the run's loads in one pass) equals :func:`rod_axial_load` row by row."""
    from mj_transport.plants.mujoco_plant import rod_axial_load, rod_axial_loads

    rng = np.random.default_rng(11)
    states, f_int, f_act = rng.normal(size=(500, 12)), rng.normal(size=(500, 2, 3)) * 30, rng.normal(size=(500, 6)) * 30
    rows = [rod_axial_load(x, f[0], f[1], a) for x, f, a in zip(states, f_int, f_act, strict=True)]
    np.testing.assert_array_equal(rod_axial_loads(states, f_int, f_act), np.array(rows))


def test_loop_series_rows_equal_the_stacked_values() -> None:
    """The loop's preallocated signal rows hold exactly the values handed in (views copied at once)."""
    from mj_transport.loop import _Series

    rng = np.random.default_rng(10)
    series = _Series(5)
    buffer = np.zeros(3)
    series.add("qpos", buffer, per_state=True)
    seen_qpos, seen_n = [buffer.copy()], []
    for _ in range(5):
        buffer[:] = rng.normal(size=3)  # the plant reuses its buffer
        n = np.asarray(float(rng.integers(3)))
        series.add("qpos", buffer)
        series.add("n", n)
        seen_qpos.append(buffer.copy())
        seen_n.append(n)
    out = series.arrays()
    np.testing.assert_array_equal(out["qpos"], np.stack(seen_qpos))
    np.testing.assert_array_equal(out["n"], np.stack(seen_n))
    assert out["n"].dtype == np.float64 and out["qpos"].shape == (6, 3)


def test_the_step_record_holds_each_value_in_its_field() -> None:
    """The step builds its ControlStep positionally (a keyword call costs about 1 us): each field
    holds its own value, checked against the controller's parts (an order slip would swap some)."""
    sc, xs, config = _recorded({"duration": 2.0, "controller.switching.reseed": True})
    ctl = TransportController(config, xs[0], sc.control_dt)
    n, N = ctl.barriers.count, config.settings.estimation.models
    for x in xs[:-1]:
        phi = ctl.bound.phi
        s = ctl.step(x)
        rows = ctl.barriers.rows(x)
        for name in ("h", "h1", "eps"):
            np.testing.assert_array_equal(getattr(s, name), getattr(rows, name), err_msg=name)
        assert s.phi == phi and s.j_star == ctl.switch.current + 1
        np.testing.assert_array_equal(s.theta_hat, s.theta_models[s.j_star - 1])
        assert s.J.shape == (N,) and s.theta_models.shape == (N, 6)
        assert s.u.shape == s.u_ref.shape == (6,) and np.abs(s.u).max() <= config.settings.u_max
        assert s.acbf_slack.shape == (n + 1,) and s.acbf_active.shape == (n,) and s.acbf_active.dtype == bool
        assert s.aclf_found is True and s.acbf_found is True and s.fallback is False
        assert type(s.switched) is bool and s.perturbed is ctl.deadlock.active and s.stalled is ctl.deadlock.stalled
        assert type(s.restarted) is bool and s.escaping is False and isinstance(s.aclf_slack, float)
        assert min(s.bank_us, s.rows_us, s.advance_us, s.aclf_us, s.acbf_us) > 0.0
        assert type(s.setup_us) is float and s.setup_us >= 0.0  # OSQP's set-up, apart (0 without OSQP)
