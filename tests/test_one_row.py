"""The ACLF-QP's exact solution (controllers.one_row): its optimality conditions written out,
against OSQP at a tight tolerance, by hand, and in the controller's QP wrapper."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.one_row import solve_one_row
from controllers.qp import QpSettings
from controllers.safety_filter import CLOSED_FORM, DUAL_ROOT, AclfQp

TIGHT = QpSettings(eps_abs=1e-11, eps_rel=1e-11, max_iter=200_000)


def _problem(rng: np.random.Generator, unit: bool = False) -> tuple[list[float], float, float, float, float]:
    a = rng.normal(size=6)
    a /= np.linalg.norm(a) if unit or rng.uniform() < 0.8 else rng.uniform(1.0, 1e3)  # unit, or shorter (floored)
    if rng.uniform() < 0.3:
        a[rng.integers(6)] = 0.0
    b = -float(rng.uniform(0.0, 1.0) * 10 ** rng.uniform(-2, 3))
    h = float(rng.choice([0.2, 1.0, 3.0]))
    p = float(rng.choice([0.0, 0.5, 10.0, 1e3]))
    u_max = float(rng.choice([0.5, 2.0, 20.0]))
    return a.tolist(), b, h, p, u_max


def test_the_solution_meets_the_kkt_conditions_of_the_qp() -> None:
    """Primal feasibility, stationarity, sign and complementarity of every multiplier, exactly as
    the module docstring states them, on 2000 random problems (slack and box active or not)."""
    rng = np.random.default_rng(3)
    cases = {"slack": 0, "box": 0}
    for _ in range(2000):
        a, b, h, p, u_max = _problem(rng)
        sol = solve_one_row(a, b, h, p, u_max)
        u, d, lam, y = np.array(sol.u), sol.slack, sol.multiplier, np.array(sol.box_duals)
        an = np.array(a)
        scale = max(1.0, abs(b), lam)
        assert np.abs(u).max() <= u_max and d >= 0.0 and lam >= 0.0  # in the box, exactly
        residual = float(an @ u) - d - b
        assert residual <= 1e-12 * scale  # the CLF row (relaxed by the slack)
        assert lam * abs(residual) <= 1e-10 * scale * scale  # complementarity
        np.testing.assert_allclose(h * u + lam * an + y, 0.0, atol=1e-12 * scale)  # stationarity in u
        # In delta: d + p - lam + y_d = 0 with y_d <= 0 the bound's multiplier and y_d d = 0.
        assert lam - p - d <= 1e-12 * scale and (d == 0.0 or abs(lam - p - d) <= 1e-12 * scale)
        at_upper, at_lower = u == u_max, u == -u_max
        assert np.all(y[~(at_upper | at_lower)] == 0.0)
        assert np.all(y[at_upper] >= -1e-12 * scale) and np.all(y[at_lower] <= 1e-12 * scale)
        cases["slack"] += d > 0.0
        cases["box"] += bool((at_upper | at_lower).any())
    assert cases["slack"] > 300 and cases["box"] > 300


def test_agrees_with_osqp_at_a_tight_tolerance() -> None:
    """The wrapper's answer (closed form or dual root) against OSQP alone at 1e-11: inputs and
    slack to 1e-7, on problems where the slack, the box or both are active."""
    rng = np.random.default_rng(8)
    seen = {CLOSED_FORM: 0, DUAL_ROOT: 0}
    for _ in range(300):
        a, b, h, p, u_max = _problem(rng, unit=True)
        scale = float(rng.uniform(0.5, 50.0))  # the wrapper scales the row itself
        row, rhs = np.array(a) * scale, b * scale
        fast = AclfQp(h, p, u_max, QpSettings()).solve(row, rhs)
        ref = AclfQp(h, p, u_max, TIGHT, closed_form=False).solve(row, rhs)
        assert ref.result.found
        seen[fast.result.status] += 1
        np.testing.assert_allclose(fast.u, ref.u, atol=1e-7 * max(1.0, u_max))
        assert fast.slack[0] == pytest.approx(ref.slack[0], abs=1e-7 * max(1.0, abs(rhs)))
        if fast.result.status == DUAL_ROOT:  # the multipliers in OSQP's layout (unique: one row, LICQ)
            np.testing.assert_allclose(fast.result.duals, ref.result.duals, atol=1e-6 * max(1.0, abs(rhs)))
    assert seen[DUAL_ROOT] > 100 and seen[CLOSED_FORM] > 20


def test_a_hand_solved_problem() -> None:
    """a = (1, 1, 0, 0, 0, 0)/sqrt(2), b = -10, h = 1, p = 2, u_max = 3: both components saturate
    (u = -3, F = 6/sqrt(2) = 4.243 < 10), the slack takes the rest: delta = 10 - 4.243, lambda = p + delta."""
    s = 2.0**-0.5
    sol = solve_one_row([s, s, 0.0, 0.0, 0.0, 0.0], -10.0, 1.0, 2.0, 3.0)
    assert sol.u == [-3.0, -3.0, 0.0, 0.0, 0.0, 0.0]
    assert sol.slack == pytest.approx(10.0 - 6.0 * s, rel=1e-15)
    assert sol.multiplier == pytest.approx(2.0 + 10.0 - 6.0 * s, rel=1e-15)
    assert sol.box_duals[0] == pytest.approx(3.0 - sol.multiplier * s, rel=1e-15) and sol.box_duals[0] < 0.0
    # No box needed, no slack: the projection u = b a (lambda = -h b = 0.5 < p).
    half = solve_one_row([1.0, 0, 0, 0, 0, 0], -0.5, 1.0, 2.0, 3.0)
    assert half.u[0] == pytest.approx(-0.5) and half.slack == 0.0 and half.multiplier == pytest.approx(0.5)
    # b >= 0: u = 0, no multiplier.
    assert solve_one_row([1.0, 0, 0, 0, 0, 0], 0.0, 1.0, 2.0, 3.0).segments == 0


def test_the_aclf_qp_never_calls_osqp_for_finite_data() -> None:
    """Steps the closed form leaves (box or slack active) are solved exactly: OSQP stays unset,
    and every answer is found (OSQP could stall at its iteration limit there)."""
    rng = np.random.default_rng(13)
    qp = AclfQp(1.0, 10.0, 2.0, QpSettings())
    for _ in range(500):
        out = qp.solve(rng.normal(size=6) * 10 ** rng.uniform(-12, 3), -float(10 ** rng.uniform(-3, 3)))
        assert out.result.found and out.result.status in (CLOSED_FORM, DUAL_ROOT)
    assert qp._qp is None


def test_a_huge_penalty_and_a_short_row_keep_the_answer_finite_and_the_slack_exact() -> None:
    """Found by review: with p = 1e16 the slack was lam - p, which cancelled to 0 (the row
    violated by 0.84); a row shorter than the floor scaled b = -1e300 to -inf and gave NaN inputs
    reported as solved. Now the slack is solved for directly, and non-finite scaled data go to
    OSQP's path, which refuses them (u = 0, not found)."""
    for p in (100.0, 1e16, 1e300):
        sol = solve_one_row([0.0] * 6, -0.84, 1.0, p, 2.0)
        assert sol.slack == pytest.approx(0.84, rel=1e-15) and sol.u == [0.0] * 6
    out = AclfQp(1.0, 100.0, 2.0, QpSettings()).solve(np.array([1e-12, 0, 0, 0, 0, 0]), -1e300)
    assert np.all(np.isfinite(out.u)) and np.isfinite(out.slack).all()
    assert not out.result.found and np.array_equal(out.u, np.zeros(6))
