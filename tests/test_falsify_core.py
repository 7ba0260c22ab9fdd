"""The falsification pieces on synthetic problems whose failure sets and probabilities are known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from mj_transport.falsify import (
    CrossEntropySearch,
    Dim,
    Move,
    ProductProposal,
    Space,
    estimate_failure,
    failure_map,
    make_method,
    monte_carlo,
    run_search,
    shrink,
)
from mj_transport.falsify.estimate import mc_from_counts, zero_failure_bound

SPACE = Space(
    (
        Dim("a", "uniform"),
        Dim("b", "uniform"),
        Dim("c", "uniform"),
        Dim("d", "uniform"),
        Dim("z", "normal"),
        Dim("k", "choice", 3),
    )
)
BALL = np.array([0.3, 0.7, 0.6, 0.2])


def ball_score(U: np.ndarray) -> list[float]:
    """Fails inside a ball of radius 0.12 in the first four coordinates: p = pi^2/2 0.12^4 = 1.02e-3."""
    return [float(np.linalg.norm(u[:4] - BALL) - 0.12) for u in U]


def tail_score(U: np.ndarray) -> list[float]:
    """Fails when z > 3, a > 0.9 and k = 2: p = (1 - Phi(3)) * 0.1 / 3 = 4.50e-5."""
    z = special.ndtri(U[:, 4])
    k = np.minimum((U[:, 5] * 3).astype(int), 2)
    return [float(max(3.0 - z[i], 0.9 - U[i, 0], -0.1 if k[i] == 2 else 0.5)) for i in range(len(U))]


TAIL_P = float(special.ndtr(-3.0) * 0.1 / 3.0)


def test_likelihood_ratios_of_a_fitted_proposal_average_to_one() -> None:
    """E_q[p/q] = 1 holds only if sample() and log_density() describe the same q.

    The parameters keep p/q of finite variance (Beta a, b < 2; sigma^2 > 1/2); a sharper q is
    checked by its normalisation, E_p[q] = 1.
    """
    rng = np.random.default_rng(0)
    probs = [np.empty(0)] * 5 + [np.array([0.7, 0.2, 0.1])]
    q = ProductProposal(
        SPACE, np.array([1.8, 0.6, 1.5, 1.0, 1.0, 0.0]), np.array([0.6, 1.5, 1.5, 1.0, 1.5, 1.0]), probs
    )
    U = q.sample(rng, 1_000_000)  # standard error of the mean about 0.005
    w = np.exp(-q.log_density(U))
    assert abs(w.mean() - 1.0) < 0.02
    sharp = ProductProposal(
        SPACE, np.array([3.0, 0.6, 1.0, 8.0, 1.0, 0.0]), np.array([0.5, 0.6, 1.0, 2.0, 0.3, 1.0]), probs
    )
    assert abs(np.exp(sharp.log_density(rng.random((400_000, SPACE.d)))).mean() - 1.0) < 0.03
    assert np.allclose(ProductProposal.nominal(SPACE).log_density(U[:100]), 0.0)


def test_the_fit_recovers_known_parameters() -> None:
    rng = np.random.default_rng(1)
    n = 20_000
    U = np.column_stack(
        [
            rng.beta(2.0, 5.0, n),
            rng.beta(0.5, 0.5, n),
            rng.random(n),
            rng.random(n),
            special.ndtr(rng.normal(1.5, 0.4, n)),
            (rng.choice(3, n, p=[0.1, 0.3, 0.6]) + rng.random(n)) / 3,
        ]
    )
    q = ProductProposal.nominal(SPACE).fit(U)
    assert q.first[0] == pytest.approx(2.0, rel=0.05) and q.second[0] == pytest.approx(5.0, rel=0.05)
    assert q.first[1] == pytest.approx(0.5, rel=0.05) and q.second[1] == pytest.approx(0.5, rel=0.05)
    assert q.first[4] == pytest.approx(1.5, abs=0.02) and np.sqrt(q.second[4]) == pytest.approx(0.4, rel=0.03)
    assert np.allclose(q.probs[5], [0.1, 0.3, 0.6], atol=0.01)


@pytest.mark.parametrize("method", ["cem", "cmaes", "tpe"])
def test_each_method_finds_the_failure_ball_within_its_budget(method: str) -> None:
    firsts = [
        run_search(make_method(method, SPACE, seed, 10), ball_score, 200, 10, SPACE.d).first_failure
        for seed in range(3)
    ]
    assert all(f is not None and f <= 200 for f in firsts), firsts
    # Random sampling needs 1/p = 977 evaluations on average (median 677); three searches of
    # 200 all finding it, with a median under 100, is what the search buys.
    assert np.median(firsts) < 100, firsts


def test_random_search_needs_about_one_over_p() -> None:
    firsts = [
        run_search(make_method("random", SPACE, s, 500), ball_score, 10_000, 500, SPACE.d).first_failure
        for s in range(20)
    ]
    assert all(f is not None for f in firsts)
    assert 550 < np.mean(firsts) < 1700  # geometric with p = 1.02e-3: mean 977, its std over 20 about 220


@pytest.mark.parametrize("method", ["cem", "cmaes", "tpe", "random"])
def test_the_same_seed_gives_the_same_search(method: str) -> None:
    a = run_search(make_method(method, SPACE, 7, 10), ball_score, 40, 10, SPACE.d)
    b = run_search(make_method(method, SPACE, 7, 10), ball_score, 40, 10, SPACE.d)
    c = run_search(make_method(method, SPACE, 8, 10), ball_score, 40, 10, SPACE.d)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.scores, b.scores)
    assert not np.array_equal(a.points, c.points)


def test_invalid_points_cost_nothing_and_are_asked_again() -> None:
    def half_invalid(U: np.ndarray) -> list[float | None]:
        return [None if u[2] < 0.5 else float(u[0]) for u in U]

    tr = run_search(CrossEntropySearch(SPACE, 0), half_invalid, 50, 10, SPACE.d)
    assert len(tr.scores) == 50 and tr.invalid > 3
    assert np.all(tr.points[:, 2] >= 0.5)


def test_the_importance_sampling_estimate_brackets_the_truth() -> None:
    estimates = [estimate_failure(SPACE, tail_score, seed=s, n_level=200, n_final=1000) for s in range(10)]
    covered = sum(e.lo <= TAIL_P <= e.hi for e in estimates)
    assert covered >= 7, [(e.lo, e.hi) for e in estimates]
    assert np.mean([e.p for e in estimates]) == pytest.approx(TAIL_P, rel=0.25)
    e = estimates[0]
    assert e.reached and e.failures > 50 and e.ess_failures > 10
    # Plain Monte Carlo of the same cost sees nothing: it can only bound p by about 3/n.
    mc = monte_carlo(SPACE, tail_score, e.cost, seed=0)
    assert mc.failures <= 1 and mc.hi > 10 * TAIL_P


def test_without_likelihood_ratios_the_estimate_would_be_far_off() -> None:
    """The failure rate of the proposal's own draws is orders of magnitude above p."""
    e = estimate_failure(SPACE, tail_score, seed=0, n_level=200, n_final=1000)
    assert e.failures / e.n > 100 * TAIL_P
    assert e.p < 3 * TAIL_P


