"""The verified active set of controllers.active_set against OSQP and against its own certificate."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.active_set import solve_hard_qp
from controllers.qp import QpSettings
from controllers.safety_filter import ACTIVE_SET, CLOSED_FORM, AclfQp, SafetyFilterQp, unit_row, unit_rows

S = QpSettings()
U_MAX, PENALTY = 20.0, 1e2


def _box(j: int) -> np.ndarray:
    row = np.zeros(6)
    row[j % 6] = 1.0 if j < 6 else -1.0
    return row


def _random_filter(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    u_ref = rng.uniform(-25.0, 25.0, 6)
    d = rng.normal(size=3)
    rod_a = np.concatenate((d, -d))
    G, b = rng.normal(size=(n, 6)), rng.normal(scale=rng.choice([8.0, 40.0]), size=n)  # some beyond reach
    return u_ref, rod_a, float(rng.normal()), G, b


def test_a_verified_solution_is_the_kkt_point_of_the_hard_qp() -> None:
    """Every solution returned meets the optimality conditions written out: stationarity
    h (u - u_ref) + a_e lambda_e + sum_W c_i lambda_i = 0, the rows of W at equality, every other
    row (and the box) met, lambda_i >= 0, and the caps."""
    rng = np.random.default_rng(3)
    h, returned = 2.0, 0
    for _ in range(400):
        u_ref, rod_a, rod_b, G, b = _random_filter(rng, 3)
        a_e, b_e = unit_row(rod_a, rod_b)
        C, d = unit_rows(G, b)
        sol = solve_hard_qp(u_ref.tolist(), h, a_e.tolist(), b_e, C.tolist(), d.tolist(), PENALTY, U_MAX, [])
        if sol is None:
            continue
        returned += 1
        u = np.array(sol.u)
        rows = [C[w] if w < 3 else _box(w - 3) for w in sol.working_set]
        rhs = [d[w] if w < 3 else U_MAX for w in sol.working_set]
        held = sum((r * m for r, m in zip(rows, sol.multipliers, strict=True)), np.zeros(6))
        grad = h * (u - u_ref) + a_e * sol.eq_multiplier + held
        assert np.abs(grad).max() < 1e-9
        assert abs(a_e @ u - b_e) < 1e-9
        assert all(abs(r @ u - e) < 1e-9 for r, e in zip(rows, rhs, strict=True))
        assert np.all(C @ u <= d + 1e-12) and np.abs(u).max() <= U_MAX + 1e-12
        assert all(m >= 0.0 for m in sol.multipliers)
        assert abs(sol.eq_multiplier) <= PENALTY
        assert all(m <= PENALTY for w, m in zip(sol.working_set, sol.multipliers, strict=True) if w < 3)
    assert returned > 150


@pytest.mark.parametrize("n", [1, 4])
def test_safety_filter_active_set_matches_osqp_and_declines_where_a_slack_is_needed(n: int) -> None:
    """Random filter QPs: where the active set answers, OSQP (shortcuts off) finds the same input,
    zero slacks and the same multipliers; where OSQP needs a slack, the active set declined."""
    rng = np.random.default_rng(17 + n)
    seen = {ACTIVE_SET: 0, "osqp": 0}
    for _ in range(300):
        fast = SafetyFilterQp(n, 1.0, PENALTY, U_MAX, S)
        slow = SafetyFilterQp(n, 1.0, PENALTY, U_MAX, S, closed_form=False)
        u_ref, rod_a, rod_b, G, b = _random_filter(rng, n)
        f, s_ = fast.solve(u_ref, rod_a, rod_b, G, b), slow.solve(u_ref, rod_a, rod_b, G, b)
        assert s_.result.found
        if f.result.status == CLOSED_FORM:
            continue
        polished = slow.qp._solver.info.status_polish == 1  # else OSQP's answer is good to its tolerance only
        if f.result.status == ACTIVE_SET:
            seen[ACTIVE_SET] += 1
            assert np.allclose(f.u, s_.u, atol=1e-8 if polished else 1e-3)
            assert np.all(f.slack == 0.0) and np.all(s_.slack < 1e-5)
            # Multipliers: the rod row's net one (its two one-sided rows both hold at a zero
            # slack, so OSQP's split between them, and the rod slack's, is not unique), the box,
            # the ACBF rows and their slacks.
            fy, sy = f.result.duals, s_.result.duals
            assert fy[0] + fy[1] == pytest.approx(sy[0] + sy[1], abs=1e-3 * PENALTY)
            unique = np.r_[2 : 8 + n, 9 + n : 9 + 2 * n]
            assert np.allclose(fy[unique], sy[unique], atol=1e-3 * PENALTY)
            assert np.array_equal(f.result.x[6:], np.zeros(n + 1))
        else:
            seen["osqp"] += 1
            assert s_.slack.max() > 1e-7  # the hard QP had no solution with its multipliers in the caps
            assert np.allclose(f.u, s_.u, atol=1e-8 if polished else 1e-3)
    assert seen[ACTIVE_SET] > 30 and seen["osqp"] >= 5


def test_known_solution_from_a_wrong_starting_set() -> None:
    """min 1/2 ||u - u_ref||^2, u_ref = (5, 0, 0, 0, 0, 0), s.t. u1 + u4 = 0 (the rod row, unit),
    u1 <= 1: u = (1, 0, 0, -1, 0, 0), lambda_1 = 2 sqrt(2) ... written out: stationarity gives
    u1 - 5 + l_e / sqrt 2 + l = 0, u4 + l_e / sqrt 2 = 0 with u4 = -1, so l_e = sqrt 2, l = 3.
    Started from the box row u2 <= u_max (inactive), the set drops it and adds row 0."""
    a_e = np.array([1.0, 0, 0, 1.0, 0, 0]) / np.sqrt(2.0)
    C = np.array([[1.0, 0, 0, 0, 0, 0]])
    sol = solve_hard_qp([5.0, 0, 0, 0, 0, 0], 1.0, a_e.tolist(), 0.0, C.tolist(), [1.0], PENALTY, U_MAX, [1 + 1])
    assert sol is not None
    assert np.allclose(sol.u, [1.0, 0, 0, -1.0, 0, 0], atol=1e-14)
    assert sol.working_set == [0] and sol.multipliers == pytest.approx([3.0])
    assert sol.eq_multiplier == pytest.approx(np.sqrt(2.0))
    assert sol.iterations == 2  # one release, one addition


def test_declines_dependent_rows_a_needed_slack_and_non_finite_data() -> None:
    """Two copies of one row, a multiplier above the penalty, and a NaN: None each time."""
    a_e = (np.array([1.0, 0, 0, -1.0, 0, 0]) / np.sqrt(2.0)).tolist()
    C = [[0, 1.0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0]]
    u_ref = [0.0, 5.0, 0, 0, 0, 0]
    assert solve_hard_qp(u_ref, 1.0, a_e, 0.0, C, [1.0, 1.0], PENALTY, U_MAX, [0, 1]) is None
    far = solve_hard_qp([0.0, 500.0, 0, 0, 0, 0], 1.0, a_e, 0.0, C[:1], [1.0], PENALTY, 1e3, [])
    assert far is None  # u2 <= 1 from 500 needs a multiplier of 499 > 100
    assert solve_hard_qp([float("nan")] + [0.0] * 5, 1.0, a_e, 0.0, C[:1], [1.0], PENALTY, U_MAX, []) is None
    ok = solve_hard_qp(u_ref, 1.0, a_e, 0.0, C[:1], [1.0], PENALTY, U_MAX, [])
    assert ok is not None and ok.u[1] == pytest.approx(1.0) and ok.multipliers == pytest.approx([4.0])


def test_many_rows_checked_as_one_product_agree_with_the_scalar_check(monkeypatch: pytest.MonkeyPatch) -> None:
    """From VECTOR_MIN rows on, the rows outside the set are checked by a matrix product: the same
    working sets and inputs (to rounding) as the row-by-row check."""
    import controllers.active_set as active_set

    rng = np.random.default_rng(8)
    n, compared = 30, 0
    for _ in range(60):
        u_ref, rod_a, rod_b, G, b = _random_filter(rng, n)
        a_e, b_e = unit_row(rod_a, rod_b)
        C, d = unit_rows(G, b + 25.0)  # most rows far: a few active
        args = (u_ref.tolist(), 1.0, a_e.tolist(), b_e, C.tolist(), d.tolist(), PENALTY, U_MAX, [])
        vector = solve_hard_qp(*args)
        monkeypatch.setattr(active_set, "VECTOR_MIN", 10**6)
        scalar = solve_hard_qp(*args)
        monkeypatch.undo()
        assert (vector is None) == (scalar is None)
        if vector is not None and scalar is not None:
            compared += 1
            assert vector.working_set == scalar.working_set
            assert np.allclose(vector.u, scalar.u, atol=1e-12)
    assert compared > 20


def test_osqp_is_set_up_only_when_a_step_needs_it() -> None:
    """Steps the closed form and the active set answer leave OSQP unset; one that needs a slack sets it up."""
    qp = SafetyFilterQp(1, 1.0, PENALTY, U_MAX, S)
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0]])
    assert qp.solve(np.ones(6), rod_a, 0.0, G, np.array([10.0])).result.status == CLOSED_FORM
    assert qp.solve(np.zeros(6), rod_a, 0.0, G, np.array([-3.0])).result.status == ACTIVE_SET
    assert qp._qp is None
    relaxed = qp.solve(np.zeros(6), rod_a, 0.0, G, np.array([-300.0]))  # u1x >= 300: beyond the box
    assert qp._qp is not None and relaxed.result.found and relaxed.slack[1] > 1.0


def test_active_set_inputs_never_leave_the_box() -> None:
    """Box rows of the working set are set exactly: an active-set input meets |u| <= u_max in
    floating point, with no tolerance (rounding left some 1e-10 outside before)."""
    rng = np.random.default_rng(21)
    seen = 0
    for _ in range(400):
        qp = SafetyFilterQp(0, 1.0, PENALTY, 3.0, S)
        u_ref = rng.uniform(-10.0, 10.0, 6)
        rod_a = rng.uniform(-3.0, 3.0, 6)
        out = qp.solve(u_ref, rod_a, 0.0, np.zeros((0, 6)), np.zeros(0))
        if out.result.status == ACTIVE_SET:
            seen += 1
            assert np.abs(out.u).max() <= 3.0
    assert seen > 100


def test_non_finite_rows_give_the_fallback_not_nan() -> None:
    """An infinite CLF row: the closed form is not tried (inf * 0 made a NaN input), OSQP's path
    reports the data and the ACLF falls back to u = 0; the filter holds its last input."""
    with np.errstate(invalid="ignore"):  # inf * 0 on OSQP's path, which then refuses the data
        out = AclfQp(1.0, PENALTY, 3.0, S).solve(np.array([1.0, 0, np.inf, 0, 0, 0]), -1.0)
        filt = SafetyFilterQp(1, 1.0, PENALTY, U_MAX, S)
        held = filt.solve(np.ones(6), np.array([np.inf, 0, 0, -1.0, 0, 0]), 0.0, np.zeros((1, 6)), np.ones(1))
    assert not out.result.found and np.array_equal(out.u, np.zeros(6))
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    assert held.fallback and np.all(np.isfinite(held.u))
    assert filt.solve(np.ones(6), rod_a, 0.0, np.zeros((1, 6)), np.ones(1)).result.found


def test_the_cost_matrix_reaches_osqp_after_a_refused_first_call() -> None:
    """OSQP's first call refused for non-finite data did not take the cost matrix: the next solve
    still hands it over (before, OSQP went on with its placeholder, h = 1 instead of 0.1)."""
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    none = (np.zeros((0, 6)), np.zeros(0))
    for closed_form in (True, False):
        fresh = SafetyFilterQp(0, 0.1, 1.0, 3.0, S, closed_form=closed_form)
        hit = SafetyFilterQp(0, 0.1, 1.0, 3.0, S, closed_form=closed_form)
        assert hit.solve(np.zeros(6), rod_a, float("nan"), *none).fallback
        u_ref = np.array([10.0, 0, 0, 0, 0, 0])  # the rod row needs a slack at p = 1, h = 0.1
        np.testing.assert_allclose(
            hit.solve(u_ref, rod_a, 0.0, *none).u, fresh.solve(u_ref, rod_a, 0.0, *none).u, atol=1e-5
        )


def test_a_float32_weight_works_like_a_float() -> None:
    """Gains given as numpy scalars (np.float32) are taken as floats: the warm start after a closed
    form is built as for a float (a float32 scalar was handed to OSQP as the dual vector)."""
    G = np.array([[-1.0, 0, 0, 0, 0, 0]])
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    for _ in range(20):
        qp = SafetyFilterQp(1, np.float32(1.0), PENALTY, 3.0, S)  # type: ignore[arg-type]
        assert qp.solve(np.full(6, 0.1), rod_a, 0.0, G, np.array([10.0])).result.status == CLOSED_FORM
        out = qp.solve(np.zeros(6), rod_a, 0.0, G, np.array([-300.0]))  # beyond the box: OSQP
        assert out.result.found and not out.fallback
