"""Lie derivatives of V and h1 against finite differences along the vector field (24)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import AcbfParams, AclfParams, ObstacleBarriers, QuadraticClf, TransportModel
from controllers.acbf import VECTOR_MIN

MODEL = TransportModel((1.3, 0.8))
GOAL = np.array([[3.0, 4.0, 4.0], [4.0, 4.0, 4.0]])
CENTERS = np.array([[0.0, 0.0, 0.0], [-0.5, 1.5, 2.5], [2.0, -1.0, 0.5]])
RADII = np.array([1.0, 0.8, 0.6])


def random_state(rng: np.random.Generator) -> np.ndarray:
    """A random state with the drones a random distance in [0.6, 1.8] m apart.

    Not 1 m: q = ||x12||^2 = 1 would hide every misplaced factor of q (the eps-rate term
    divides by q^2).
    """
    x = rng.normal(scale=2.0, size=12)
    direction = rng.normal(size=3)
    x[6:9] = x[0:3] - rng.uniform(0.6, 1.8) * direction / np.linalg.norm(direction)
    return x


def directional(fun, x: np.ndarray, xdot: np.ndarray, tau: float = 1e-6) -> float:
    return (fun(x + tau * xdot) - fun(x - tau * xdot)) / (2 * tau)


@pytest.mark.parametrize("seed", range(8))
def test_clf_lie_derivatives_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    clf = QuadraticClf(MODEL, AclfParams(), GOAL)
    x, theta, u = random_state(rng), rng.uniform(0, 2, 6), rng.normal(size=6)
    rows = clf.rows(x)
    xdot = MODEL.xdot(x, theta, u)
    fd = directional(clf.value, x, xdot)
    assert pytest.approx(clf.value(x)) == rows.V
    assert rows.LfV + rows.LYV @ theta + rows.LgV @ u == pytest.approx(fd, rel=1e-6, abs=1e-6)
    # Each part separately: L_f V along f, L_g V columns along g, L_Y V along Y.
    assert rows.LfV == pytest.approx(directional(clf.value, x, MODEL.f(x)), rel=1e-6, abs=1e-6)
    for i in range(6):
        assert rows.LgV[i] == pytest.approx(directional(clf.value, x, MODEL.g(x)[:, i]), rel=1e-6, abs=1e-6)
        assert rows.LYV[i] == pytest.approx(directional(clf.value, x, MODEL.Y(x)[:, i]), rel=1e-6, abs=1e-6)


def test_clf_bounds_and_condition_18() -> None:
    params = AclfParams()
    Pc = np.asarray(params.clf_matrix)
    c1, c2 = np.linalg.eigvalsh(Pc)
    clf = QuadraticClf(MODEL, params, GOAL)
    rng = np.random.default_rng(0)
    for _ in range(50):
        x = random_state(rng)
        err = np.concatenate((x[0:3] - GOAL[0], x[3:6], x[6:9] - GOAL[1], x[9:12]))
        assert c1 * err @ err - 1e-9 <= clf.value(x) <= c2 * err @ err + 1e-9  # (17)
    # (18) where L_g V = 0: v = -(p12/p22) e gives Vdot = -2 (p12/p22) V <= -c3 V.
    (_, p12), (_, p22) = params.clf_matrix
    x = np.zeros(12)
    x[0:3], x[6:9] = GOAL[0] + [1.0, -2.0, 0.5], GOAL[1] + [1.0, -2.0, 0.5]
    x[3:6] = -(p12 / p22) * (x[0:3] - GOAL[0])
    x[9:12] = -(p12 / p22) * (x[6:9] - GOAL[1])
    rows = clf.rows(x)
    assert np.allclose(rows.LgV, 0.0) and np.allclose(rows.LYV, 0.0)
    assert rows.LfV == pytest.approx(-2 * p12 / p22 * rows.V)
    assert rows.LfV <= -params.c3 * rows.V


def h_of(barriers: ObstacleBarriers, x: np.ndarray) -> np.ndarray:
    return barriers.rows(x).h


@pytest.mark.parametrize("seed", range(10))
def test_hdot_is_n_dot_v_eps(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    barriers = ObstacleBarriers(MODEL, AcbfParams(), CENTERS, RADII)
    x, theta, u = random_state(rng), rng.uniform(0, 2, 6), rng.normal(size=6)
    rows = barriers.rows(x)
    xdot = MODEL.xdot(x, theta, u)
    for i in range(len(RADII)):
        fd = directional(lambda z, i=i: h_of(barriers, z)[i], x, xdot)
        assert rows.h1[i] - barriers.params.gamma * rows.h[i] == pytest.approx(fd, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("seed", range(10))
def test_h1_lie_derivatives_with_eps_rate_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    barriers = ObstacleBarriers(MODEL, AcbfParams(include_eps_rate=True), CENTERS, RADII)
    x, theta, u = random_state(rng), rng.uniform(0, 2, 6), rng.normal(size=6)
    rows = barriers.rows(x)
    xdot = MODEL.xdot(x, theta, u)
    for i in range(len(RADII)):
        fd = directional(lambda z, i=i: barriers.rows(z).h1[i], x, xdot)
        model_rate = rows.Lf[i] + rows.LY[i] @ theta + rows.Lg[i] @ u
        assert model_rate == pytest.approx(fd, rel=1e-5, abs=1e-5)


def test_h1_with_frozen_eps_matches_derivative_at_fixed_eps() -> None:
    """Without the eps-rate term, the rows are the derivative of h1 with eps* held fixed."""
    rng = np.random.default_rng(7)
    params = AcbfParams(include_eps_rate=False)
    barriers = ObstacleBarriers(MODEL, params, CENTERS, RADII)
    checked_interior = 0
    for _ in range(20):
        x, theta, u = random_state(rng), rng.uniform(0, 2, 6), rng.normal(size=6)
        rows = barriers.rows(x)
        xdot = MODEL.xdot(x, theta, u)
        for i in range(len(RADII)):
            eps = rows.eps[i]

            def h1_fixed(z: np.ndarray, eps: float = eps, i: int = i) -> float:
                p = eps * z[0:3] + (1 - eps) * z[6:9]
                v = eps * z[3:6] + (1 - eps) * z[9:12]
                d = p - CENTERS[i]
                return float(d @ v / np.linalg.norm(d) + params.gamma * (np.linalg.norm(d) - RADII[i]))

            fd = directional(h1_fixed, x, xdot)
            assert rows.Lf[i] + rows.LY[i] @ theta + rows.Lg[i] @ u == pytest.approx(fd, rel=1e-5, abs=1e-5)
            checked_interior += int(0 < eps < 1)
    assert checked_interior > 5  # the interior case, where eps* moves, was exercised


def h1_by_hand(x: np.ndarray, centers: np.ndarray, radii: np.ndarray, gamma: float) -> np.ndarray:
    """h1 = hdot + gamma h of (30)-(32) from the definitions, per obstacle, shape (n,).

    eps* = clip((o - x2)^T x12 / ||x12||^2, 0, 1), x_eps = eps* x1 + (1 - eps*) x2, d = x_eps - o,
    h = ||d|| - r and hdot = d^T v_eps / ||d|| (eps* minimises ||x_eps - o||).
    """
    x1, v1, x2, v2 = x[0:3], x[3:6], x[6:9], x[9:12]
    eps = np.clip((centers - x2) @ (x1 - x2) / np.sum((x1 - x2) ** 2), 0.0, 1.0)[:, None]
    d = eps * x1 + (1 - eps) * x2 - centers
    v = eps * v1 + (1 - eps) * v2
    dist = np.linalg.norm(d, axis=1)
    return np.sum(d * v, axis=1) / dist + gamma * (dist - radii)


@pytest.mark.parametrize("seed", range(4))
def test_vectorised_h1_lie_derivatives_match_finite_differences_of_h1_by_hand(seed: int) -> None:
    """The array path (VECTOR_MIN obstacles and more) with the eps-rate term: h1 is (32) by hand and
    L_f h1, each column of L_g h1 and of L_Y h1 are its derivatives along f, the columns of g and Y.

    The drones are 0.6 to 1.8 m apart and most obstacles sit beside the rod (eps* inside (0, 1),
    where the eps-rate term, with P_n x12 in it, is non-zero).
    """
    rng = np.random.default_rng(500 + seed)
    n = VECTOR_MIN + 4
    x = random_state(rng)
    x12 = x[0:3] - x[6:9]
    side = rng.normal(size=(n, 3))
    side -= (side @ x12)[:, None] * x12 / (x12 @ x12)  # perpendicular to the rod: eps* is the drawn fraction
    centers = (
        x[6:9]
        + rng.uniform(-0.2, 1.2, (n, 1)) * x12
        + rng.uniform(1.2, 3.0, (n, 1)) * side / np.linalg.norm(side, axis=1, keepdims=True)
    )
    radii = rng.uniform(0.3, 1.0, n)
    params = AcbfParams(gamma=1.3, include_eps_rate=True)
    barriers = ObstacleBarriers(MODEL, params, centers, radii)
    rows = barriers.rows(x)
    assert barriers.count >= VECTOR_MIN  # rows() takes the array path
    interior = (rows.eps > 0.0) & (rows.eps < 1.0)
    assert interior.sum() >= n // 2 and (~interior).sum() >= 1

    def h1(z: np.ndarray) -> np.ndarray:
        return h1_by_hand(z, centers, radii, params.gamma)

    np.testing.assert_allclose(rows.h1, h1(x), rtol=1e-12, atol=1e-12)
    tol = {"rtol": 1e-6, "atol": 1e-6}
    np.testing.assert_allclose(rows.Lf, directional(h1, x, MODEL.f(x)), **tol)
    g, Y = MODEL.g(x), MODEL.Y(x)
    for i in range(6):
        np.testing.assert_allclose(rows.Lg[:, i], directional(h1, x, g[:, i]), **tol)
        np.testing.assert_allclose(rows.LY[:, i], directional(h1, x, Y[:, i]), **tol)


def test_closest_point_is_the_minimiser() -> None:
    rng = np.random.default_rng(3)
    barriers = ObstacleBarriers(MODEL, AcbfParams(), CENTERS, RADII)
    grid = np.linspace(0, 1, 2001)
    for _ in range(20):
        x = random_state(rng)
        rows = barriers.rows(x)
        pts = grid[:, None] * x[0:3] + (1 - grid[:, None]) * x[6:9]
        for i in range(len(RADII)):
            brute = np.linalg.norm(pts - CENTERS[i], axis=1).min() - RADII[i]
            assert rows.h[i] == pytest.approx(brute, abs=1e-6)
            assert rows.h[i] <= brute + 1e-12


@pytest.mark.parametrize("include_eps_rate", [False, True])
def test_vectorised_barrier_rows_equal_the_scalar_ones(include_eps_rate: bool) -> None:
    """The array path over many obstacles and the per-obstacle scalar path agree on random states."""
    rng = np.random.default_rng(7)
    model = TransportModel((1.0, 1.3))
    centers, radii = rng.normal(size=(37, 3)) * 3.0, rng.random(37) + 0.2
    barriers = ObstacleBarriers(model, AcbfParams(include_eps_rate=include_eps_rate), centers, radii)
    theta = rng.random(6) * 2.0
    for _ in range(200):
        x = rng.normal(size=12) * np.r_[np.full(3, 3.0), np.ones(3), np.full(3, 3.0), np.ones(3)]
        a, b = barriers.rows_scalar(x), barriers.rows_vectorised(x)
        for name in ("eps", "h", "h1", "Lf", "Lg", "LY"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-12)
        Ga, ba = barriers.constraints(a, theta, 0.7)
        Gb, bb = barriers.constraints(b, theta, 0.7)
        np.testing.assert_allclose(Gb, Ga, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bb, ba, rtol=1e-12, atol=1e-12)
    assert barriers.count >= VECTOR_MIN  # so rows() takes the array path for this many obstacles
