"""Deadlocks (Sec. IV-C, issue 12): the detector, the escape policy, the planner and the metrics."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.deadlock import DeadlockMonitor, DeadlockParams
from controllers.escape import (
    MAX_GRID_CELLS,
    EscapeGridError,
    EscapeParams,
    EscapePlanner,
    Route,
    point_clearance,
    segment_sphere_clearance,
)
from mj_transport.loop import simulate
from mj_transport.metrics import compute_metrics, deadlock_episodes
from mj_transport.scenario import ScenarioError, load_scenario


@pytest.fixture(scope="module")
def escape_run():
    run = simulate(load_scenario("deadlock", {"controller.deadlock.policy": "escape"}))
    return run, compute_metrics(run)


def test_escape_brings_the_deadlock_scenario_home_safely(escape_run) -> None:
    """The head-on stall is left by an escape route, not a perturbation, with every barrier kept."""
    run, m = escape_run
    assert m["arrival_time"] is not None and not m["deadlocked"]
    assert m["deadlock_escapes"] >= 1 and m["deadlock_perturbations"] == 0 and not run["perturbed"].any()
    assert run["escaping"].any() and not run["escaping"][-1]  # the route was dropped before the end
    # The route changed u_ref only: the filter kept the true clearance positive throughout, and h
    # (which includes the 0.05 m margin) within a few mm of zero: the rows hold at every step, but
    # in discrete time with eps* frozen (the paper's choice) h can dip a little when the transport
    # slides along the sphere at speed (-0.009 m here; the perturbation slides slower).
    assert min(m["min_clearance"]) > 0.0 and run["h"].min() > -0.01
    assert m["acbf_failed_steps"] == 0
    # While escaping the ACLF points away from the straight line through the sphere: u_ref differs
    # from what the final goal would ask (x along the line, y off it).
    esc = run["escaping"]
    assert np.abs(run["u_ref"][esc][:, [1, 4]]).max() > 0.1


def test_escape_stall_was_declared_where_perturb_declares_it(escape_run) -> None:
    """Both policies declare the same first deadlock (same detector); only the way out differs."""
    run, m = escape_run
    perturb = simulate(load_scenario("deadlock"))
    k_escape = int(np.argmax(run["escaping"]))
    k_perturb = int(np.argmax(perturb["perturbed"]))
    assert k_escape == k_perturb
    assert m["deadlock_time"] == pytest.approx(compute_metrics(perturb)["deadlock_time"], abs=0.02)  # T_w, +- a step


def test_no_deadlock_metrics_without_a_stall() -> None:
    """A run that never stalls next to a barrier has no deadlock time; one that stays stalled does."""
    stuck = compute_metrics(simulate(load_scenario("deadlock", {"controller.deadlock.enabled": False})))
    assert stuck["deadlocked"] and stuck["arrival_time"] is None
    assert 10.0 < stuck["deadlock_time"] < 13.0  # stalled from about 8 s to the end at 20 s
    wind = compute_metrics(simulate(load_scenario("paper", {"plant.kind": "pointmass", "plant.wind": [0.5, 0, 0]})))
    assert max(wind["final_goal_error"]) > 0.1  # at rest off the goal ...
    assert wind["deadlock_time"] == 0.0 and not wind["deadlocked"]  # ... but with no barrier near


def test_deadlock_episodes_known_answer() -> None:
    """Stalled stretches closer than T_w merge; an episode needs T_w of stalled time."""
    dt, K = 0.1, 100
    t = np.arange(K + 1) * dt
    x = np.zeros((K + 1, 12))
    x[:, 0] = x[:, 6] = -5.0  # far from the goal at 0
    x[:, 3] = 1.0  # moving ...
    x[20:35, 3] = 0.0  # ... at rest for 1.5 s from t = 2
    x[40:50, 3] = 0.0  # 1.0 s more after a 0.5 s gap: the same episode
    x[80:85, 3] = 0.0  # 0.5 s only: not a deadlock
    near = np.ones(K, dtype=bool)
    eps = deadlock_episodes(t, x, np.zeros((2, 3)), near, 0.02, 0.1, 1.0)
    assert eps == [(pytest.approx(2.0), pytest.approx(5.0))]
    near[:] = False
    assert deadlock_episodes(t, x, np.zeros((2, 3)), near, 0.02, 0.1, 1.0) == []


def _planner(centers, radii, goal=(5.0, 0.0, 0.0), start=(-5.0, 0.0, 0.0)) -> EscapePlanner:
    return EscapePlanner(
        EscapeParams(), np.array(centers, float), np.array(radii, float), 1.0, np.array(goal), np.array(start)
    )


def test_route_keeps_the_rod_clear_of_every_inflated_sphere() -> None:
    """Every route segment keeps L/2 + clearance from the spheres, but for the joins at its ends,
    which keep at least their end point's clearance."""
    centers = [[0.0, 0.0, 0.0], [0.0, 2.2, 0.0], [0.0, -2.2, 0.3]]
    radii = [1.05, 1.0, 1.0]
    planner = _planner(centers, radii)
    start = np.array([-1.6, 0.05, 0.0])  # stalled in front of the middle sphere
    route = planner.plan(start)
    assert route is not None
    c, r = np.array(centers), np.array(radii)
    pts = route.points
    assert np.allclose(pts[0], start) and np.allclose(pts[-1], planner.goal)
    for k in range(len(pts) - 1):
        need = min(planner.R, point_clearance(pts[k], c, r), point_clearance(pts[k + 1], c, r))
        assert segment_sphere_clearance(pts[k], pts[k + 1], c, r) >= need - 1e-9
    assert segment_sphere_clearance(start, planner.goal, c, r) < 0.0  # the straight line is blocked
    # The carrot runs ahead of the closest point and never backwards.
    a = route.carrot(start)
    b = route.carrot(start)
    assert np.allclose(a, b) and np.linalg.norm(a - start) == pytest.approx(route.lookahead, abs=0.31)


