"""The QP module, the ACLF-QP, the safety filter and the rod rows."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import (
    AclfQp,
    QpProblem,
    QpResult,
    QpSettings,
    RodConstraint,
    RodParams,
    SafetyFilterQp,
    TransportModel,
)
from controllers.safety_filter import SLACK_TOL, unit_row, unit_rows

S = QpSettings()


def test_qp_known_solution_projection_on_a_halfspace() -> None:
    # min 1/2 |z - z0|^2  s.t.  a^T z <= b  ->  z0 - max(0, a^T z0 - b) a / |a|^2
    n = 3
    qp = QpProblem(np.eye(n, dtype=bool), np.ones((1, n), dtype=bool), S)
    z0 = np.array([1.0, 2.0, 3.0])
    a = np.array([[1.0, 1.0, 1.0]]) * 1e-3  # tiny row: scaling must not change the answer
    b = np.array([3.0e-3])
    res = qp.solve(-z0, a, np.array([-np.inf]), b, np.zeros(n), P=np.eye(n))
    expected = z0 - (a[0] @ z0 - b[0]) * a[0] / (a[0] @ a[0])
    assert res.found and res.status == "solved"
    assert np.allclose(res.x, expected, atol=1e-5)
    assert res.duals[0] > 0  # the row is active


def test_warm_start_from_a_given_point_replaces_osqp_own_iterate() -> None:
    """Solved from its own optimum (primal and dual), a QP stops at the first termination check;
    from the iterate another QP left, it takes longer. The same answer either way."""
    rng = np.random.default_rng(2)
    n, m = 6, 8
    mask = np.ones((m, n), dtype=bool)
    A1, A2 = rng.normal(size=(m, n)), rng.normal(size=(m, n))
    q1, q2 = rng.normal(size=n), rng.normal(size=n) * 5.0
    lo, hi = -np.ones(m), np.ones(m)
    qp = QpProblem(np.eye(n, dtype=bool), mask, QpSettings(polishing=False))
    first = qp.solve(q1, A1, lo, hi, np.zeros(n), P=np.eye(n))
    qp.solve(q2, A2, lo, hi, np.zeros(n))  # OSQP's iterate is now this other QP's
    stale = qp.solve(q1, A1, lo, hi, np.zeros(n))
    qp.solve(q2, A2, lo, hi, np.zeros(n))
    warm = qp.solve(q1, A1, lo, hi, np.zeros(n), warm=(first.x, first.duals))
    assert first.found and stale.found and warm.found
    assert warm.iterations <= S.check_termination < stale.iterations
    assert np.allclose(warm.x, first.x, atol=1e-5) and np.allclose(stale.x, first.x, atol=1e-5)


def test_qp_failure_returns_fallback_not_nan() -> None:
    qp = QpProblem(np.eye(2, dtype=bool), np.eye(2, dtype=bool), QpSettings(max_iter=1, check_termination=1))
    res = qp.solve(
        np.array([1.0, -1.0]), np.eye(2), np.array([3.0, 3.0]), np.array([4.0, 4.0]), np.array([7.0, 7.0]), P=np.eye(2)
    )
    assert not res.found
    assert np.array_equal(res.x, [7.0, 7.0])


def test_unit_rows_divide_by_input_norm() -> None:
    a, b = unit_rows(np.array([[3.0, 4.0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 2.0]]), np.array([10.0, 1.0]))
    assert np.allclose(a, [[0.6, 0.8, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1.0]]) and np.allclose(b, [2.0, 0.5])
    a1, b1 = unit_row(np.array([3.0, 4.0, 0, 0, 0, 0]), 10.0)
    assert np.allclose(a1, a[0]) and b1 == 2.0


def test_aclf_qp_minimum_norm_solution_and_box() -> None:
    qp = AclfQp(1.0, 1e2, 20.0, S)
    a = np.array([1.0, -2.0, 0.5, 0.0, 1.0, 3.0])
    out = qp.solve(a, -4.0)
    assert np.allclose(out.u, a * (-4.0) / (a @ a), atol=1e-5)  # min |u| on a^T u <= b
    assert out.slack[0] < SLACK_TOL
    # Needs more than the box allows: the slack takes the rest, the box holds.
    out = qp.solve(np.array([1.0, 0, 0, 0, 0, 0]), -50.0)
    assert out.result.found
    assert np.max(np.abs(out.u)) <= 20.0 + 1e-4
    assert out.u[0] == pytest.approx(-20.0, abs=1e-4)
    assert out.slack[0] == pytest.approx(30.0, abs=1e-3)


def test_safety_filter_keeps_u_ref_when_feasible_and_meets_rows() -> None:
    qp = SafetyFilterQp(2, 1.0, 1e2, 20.0, S)
    u_ref = np.array([1.0, 2.0, -1.0, 1.0, 2.0, -1.0])
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0], [0, 0, 0, 0, -1.0, 0]])
    out = qp.solve(u_ref, rod_a, 0.0, G, np.array([10.0, 10.0]))
    assert np.allclose(out.u, u_ref, atol=1e-5)
    # Active: -u1x <= -3 (u1x >= 3); rod row u1x - u2x = 0 drags u2x along.
    out = qp.solve(u_ref, rod_a, 0.0, G, np.array([-3.0, 10.0]))
    assert out.u[0] == pytest.approx(3.0, abs=1e-4)
    assert out.u[0] - out.u[3] == pytest.approx(0.0, abs=1e-5)  # equality residual
    assert np.all(out.slack < SLACK_TOL)


def test_safety_filter_infeasible_takes_the_slack_policy() -> None:
    qp = SafetyFilterQp(2, 1.0, 1e2, 20.0, S)
    u_ref = np.zeros(6)
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    # u1x >= 30 is outside the box; u1x <= -5 contradicts it as well.
    G = np.array([[-1.0, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0]])
    out = qp.solve(u_ref, rod_a, 0.0, G, np.array([-30.0, -5.0]))
    assert out.result.found
    assert np.all(np.isfinite(out.u))
    assert np.max(np.abs(out.u)) <= 20.0 + 1e-4
    assert np.max(out.slack[1:]) > 1.0  # relaxed, and so counted


@pytest.mark.parametrize("variant", ["literal", "velocity", "exact"])
def test_rod_rows(variant: str) -> None:
    model = TransportModel((1.0, 1.0))
    dt = 0.01
    rod = RodConstraint(model, RodParams(variant=variant), 1.0, dt)
    rng = np.random.default_rng(0)
    x = rng.normal(size=12)
    x[6:9] = x[0:3] - np.array([1.05, 0.0, 0.0])  # slightly stretched
    theta = rng.uniform(0, 2, 6)
    a, b = rod.row(x, theta)
    # Any u on the row: pick the minimum-norm one.
    u = a * b / (a @ a)
    xd = model.xdot(x, theta, u)
    x12, v12 = x[0:3] - x[6:9], x[3:6] - x[9:12]
    a12 = xd[3:6] - xd[9:12]
    if variant == "literal":
        assert x12 @ (u[0:3] - u[3:6]) == pytest.approx(0.0, abs=1e-12)
    elif variant == "velocity":
        assert x12 @ (v12 + dt * a12) == pytest.approx(0.0, abs=1e-9)  # x12(k)^T v12(k+1) = 0
    else:
        c = 0.5 * (x12 @ x12 - 1.0)
        cdd = v12 @ v12 + x12 @ a12
        assert cdd == pytest.approx(-rod.params.baumgarte_kd * (x12 @ v12) - rod.params.baumgarte_kp * c, abs=1e-9)


def test_closed_form_matches_osqp_on_random_instances() -> None:
    """The reduced-problem shortcut returns what OSQP returns, and declines when it must."""
    rng = np.random.default_rng(11)
    used = {"aclf": 0, "filter": 0}
    declined = 0
    for _ in range(300):
        fast_aclf, slow_aclf = AclfQp(1.0, 1e2, 20.0, S), AclfQp(1.0, 1e2, 20.0, S, closed_form=False)
        a, b = rng.normal(size=6) * rng.uniform(0.01, 3.0), rng.normal(scale=20.0)
        fa, sa = fast_aclf.solve(a, b), slow_aclf.solve(a, b)
        used["aclf"] += fa.result.status == "solved (closed form)"
        assert np.allclose(fa.u, sa.u, atol=1e-4), (a, b)
        fast, slow = SafetyFilterQp(3, 1.0, 1e2, 20.0, S), SafetyFilterQp(3, 1.0, 1e2, 20.0, S, closed_form=False)
        u_ref = rng.uniform(-15, 15, 6)
        rod_a = np.concatenate((d := rng.normal(size=3), -d))
        G, bh = rng.normal(size=(3, 6)), rng.normal(scale=10.0, size=3)
        rod_b = rng.normal()
        f, s_ = fast.solve(u_ref, rod_a, rod_b, G, bh), slow.solve(u_ref, rod_a, rod_b, G, bh)
        closed = f.result.status == "solved (closed form)"
        used["filter"] += closed
        declined += not closed
        assert np.allclose(f.u, s_.u, atol=1e-4)
        assert np.allclose(f.slack, np.maximum(s_.slack, 0.0), atol=1e-4)
    assert used["aclf"] > 50 and used["filter"] > 20 and declined > 20  # both paths exercised


def test_closed_forms_leave_a_row_shorter_than_the_floor_to_osqp() -> None:
    """Below ROW_FLOOR the scaled row is not a unit one, so the projection would miss it: the
    shortcuts decline and OSQP's answer meets the row (the filter's rod row alike)."""
    from controllers.qp import ROW_FLOOR

    for norm in (1e-10, 5e-10):
        a = np.zeros(6)
        a[0] = norm
        fast, slow = AclfQp(1.0, 1e2, 20.0, S), AclfQp(1.0, 1e2, 20.0, S, closed_form=False)
        f, s_ = fast.solve(a, -norm), slow.solve(a, -norm)  # needs u1 <= -1
        assert f.result.status != "solved (closed form)"
        assert f.u[0] == pytest.approx(-1.0, abs=1e-4) and np.allclose(f.u, s_.u, atol=1e-6)
        assert norm < ROW_FLOOR
    filt = SafetyFilterQp(0, 1.0, 1e2, 20.0, S)
    rod = np.zeros(6)
    rod[0] = 1e-10
    out = filt.solve(np.ones(6), rod, -1e-10, np.zeros((0, 6)), np.zeros(0))  # needs u1 <= -1
    assert out.result.status != "solved (closed form)" and out.u[0] == pytest.approx(-1.0, abs=1e-4)


# --- the safety filter's fallback -----------------------------------------------------------------


def test_safety_filter_fallback_holds_the_last_input_of_any_path() -> None:
    """A forced OSQP failure (one iteration) returns the last input returned, here a closed-form one."""
    qp = SafetyFilterQp(1, 1.0, 1e2, 20.0, QpSettings(max_iter=1))
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0]])
    u_ref = np.array([1.0, 2.0, -1.0, 3.0, 2.0, -1.0])
    first = qp.solve(u_ref, rod_a, 0.0, G, np.array([10.0]))  # row inactive: closed form
    assert first.result.status == "solved (closed form)" and not first.fallback
    # u1x >= 300 lies beyond the box: only a slack meets it, so the active set declines, OSQP is
    # needed and, at one iteration, fails.
    second = qp.solve(np.zeros(6), rod_a, 0.0, G, np.array([-300.0]))
    assert not second.result.found and second.fallback
    assert np.array_equal(second.u, first.u)
    assert np.all(second.slack == 0.0) and np.all(np.isfinite(second.u))
    # It keeps holding that input, not a stale OSQP solution or zero.
    third = qp.solve(-u_ref, rod_a, 0.0, G, np.array([-300.0]))
    assert third.fallback and np.array_equal(third.u, first.u)


def test_safety_filter_fallback_is_clipped_to_the_box(monkeypatch: pytest.MonkeyPatch) -> None:
    """The held input of an OSQP solve is clipped to the box (OSQP meets it only to its tolerance;
    the shortcuts, which meet it exactly, are off)."""
    qp = SafetyFilterQp(1, 1.0, 1e2, 20.0, S, closed_form=False)
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0]])
    solved = qp.solve(np.full(6, 50.0), rod_a, 0.0, G, np.array([-3.0]))  # box active
    assert solved.result.found and solved.result.status != "solved (closed form)"

    def infeasible(q, A, lower, upper, fallback, P=None, warm=None):  # type: ignore[no-untyped-def]
        return QpResult(False, np.array(fallback), "primal infeasible (forced)", 0, 0.0, np.zeros(A.shape[0]))

    monkeypatch.setattr(qp.qp, "solve", infeasible)
    held = qp.solve(np.zeros(6), rod_a, 0.0, G, np.array([-3.0]))
    assert held.fallback and not held.result.found
    assert np.array_equal(held.u, np.clip(solved.u, -20.0, 20.0))
    assert np.abs(held.u).max() <= 20.0


def test_controller_counts_and_logs_fallback_steps() -> None:
    """Closed loop with OSQP limited to one iteration: every failed filter step holds u of the step before.

    The slack penalty is lowered to 10 so that the barrier rows need their slacks (the active set
    declines those steps and OSQP is called)."""
    from mj_transport.loop import simulate
    from mj_transport.metrics import compute_metrics
    from mj_transport.scenario import load_scenario

    over = {"plant.kind": "pointmass", "duration": 8.0, "controller.qp.max_iter": 1}
    over["controller.acbf.slack_penalty"] = 10.0
    run = simulate(load_scenario("paper", over))
    m = compute_metrics(run)
    fb = run["fallback"]
    assert m["fallback_steps"] == int(fb.sum()) == m["acbf_failed_steps"] > 0
    k = np.nonzero(fb)[0]
    k = k[k > 0]
    assert k.size > 0 and np.any(~fb[k - 1])  # some held inputs came from a solved step
    assert np.array_equal(run["u"][k], run["u"][k - 1])  # held, whatever produced u at k - 1
    if fb[0]:
        assert np.all(run["u"][0] == 0.0)  # nothing to hold yet: zero, the transport is at rest
    assert np.abs(run["u"]).max() <= 20.0


def test_aclf_qp_slack_balances_the_weights() -> None:
    """KKT of min h/2 ||u||^2 + p d + d^2/2, a^T u - d <= b: u = -(lambda/h) a, d = lambda - p.

    h = 2, p = 10, b = -30 (beyond the closed form's reach, -h b > p): lambda = 80/3, d = 50/3.
    """
    qp = AclfQp(2.0, 10.0, 20.0, S)
    a = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)
    out = qp.solve(3.0 * a, -90.0)  # the same row scaled by 3: unit-scaled inside
    assert out.result.found and out.result.status != "solved (closed form)"
    assert np.allclose(out.u, -(40.0 / 3.0) * a, atol=1e-4)
    assert out.slack[0] == pytest.approx(50.0 / 3.0, abs=1e-4)


def test_safety_filter_relaxes_the_rod_row_and_each_barrier_by_its_own_slack() -> None:
    """Box |u| <= 20 against u1x - u2x = +-50 (rod) and u1z >= 30 (barrier 2): the slacks in unit rows."""
    qp = SafetyFilterQp(2, 1.0, 1e2, 20.0, S)
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0], [0, 0, -1.0, 0, 0, 0]])
    out = qp.solve(np.zeros(6), rod_a, 50.0, G, np.array([30.0, -30.0]))
    assert out.result.found
    assert out.u[0] == pytest.approx(20.0, abs=1e-3) and out.u[3] == pytest.approx(-20.0, abs=1e-3)
    assert out.u[2] == pytest.approx(20.0, abs=1e-3)
    delta_r, delta_1, delta_2 = out.slack
    assert delta_r == pytest.approx(10.0 / np.sqrt(2.0), abs=1e-3) and delta_1 < SLACK_TOL
    assert delta_2 == pytest.approx(10.0, abs=1e-3)
    out = qp.solve(np.zeros(6), rod_a, -50.0, G, np.array([30.0, 30.0]))
    assert out.u[0] == pytest.approx(-20.0, abs=1e-3) and out.u[3] == pytest.approx(20.0, abs=1e-3)
    assert out.slack[0] == pytest.approx(10.0 / np.sqrt(2.0), abs=1e-3) and np.all(out.slack[1:] < SLACK_TOL)


def test_csc_pattern_is_scipys_column_order() -> None:
    """The pattern OSQP is set up with has scipy's CSC indices and pointers, on random masks."""
    import scipy.sparse as sp

    from controllers.qp import _csc_layout

    rng = np.random.default_rng(3)
    for _ in range(50):
        mask = rng.random((int(rng.integers(1, 9)), int(rng.integers(1, 9)))) < 0.4
        ref = sp.csc_matrix(mask.astype(float))
        rows, cols, indptr = _csc_layout(mask)
        assert np.array_equal(rows, ref.indices) and np.array_equal(indptr, ref.indptr)
        assert np.array_equal(cols, np.repeat(np.arange(mask.shape[1]), np.diff(ref.indptr)))


def test_solutions_equal_osqps_public_wrapper_bit_for_bit() -> None:
    """The solver set up through OSQP's extension alone gives what ``osqp.OSQP`` (the package's
    wrapper, scipy.sparse matrices) gives with the same pattern, settings and updates: the same
    x, duals and iterations on a warm-started sequence of random QPs."""
    import osqp
    import scipy.sparse as sp

    rng = np.random.default_rng(5)
    n, m = 4, 6
    P_mask, A_mask = np.eye(n, dtype=bool), rng.random((m, n)) < 0.7
    A_mask[:, 0] = True
    ours = QpProblem(P_mask, A_mask, S, normalize_rows=False)
    ref = osqp.OSQP()
    ref.setup(
        P=sp.csc_matrix(np.triu(P_mask).astype(float)),
        q=np.zeros(n),
        A=sp.csc_matrix(A_mask.astype(float)),
        l=-np.ones(m),
        u=np.ones(m),
        eps_abs=S.eps_abs,
        eps_rel=S.eps_rel,
        max_iter=S.max_iter,
        polishing=S.polishing,
        check_termination=S.check_termination,
        warm_starting=True,
        verbose=False,
    )
    order = sp.csc_matrix(A_mask.astype(float))
    cols = np.repeat(np.arange(n), np.diff(order.indptr))
    kept: list[np.ndarray] = []
    for k in range(20):
        P = np.diag(rng.uniform(0.5, 2.0, n))
        q, A = rng.normal(size=n), rng.normal(size=(m, n)) * A_mask
        hi = rng.uniform(0.1, 2.0, m)
        lo = np.where(rng.random(m) < 0.5, -np.inf, -hi)
        got = ours.solve(q, A, lo, hi, np.zeros(n), P=P)
        ref.update(q=q, l=np.maximum(lo, -1e30), u=hi, Px=np.diag(P).copy(), Ax=A[order.indices, cols])
        want = ref.solve(raise_error=False)
        assert got.found, k
        assert got.iterations == want.info.iter
        assert np.array_equal(got.x, want.x) and np.array_equal(got.duals, want.y)
        assert not any(np.shares_memory(got.x, old) or np.shares_memory(got.duals, old) for old in kept)
        kept += [got.x, got.duals]  # results are the caller's to keep: the next solve writes elsewhere


def test_rod_projection_is_declined_when_its_multiplier_exceeds_the_penalty() -> None:
    """The closed form onto the rod row holds only while its multiplier h |d0| stays below the
    slack penalty p. Here u_ref = 0 lies d0 = 5 from the unit rod row, h = 1 and p = 1: the soft
    QP min 1/2 s^2 + p delta + 1/2 delta^2 over u = -s a, delta = d0 - s has s = (p + d0) / (h + 1)
    = 3 and a rod slack delta = 2 (by hand), not the projection s = 5 with a zero slack."""
    h, p = 1.0, 1.0
    qp = SafetyFilterQp(0, h, p, 20.0, S)
    rod_a = np.array([1.0, 0.0, 0.0, -1.0, 0.0, 0.0])
    a_unit = rod_a / np.linalg.norm(rod_a)
    d0 = 5.0
    rod_b = -d0 * np.linalg.norm(rod_a)  # unit row: a_unit^T u <= -d0 at equality
    out = qp.solve(np.zeros(6), rod_a, rod_b, np.zeros((0, 6)), np.zeros(0))
    s_star = (p + d0) / (h + 1.0)
    assert out.result.found and out.result.status != "solved (closed form)"
    np.testing.assert_allclose(out.u, -s_star * a_unit, atol=1e-3)
    assert out.slack[0] == pytest.approx(d0 - s_star, abs=1e-3)


def test_rod_projection_that_misses_an_acbf_row_by_a_little_is_not_returned() -> None:
    """The closed form is returned only when it meets every ACBF row exactly: u_ref on the rod row
    breaks u_{1,y} <= -5e-4 by 5e-4, so the answer is u_ref with u_{1,y} = -5e-4 (the projection
    onto both rows, by hand), and it meets the row."""
    qp = SafetyFilterQp(1, 1.0, 1e2, 20.0, S)
    rod_a = np.array([1.0, 0.0, 0.0, -1.0, 0.0, 0.0])
    u_ref = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # on the rod row: a^T u_ref = 0 = b
    G, b = np.array([[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]]), np.array([-5e-4])
    out = qp.solve(u_ref, rod_a, 0.0, G, b)
    assert out.result.found and out.result.status != "solved (closed form)"
    assert np.all(G @ out.u <= b + 1e-12)
    np.testing.assert_allclose(out.u, [1.0, -5e-4, 0.0, 1.0, 0.0, 0.0], atol=1e-9)


def test_held_input_after_an_osqp_answer_outside_the_box_is_clipped(monkeypatch: pytest.MonkeyPatch) -> None:
    """OSQP meets the box only to its tolerance: an OSQP answer 0.3 past u_max, then a failure, holds
    that answer clipped to the box (module docstring of controllers.safety_filter)."""
    qp = SafetyFilterQp(1, 1.0, 1e2, 20.0, S, closed_form=False)
    rod_a = np.array([1.0, 0, 0, -1.0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0]])
    over = np.zeros(8)
    over[0:6] = [20.3, -20.2, 1.0, 20.3, 0.0, -1.0]

    def loose(q, A, lower, upper, fallback, P=None, warm=None):  # type: ignore[no-untyped-def]
        return QpResult(True, over.copy(), "solved inaccurate (forced)", 10, 0.0, np.zeros(A.shape[0]))

    monkeypatch.setattr(qp.qp, "solve", loose)
    first = qp.solve(np.full(6, 50.0), rod_a, 0.0, G, np.array([-3.0]))
    assert first.result.found and not first.fallback

    def infeasible(q, A, lower, upper, fallback, P=None, warm=None):  # type: ignore[no-untyped-def]
        return QpResult(False, np.array(fallback), "primal infeasible (forced)", 0, 0.0, np.zeros(A.shape[0]))

    monkeypatch.setattr(qp.qp, "solve", infeasible)
    held = qp.solve(np.zeros(6), rod_a, 0.0, G, np.array([-3.0]))
    assert held.fallback
    np.testing.assert_array_equal(held.u, [20.0, -20.0, 1.0, 20.0, 0.0, -1.0])
