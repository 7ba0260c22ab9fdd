"""mj_transport.bench: every part of a step is reported, and the sweep builds what it says."""

from __future__ import annotations

import numpy as np
import pytest

from mj_transport.bench import PARTS, bench, sweep_scenarios
from mj_transport.scenario import load_scenario, segment_clearance


def test_bench_reports_every_part_of_a_step() -> None:
    sc = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.3})
    r = bench(sc, repeat=2)
    assert r["steps"] == 30 and r["repeat"] == 2 and r["kernels"] == "python"
    for part in (*PARTS, "loop"):
        assert r[f"{part}_us_median"] > 0.0 and r[f"{part}_us_mean"] > 0.0
        assert r[f"{part}_us_p99"] >= r[f"{part}_us_median"]
    # the loop step holds the controller, the plant and the logging: step by step, so on average
    assert r["loop_us_median"] >= r["controller_us_median"]
    assert r["loop_us_mean"] == pytest.approx(r["controller_us_mean"] + r["plant_us_mean"] + r["log_us_mean"])
    # the timed parts of the controller step fit inside it
    parts = sum(r[f"{p}_us_median"] for p in ("bank", "rows", "aclf_qp", "acbf_qp", "advance"))
    assert parts <= r["controller_us_median"] * 1.5
    with pytest.raises(ValueError, match="repeat"):
        bench(sc, repeat=0)


def test_sweep_scenarios_have_the_sphere_and_model_counts_and_far_spheres() -> None:
    scs = dict(sweep_scenarios("paper", "pointmass", spheres=(1, 4, 20), models=(11, 1001)))
    assert [len(scs[f"{n} spheres"].obstacles) for n in (1, 4, 20)] == [1, 4, 20]
    assert scs["11 models"].controller.estimation.models == 11
    assert scs["1001 models"].controller.estimation.models == 1001
    base = load_scenario("paper", {"plant.kind": "pointmass"})
    extra = scs["20 spheres"].obstacles[len(base.obstacles) :]
    centers = np.array([o.center for o in extra])
    radii = np.array([o.radius for o in extra])
    # the added spheres stay at least 2.5 m from the straight route between start and goal
    start = np.mean(np.asarray(base.transport.start), axis=0)
    goal = np.mean(np.asarray(base.transport.goal), axis=0)
    assert np.min(segment_clearance(start, goal, centers, radii)) > 2.5


def test_sweep_scenarios_carry_the_overrides() -> None:
    """``bench --sweep --set KEY=VALUE``: every scenario of the sweep has the override."""
    scs = sweep_scenarios("paper", "pointmass", spheres=(1, 20), models=(11,), overrides={"controller.u_max": 7.0})
    assert [sc.controller.u_max for _, sc in scs] == [7.0, 7.0, 7.0]


def test_osqp_set_up_is_timed_apart_from_the_solve() -> None:
    """The first OSQP solve of a QP sets OSQP up (in a fresh process, with scipy.sparse's
    import: 0.3 s); that was counted in the solve's time and the step's."""
    import time

    from controllers.qp import QpSettings
    from controllers.safety_filter import AclfQp

    qp = AclfQp(1.0, 10.0, 5.0, QpSettings(), closed_form=False)  # OSQP at every solve
    a = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    t0 = time.perf_counter()
    first = qp.solve(a, -1.0).result
    wall = (time.perf_counter() - t0) * 1e6
    assert first.found and first.setup_us > 0.0 and first.solve_time_us + first.setup_us <= wall
    assert qp.solve(a, -1.0).result.setup_us == 0.0  # set up once


def test_bench_leaves_the_osqp_set_up_out_of_the_per_step_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """The combined QP is OSQP's at every step: its set-up lands in step 0's controller time,
    and bench reports it apart (osqp_setups, osqp_setup_us_total), not in the step figures."""
    import mj_transport.loop

    runs = []
    record = mj_transport.loop.simulate

    def kept(*args, **kwargs):  # type: ignore[no-untyped-def]
        runs.append(record(*args, **kwargs))
        return runs[-1]

    monkeypatch.setattr(mj_transport.loop, "simulate", kept)
    sc = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.3, "controller.structure": "combined"})
    result = bench(sc, repeat=2)
    setup = np.concatenate([r["setup_us"] for r in runs])
    ctl = np.concatenate([r["controller_us"] for r in runs])
    assert np.count_nonzero(setup) == 2 and setup[0] > 0 and setup[sc.steps] > 0  # step 0 of each run
    assert np.all(ctl >= setup)
    assert result["osqp_setups"] == 2 and result["osqp_setup_us_total"] == pytest.approx(setup.sum())
    assert result["controller_us_mean"] == pytest.approx(np.mean(ctl - setup))
    assert result["controller_us_p99"] == pytest.approx(np.percentile(ctl - setup, 99))