def test_a_long_lookahead_holds_the_carrot_where_the_midpoint_sees_it() -> None:
    """With a lookahead longer than the route the carrot was the goal behind the sphere: the
    straight pull went through the sphere, and the route was dropped at once (carrot at its
    end). Now it stops at the furthest route point whose segment from p enters no inflated
    sphere, and moves on as p comes round."""
    centers, radii = np.array([[0.0, 0.0, 0.0]]), np.array([1.05])
    planner = _planner(centers, radii)
    p = np.array([-1.6, 0.05, 0.0])  # stalled in front of the sphere
    route = planner.plan(p)
    assert route is not None and route.lookahead == EscapeParams().lookahead
    bare = Route(route.points, 100.0)  # no spheres to see past: the carrot is the goal
    assert np.allclose(bare.carrot(p), planner.goal) and bare.carrot_at_end
    assert segment_sphere_clearance(p, planner.goal, centers, radii) < 0.0  # ... through the sphere
    far = Route(route.points, 100.0, centers, radii, EscapeParams().cell)
    c = far.carrot(p)
    need = min(0.0, point_clearance(p, centers, radii), point_clearance(c, centers, radii))
    assert segment_sphere_clearance(p, c, centers, radii) >= need - 1e-9 and not far.carrot_at_end
    assert np.linalg.norm(c - p) > 1.0  # held, but well ahead of p
    # Round the sphere, the goal is in sight: the carrot is the goal and the route can be dropped.
    beyond = np.array([0.5, 1.8, 0.0])
    assert np.allclose(far.carrot(beyond), planner.goal) and far.carrot_at_end


@pytest.mark.parametrize("lookahead", [6.0, 50.0])
def test_escape_with_a_long_lookahead_still_leaves_the_pocket(lookahead: float) -> None:
    """deadlock_pocket with lookaheads of 6 m or more: the carrot landed beyond the pocket's rim
    (or at the goal, dropping the route the step it was planned), 20 escapes, deadlocked. Now one
    escape brings it home, every barrier kept."""
    s = load_scenario(
        "deadlock_pocket",
        {"controller.deadlock.policy": "escape", "controller.deadlock.escape_lookahead": lookahead},
    )
    run = simulate(s)
    m = compute_metrics(run)
    assert m["arrival_time"] is not None and not m["deadlocked"]
    assert m["deadlock_escapes"] == 1 and m["deadlock_perturbations"] == 0 and run["escaping"].any()
    assert min(m["min_clearance"]) > 0.0 and run["h"].min() > -0.01


