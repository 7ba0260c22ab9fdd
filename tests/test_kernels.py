"""The numba kernels (``controller.kernels = "numba"``) against the Python step they replace.

The kernels claim the same bits as the Python-float code (IEEE order kept, no fast math), so
these tests compare with ``array_equal``, not a tolerance: a reordered sum or a fused
multiply-add would fail them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

pytest.importorskip("numba")

from controllers import (
    AcbfParams,
    AclfParams,
    EstimationParams,
    IdentificationBank,
    ObstacleBarriers,
    PerformanceIndex,
    QuadraticClf,
    SwitchingParams,
    TransportController,
    TransportModel,
)
from controllers.acbf import VECTOR_MIN
from controllers.kernels import compiled
from mj_transport.experiment import simulate
from mj_transport.loop import STEP_FIELDS
from mj_transport.loop import simulate as record
from mj_transport.scenario import load_scenario

VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "force columns": {"controller.estimation.disturbance": True},
    "per-axis bound, rho": {"controller.estimation.bound": "per_axis", "controller.estimation.rho": 0.3},
    "eps rate, combined QP": {"controller.acbf.include_eps_rate": True, "controller.structure": "combined"},
    "escape, reseed": {"controller.deadlock.policy": "escape", "controller.switching.reseed": True},
}
TIMING = {"aclf_us", "acbf_us", "bank_us", "rows_us", "advance_us", "setup_us"}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_compiled_step_equals_the_python_step_bit_for_bit(variant: str) -> None:
    """Two controllers, one with the kernels, on recorded states with random perturbations: every
    logged field of every step equal, both QP paths taken."""
    sc = load_scenario("paper", {"plant.kind": "pointmass", "duration": 4.0, **VARIANTS[variant]})
    xs = np.asarray(record(sc)["x"])
    config = sc.controller_config(sc.believed_masses(), 0.0)
    compiled_config = dataclasses.replace(config, settings=dataclasses.replace(config.settings, kernels="numba"))
    fast = TransportController(compiled_config, xs[0], sc.control_dt)
    plain = TransportController(config, xs[0], sc.control_dt)
    assert fast.kernels is not None and plain.kernels is None
    rng = np.random.default_rng(8)
    osqp = 0
    for k, x in enumerate(xs[:-1]):
        x = x + rng.normal(scale=0.05, size=12) * (k % 2 == 0)
        a, b = fast.step(x), plain.step(x)
        for name in [*STEP_FIELDS, "theta_models"]:
            if name in TIMING:
                continue
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at step {k}")
        osqp += a.acbf_active is not fast._no_row_active
    np.testing.assert_array_equal(fast.bank.theta_hat, plain.bank.theta_hat)
    assert osqp > 0


def test_compiled_rows_for_many_obstacles_equal_the_vectorised_rows() -> None:
    """From VECTOR_MIN obstacles the Python step takes the array form, the kernel its scalar loop:
    equal to rounding."""
    rng = np.random.default_rng(5)
    model = TransportModel((1.2, 0.9))
    centers, radii = rng.uniform(-4, 4, (VECTOR_MIN + 7, 3)), rng.uniform(0.2, 1.0, VECTOR_MIN + 7)
    params = AcbfParams(include_eps_rate=True)
    fast = ObstacleBarriers(model, params, centers, radii, compiled())
    plain = ObstacleBarriers(model, params, centers, radii)
    for _ in range(50):
        x, theta, phi = rng.normal(scale=2.0, size=12), rng.uniform(0, 2, 6), float(rng.uniform(0, 3))
        (ra, Ga, ba), (rb, Gb, bb) = fast.constraints_at(x, theta, phi), plain.constraints_at(x, theta, phi)
        for name in ("eps", "h", "h1", "Lf", "Lg", "LY"):
            np.testing.assert_allclose(getattr(ra, name), getattr(rb, name), rtol=1e-12, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(Ga, Gb, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ba, bb, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("disturbance", "rho"), [(False, 0.0), (True, 0.0), (False, 0.4), (True, 0.4)])
def test_compiled_bank_equals_the_python_bank_bit_for_bit(disturbance: bool, rho: float) -> None:
    rng = np.random.default_rng(6)
    model = TransportModel((1.3, 0.8), disturbance)
    params = EstimationParams(models=23, disturbance=disturbance, rho=rho, init="random", mu=1.7, a0=-0.7)
    x0 = rng.normal(size=12)
    fast, plain = IdentificationBank(model, params, x0, compiled()), IdentificationBank(model, params, x0)
    for _ in range(80):
        x, u = rng.normal(scale=2.0, size=12), rng.normal(scale=5.0, size=6)
        (sq_a, ev_a), (sq_b, ev_b) = fast.squared_errors(x), plain.squared_errors(x)
        np.testing.assert_array_equal(sq_a, sq_b)
        np.testing.assert_array_equal(ev_a, ev_b)
        fast.advance(x, u, 0.01, ev_a)
        plain.advance(x, u, 0.01, ev_b)
        np.testing.assert_array_equal(fast.theta_hat, plain.theta_hat)
        np.testing.assert_array_equal(fast.omega0, plain.omega0)
        np.testing.assert_array_equal(fast.omega_t, plain.omega_t)
    assert np.abs(fast.omega_t).max() > 0.01


@pytest.mark.parametrize("disturbance", [False, True])
def test_compiled_clf_row_equals_the_python_row_bit_for_bit(disturbance: bool) -> None:
    rng = np.random.default_rng(7)
    model = TransportModel((1.1, 0.7), disturbance)
    goal = rng.normal(size=(2, 3))
    fast = QuadraticClf(model, AclfParams(c3=1.3), goal, compiled())
    plain = QuadraticClf(model, AclfParams(c3=1.3), goal)
    for _ in range(100):
        x, theta, phi = rng.normal(scale=3.0, size=12), rng.uniform(-1, 2, model.n_param), float(rng.uniform(0, 2))
        (a1, b1), (a2, b2) = fast.constraint(x, theta, phi), plain.constraint(x, theta, phi)
        np.testing.assert_array_equal(a1, a2)
        assert b1 == b2


@pytest.mark.parametrize("forgetting", [0.0, 0.7])
def test_compiled_index_equals_the_python_index_bit_for_bit(forgetting: float) -> None:
    """J of (16) and its integral over many steps, errors spread over ten decades."""
    rng = np.random.default_rng(9)
    params = SwitchingParams(alpha=3.7, beta=11.3, forgetting=forgetting)
    fast, plain = PerformanceIndex(57, params, compiled()), PerformanceIndex(57, params)
    for _ in range(200):
        sq = rng.uniform(0.0, 1.0, 57) * 10.0 ** rng.uniform(-8, 2, 57)
        np.testing.assert_array_equal(fast.evaluate_squared(sq), plain.evaluate_squared(sq))
        fast.advance(0.013)
        plain.advance(0.013)
        np.testing.assert_array_equal(fast.integral, plain.integral)
    assert plain.integral.min() > 0.0


def test_a_run_with_the_kernels_has_the_python_runs_metrics() -> None:
    """The whole closed loop on the point mass: the same metrics.json but for wall times."""
    base = {"plant.kind": "pointmass", "duration": 8.0}
    a = simulate(load_scenario("paper", base)).metrics
    b = simulate(load_scenario("paper", {**base, "controller.kernels": "numba"})).metrics
    timing = {"controller_step_us_median", "controller_step_us_p99", "plant_step_us_median"}
    timing |= {"loop_step_us_median", "wall_time", "realtime_factor"}
    assert set(a) == set(b) and timing <= set(a)
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
    assert a["scenario"] == b["scenario"]
