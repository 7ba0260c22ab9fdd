"""The quadrotor plant: model, hover, acceleration steps through the attitude loop, the paper scenario,
rotor limits, and its scenario keys."""

from __future__ import annotations

import logging
import math
import warnings

import mujoco
import numpy as np
import pytest

from mj_transport.errors import ScenarioError, UnusedScenarioKeyWarning
from mj_transport.loop import RunLog, simulate
from mj_transport.metrics import compute_metrics
from mj_transport.mjcf_model import build_quadrotor_spec, carried_masses, quadrotor_spec
from mj_transport.plants import make_plant, registry
from mj_transport.plants.quadrotor import (
    QUADROTOR_KEYS,
    QuadrotorOptions,
    QuadrotorPlant,
    fitting_u_max,
    hover_thrust,
    parse_quadrotor_options,
)
from mj_transport.plots import plot_quadrotor
from mj_transport.scenario import load_scenario

QUAD = {"plant.kind": "quadrotor"}


def _scenario(**overrides: object):  # type: ignore[no-untyped-def]
    return load_scenario("paper", {**QUAD, **overrides})


def test_model_compiles_and_steps_without_warnings() -> None:
    opts = QuadrotorOptions()
    m = quadrotor_spec(opts, 1.0).compile()
    assert m.opt.density == 0.0 and m.opt.viscosity == 0.0  # MuJoCo's fluid drag off
    for obj, n in (
        (mujoco.mjtObj.mjOBJ_BODY, m.nbody),
        (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
        (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
    ):
        assert all(mujoco.mj_id2name(m, obj, i) for i in range(1 if obj == mujoco.mjtObj.mjOBJ_BODY else 0, n))
    assert m.nu == 4 and m.na == 4
    assert (m.actuator_dyntype == mujoco.mjtDyn.mjDYN_FILTEREXACT).all()
    np.testing.assert_allclose(m.actuator_dynprm[:, 0], opts.motor_tau)
    np.testing.assert_allclose(m.actuator_ctrlrange, [[0.0, opts.max_thrust]] * 4)
    np.testing.assert_allclose(m.actuator_actrange, [[0.0, opts.max_thrust]] * 4)
    assert m.actuator_actearly.all()
    np.testing.assert_allclose(m.actuator_gear[:, :5], [[0, 0, 1, 0, 0]] * 4)
    np.testing.assert_allclose(np.abs(m.actuator_gear[:, 5]), opts.yaw_moment_coefficient)
    assert m.actuator_gear[:, 5].sum() == 0.0  # two spin each way
    np.testing.assert_allclose(np.abs(m.site_pos[[m.site(f"rotor{i}").id for i in range(1, 5)], :2]), opts.arm_length)
    visual = [i for i in range(m.ngeom) if m.geom_group[i] == 2]
    assert visual and all(m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0 for i in visual)
    d = mujoco.MjData(m)
    d.ctrl[:] = 9.81 / 4
    d.act[:] = 9.81 / 4
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert not d.warning.number.any()
    np.testing.assert_allclose(d.qvel, 0.0, atol=1e-9)  # hover on its own free joint

    s = _scenario()
    m = build_quadrotor_spec(s, opts).compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("rest").id)
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert not d.warning.number.any()
    assert np.isfinite(d.qpos).all()
    # the hooks are the rod's ends, the centres of mass hook_offset above
    np.testing.assert_allclose(d.site("drone1_hook").xpos, s.transport.start[0], atol=1e-9)
    np.testing.assert_allclose(d.site("drone2_hook").xpos, s.transport.start[1], atol=1e-9)
    np.testing.assert_allclose(
        d.site("drone1_com").xpos - d.site("drone1_hook").xpos, [0, 0, opts.hook_offset], atol=1e-9
    )


def test_hover_with_the_rod_holds_position_on_the_weight_share() -> None:
    s = _scenario()
    plant = make_plant(s)
    assert isinstance(plant, QuadrotorPlant)
    x0 = plant.reset()
    for _ in range(100):
        x = plant.step(np.zeros(6))
    np.testing.assert_allclose(x, x0, atol=1e-9)
    sig = plant.signals()
    share = np.repeat(hover_thrust(s), 4)
    np.testing.assert_allclose(sig["rotor_thrust"], share, atol=1e-9)
    np.testing.assert_allclose(share.reshape(2, 4).sum(axis=1), np.array(carried_masses(s)) * 9.81)
    assert not sig["rotor_saturation"].any() and np.abs(sig["tilt"]).max() < 1e-9
    assert np.abs(sig["rod_axial_load"]).max() < 1e-6  # a level rod hanging from two hooks: no axial load


def test_recovers_from_a_tilted_start_to_the_weight_share() -> None:
    # A wrong sign anywhere (mixer, gyro frame, moments) makes this diverge.
    s = _scenario()
    plant = QuadrotorPlant(s)
    plant.reset()
    d = plant.data
    for adr, axis in ((7, (1.0, 0.3, 0.0)), (11, (-0.2, 1.0, 0.0))):
        a = np.asarray(axis) / np.linalg.norm(axis)
        d.qpos[adr : adr + 4] = np.concatenate(([math.cos(0.2)], math.sin(0.2) * a))  # 0.4 rad
    d.qvel[6:12] = [1.0, -0.5, 0.8, 0.3, 0.4, -0.6]
    mujoco.mj_step1(plant.model, d)
    tilts = []
    for _ in range(150):
        plant.step(np.zeros(6))
        tilts.append(plant.signals()["tilt"].max())
    assert tilts[0] > 0.2
    assert tilts[-1] < 1e-3
    thrust = plant.signals()["rotor_thrust"].reshape(2, 4)
    np.testing.assert_allclose(thrust.sum(axis=1), 4 * np.array(hover_thrust(s)), rtol=1e-3)  # the weight share
    np.testing.assert_allclose(thrust, np.repeat(hover_thrust(s), 4).reshape(2, 4), atol=2e-2)  # yaw settling


def _linear_step(tau: float, inertia: float, k_R: float, k_Omega: float) -> tuple[float, float]:
    """90 % rise time and overshoot of the linearised tilt loop to a unit step:
    J th'' = M, tau M' = M_c - M, M_c = -k_R (th - 1) - k_Omega th' (Euler, 10 us, 1.5 s)."""
    dt = 1e-5
    th = om = moment = 0.0
    t90, peak = math.nan, 0.0
    for i in range(1, 150_000):
        m_c = -k_R * (th - 1.0) - k_Omega * om
        moment += dt * (m_c - moment) / tau
        om += dt * moment / inertia
        th += dt * om
        if th >= 0.9 and math.isnan(t90):
            t90 = i * dt
        peak = max(peak, th)
    return t90, peak - 1.0


@pytest.mark.parametrize("tau", [0.01, 0.05])
def test_acceleration_step_is_realised_within_the_lag_and_the_attitude_bandwidth(tau: float) -> None:
    # A step of 2 m/s^2 along x for both drones (the rod translates): the horizontal acceleration
    # follows the tilt, whose loop with the motor lag is third order (tau s^3 + s^2 + 2 zeta w s + w^2
    # with w = 20 rad/s, zeta = 1): 0.19 s to 90 % with tau = 0.01 s; with tau = 0.05 s the lag
    # lowers the damping, the response overshoots and crosses 90 % sooner (0.13 s). Compared with
    # the linearised loop, rise time and overshoot.
    s = _scenario(**{"plant.quadrotor.motor_tau": tau})
    plant = QuadrotorPlant(s)
    plant.reset()
    u = np.array([2.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    realised = []
    for _ in range(150):
        plant.step(u)
        realised.append(plant.signals()["u_realised"].copy())  # a view of the plant's buffer
    r = np.array(realised)
    dt = s.control_dt
    t90 = (np.argmax(r[:, 0] >= 0.9 * 2.0) + 0.5) * dt  # u_realised is the step's mean
    opts = s.plant.options
    expected_t90, expected_overshoot = _linear_step(tau, opts.inertia[0], *opts.attitude_gains)
    assert t90 == pytest.approx(expected_t90, abs=0.02)
    assert r[:, 0].max() / 2.0 - 1.0 == pytest.approx(expected_overshoot, abs=0.04)
    # Held 1.5 s later within 2 %: the rod pulls at the hook 5 cm below the centre of mass, a
    # torque the attitude loop (no integral action) answers with a small attitude offset.
    np.testing.assert_allclose(r[-1], u, atol=0.04)


def test_with_the_hook_at_the_centre_of_mass_the_step_is_held_exactly() -> None:
    s = _scenario(**{"plant.quadrotor.hook_offset": 0.0})
    plant = QuadrotorPlant(s)
    plant.reset()
    u = np.array([2.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    for _ in range(150):
        plant.step(u)
    np.testing.assert_allclose(plant.signals()["u_realised"], u, atol=2e-3)


def test_paper_scenario_on_quadrotors_arrives_and_reports_the_inner_loop(paper_quadrotor: tuple[RunLog, dict]) -> None:
    run, m = paper_quadrotor
    assert m["plant"] == "quadrotor"
    assert m["arrival_time"] is not None and m["arrival_time"] < run.scenario.duration
    assert m["rod_length_max_rel_error"] < 1e-9
    for key in (
        "tilt_max_deg",
        "saturation_fraction",
        "accel_tracking_rms",
        "accel_tracking_max",
        "geometric_clearance",
    ):
        assert key in m
    # attitude transients still saturate the rotors on some steps: counted
    assert 0.0 < m["saturation_fraction"] < 0.5
    a = run.arrays
    assert a["drone_quat"].shape == (run.scenario.steps, 8)
    np.testing.assert_allclose(np.linalg.norm(a["drone_quat"].reshape(-1, 4), axis=1), 1.0, atol=1e-9)
    assert (a["rotor_thrust"] >= 0).all() and (a["rotor_thrust"] <= 8.0 + 1e-9).all()
    # the body rates the attitude loop computes from cvel are the gyros' (logged at the step's end)
    plant = QuadrotorPlant(run.scenario)
    plant.reset()
    for _ in range(20):
        plant.step(np.array([2.0, -1.0, 1.0, 2.0, -1.0, 1.0]))
    R = plant.data.xmat[plant._drone_bodies].reshape(2, 3, 3)
    omega = plant.data.cvel[plant._drone_bodies, 0:3]
    np.testing.assert_allclose(np.einsum("nji,nj->ni", R, omega).ravel(), plant.signals()["body_rates"], atol=1e-12)


def test_paper_scenario_on_quadrotors_flies_within_the_vehicle_bound(paper_quadrotor: tuple[RunLog, dict]) -> None:
    run, m = paper_quadrotor
    s = run.scenario
    # the paper asks for 20 m/s^2 per axis; the quadrotors declare what they can realise
    assert s.input_bound is not None and s.input_bound.requested == 20.0
    assert s.controller.u_max == pytest.approx(fitting_u_max(s), abs=0.01) and s.controller.u_max <= fitting_u_max(s)
    assert m["u_max"] == s.controller.u_max and m["u_max_requested"] == 20.0 and "tilt limit" in m["u_max_reason"]
    on_bound = np.abs(run.arrays["u"]).max(axis=1) >= s.controller.u_max - 1e-9
    assert m["u_max_bound_fraction"] == pytest.approx(on_bound.mean()) and 0.0 < m["u_max_bound_fraction"] < 1.0
    assert np.abs(run.arrays["u"]).max() <= s.controller.u_max + 1e-9
    assert m["contacts"] == 0 and min(m["geometric_clearance"]) > 0.0
    assert m["tilt_max_deg"] < 50.0  # the 45 deg limit holds the desired thrust; the attitude overshoots a little
    # inside the bound the desired force never needs cutting
    assert m["tilt_limit_fraction"] == 0.0 and m["collective_limit_fraction"] == 0.0
    assert m["descent_limit_fraction"] == 0.0


def test_fitting_u_max() -> None:
    s = _scenario()
    # 8 N per rotor, 1.5 kg: the collective bound is 8.15 m/s^2, the 45 deg tilt limit 4.06 m/s^2
    assert fitting_u_max(s) == pytest.approx(9.81 / (math.sqrt(2) + 1))
    wide = _scenario(**{"plant.quadrotor.max_tilt": 60.0})
    assert fitting_u_max(wide) == pytest.approx(9.81 * math.sqrt(3) / (math.sqrt(2) + math.sqrt(3)))
    low = _scenario(**{"plant.quadrotor.max_thrust": 6.0, "plant.quadrotor.max_tilt": 60.0})  # thrust binds
    c = 4 * 6.0 / 1.5
    a = (math.sqrt(3 * c * c - 2 * 9.81**2) - 9.81) / 3
    assert fitting_u_max(low) == pytest.approx(a)
    assert 1.5 * math.sqrt(2 * a * a + (a + 9.81) ** 2) == pytest.approx(4 * 6.0)  # the worst corner uses all thrust


def test_the_input_bound_is_recorded_and_round_trips(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from mj_transport.experiment import write_scenario
    from mj_transport.scenario import parse_scenario, scenario_to_dict

    s = _scenario()
    assert s.input_bound is not None and s.controller.u_max == 4.06
    d = scenario_to_dict(s)
    assert d["controller"]["u_max"] == 20.0  # the file keeps what was asked for ...
    assert parse_scenario(d) == s  # ... and parsing lowers it again
    write_scenario(s, tmp_path / "s.toml")
    assert "controller.u_max = 20 is lowered to 4.06 m/s^2" in (tmp_path / "s.toml").read_text()
    kept = _scenario(**{"plant.quadrotor.limit_u_max": False})
    assert kept.input_bound is None and kept.controller.u_max == 20.0
    below = _scenario(**{"controller.u_max": 3.0})
    assert below.input_bound is None and below.controller.u_max == 3.0  # a bound inside is left alone
    assert load_scenario("paper_quadrotor").input_bound is None


def test_without_the_bound_the_prioritisation_bites_and_is_counted() -> None:
    s = _scenario(**{"plant.quadrotor.limit_u_max": False, "duration": 4.0})
    run = simulate(s)
    m = compute_metrics(run)
    assert "u_max_requested" not in m and s.controller.u_max == 20.0
    assert m["tilt_limit_fraction"] > 0.0 and m["descent_limit_fraction"] > 0.0
    a = run.arrays
    # the logged flags are the commands': the tilt limit bit exactly where M (u + g e3) leans past
    # 45 deg with its vertical part inside [floor, 4 T_max]
    u = a["u"].reshape(-1, 2, 3)
    F = np.asarray(s.believed_masses())[None, :, None] * u
    F[:, :, 2] += np.asarray(s.believed_masses()) * 9.81
    inside = ~(a["descent_limited"].astype(bool) | a["collective_limited"].astype(bool))
    leans = np.hypot(F[:, :, 0], F[:, :, 1]) > F[:, :, 2] * math.tan(math.radians(45.0))
    assert inside.mean() > 0.5
    np.testing.assert_array_equal(a["tilt_limited"].astype(bool)[inside], leans[inside])
    np.testing.assert_array_equal(a["descent_limited"].astype(bool), F[:, :, 2] < 0.1 * 1.5 * 9.81)


def test_quadrotor_plot(paper_quadrotor: tuple[RunLog, dict], tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = plot_quadrotor(paper_quadrotor[0], tmp_path / "quadrotor.png")
    assert path.stat().st_size > 10_000


@pytest.mark.parametrize("limit", [True, False])
def test_rotor_limit_near_hover_fails_honestly(limit: bool) -> None:
    need = max(hover_thrust(_scenario()))
    s = _scenario(**{"plant.quadrotor.max_thrust": 1.1 * need, "plant.quadrotor.limit_u_max": limit, "duration": 8.0})
    assert (s.controller.u_max < 1.0) if limit else (s.controller.u_max == 20.0)  # 0.9 m/s^2 fits 1.1x hover
    run = simulate(s)  # no exception
    m = compute_metrics(run)
    # counted: the rotors saturate (within the bound, the moments find no headroom) or, asked for
    # 20 m/s^2, the collective limit cuts the desired force on most steps
    assert (m["saturation_fraction"] if limit else m["collective_limit_fraction"]) > 0.5
    assert m["arrival_time"] is None or m["contacts"] > 0
    assert m["rotor_thrust_max"] <= 1.1 * need + 1e-9


def test_max_thrust_below_hover_is_rejected_with_the_figure_needed() -> None:
    need = max(hover_thrust(_scenario()))
    assert need == pytest.approx(1.5 * 9.81 / 4)
    with pytest.raises(ScenarioError, match=f"{need:.3f} N per rotor"):
        _scenario(**{"plant.quadrotor.max_thrust": 3.5})


def test_thrust_just_above_hover_leaves_no_bound_and_is_rejected_with_the_figure_needed() -> None:
    """Between hover and the thrust that leaves 0.01 m/s^2 the lowered box would be empty: a
    clear error naming max_thrust (not the controller's ValueError), and the figure it names works."""
    need = max(hover_thrust(_scenario()))
    with pytest.raises(ScenarioError, match=r"plant\.quadrotor\.max_thrust") as exc:
        _scenario(**{"plant.quadrotor.max_thrust": need + 1e-3})
    figure = float(str(exc.value).split("at least ")[1].split(" N")[0])
    assert need < figure < need + 0.01
    assert _scenario(**{"plant.quadrotor.max_thrust": figure}).controller.u_max == pytest.approx(0.01)
    assert _scenario(**{"plant.quadrotor.max_thrust": need + 1e-3, "plant.quadrotor.limit_u_max": False})
    with pytest.raises(ScenarioError, match=r"plant\.quadrotor\.max_tilt") as exc:  # the tilt limit closes it too
        _scenario(**{"plant.quadrotor.max_tilt": 0.01})
    tilt = float(str(exc.value).split("at least ")[1].split(" deg")[0])
    assert _scenario(**{"plant.quadrotor.max_tilt": tilt}).controller.u_max == pytest.approx(0.01)


def test_options_defaults_and_gains_from_the_bandwidth() -> None:
    o = parse_quadrotor_options({}, "plant.quadrotor")
    assert o == QuadrotorOptions()
    assert o.attitude_gains == pytest.approx((0.025 * 20**2, 2 * 20 * 0.025))
    o = parse_quadrotor_options({"inertia": [0.05, 0.05, 0.06]}, "plant.quadrotor")
    assert o.attitude_gains == pytest.approx((0.05 * 400, 2 * 20 * 0.05))
    assert _scenario().plant.options == QuadrotorOptions()
    assert registry.get("quadrotor").keys == QUADROTOR_KEYS


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("arm_length", -0.1, "positive"),
        ("inertia", [0.01, 0.01, 0.05], "sum of the other two"),
        ("inertia", [0.01, 0.01], "3 numbers"),
        ("motor_tau", 0.0, "positive"),
        ("yaw_moment_coefficient", "big", "number"),
        ("hook_offset", -0.01, "non-negative"),
        ("attitude_gains", [10.0, 0.0], "positive"),
        ("attitude_rate", 300.0, "whole number of physics steps"),
        ("attitude_rate", 5000.0, "whole number of physics steps"),
        ("max_tilt", 90.0, "in \\(0, 90\\)"),
        ("max_tilt", 0.0, "positive"),
        ("limit_u_max", "yes", "true or false"),
        ("propellers", 4, "unknown key"),
    ],
)
def test_bad_quadrotor_keys_are_rejected(key: str, value: object, match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as err:
        _scenario(**{f"plant.quadrotor.{key}": value})
    assert f"plant.quadrotor.{key}" in str(err.value)


def _unused(caught: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in caught if issubclass(w.category, UnusedScenarioKeyWarning)]


@pytest.mark.parametrize("kind", ["mujoco", "pointmass"])
def test_a_quadrotor_table_under_another_kind_is_checked_and_a_warning_says_it_is_unused(kind: str) -> None:
    """paper_quadrotor run with --plant mujoco (or pointmass): [plant.quadrotor] was validated,
    then ignored without a word. It still runs, and one warning names the table and the kind;
    the table's values are still checked; a saved scenario holds only the kind's own table."""
    from mj_transport.scenario import scenario_to_dict

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UnusedScenarioKeyWarning)
        s = load_scenario("paper_quadrotor", {"plant.kind": kind})
    assert s.plant.kind == kind and s.plant.options is None and "quadrotor" not in scenario_to_dict(s)["plant"]
    (text,) = _unused(caught)
    assert text.startswith("plant.quadrotor: checked but unused") and f"plant.kind is {kind!r}" in text
    with pytest.raises(ScenarioError, match="in \\(0, 90\\)"):
        load_scenario("paper_quadrotor", {"plant.kind": kind, "plant.quadrotor.max_tilt": 95.0})


def test_the_unused_warning_is_python_s_to_filter_not_a_set_in_the_library() -> None:
    """It was logged once per source, table and kind in a process, through a module-level set:
    a notebook or a campaign worker never heard it again (and tests had to empty the set). Now
    Python's filters decide: by default once per message, every time under "always", never
    under "ignore"; the warning's own category is filtered, not all warnings."""
    quad = {"plant.kind": "mujoco"}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default", UnusedScenarioKeyWarning)
        load_scenario("paper_quadrotor", quad)
        load_scenario("paper_quadrotor", quad)  # the same message: once
    assert len(_unused(caught)) == 1
    for _ in range(2):  # a long-lived process, another session: heard again under a fresh filter
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", UnusedScenarioKeyWarning)
            load_scenario("paper_quadrotor", quad)
            load_scenario("paper_quadrotor", quad)
        assert len(_unused(caught)) == 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.simplefilter("ignore", UnusedScenarioKeyWarning)
        load_scenario("paper_quadrotor", quad)
    assert _unused(caught) == []
    assert issubclass(UnusedScenarioKeyWarning, UserWarning)


def test_no_unused_warning_where_the_table_is_the_kinds_own_or_absent() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UnusedScenarioKeyWarning)
        assert load_scenario("paper_quadrotor").plant.options is not None
        load_scenario("paper", {"plant.kind": "mujoco"})
        load_scenario("paper", {"plant.kind": "quadrotor"})
    assert _unused(caught) == []


def test_run_paper_quadrotor_with_plant_mujoco_runs_and_warns_once(
    tmp_path,
    caplog: pytest.LogCaptureFixture,  # type: ignore[no-untyped-def]
) -> None:
    """One WARNING line of the command's log (not Python's file:line form), in each command."""
    from mj_transport.cli import main

    args = ["run", "paper_quadrotor", "--plant", "mujoco", "--duration", "0.05", "--no-video", "--no-plots"]
    for i in range(2):  # a second command in the same process warns again
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="mj_transport"):
            assert main([*args, "--out", str(tmp_path / str(i))]) == 0
        lines = [r for r in caplog.records if "checked but unused" in r.getMessage()]
        assert len(lines) == 1 and lines[0].levelno == logging.WARNING
        assert lines[0].getMessage().startswith("plant.quadrotor: checked but unused")
        assert (tmp_path / str(i) / "metrics.json").is_file()


def test_a_campaign_that_parses_its_scenario_for_every_run_warns_once(
    tmp_path,
    caplog: pytest.LogCaptureFixture,  # type: ignore[no-untyped-def]
) -> None:
    from mj_transport.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text(
        'name = "w"\nbase = "paper_quadrotor"\nruns = 2\nseed = 1\n[set]\n"plant.kind" = "mujoco"\nduration = 0.05\n'
    )
    with caplog.at_level(logging.WARNING, logger="mj_transport"):
        main(["campaign", str(spec), "--workers", "1", "--out", str(tmp_path / "o")])
    assert len([r for r in caplog.records if "checked but unused" in r.getMessage()]) == 1


def test_a_physics_dt_given_to_a_kind_without_a_physics_step_warns_that_it_is_unused() -> None:
    """plant.physics_dt = 0.0005 on pointmass did nothing, without a word (only options tables
    warned). Now one warning names the key and the kind; the default, which every saved
    scenario.toml writes and paper.toml states, says nothing, nor does any value on a kind with a
    physics step."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UnusedScenarioKeyWarning)
        load_scenario("paper", {"plant.kind": "pointmass"})  # physics_dt = 0.001 in the file: the default
        load_scenario("deadlock")  # pointmass, no physics_dt
        load_scenario("paper", {"plant.physics_dt": 0.0005})  # mujoco: used
        assert _unused(caught) == []
        s = load_scenario("paper", {"plant.kind": "pointmass", "plant.physics_dt": 0.0005})
    (text,) = _unused(caught)
    assert s.plant.physics_dt == 0.0005
    assert text.startswith("plant.physics_dt: given (0.0005 s) but unused") and "'pointmass'" in text


def test_attitude_rate_below_the_physics_rate_runs_the_loop_less_often() -> None:
    s = _scenario(**{"plant.quadrotor.attitude_rate": 200.0})
    plant = QuadrotorPlant(s)
    assert plant.n_att == 5
    plant.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(50):
            plant.step(np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0]))
    assert plant.signals()["u_realised"][0] > 0.5


def test_wind_and_drag_act_on_the_drones_as_on_the_mujoco_plant() -> None:
    # Level drones (u = 0), a 1.5 N wind on each along x, theta = 1 N s/m: each drone with half the
    # rod (1.5 kg) obeys M v' = w - theta v, v(t) = (w / theta) (1 - exp(-theta t / M)). The hook
    # at the centre of mass: below it, the rod's reaction at the hook would tilt the drones by
    # 2 mrad (the attitude loop has no integral action) and add 2 % through the thrust.
    s = _scenario(**{"plant.wind": [1.5, 0.0, 0.0], "plant.quadrotor.hook_offset": 0.0})
    plant = QuadrotorPlant(s)
    plant.reset()
    for _ in range(50):
        x = plant.step(np.zeros(6))
    v = 1.5 * (1.0 - math.exp(-0.5 / 1.5))
    np.testing.assert_allclose(x[[3, 9]], v, rtol=1e-3)
    np.testing.assert_allclose(x[[4, 5, 10, 11]], 0.0, atol=1e-6)
    assert plant.signals()["tilt"].max() < 1e-6  # the attitude loop holds the drones level


def test_every_physics_step_in_contact_is_counted() -> None:
    # The collision scenario (no safety filter, an obstacle on the straight path) on quadrotors: the
    # plant's count of physics steps in contact equals a count taken after every single physics
    # step of the same flight (dm_control physics, bit for bit the plant's states, same pairs).
    from mj_transport.env import load as load_env

    s = load_scenario("collision", {**QUAD, "duration": 3.0})
    run = simulate(s)
    m = compute_metrics(run)
    assert m["contacts"] > 20
    env = load_env(s)
    env.reset()
    physics = env.physics
    obstacles = {int(physics.model.ptr.geom(f"obstacle_{i}").id) for i in range(len(s.obstacles))}
    counted = 0
    for u in run.arrays["u"]:
        physics.set_command(u)
        for _ in range(10):
            physics.step(1)
            d = physics.data.ptr
            counted += any(int(g) in obstacles for g in d.contact.geom[: d.ncon].ravel())
    assert counted == int(run.arrays["contact_steps"].sum())


_LOGGED_STEP_NAMES = {
    "rod_axial_load",
    "contact_steps",
    "penetration",
    "other_contact_steps",
    "drone_quat",
    "body_rates",
    "tilt",
    "tilt_max",
    "rotor_thrust",
    "rotor_command",
    "rotor_saturation",
    "u_realised",
    "tilt_limited",
    "collective_limited",
    "descent_limited",
}


def _logged_and_per_step(plant: QuadrotorPlant, us: list[np.ndarray]) -> tuple[dict, dict]:
    """What the loop logs (log_initial_signals, log_signals of every step, then run_signals), and
    initial_signals() with signals() of each step."""
    xs = [plant.reset()]
    logged: dict[str, list[np.ndarray]] = {name: [np.array(v)] for name, v in plant.log_initial_signals().items()}
    kept: dict[str, list[np.ndarray]] = {name: [v.copy()] for name, v in plant.initial_signals().items()}
    for u in us:
        xs.append(plant.step(u))
        for name, value in plant.signals().items():
            kept.setdefault(name, []).append(np.array(value))
        for name, value in plant.log_signals().items():
            logged.setdefault(name, []).append(np.array(value))
    series = {"x": np.array(xs), **{name: np.array(rows) for name, rows in logged.items()}}
    run = plant.run_signals(series)
    assert not set(run) & set(series)  # as the loop refuses
    return {**series, **run}, {name: np.array(rows) for name, rows in kept.items()}


def test_the_logged_signals_equal_the_per_step_signals_bit_for_bit() -> None:
    """log_signals keeps two rows a step and run_signals gives every signal of signals() from them
    (the tilt, the rod load, the limit flags computed after the run): the same names, shapes,
    dtypes and bits as signals() of each step and initial_signals(), under a gust, a delay and a
    drag jump, in contact with an obstacle, past the rows made for the scenario's steps, and from
    a reset on after a run that touched."""
    s = load_scenario(
        "collision",
        {
            **QUAD,
            "duration": 0.5,
            "plant.gust.intensity": 0.5,
            "plant.input_delay": 0.02,
            "plant.drag_schedule": [[0.1, [0.9, 1.0, 1.1, 1.2, 1.3, 1.4]]],
        },
    )
    plant = QuadrotorPlant(s)
    assert plant._logs_rows
    sideways, up = np.tile([8.0, 0.0, -5.0], 2), np.tile([0.0, 0.0, 15.0], 2)  # beyond the tilt, the collective limit
    toward = np.tile([1.5, 1.9, 1.9], 2)  # toward the obstacle: a contact from about step 250 on
    runs = ([sideways] * 3 + [up] * 2 + [toward] * 225 + [np.zeros(6)] * 70, [np.zeros(6)] * 20)
    for us, touched in zip(runs, (True, False), strict=True):
        out, kept = _logged_and_per_step(plant, us)
        assert plant.log_signals() == {} and plant.log_initial_signals() == {}
        assert set(kept) == {*_LOGGED_STEP_NAMES, "qpos", "qvel"}
        for name, value in kept.items():
            assert out[name].dtype == value.dtype and out[name].shape == value.shape, name
            np.testing.assert_array_equal(out[name], value, err_msg=name)
        assert (kept["contact_steps"].sum() > 0) == touched
        assert len(us) > s.steps or not touched  # the first run grows the rows
        flags = [bool(out[f"{name}_limited"].any()) for name in ("tilt", "collective", "descent")]
        assert flags == [touched, touched, False], flags  # the flags are not all zero


def _step_rows(plant: QuadrotorPlant) -> int:
    """Rows of the MuJoCo plant's per-step buffers that the quadrotor plant never writes: its
    rod-force rows and its saved starts past the first (the reset's)."""
    return len(plant._load_f_int) + len(plant._load_f_act) + len(plant._starts) - 1


def test_the_plant_holds_no_rod_force_or_start_rows_it_never_writes() -> None:
    """The quadrotor plant's log keeps its own rows: it holds none of the MuJoCo plant's rod-force
    rows (12 floats a step) and only the start's saved state, also after a run past the rows made
    for the scenario's steps; the rod load is logged all the same (its bits are checked above).
    Before, it held a row of each for every step of the scenario."""
    s = _scenario(duration=0.1)
    plant = QuadrotorPlant(s)
    assert _step_rows(plant) == 0
    out, kept = _logged_and_per_step(plant, [np.tile([1.0, -0.5, 0.5], 2)] * (s.steps + 5))
    np.testing.assert_array_equal(out["rod_axial_load"], kept["rod_axial_load"])
    assert _step_rows(plant) == 0 and len(plant._log_rows) > s.steps


class _OwnSignalsQuadrotor(QuadrotorPlant):
    """A plant kind on the quadrotor plant that adds a signal of its own."""

    def signals(self) -> dict[str, np.ndarray]:
        return {**super().signals(), "thrust_sum": np.array(self._rotor_act.sum())}


class _OwnStepQuadrotor(QuadrotorPlant):
    """A plant kind on the quadrotor plant whose step() is its own (here: the plant's, doubled)."""

    def step(self, u: np.ndarray) -> np.ndarray:
        return super().step(0.5 * u)


@pytest.mark.parametrize("cls", [_OwnSignalsQuadrotor, _OwnStepQuadrotor])
def test_a_subclass_with_its_own_signals_or_step_logs_what_its_signals_give(cls: type[QuadrotorPlant]) -> None:
    """A subclass's own signals() is logged as it is (the kept rows would miss what it adds); a
    subclass whose step() is its own keeps the rows as the plant does, read after its step."""
    s = _scenario(duration=0.1)
    plant = cls(s)
    assert plant._logs_rows == (cls is _OwnStepQuadrotor)
    out, kept = _logged_and_per_step(plant, [np.tile([1.0, -0.5, 0.5], 2)] * s.steps)
    for name, value in kept.items():
        np.testing.assert_array_equal(out[name], value, err_msg=name)
    assert ("thrust_sum" in out) == (cls is _OwnSignalsQuadrotor)
    assert _step_rows(plant) == 0  # neither logs through the MuJoCo plant's rows