def test_no_route_falls_back_to_the_perturbation() -> None:
    """A goal walled in by spheres (every gap narrower than the rod) has no route: perturb instead."""
    axes = np.vstack((np.eye(3), -np.eye(3)))
    centers, radii = 1.0 * axes, 0.9 * np.ones(6)
    params = DeadlockParams(policy="escape")
    goal = np.array([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]) * 0.05  # a tiny rod goal in the cavity
    mon = DeadlockMonitor(params, goal, 0.01, centers, radii, 1.0, np.r_[-4.0, 0, 0, 0, 0, 0, -3.0, 0, 0, 0, 0, 0])
    x = np.zeros(12)
    x[0], x[6] = -2.9, -1.9  # at rest off the goal
    for _ in range(mon.window_steps):
        mon.perturbation(x, True)
    assert mon.count == 1 and mon.escapes == 0 and mon.active and mon.route is None


def test_a_grid_past_the_cap_is_refused_before_the_run_with_a_spacing_that_fits() -> None:
    """The planner's grid (about 1 kB a cell) is sized at construction: past MAX_GRID_CELLS the
    error names the least spacing that fits, and that spacing does fit; a deadlock point far
    outside the box gets no route (the perturbation) instead of a grid past the cap."""
    centers, radii = np.array([[0.0, 0.0, 0.0]]), np.array([1.0])
    goal, start = np.array([4.0, 4.0, 4.0]), np.array([-4.0, -5.0, -5.0])
    with pytest.raises(EscapeGridError) as exc:
        EscapePlanner(EscapeParams(cell=0.02), centers, radii, 1.0, goal, start)
    assert exc.value.cells > MAX_GRID_CELLS and f"at least {exc.value.smallest_cell:.3g} m" in str(exc.value)
    fits = EscapePlanner(EscapeParams(cell=exc.value.smallest_cell), centers, radii, 1.0, goal, start)
    assert np.prod(fits._box()[1]) <= MAX_GRID_CELLS
    coarse = EscapePlanner(EscapeParams(cell=0.3), centers, radii, 1.0, goal, start)
    assert coarse.plan(np.array([400.0, 0.0, 0.0])) is None and coarse._dist is None  # nothing was built
    with pytest.raises(ScenarioError, match=r"^controller\.deadlock\.escape_cell: got 0\.02; .* at least 0\.\d+ m"):
        simulate(
            load_scenario("deadlock", {"controller.deadlock.policy": "escape", "controller.deadlock.escape_cell": 0.02})
        )


def test_policy_is_checked() -> None:
    with pytest.raises(ScenarioError, match="policy"):
        load_scenario("deadlock", {"controller.deadlock.policy": "wiggle"})


def test_a_stable_deadlock_defeats_the_perturbation_and_not_the_escape() -> None:
    """Reis et al.'s stable equilibrium, in a concave pocket: every push decays back to the same
    rest point, so perturb stays stuck; the escape route leaves the pocket, safely."""
    runs = {
        p: simulate(load_scenario("deadlock_pocket", {"controller.deadlock.policy": p})) for p in ("perturb", "escape")
    }
    stuck, home = compute_metrics(runs["perturb"]), compute_metrics(runs["escape"])
    assert stuck["deadlocked"] and stuck["arrival_time"] is None
    assert stuck["deadlock_perturbations"] >= 5 and stuck["deadlock_time"] > 15.0
    assert max(stuck["final_goal_error"]) > 5.0
    assert np.sum(runs["perturb"]["acbf_active"][-1]) >= 3  # held by several rows at once
    assert home["arrival_time"] is not None and not home["deadlocked"]
    assert home["deadlock_escapes"] >= 1 and home["deadlock_perturbations"] == 0
    assert runs["escape"]["h"].min() > 0.0 and min(home["min_clearance"]) > 0.0


