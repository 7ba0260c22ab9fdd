"""The combined CLF-CBF-QP baseline (controller.structure = "combined") and the deadlock barrier condition."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import (
    AclfQp,
    CombinedQp,
    ControllerConfig,
    ControllerSettings,
    DeadlockMonitor,
    DeadlockParams,
    QpResult,
    QpSettings,
    SafetyFilterQp,
    TransportController,
)
from controllers.safety_filter import SLACK_TOL
from mj_transport.errors import ScenarioError
from mj_transport.loop import simulate
from mj_transport.metrics import compute_metrics
from mj_transport.scenario import load_scenario

S = QpSettings()
ROD_A = np.array([1.0, 0, 0, -1.0, 0, 0])


def test_combined_qp_meets_the_clf_row_when_nothing_conflicts() -> None:
    """Without active barriers: the least-norm u on the CLF row (|b| below p_c: no slack), rod row met."""
    qp = CombinedQp(1, 1.0, 10.0, 1e2, 20.0, S)
    a = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)
    out = qp.solve(a, -3.0, ROD_A, 0.0, np.array([[-1.0, 0, 0, 0, 0, 0]]), np.array([10.0]), np.zeros(6))
    assert out.result.found and not out.fallback
    assert np.allclose(out.u, -3.0 * a, atol=1e-5)  # the projection of 0 on a^T u <= -3
    assert np.all(out.slack < SLACK_TOL)


def test_combined_qp_gives_up_the_clf_not_the_barrier_in_a_conflict() -> None:
    """CLF row asks u1x <= -5, the barrier u1x >= 2: the CLF slack opens, the barrier holds."""
    qp = CombinedQp(1, 1.0, 10.0, 1e2, 20.0, S)
    a = np.array([1.0, 0, 0, 0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0]])
    out = qp.solve(a, -5.0, ROD_A, 0.0, G, np.array([-2.0]), np.zeros(6))
    assert out.result.found
    assert out.u[0] == pytest.approx(2.0, abs=1e-4)  # on the barrier row
    assert out.slack[0] == pytest.approx(7.0, abs=1e-4)  # delta_V = a^T u - b
    assert np.all(out.slack[1:] < SLACK_TOL)  # rod and barrier exact
    assert out.result.duals[qp.obstacle_rows[0]] > 1e-7


def test_combined_qp_pulls_towards_the_perturbation() -> None:
    qp = CombinedQp(0, 1.0, 10.0, 1e2, 20.0, S)
    push = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    out = qp.solve(np.array([1.0, 0, 0, 1.0, 0, 0]), 5.0, ROD_A, 0.0, np.zeros((0, 6)), np.zeros(0), push)
    assert np.allclose(out.u, push, atol=1e-5)


def test_combined_structure_is_safe_and_arrives_on_paper() -> None:
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "controller.structure": "combined"}))
    m = compute_metrics(run)
    assert m["arrival_time"] is not None
    assert min(m["min_clearance"]) > 0.0 and run["h"].min() > 0.0
    assert m["acbf_slack_steps"] == 0 and m["fallback_steps"] == 0
    assert m["aclf_slack_steps"] > 0  # the CLF is given up where a barrier blocks it
    assert np.array_equal(run["u"], run["u_ref"])  # no nominal input in this structure


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"controller.structure": "merged"}, "controller.structure"),
        ({"controller.structure": "combined", "controller.safety_filter": False}, "controller.structure"),
    ],
)
def test_structure_key_is_checked(overrides: dict, field: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper", overrides)
    assert err.value.field == field


def test_deadlock_counts_rest_only_next_to_a_barrier() -> None:
    dt = 0.01
    goal = np.array([[5.0, 0.0, 0.0], [6.0, 0.0, 0.0]])
    x = np.zeros(12)
    x[6] = 1.0  # at rest, 5 m from the goal
    far = DeadlockMonitor(DeadlockParams(), goal, dt)
    assert not far.barrier_near(np.array([0.5, 2.0]), np.array([False, False]))
    assert far.barrier_near(np.array([0.05, 2.0]), np.array([False, False]))  # h below barrier_tol
    assert far.barrier_near(np.array([0.5, 2.0]), np.array([False, True]))  # a row active
    for _ in range(500):
        far.perturbation(x, False)
    assert far.count == 0
    near = DeadlockMonitor(DeadlockParams(), goal, dt)
    steps = [k for k in range(500) if (near.perturbation(x, True), near.active)[1]]
    assert near.count >= 1 and steps[0] == near.window_steps - 1  # after the window T_w at rest


def test_combined_qp_clf_slack_balances_the_weights() -> None:
    """No barrier, CLF row asking more than p_c: min h/2 ||u||^2 + p_c d + d^2/2, a^T u - d <= b.

    KKT: u = -(lambda/h) a, d = lambda - p_c, so -lambda/h - (lambda - p_c) = b. With h = 2,
    p_c = 10, b = -30: lambda = 80/3, d = 50/3, u = -(40/3) a.
    """
    qp = CombinedQp(2, 2.0, 10.0, 1e2, 20.0, S)
    a = np.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)
    G = np.array([[-1.0, 0, 0, 0, 0, 0], [0, 0, -1.0, 0, 0, 0]])
    out = qp.solve(a, -30.0, ROD_A, 0.0, G, np.array([10.0, 10.0]), np.zeros(6))
    assert out.result.found
    assert np.allclose(out.u, -(40.0 / 3.0) * a, atol=1e-4)
    assert out.slack[0] == pytest.approx(50.0 / 3.0, abs=1e-4)
    assert np.all(out.slack[1:] < SLACK_TOL)


def test_combined_qp_relaxes_the_rod_row_and_each_barrier_by_its_own_slack() -> None:
    """Box |u| <= 20 against u1x - u2x = 50 (rod) and u1z >= 30 (barrier 2): slacks in unit rows."""
    qp = CombinedQp(2, 1.0, 10.0, 1e2, 20.0, S)
    a = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0], [0, 0, -1.0, 0, 0, 0]])
    out = qp.solve(a, 5.0, ROD_A, 50.0, G, np.array([10.0, -30.0]), np.zeros(6))
    assert out.result.found
    assert out.u[0] == pytest.approx(20.0, abs=1e-3) and out.u[3] == pytest.approx(-20.0, abs=1e-3)
    assert out.u[2] == pytest.approx(20.0, abs=1e-3)
    delta_v, delta_r, delta_1, delta_2 = out.slack
    assert delta_v < SLACK_TOL and delta_1 < SLACK_TOL
    assert delta_r == pytest.approx(10.0 / np.sqrt(2.0), abs=1e-3)  # (50 - 40) / ||rod_a||
    assert delta_2 == pytest.approx(10.0, abs=1e-3)
    # The rod row binds from either side: u1x - u2x = -50 relaxes the other way.
    out = qp.solve(a, 5.0, ROD_A, -50.0, G, np.array([30.0, 30.0]), np.zeros(6))
    assert out.u[0] == pytest.approx(-20.0, abs=1e-3) and out.u[3] == pytest.approx(20.0, abs=1e-3)
    assert out.slack[1] == pytest.approx(10.0 / np.sqrt(2.0), abs=1e-3)
    # And holds exactly when it can.
    out = qp.solve(a, 5.0, ROD_A, 3.0, G, np.array([10.0, 10.0]), np.zeros(6))
    assert out.u[0] - out.u[3] == pytest.approx(3.0, abs=1e-5) and out.slack[1] < SLACK_TOL


def test_combined_qp_fallback_holds_the_last_input(monkeypatch: pytest.MonkeyPatch) -> None:
    qp = CombinedQp(1, 1.0, 10.0, 1e2, 20.0, S)
    a = np.array([1.0, 0, 0, 0, 0, 0])
    G = np.array([[-1.0, 0, 0, 0, 0, 0]])
    first = qp.solve(a, -5.0, ROD_A, 0.0, G, np.array([10.0]), np.zeros(6))
    assert first.result.found and not first.fallback

    def infeasible(q, A, lower, upper, fallback, P=None, warm=None):  # type: ignore[no-untyped-def]
        return QpResult(False, np.array(fallback), "primal infeasible (forced)", 0, 0.0, np.zeros(A.shape[0]))

    monkeypatch.setattr(qp.qp, "solve", infeasible)
    held = qp.solve(a, -1.0, ROD_A, 0.0, G, np.array([-3.0]), np.zeros(6))
    assert held.fallback and not held.result.found
    assert np.array_equal(held.u, np.clip(first.u, -20.0, 20.0)) and held.u.shape == (6,)
    assert np.all(held.slack == 0.0) and held.slack.shape == (3,)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"u_max": 0.0}, "u_max and h_weight must be positive"),
        ({"h_weight": 0.0}, "u_max and h_weight must be positive"),
        ({"structure": "merged"}, "structure must be one of"),
        ({"structure": "combined", "safety_filter": False}, "structure 'combined' holds the safety rows"),
    ],
)
def test_controller_settings_are_checked(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ControllerSettings(**kwargs)


def test_controller_settings_accept_the_edges() -> None:
    ControllerSettings(u_max=0.5, h_weight=0.5)
    ControllerSettings(structure="split", safety_filter=False)
    ControllerSettings(structure="combined", safety_filter=True)


# --- the controller's two structures, one step at a crafted state ------------------------------------


def crafted(structure: str, safety_filter: bool = True) -> tuple[TransportController, np.ndarray]:
    """A controller with one sphere at the origin and a rod 0.4 m from it flying at it at 2 m/s."""
    config = ControllerConfig(
        masses=(1.0, 1.0),
        goal=((5.0, -0.5, 0.0), (5.0, 0.5, 0.0)),
        rod_length=1.0,
        obstacle_centers=((0.0, 0.0, 0.0), (0.0, 6.0, 0.0)),
        obstacle_radii=(1.0, 1.0),
        settings=ControllerSettings(structure=structure, safety_filter=safety_filter),
    )
    x = np.zeros(12)
    x[0:3], x[6:9] = [-1.4, -0.5, 0.0], [-1.4, 0.5, 0.0]
    x[3:6] = x[9:12] = [2.0, 0.3, 0.0]
    return TransportController(config, x, 0.01), x


@pytest.mark.parametrize("structure", ["split", "combined"])
def test_controller_step_applies_its_structure(structure: str) -> None:
    ctl, x = crafted(structure)
    theta_hat, phi = ctl.bank.theta_hat[0].copy(), ctl.bound.phi
    a, b = ctl.clf.constraint(x, theta_hat, phi)
    rows = ctl.barriers.rows(x)
    G, bh = ctl.barriers.constraints(rows, theta_hat, phi)
    rod_a, rod_b = ctl.rod.row(x, theta_hat)
    s = ctl.step(x)
    assert isinstance(s.switched, bool) and s.j_star == 1 and not s.perturbed and not s.fallback
    assert np.array_equal(s.h, rows.h) and np.array_equal(s.h1, rows.h1)
    if structure == "combined":
        ref = CombinedQp(2, 1.0, 10.0, 1e2, 20.0, S).solve(a, b, rod_a, rod_b, G, bh, np.zeros(6))
        assert np.allclose(s.u, ref.u, atol=1e-6) and np.array_equal(s.u_ref, s.u)
        assert s.aclf_slack == pytest.approx(ref.slack[0], abs=1e-6)
        assert np.allclose(s.acbf_slack, ref.slack[1:], atol=1e-6)
        assert s.aclf_slack > 0.1  # the CLF row gives way to the barrier here
    else:
        nominal = AclfQp(1.0, 1e2, 20.0, S).solve(a, b)
        safe = SafetyFilterQp(2, 1.0, 1e2, 20.0, S).solve(nominal.u, rod_a, rod_b, G, bh)
        assert np.allclose(s.u_ref, nominal.u, atol=1e-6) and np.allclose(s.u, safe.u, atol=1e-6)
        assert np.allclose(s.acbf_slack, safe.slack, atol=1e-6)
    assert s.acbf_active.tolist() == [True, False]  # the sphere ahead binds, the other does not
    assert np.abs(s.u).max() <= 20.0


@pytest.mark.parametrize("structure", ["split", "combined"])
def test_controller_perturbs_only_at_rest_next_to_a_barrier(structure: str) -> None:
    ctl, x = crafted(structure)
    x[3:6] = x[9:12] = 0.0  # at rest in front of the sphere, the goal behind it
    steps = [k for k in range(150) if ctl.step(x).perturbed]
    # h = 0.4 m > barrier_tol: rest counts from step 1, once step 0 found the sphere's row active
    assert steps and steps[0] == ctl.deadlock.window_steps and ctl.deadlock.count == 1
    far, y = crafted(structure)
    y[0:3], y[6:9] = [-1.4, -10.5, 0.0], [-1.4, -9.5, 0.0]  # at rest, no barrier near
    y[3:6] = y[9:12] = 0.0
    assert not any(far.step(y).perturbed for _ in range(150)) and far.deadlock.count == 0


# --- the deadlock detector, step by step ----------------------------------------------------------------

GOAL_D = np.array([[5.0, 0.0, 0.0], [6.0, 0.2, 0.0]])


def rest_state(offset1: float = 5.0, offset2: float = 5.0) -> np.ndarray:
    """At rest, drone k ``offset_k`` metres short of its goal along x."""
    x = np.zeros(12)
    x[0:3] = GOAL_D[0] - [offset1, 0.0, 0.0]
    x[6:9] = GOAL_D[1] - [offset2, 0.0, 0.0]
    return x


def run_monitor(monitor: DeadlockMonitor, states: list[np.ndarray], near: bool = True) -> list[np.ndarray]:
    return [monitor.perturbation(x, near).copy() for x in states]


def test_deadlock_window_and_duration_in_steps() -> None:
    m = DeadlockMonitor(DeadlockParams(), GOAL_D, 0.01)
    assert (m.window_steps, m.duration_steps) == (100, 20)  # 1 s and 0.2 s at 10 ms, no rounding up
    short = DeadlockMonitor(DeadlockParams(window=0.01, duration=0.01), GOAL_D, 0.01)
    assert (short.window_steps, short.duration_steps) == (1, 1)
    assert m.active is False


def test_deadlock_perturbation_shape_timing_and_count() -> None:
    p = DeadlockParams(magnitude=0.7)
    m = DeadlockMonitor(p, GOAL_D, 0.01)
    x = rest_state()
    out, flags = [], []
    for _ in range(400):
        out.append(m.perturbation(x, True).copy())
        flags.append(m.active)
    on = [bool(np.any(o)) for o in out]
    assert flags == on  # active exactly while a push is handed out, its first step and the rest
    first = on.index(True)
    assert first == 99 and on[first : first + 20] == [True] * 20 and not on[first + 20]
    push = out[first]
    assert np.linalg.norm(push[0:3]) == pytest.approx(0.7) and np.array_equal(push[0:3], push[3:6])
    assert all(np.array_equal(o, push) for o in out[first : first + 20])  # the same push throughout
    # Still at rest: the next one a full window after the last push ended.
    second = on.index(True, first + 20)
    assert second == first + 20 + 99
    assert m.count == sum(1 for k in range(1, 400) if on[k] and not on[k - 1]) == 3
    fresh = DeadlockMonitor(p, GOAL_D, 0.01)
    zero = fresh.perturbation(x, True)
    assert not np.any(zero) and not zero.flags.writeable and fresh.active is False


def test_deadlock_directions_follow_the_seed() -> None:
    def first_push(seed: int) -> np.ndarray:
        m = DeadlockMonitor(DeadlockParams(seed=seed, window=0.01), GOAL_D, 0.01)
        return m.perturbation(rest_state(), True)

    assert np.array_equal(first_push(3), first_push(3)) and not np.array_equal(first_push(3), first_push(4))


@pytest.mark.parametrize("index", [3, 4, 5, 9, 10, 11])
def test_deadlock_any_velocity_component_above_tol_is_motion(index: int) -> None:
    m = DeadlockMonitor(DeadlockParams(window=0.05), GOAL_D, 0.01)
    x = rest_state()
    x[index] = 0.021  # just above speed_tol = 0.02
    assert not any(np.any(o) for o in run_monitor(m, [x] * 20))
    x[index] = 0.019
    assert any(np.any(o) for o in run_monitor(m, [x] * 20))


@pytest.mark.parametrize(
    ("off1", "off2", "far"),
    [(0.0, 0.0, False), (0.09, 0.0, False), (0.0, 0.09, False), (0.11, 0.0, True), (0.0, 0.11, True)],
)
def test_deadlock_needs_either_drone_away_from_its_goal(off1: float, off2: float, far: bool) -> None:
    m = DeadlockMonitor(DeadlockParams(window=0.05), GOAL_D, 0.01)
    assert any(np.any(o) for o in run_monitor(m, [rest_state(off1, off2)] * 20)) == far


def test_deadlock_rest_counter_restarts_after_motion() -> None:
    m = DeadlockMonitor(DeadlockParams(window=0.05), GOAL_D, 0.01)  # five steps
    moving = rest_state()
    moving[3] = 1.0
    seq = [rest_state()] * 3 + [moving] + [rest_state()] * 6
    on = [bool(np.any(o)) for o in run_monitor(m, seq)]
    assert on.index(True) == 4 + 4  # five resting steps after the motion: steps 4..8


def test_deadlock_barrier_tol_is_strict() -> None:
    m = DeadlockMonitor(DeadlockParams(barrier_tol=0.25), GOAL_D, 0.01)
    assert not m.barrier_near(np.array([0.25]), np.array([False]))
    assert m.barrier_near(np.array([0.2499]), np.array([False]))


@pytest.mark.parametrize(
    "key",
    ["speed_tol", "goal_tol", "window", "magnitude", "duration", "barrier_tol", "escape_cell", "escape_lookahead"],
)
def test_deadlock_params_are_checked(key: str) -> None:
    with pytest.raises(ValueError, match=rf"^{key} must be positive, got 0\.0"):
        DeadlockParams(**{key: 0.0})
    with pytest.raises(ValueError, match=r"^escape_clearance must be non-negative"):
        DeadlockParams(escape_clearance=-0.1)


def test_controller_step_without_the_safety_filter_applies_u_ref() -> None:
    ctl, x = crafted("split", safety_filter=False)
    s = ctl.step(x)
    assert np.array_equal(s.u, s.u_ref) and np.any(s.u)
    assert s.acbf_slack.shape == (3,) and not np.any(s.acbf_slack)
    assert s.acbf_active.tolist() == [False, False] and s.acbf_found and not s.fallback