def test_zero_failure_bound() -> None:
    assert zero_failure_bound(100) == pytest.approx(0.0295, abs=1e-4)
    mc = mc_from_counts(0, 1000)
    assert mc.p == 0.0 and mc.hi == pytest.approx(1 - 0.05**0.001) and mc.zero_failure_bound == mc.hi


def test_shrinking_keeps_the_run_failing_and_reaches_the_boundary() -> None:
    """Fails when x0 > 0.5 and x1 > 0.2 with obstacle 1 present; nominal is all zeros."""
    calls = []

    def fails(p: tuple[np.ndarray, frozenset[int]]) -> bool:
        x, dropped = p
        calls.append(p)
        return bool(x[0] > 0.5 and x[1] > 0.2 and 1 not in dropped)

    def pull(i: int) -> Move[tuple[np.ndarray, frozenset[int]]]:
        def apply(p: tuple[np.ndarray, frozenset[int]], t: float) -> tuple[np.ndarray, frozenset[int]]:
            x = p[0].copy()
            x[i] *= 1.0 - t
            return x, p[1]

        return Move(f"pull x{i}", apply)

    def drop(j: int) -> Move[tuple[np.ndarray, frozenset[int]]]:
        return Move(f"drop {j}", lambda p, t: (p[0], p[1] | {j}), binary=True)

    start = (np.array([0.9, 0.9, 0.9]), frozenset[int]())
    r = shrink(start, [drop(0), drop(1), pull(2), pull(0), pull(1)], fails, steps=6)
    x, dropped = r.point
    assert fails(r.point)
    assert dropped == {0} and x[2] == 0.0
    assert 0.5 < x[0] < 0.52 and 0.2 < x[1] < 0.22
    assert r.evaluations == len(calls) - 1


def test_the_map_marks_a_known_boundary() -> None:
    """Fails when a + b > 1: the failure rate is 1 above the anti-diagonal and 0 below."""
    m = failure_map(lambda U: [float(1.0 - U[i, 0] - U[i, 1]) for i in range(len(U))], SPACE.d, 0, 1, 10, 10, 3)
    total = m.ua[None, :] + m.ub[:, None]
    assert np.all(m.fail_rate[total > 1.0 + 1e-9] == 1.0) and np.all(m.fail_rate[total < 1.0 - 1e-9] == 0.0)
    assert np.allclose(m.min_score, 1.0 - m.ua[None, :] - m.ub[:, None])


def test_an_estimate_without_failures_bounds_p_instead_of_a_zero_width_interval() -> None:
    """No failure in the final stage: the weighted variance is 0, so the interval comes from the
    zero-failure bound over the mixture divided by the defensive share (W <= 1 / defensive)."""

    def never(U: np.ndarray) -> list[float]:
        return [1.0 + float(u[0]) for u in U]

    e = estimate_failure(SPACE, never, seed=0, n_level=50, n_final=200, defensive=0.1)
    assert e.failures == 0 and e.p == 0.0 and e.lo == 0.0
    assert e.hi == pytest.approx((1.0 - 0.05 ** (1.0 / 200)) / 0.1)
