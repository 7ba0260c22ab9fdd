"""Each QP row against its own definition along the model, and the robust terms shown to be needed.

The Lie-derivative tests check the parts; these check the assembly. For a row and any input u,
the row's residual must equal the quantity the paper constrains, measured by finite differences
of the model trajectory (24) under the worst parameter the row allows:

* ACLF (28): :math:`a^Tu - b = \\dot V(\\theta_w) + c_3V`, :math:`\\theta_w = \\hat\\theta +
  \\varphi L_YV^T/\\|L_YV\\|` (the θ in the ball that raises V fastest);
* ACBF (36): :math:`b - Gu = \\dot h_1(\\theta_w) + \\alpha h_1`, :math:`\\theta_w = \\hat\\theta -
  \\varphi L_Yh_1^T/\\|L_Yh_1\\|` (the θ that lowers h1 fastest);
* rod (exact): :math:`a^Tu - b = \\ddot c + k_d\\dot c + k_pc` with :math:`\\hat\\theta = \\theta`.

A wrong sign anywhere in a row (of :math:`L_Y\\hat\\theta`, of the robust term, of
:math:`\\alpha h_1`) breaks these identities.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from controllers import (
    AcbfParams,
    AclfParams,
    AclfQp,
    ObstacleBarriers,
    QpSettings,
    QuadraticClf,
    RodConstraint,
    RodParams,
    SafetyFilterQp,
    TransportModel,
    clf_rate_margin,
)
from controllers.safety_filter import SLACK_TOL

MODEL = TransportModel((1.3, 0.8))
GOAL = np.array([[3.1, 4.2, 3.7], [4.05, 3.9, 4.4]])  # all entries distinct
CENTERS = np.array([[0.0, 0.0, 0.0], [-0.5, 1.5, 2.5], [2.0, -1.0, 0.5]])
RADII = np.array([1.0, 0.8, 0.6])
U_MAX = 20.0


def random_state(rng: np.random.Generator, length: float = 1.3) -> np.ndarray:
    """A random state with the drones ``length`` apart (not 1: q = ||x12||^2 = 1 hides q factors)."""
    x = rng.normal(scale=2.0, size=12)
    direction = rng.normal(size=3)
    x[6:9] = x[0:3] - length * direction / np.linalg.norm(direction)
    return x


def rk4(x: np.ndarray, theta: np.ndarray, u: np.ndarray, tau: float) -> np.ndarray:
    """The model trajectory (24) from x over tau (negative: backwards) with u held."""

    def f(z: np.ndarray) -> np.ndarray:
        return MODEL.xdot(z, theta, u)

    k1 = f(x)
    k2 = f(x + 0.5 * tau * k1)
    k3 = f(x + 0.5 * tau * k2)
    k4 = f(x + tau * k3)
    return x + tau / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def rate(fun: Callable[[np.ndarray], float], x: np.ndarray, theta: np.ndarray, u: np.ndarray) -> float:
    """d/dt fun(x(t)) at t = 0 along the model trajectory, by central differences."""
    tau = 1e-5
    return (fun(rk4(x, theta, u, tau)) - fun(rk4(x, theta, u, -tau))) / (2 * tau)


# --- ACLF row (28) ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("phi", [0.0, 0.7])
def test_aclf_row_is_vdot_plus_c3_v_under_the_worst_theta(seed: int, phi: float) -> None:
    rng = np.random.default_rng(seed)
    params = AclfParams(c3=1.3)
    clf = QuadraticClf(MODEL, params, GOAL)
    x, theta_hat = random_state(rng), rng.uniform(0, 2, 6)
    a, b = clf.constraint(x, theta_hat, phi)
    LYV = clf.rows(x).LYV
    theta_w = theta_hat + phi * LYV / np.linalg.norm(LYV)
    for _ in range(3):
        u = rng.normal(scale=5.0, size=6)
        vdot = rate(clf.value, x, theta_w, u)
        assert a @ u - b == pytest.approx(vdot + params.c3 * clf.value(x), rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_clf_row_written_out_equals_the_loop_bit_for_bit(seed: int) -> None:
    """The drag-only CLF row (28) written out axis by axis (the step's path) against the same sums
    over :meth:`QuadraticClf.rows` in axis order: equal bits, signed zeros included (a state with
    zero errors and speeds on some axes gives -0.0 terms)."""
    rng = np.random.default_rng(500 + seed)
    clf = QuadraticClf(MODEL, AclfParams(c3=0.7, clf_matrix=((1.2, 0.3), (0.3, 0.9))), GOAL)
    for k in range(200):
        x = random_state(rng) * 10.0 ** rng.uniform(-6, 3)
        if k % 2:  # an axis at its goal and at rest: its terms are signed zeros
            i = int(rng.integers(6))
            x[3 * (i // 3) * 2 + i % 3] = GOAL.reshape(6)[i]
            x[3 * (i // 3) * 2 + 3 + i % 3] = -0.0
        theta, phi = rng.uniform(-1, 2, 6), float(rng.uniform(0, 2))
        a, b = clf.constraint(x, theta, phi)
        r = clf.rows(x)
        ly_theta = ly_sq = 0.0
        for c, t in zip(r.LYV.tolist(), theta.tolist(), strict=True):
            ly_theta += c * t
            ly_sq += c * c
        expected = -clf.params.c3 * r.V - r.LfV - ly_theta - math.sqrt(ly_sq) * phi
        assert a.tobytes() == r.LgV.tobytes()
        assert math.copysign(1.0, b) == math.copysign(1.0, expected) and b == expected


def test_clf_value_is_the_quadratic_form_of_the_goal_errors() -> None:
    """V = sum_k [e_k; v_k]^T (P_c kron I_3) [e_k; v_k], e_k = x_k - goal_k, written out independently."""
    rng = np.random.default_rng(12)
    params = AclfParams(clf_matrix=((1.7, 0.4), (0.4, 0.6)))
    clf = QuadraticClf(MODEL, params, GOAL)
    Pc = np.kron(np.asarray(params.clf_matrix), np.eye(3))
    for _ in range(5):
        x = random_state(rng)
        V = 0.0
        for k, base in enumerate((0, 6)):
            z = np.concatenate((x[base : base + 3] - GOAL[k], x[base + 3 : base + 6]))
            V += z @ Pc @ z
        assert clf.value(x) == pytest.approx(V, rel=1e-12)


def test_aclf_robust_term_is_needed() -> None:
    """The ACLF-QP's input decreases V at rate c3 for every theta in the ball only with ||L_YV|| phi."""
    rng = np.random.default_rng(3)
    params = AclfParams()
    clf = QuadraticClf(MODEL, params, GOAL)
    x = np.zeros(12)
    x[0:3], x[6:9] = GOAL[0] - [2.0, 1.0, 0.5], GOAL[1] - [2.0, 1.0, 0.5]
    x[3:6] = x[9:12] = [-1.0, -0.5, 0.8]  # moving away from the goal: the row binds
    theta_hat, phi = np.full(6, 1.0), 0.8
    LYV = clf.rows(x).LYV
    theta_w = theta_hat + phi * LYV / np.linalg.norm(LYV)
    V = clf.value(x)
    worst = {}
    for label, p in (("robust", phi), ("nominal", 0.0)):
        qp = AclfQp(1.0, params.slack_penalty, U_MAX, QpSettings())
        out = qp.solve(*clf.constraint(x, theta_hat, p))
        assert out.result.found and out.slack[0] < SLACK_TOL and np.abs(out.u).max() < U_MAX
        worst[label] = rate(clf.value, x, theta_w, out.u) + params.c3 * V
        # every theta in the ball does no worse than theta_w
        for _ in range(20):
            d = rng.normal(size=6)
            theta = theta_hat + phi * rng.uniform() * d / np.linalg.norm(d)
            assert rate(clf.value, x, theta, out.u) + params.c3 * V <= worst[label] + 1e-6
    assert worst["robust"] <= 1e-6  # (18) holds for every theta the bound allows
    assert worst["nominal"] == pytest.approx(np.linalg.norm(LYV) * phi, rel=1e-4)  # violated
    assert worst["nominal"] > 0.1


# --- ACBF rows (36) -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("phi", [0.0, 0.7])
def test_acbf_rows_are_h1dot_plus_alpha_h1_under_the_worst_theta(seed: int, phi: float) -> None:
    rng = np.random.default_rng(50 + seed)
    params = AcbfParams(alpha=4.0, gamma=1.5, include_eps_rate=True)  # h1 then differentiable as is
    barriers = ObstacleBarriers(MODEL, params, CENTERS, RADII)
    x, theta_hat = random_state(rng), rng.uniform(0, 2, 6)
    rows = barriers.rows(x)
    G, b = barriers.constraints(rows, theta_hat, phi)
    for i in range(len(RADII)):
        LY = rows.LY[i]
        theta_w = theta_hat - phi * LY / np.linalg.norm(LY)
        for _ in range(3):
            u = rng.normal(scale=5.0, size=6)
            h1dot = rate(lambda z, i=i: float(barriers.rows(z).h1[i]), x, theta_w, u)
            assert b[i] - G[i] @ u == pytest.approx(h1dot + params.alpha * rows.h1[i], rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_acbf_rows_with_the_eps_rate_where_the_closest_point_is_inside_the_rod(seed: int) -> None:
    """eps* strictly between 0 and 1 (the obstacle beside the rod): the d(eps*)/dt term is exercised."""
    rng = np.random.default_rng(70 + seed)
    params = AcbfParams(alpha=3.0, gamma=0.7, include_eps_rate=True)
    x, theta_hat, phi = random_state(rng), rng.uniform(0, 2, 6), 0.4
    x12 = x[0:3] - x[6:9]
    side = np.cross(x12, rng.normal(size=3))
    center = x[6:9] + rng.uniform(0.2, 0.8) * x12 + 2.5 * side / np.linalg.norm(side)
    barriers = ObstacleBarriers(MODEL, params, center[None, :], np.array([1.0]))
    rows = barriers.rows(x)
    assert 0.0 < rows.eps[0] < 1.0
    G, b = barriers.constraints(rows, theta_hat, phi)
    LY = rows.LY[0]
    theta_w = theta_hat - phi * LY / np.linalg.norm(LY)
    for _ in range(3):
        u = rng.normal(scale=5.0, size=6)
        h1dot = rate(lambda z: float(barriers.rows(z).h1[0]), x, theta_w, u)
        assert b[0] - G[0] @ u == pytest.approx(h1dot + params.alpha * rows.h1[0], rel=1e-6, abs=1e-6)


def test_acbf_rows_with_frozen_eps_hold_along_the_model_where_eps_is_clamped() -> None:
    """The paper's frozen eps* (the default): exact wherever eps* sits at an end of the rod."""
    rng = np.random.default_rng(9)
    params = AcbfParams()
    barriers = ObstacleBarriers(MODEL, params, CENTERS, RADII)
    checked = 0
    for _ in range(30):
        x, theta = random_state(rng), rng.uniform(0, 2, 6)
        rows = barriers.rows(x)
        G, b = barriers.constraints(rows, theta, 0.0)
        u = rng.normal(scale=5.0, size=6)
        for i in np.nonzero((rows.eps == 0.0) | (rows.eps == 1.0))[0]:
            h1dot = rate(lambda z, i=i: float(barriers.rows(z).h1[i]), x, theta, u)
            assert b[i] - G[i] @ u == pytest.approx(h1dot + params.alpha * rows.h1[i], rel=1e-6, abs=1e-6)
            checked += 1
    assert checked > 20


@pytest.mark.parametrize("seed", range(4))
def test_fused_acbf_rows_on_python_floats_are_36_written_out(seed: int) -> None:
    r"""``constraints_at`` on the Python path (no kernels, fewer than VECTOR_MIN obstacles, no force
    columns: b of (36) summed in the scalar loop) against (36) written out and along the model.

    b = L_f h1 + L_Y h1 theta_hat - ||L_Y h1|| phi + alpha h1 with ||L_Y h1|| the Euclidean norm
    (phi > 0, and ||L_Y h1|| far from 1, so the robust term's sign and its square root both show),
    and b - G u = h1dot(theta_w) + alpha h1 under the worst theta of the ball.
    """
    rng = np.random.default_rng(90 + seed)
    params = AcbfParams(alpha=4.0, gamma=1.5, include_eps_rate=True)
    barriers = ObstacleBarriers(MODEL, params, CENTERS, RADII)  # kernels=None: the Python loop
    x, theta_hat, phi = random_state(rng), rng.uniform(0, 2, 6), 0.9
    rows, G, b = barriers.constraints_at(x, theta_hat, phi)
    for i in range(len(RADII)):
        LY = rows.LY[i]
        norm = math.sqrt(sum(c * c for c in LY))
        assert abs(norm - 1.0) > 0.05 and norm * phi > 0.05  # the robust term is large and not its square
        assert b[i] == pytest.approx(rows.Lf[i] + LY @ theta_hat - norm * phi + params.alpha * rows.h1[i], rel=1e-12)
        np.testing.assert_array_equal(G[i], -rows.Lg[i])
        theta_w = theta_hat - phi * LY / norm
        for _ in range(2):
            u = rng.normal(scale=5.0, size=6)
            h1dot = rate(lambda z, i=i: float(barriers.rows(z).h1[i]), x, theta_w, u)
            assert b[i] - G[i] @ u == pytest.approx(h1dot + params.alpha * rows.h1[i], rel=1e-6, abs=1e-6)


def approach_state() -> np.ndarray:
    """The rod 0.4 m from the (inflated) unit sphere at the origin, flying at it at 2 m/s."""
    x = np.zeros(12)
    x[0:3], x[6:9] = [-1.4, -0.5, 0.0], [-1.4, 0.5, 0.0]
    x[3:6] = x[9:12] = [2.0, 0.3, 0.0]
    return x


def test_acbf_robust_term_is_needed() -> None:
    """Without ||L_Y h1|| phi the filter's input breaks (33) under the worst theta the bound allows.

    theta_hat overestimates the drag (the plant's is lower): the filter counts on drag that is not
    there to brake. With the robust term it brakes enough for every theta within phi of theta_hat.
    """
    rng = np.random.default_rng(4)
    params = AcbfParams(include_eps_rate=True)  # eps* = 0.5 moves here: the exact h1 rate
    centers, radii = np.zeros((1, 3)), np.array([1.0])
    barriers = ObstacleBarriers(MODEL, params, centers, radii)
    rod = RodConstraint(MODEL, RodParams(), 1.0, 0.01)
    x = approach_state()
    theta_hat, phi = np.full(6, 1.5), 1.2
    rows = barriers.rows(x)
    LY = rows.LY[0]
    theta_w = theta_hat - phi * LY / np.linalg.norm(LY)
    u_ref = np.array([5.0, 0.0, 0.0, 5.0, 0.0, 0.0])  # straight at the sphere

    def h1(z: np.ndarray) -> float:
        return float(barriers.rows(z).h1[0])

    worst = {}
    for label, p in (("robust", phi), ("nominal", 0.0)):
        qp = SafetyFilterQp(1, 1.0, params.slack_penalty, U_MAX, QpSettings())
        out = qp.solve(u_ref, *rod.row(x, theta_hat), *barriers.constraints(rows, theta_hat, p))
        assert out.result.found and np.all(out.slack < SLACK_TOL) and np.abs(out.u).max() < U_MAX
        assert out.result.duals[qp.obstacle_rows[0]] > 1e-7  # the ACBF row is active
        worst[label] = rate(h1, x, theta_w, out.u) + params.alpha * rows.h1[0]
        for _ in range(20):
            d = rng.normal(size=6)
            theta = theta_hat + phi * rng.uniform() * d / np.linalg.norm(d)
            assert rate(h1, x, theta, out.u) + params.alpha * rows.h1[0] >= worst[label] - 1e-6
    assert worst["robust"] >= -1e-5  # (33) holds for every theta the bound allows
    assert worst["nominal"] == pytest.approx(-np.linalg.norm(LY) * phi, rel=1e-3)  # violated
    assert worst["nominal"] < -0.5


# --- rod row ------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_exact_rod_row_is_the_baumgarte_condition_along_the_model(seed: int) -> None:
    rng = np.random.default_rng(80 + seed)
    params = RodParams(variant="exact", baumgarte_kp=30.0, baumgarte_kd=7.0)
    length = 1.3
    rod = RodConstraint(MODEL, params, length, 0.01)
    x, theta = random_state(rng), rng.uniform(0, 2, 6)
    x[6:9] += rng.normal(scale=0.05, size=3)  # not exactly one rod length

    def c(z: np.ndarray) -> float:
        d = z[0:3] - z[6:9]
        return 0.5 * (float(d @ d) - length**2)

    def cdot(z: np.ndarray) -> float:
        return float((z[0:3] - z[6:9]) @ (z[3:6] - z[9:12]))

    a, b = rod.row(x, theta)
    for _ in range(3):
        u = rng.normal(scale=5.0, size=6)
        assert rate(c, x, theta, u) == pytest.approx(cdot(x), rel=1e-7, abs=1e-7)
        cdd = rate(cdot, x, theta, u)
        expected = cdd + params.baumgarte_kd * cdot(x) + params.baumgarte_kp * c(x)
        assert a @ u - b == pytest.approx(expected, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("variant", ["literal", "velocity"])
def test_discrete_rod_rows_along_one_euler_step(variant: str) -> None:
    """``velocity``: a^T u - b = x12(k)^T v12(k+1) after one Euler step of the model; ``literal``:
    a^T u - b = dt x12^T (u1 - u2)."""
    rng = np.random.default_rng(5)
    dt = 0.01
    rod = RodConstraint(MODEL, RodParams(variant=variant), 1.0, dt)
    for _ in range(5):
        x, theta, u = random_state(rng), rng.uniform(0, 2, 6), rng.normal(scale=5.0, size=6)
        a, b = rod.row(x, theta)
        x12 = x[0:3] - x[6:9]
        nxt = x + dt * MODEL.xdot(x, theta, u)
        if variant == "velocity":
            expected = float(x12 @ (nxt[3:6] - nxt[9:12]))
        else:
            expected = dt * float(x12 @ (u[0:3] - u[3:6]))
        assert a @ u - b == pytest.approx(expected, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"variant": "stiff"}, "rod constraint must be one of"),
        ({"baumgarte_kp": -1.0}, "baumgarte_kp must be non-negative"),
        ({"baumgarte_kd": -1.0}, "baumgarte_kd must be non-negative"),
        ({"baumgarte_kp": -1.0, "baumgarte_kd": 5.0}, "baumgarte_kp must be non-negative"),
    ],
)
def test_rod_params_are_checked(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RodParams(**kwargs)


def test_rod_params_accept_zero_gains() -> None:
    RodParams(baumgarte_kp=0.0, baumgarte_kd=0.0)
    RodParams(baumgarte_kp=0.5, baumgarte_kd=0.5)


def test_clf_rate_margin_is_2_p12_over_p22_minus_c3() -> None:
    assert clf_rate_margin(AclfParams()) == pytest.approx(1.0)
    assert clf_rate_margin(AclfParams(c3=0.3, clf_matrix=((2.0, 0.6), (0.6, 0.8)))) == pytest.approx(1.2 / 0.8 - 0.3)


def test_drones_at_one_point_give_finite_rows_on_every_path() -> None:
    """x12 = 0 (a ControllerConfig built without a scenario, or a collapse mid-run): the closest
    point is the drones' point (eps = 0), every path gives the same finite rows, and the barrier
    is the distance from that point (before: ZeroDivisionError in the scalar loop and the
    kernel, NaN in the vectorised path)."""
    from controllers.acbf import AcbfParams, ObstacleBarriers
    from controllers.kernels import compiled
    from controllers.model import TransportModel

    model = TransportModel((1.5, 1.5))
    centers, radii = np.array([[2.0, 0.0, 0.0], [0.0, -3.0, 1.0]]), np.array([0.5, 1.0])
    x = np.zeros(12)
    x[0:3] = x[6:9] = (0.5, 0.2, -0.1)
    x[3:6], x[9:12] = (0.3, -0.2, 0.1), (0.1, 0.4, 0.0)
    theta, phi = np.full(6, 0.7), 1.5
    scalar = ObstacleBarriers(model, AcbfParams(), centers, radii)
    rows, G, b = scalar.constraints_at(x, theta, phi)
    vec = scalar.rows_vectorised(x)
    assert np.all(rows.eps == 0.0) and np.all(np.isfinite(G)) and np.all(np.isfinite(b))
    np.testing.assert_allclose(rows.h, np.linalg.norm(centers - x[0:3], axis=1) - radii, rtol=1e-15)
    np.testing.assert_allclose(vec.h, rows.h, rtol=1e-15)
    np.testing.assert_allclose(vec.Lf, rows.Lf, rtol=1e-12)
    pytest.importorskip("numba")
    fast = ObstacleBarriers(model, AcbfParams(), centers, radii, compiled())
    krows, kG, kb = fast.constraints_at(x, theta, phi)
    assert np.array_equal(krows.h, rows.h) and np.array_equal(kb, b) and np.array_equal(kG, G)