def test_campaign_outcome_deadlock_apart_from_no_arrival() -> None:
    """A run that ends stuck next to a barrier is a `deadlock`, one merely late is `no_arrival`."""
    from mj_transport.campaign.worker import classify

    stuck = compute_metrics(simulate(load_scenario("deadlock", {"controller.deadlock.enabled": False})))
    assert classify(stuck) == "deadlock"
    late = compute_metrics(simulate(load_scenario("deadlock", {"duration": 6.0})))  # still on its way
    assert late["arrival_time"] is None and not late["deadlocked"] and classify(late) == "no_arrival"


def test_deadlock_fields_campaign_puts_two_spheres_on_the_straight_line() -> None:
    from mj_transport.campaign import IndependentSource, load_spec
    from mj_transport.campaign.runner import jobs_for

    spec = load_spec("deadlock_fields")
    assert spec.obstacles is not None and spec.obstacles.on_line == 2
    a, b = np.array([-3.5, -5.0, -5.0]), np.array([3.5, 4.0, 4.0])  # the rod's midpoints at start and goal
    draw = IndependentSource(spec).draw(0)
    assert draw.obstacles is not None and 6 <= len(draw.obstacles) <= 12
    jobs = jobs_for(spec, draw)
    for job in jobs:
        assert job.obstacles == job.raw["obstacles"] and len(job.obstacles) == len(draw.obstacles)
        for o in job.obstacles[:2]:  # on the segment, between a quarter and three quarters of the way
            c = np.asarray(o["center"])
            f = float((c - a) @ (b - a) / ((b - a) @ (b - a)))
            assert np.allclose(c, a + f * (b - a)) and 0.25 <= f <= 0.75
    cells = {(j.raw["controller"]["u_max"], j.raw["controller"]["deadlock"]["policy"]) for j in jobs}
    assert cells == {(u, p) for u in (3.0, 6.0, 20.0) for p in ("perturb", "escape")}


def test_on_line_is_checked() -> None:
    from mj_transport.campaign.distributions import parse_obstacle_field

    field = {"count": [2, 4], "radius": [0.5, 1.0], "region": [[-1, -1, -1], [1, 1, 1]]}
    with pytest.raises(ScenarioError, match="on_line"):
        parse_obstacle_field({**field, "on_line": 3})


def _rest_state(speed: float) -> np.ndarray:
    """Both drones 5 m off the goal at the origin, moving at ``speed`` along x [m/s]."""
    x = np.zeros(12)
    x[0:3], x[6:9] = [-5.0, 0.5, 0.0], [-5.0, -0.5, 0.0]
    x[3], x[9] = speed, speed
    return x


def _monitor(**kw: float) -> DeadlockMonitor:
    goal = np.array([[0.0, 0.5, 0.0], [0.0, -0.5, 0.0]])
    return DeadlockMonitor(DeadlockParams(**kw), goal, 0.01)  # type: ignore[arg-type]


def test_a_barrier_is_near_when_a_row_is_active_or_a_clearance_is_below_h_tol() -> None:
    """The detector's barrier condition: some h_l < h_tol, or some ACBF row active (either one)."""
    monitor = _monitor(barrier_tol=0.1)
    far, close = np.array([5.0, 3.0]), np.array([5.0, 0.05])
    assert monitor.barrier_near(far, np.array([False, True]))
    assert monitor.barrier_near(close, np.array([False, False]))
    assert not monitor.barrier_near(far, np.array([False, False]))
    assert not monitor.barrier_near(np.array([5.0, 0.1]), np.array([False, False]))  # h < h_tol, strictly


def test_rest_is_a_speed_below_v_tol_and_the_push_lasts_t_p() -> None:
    """At rest means every drone speed below v_tol: 0.05 m/s is not at rest for v_tol = 0.02 m/s
    (so no deadlock in 3 s), 0.01 m/s is; then after T_w at rest the push (same for both drones,
    norm a_p) is handed out for exactly T_p / dt steps."""
    moving = _monitor(speed_tol=0.02, window=0.05, duration=0.2, magnitude=0.7)
    for _ in range(300):
        assert not moving.perturbation(_rest_state(0.05), True).any()
    assert moving.count == 0 and not moving.stalled
    monitor = _monitor(speed_tol=0.02, window=0.05, duration=0.2, magnitude=0.7)
    active = []
    for _ in range(28):  # one push, and less than T_w at rest after it
        push = monitor.perturbation(_rest_state(0.01), True)
        active.append(monitor.active)
        if monitor.active:
            assert np.array_equal(push[0:3], push[3:6]) and np.linalg.norm(push[0:3]) == pytest.approx(0.7)
    first = active.index(True)
    assert first == 4  # the fifth step at rest completes T_w = 5 steps
    assert active[first : first + 20] == [True] * 20 and not active[first + 20]  # T_p = 20 steps
    assert monitor.count == 1


def test_the_carrot_never_goes_back_along_the_route() -> None:
    """s, the arc length of the closest route point, never decreases: a midpoint pushed back keeps
    the carrot where it was (lookahead 2 m ahead of the furthest point reached)."""
    route = Route(np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]), 2.0)
    np.testing.assert_allclose(route.carrot(np.array([5.0, 0.3, 0.0])), [7.0, 0.0, 0.0])
    np.testing.assert_allclose(route.carrot(np.array([1.0, 0.0, 0.0])), [7.0, 0.0, 0.0])
    np.testing.assert_allclose(route.carrot(np.array([6.0, 0.0, 0.0])), [8.0, 0.0, 0.0])


def test_segment_sphere_clearance_by_hand() -> None:
    """The distance from the segment (0,0,0)-(1,0,0), not its line, to each sphere, minus the radius."""
    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    cases = [([1.5, 0.0, 0.0], 0.2, 0.3), ([-0.5, 0.0, 0.0], 0.2, 0.3), ([0.5, 1.0, 0.0], 0.5, 0.5)]
    cases.append(([2.0, 1.0, 0.0], 0.1, np.sqrt(2.0) - 0.1))
    for center, radius, expected in cases:
        got = segment_sphere_clearance(a, b, np.array([center]), np.array([radius]))
        assert got == pytest.approx(expected, rel=1e-12)
    both = segment_sphere_clearance(a, b, np.array([[1.5, 0, 0], [0.5, 0.4, 0]]), np.array([0.2, 0.2]))
    assert both == pytest.approx(0.2)  # the least over the spheres


def test_on_line_spheres_sit_on_each_cells_own_start_goal_line(tmp_path) -> None:
    """A grid over the start moves the line: every cell's on-line sphere is on its own line (they
    were all on cell 0's), at the same fraction of the way, and its record keeps those centres,
    so ``--only`` and ``scenario.toml`` replay the cell's own field."""
    from mj_transport.campaign import IndependentSource, load_spec
    from mj_transport.campaign.runner import jobs_for, replay_raw
    from mj_transport.scenario import parse_scenario

    starts = [[[-4.0, -5.0, -5.0], [-3.0, -5.0, -5.0]], [[-4.0, -2.0, -5.0], [-3.0, -2.0, -5.0]]]
    text = (
        'name = "lines"\nbase = "paper"\nruns = 1\nseed = 3\n[set]\n"plant.kind" = "pointmass"\n'
        f'[grid]\n"transport.start" = {starts}\n'
        "[obstacles]\ncount = [1, 1]\nradius = [0.3, 0.3]\non_line = 1\n"
        "region = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]\n"
    )
    (tmp_path / "lines.toml").write_text(text)
    spec = load_spec(tmp_path / "lines.toml")
    draw = IndependentSource(spec).draw(0)
    fractions = []
    for job in jobs_for(spec, draw):
        t = parse_scenario(job.raw, spec.base_source).transport
        a, b = np.mean(t.start, axis=0), np.mean(t.goal, axis=0)
        c = np.asarray(job.obstacles[0]["center"])
        f = float((c - a) @ (b - a) / ((b - a) @ (b - a)))
        assert np.allclose(c, a + f * (b - a)), (job.cell, c, a, b)  # on this cell's line
        fractions.append(f)
        record = {"values": job.values, "obstacles": job.obstacles}
        assert replay_raw(spec, record)["obstacles"] == job.raw["obstacles"]
    assert len(fractions) == 2 and np.isclose(fractions[0], fractions[1]) and 0.25 <= fractions[0] <= 0.75
