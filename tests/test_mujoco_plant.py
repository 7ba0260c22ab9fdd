"""MujocoPlant: agrees with model (24) where it should, reports contacts and divergence, measures loads."""

from __future__ import annotations

import numpy as np
import pytest

from mj_transport.contacts import geom_ids, geometric_clearance, summarize_contacts
from mj_transport.plants import PlantDivergedError, make_plant
from mj_transport.plants.mujoco_plant import MujocoPlant, obstacle_geom_ids, transport_geom_ids
from mj_transport.plants.pointmass import PointMassPlant
from mj_transport.scenario import load_scenario, segment_clearance

AGREEMENT_TOL = 1e-3  # [m] drone positions, MuJoCo vs model (24), over 1 s at dt = 0.0005 s


@pytest.fixture(scope="module")
def paper_plant() -> MujocoPlant:
    return MujocoPlant(load_scenario("paper", {"plant.kind": "mujoco"}))


def test_make_plant_and_protocol(paper_plant: MujocoPlant) -> None:
    s = load_scenario("paper", {"plant.kind": "mujoco"})
    plant = make_plant(s)
    assert isinstance(plant, MujocoPlant) and plant.kind == "mujoco"
    tr = s.transport
    assert plant.model_masses == (tr.drone_mass[0] + tr.rod_mass / 2, tr.drone_mass[1] + tr.rod_mass / 2)
    assert plant.collision_radius == pytest.approx(0.15)
    x0 = plant.reset()
    np.testing.assert_allclose(x0, np.concatenate((tr.start[0], [0, 0, 0], tr.start[1], [0, 0, 0])))
    init = plant.initial_signals()
    assert init["qpos"].shape == (plant.model.nq,) and init["qvel"].shape == (plant.model.nv,)
    x1 = plant.step(np.zeros(6))
    np.testing.assert_allclose(x1, x0, atol=1e-9)  # hover: gravity compensated exactly
    sig = plant.signals()
    n_obs = len(s.obstacles)
    shapes = {k: v.shape for k, v in sig.items()}
    assert shapes == {
        "qpos": (15,),
        "qvel": (12,),
        "rod_axial_load": (2,),
        "contact_steps": (n_obs,),
        "penetration": (n_obs,),
        "other_contact_steps": (),
    }
    assert all(np.isfinite(v).all() for v in sig.values())
    plant.close()


def test_agrees_with_point_mass_model_in_translation() -> None:
    dt = 0.0005
    overrides = {
        "plant.gravity": 0.0,
        "transport.rod_mass": 1e-6,
        "plant.physics_dt": dt,
        "control_dt": dt,
        "plant.drag": [0.7, 1.3, 0.4, 0.7, 1.3, 0.4],
    }
    s = load_scenario("paper", overrides)
    mj = MujocoPlant(s)
    # The point-mass model of the same transport: drones carrying their share of the rod.
    same = {"plant.kind": "pointmass", "transport.drone_mass": list(mj.model_masses), "transport.rod_mass": 0.0}
    pm_overrides = {k: v for k, v in overrides.items() if k != "plant.physics_dt"}  # unused there: it warns
    pm = PointMassPlant(load_scenario("paper", {**pm_overrides, **same}))
    x_mj, x_pm = mj.reset(), pm.reset()
    err = 0.0
    for k in range(round(1.0 / dt)):
        t = k * dt
        a = np.array([3.0 * np.sin(2 * t), 2.0 * np.cos(3 * t), 1.5])
        u = np.concatenate((a, a))  # identical accelerations: a pure translation, rod length kept
        x_mj, x_pm = mj.step(u), pm.step(u)
        err = max(err, float(np.max(np.abs(x_mj[[0, 1, 2, 6, 7, 8]] - x_pm[[0, 1, 2, 6, 7, 8]]))))
    assert np.linalg.norm(x_mj[3:6]) > 0.5  # it did move
    assert err < AGREEMENT_TOL, err
    np.testing.assert_allclose(x_mj[3:6], x_pm[3:6], atol=AGREEMENT_TOL)


def test_nan_input_raises_with_time(paper_plant: MujocoPlant) -> None:
    paper_plant.reset()
    paper_plant.step(np.zeros(6))
    with pytest.raises(PlantDivergedError, match=r"t = 0\.010 s"):
        paper_plant.step(np.array([np.nan, 0, 0, 0, 0, 0]))


def test_huge_input_raises_with_time_and_warning(paper_plant: MujocoPlant) -> None:
    paper_plant.reset()
    with pytest.raises(PlantDivergedError, match=r"from t = 0\.000 s to 0\.010 s.*mjWARN_BADCTRL"):
        paper_plant.step(np.full(6, 1e12))
    paper_plant.reset()  # a reset clears the error state
    paper_plant.step(np.zeros(6))


@pytest.mark.parametrize(("field", "index", "value"), [("qpos", 0, np.nan), ("qvel", 3, np.inf), ("qpos", 2, 2e10)])
def test_a_non_finite_state_raises_through_mujocos_warning(
    paper_plant: MujocoPlant, field: str, index: int, value: float
) -> None:
    """The plant checks MuJoCo's warnings alone: a NaN, infinite or huge (beyond 1e10) position
    or velocity warns (MuJoCo checks both in every physics step), and the step raises naming its
    time and the warning."""
    paper_plant.reset()
    paper_plant.step(np.zeros(6))
    getattr(paper_plant.data, field)[index] = value
    with pytest.raises(PlantDivergedError, match=r"from t = 0\.010 s to 0\.020 s.*mjWARN_BAD"):
        paper_plant.step(np.zeros(6))
    paper_plant.reset()


def test_rod_axial_load_sign(paper_plant: MujocoPlant) -> None:
    m1, m2 = paper_plant.model_masses
    for sign in (1.0, -1.0):
        paper_plant.reset()
        a = 2.0 * sign
        # Drone 1 at the rod's -x end pulled toward -x, drone 2 toward +x: tension m*a on each end.
        u = np.array([-a / m1, 0, 0, a / m2, 0, 0])  # forces -a and +a [N]
        for _ in range(30):
            paper_plant.step(u)
        load = paper_plant.signals()["rod_axial_load"]
        np.testing.assert_allclose(load, [sign * 2.0, sign * 2.0], rtol=1e-6)


_KEPT = ("rod_axial_load", "contact_steps", "penetration", "other_contact_steps")  # one row a step
_STATES = ("qpos", "qvel")  # one row a state, the start's first


def test_the_logged_states_load_and_contacts_equal_the_per_step_signals_bit_for_bit() -> None:
    """log_signals and log_initial_signals give nothing: the plant keeps the forces, the contact
    rows and the start of every step, and run_signals gives every state's qpos and qvel (the
    start's included), every step's rod load (computed in one pass) and contact signals: the same
    bits as initial_signals() and signals() of each step, also past the rows made for the
    scenario's steps, and from a reset on, where a run before it touched the obstacle."""
    s = load_scenario("paper", {"plant.kind": "mujoco", "duration": 0.3})
    plant = MujocoPlant(s)
    toward = np.tile([3.5, 2.5, 2.0], 2)  # toward obstacle 2: contacts from step 130 on
    for steps, push in ((s.steps + 150, True), (160, False)):  # the rows grow; a reset starts them again
        xs = [plant.reset()]
        assert plant.log_initial_signals() == {}
        kept: dict[str, list[np.ndarray]] = {name: [] for name in _KEPT}
        kept.update({name: [value] for name, value in plant.initial_signals().items()})
        for _ in range(steps):
            xs.append(plant.step(toward if push else np.zeros(6)))  # then hover: no contact
            full = plant.signals()
            assert plant.log_signals() == {} and set(full) == {*_KEPT, *_STATES}
            for name in full:
                kept[name].append(full[name].copy())
        out = plant.run_signals({"x": np.array(xs)})
        for name in (*_KEPT, *_STATES):
            np.testing.assert_array_equal(out[name], np.array(kept[name]), err_msg=name)
        assert out["geometric_clearance"].shape == (steps + 1, len(s.obstacles))
        assert (np.array(kept["contact_steps"]).sum() > 0) == push  # the first run touched, the second not
        # the rod load's forces and the starts are kept here, a row a step (a row a state)
        assert len(plant._load_f_int) == len(plant._load_f_act) >= steps and len(plant._starts) > steps
    plant.reset()
    out = plant.run_signals({"x": np.array(xs[:1])})
    assert not set(_KEPT) & set(out) and out["qpos"].shape == (1, plant.model.nq)  # no step since the reset


def test_contact_with_obstacle_is_counted() -> None:
    s = load_scenario("paper", {"plant.kind": "mujoco"})
    plant = MujocoPlant(s)
    plant.reset()
    steps = np.zeros((150, len(s.obstacles)))
    pen = np.zeros_like(steps)
    u = np.tile([3.5, 2.5, 2.0], 2)  # straight toward obstacle 2 at (-0.5, -2.5, -3)
    for k in range(150):
        plant.step(u)
        sig = plant.signals()
        steps[k], pen[k] = sig["contact_steps"], sig["penetration"]
    assert steps[:, 2].sum() > 0 and pen[:, 2].max() > 0
    assert steps[:, [0, 1, 3]].sum() == 0
    assert np.all(steps <= plant.n_sub)
    summary = summarize_contacts(steps, pen, s.control_dt, s.plant.physics_dt)
    assert summary["contacts"] == int(steps.sum())
    assert summary["contact_steps_per_obstacle"][2] == int(steps[:, 2].sum())
    assert summary["max_penetration"][2] == pytest.approx(pen[:, 2].max())
    first = int(np.flatnonzero(steps[:, 2])[0])
    assert summary["first_contact_time"] == [None, None, pytest.approx(first * s.control_dt), None]
    # MuJoCo's own distance agrees: the transport geometry penetrates obstacle 2 at first contact.
    qpos = plant.signals()["qpos"][None, :]
    clear = geometric_clearance(plant.model, qpos, obstacle_geom_ids(plant.model), transport_geom_ids(plant.model))
    assert clear.shape == (1, 4) and clear[0, 2] < 0.05


def test_floor_contact_is_other_contact() -> None:
    s = load_scenario("paper", {"plant.kind": "mujoco"})
    plant = MujocoPlant(s)
    plant.reset()
    other = 0.0
    for _ in range(120):  # 1.5 m down to the floor at 5 m/s^2
        plant.step(np.array([0, 0, -5.0, 0, 0, -5.0]))
        sig = plant.signals()
        other += float(sig["other_contact_steps"])
        assert sig["contact_steps"].sum() == 0
    assert other > 0


def test_geometric_clearance_at_start(paper_plant: MujocoPlant) -> None:
    s = paper_plant.scenario
    m = paper_plant.model
    obs = geom_ids(m, [f"obstacle_{i}" for i in range(len(s.obstacles))])
    np.testing.assert_array_equal(obs, obstacle_geom_ids(m))
    tr = geom_ids(m, ["rod_collision", "drone1_collision", "drone2_collision"])
    paper_plant.reset()
    qpos = paper_plant.initial_signals()["qpos"]
    clear = geometric_clearance(m, np.stack((qpos, qpos)), obs, tr)
    assert clear.shape == (2, len(s.obstacles))
    p1, p2 = (np.asarray(p, dtype=float) for p in s.transport.start)
    seg = np.array([segment_clearance(p1, p2, np.asarray(o.center), o.radius) for o in s.obstacles])
    r = paper_plant.collision_radius
    assert np.all(clear > 0)
    # Between the bounds: the drone spheres reach r beyond the segment, the rod less.
    assert np.all(clear[0] >= seg - r - 1e-6) and np.all(clear[0] <= seg + 1e-6)
    # Here the nearest point of each obstacle to the rod is a drone centre, so it is exactly seg - r.
    np.testing.assert_allclose(clear[0], seg - r, atol=1e-3)


def test_summarize_no_contacts() -> None:
    out = summarize_contacts(np.zeros((5, 2)), np.zeros((5, 2)), 0.01, 0.001)
    assert out == {
        "contacts": 0,
        "contact_steps_per_obstacle": [0, 0],
        "max_penetration": [0.0, 0.0],
        "first_contact_time": [None, None],
        "contact_time": [0.0, 0.0],
    }


def test_summarize_contacts_by_hand() -> None:
    """Physics steps in contact per control step: time in contact is their count times the physics
    step (not the control step), the first contact the start of its control step."""
    steps = np.array([[0, 3], [2, 0], [0, 1]])
    pen = np.array([[0.0, 0.004], [0.001, 0.0], [0.0, 0.002]])
    out = summarize_contacts(steps, pen, 0.01, 0.001)
    assert out["contacts"] == 6 and out["contact_steps_per_obstacle"] == [2, 4]
    assert out["contact_time"] == [pytest.approx(0.002), pytest.approx(0.004)]
    assert out["first_contact_time"] == [pytest.approx(0.01), pytest.approx(0.0)]
    assert out["max_penetration"] == [pytest.approx(0.001), pytest.approx(0.004)]


def test_physics_steps_in_one_call_give_the_same_run_and_every_contact() -> None:
    """The control step's middle physics steps run as one call, and a step in which any physics
    step had a contact (MuJoCo's maxuse_con) is redone one physics step at a time from its saved
    start. Against a plant that always steps one at a time (its ``_dirty`` flag forced, the
    path taken after a touching step): the same states bit for bit, the same contact counts and
    penetrations per control step, through an obstacle and across the floor; and the one-call
    path is the one taken while nothing touches."""
    s = load_scenario("paper", {"plant.kind": "mujoco"})
    fast, slow = MujocoPlant(s), MujocoPlant(s)
    calls = {"redo": 0}
    real_set_state = __import__("mujoco").mj_setState

    def counting_set_state(*args: object) -> None:
        calls["redo"] += 1
        real_set_state(*args)

    import mujoco

    def integration_state(plant: MujocoPlant) -> np.ndarray:
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        out = np.empty(mujoco.mj_stateSize(plant.model, spec))
        mujoco.mj_getState(plant.model, plant.data, out, spec)
        return out

    touched = 0
    inputs = [np.tile([3.5, 2.5, 2.0], 2)] * 150 + [np.array([0, 0, -5.0, 0, 0, -5.0])] * 150  # obstacle, then floor
    try:
        mujoco.mj_setState = counting_set_state
        for u in inputs:
            slow._dirty = True  # one physics step at a time, always
            xs, xf = slow.step(u), fast.step(u)
            assert np.array_equal(xs, xf)
            # All of MuJoCo's state, inputs and warm start included: a redo restores what it needs.
            assert np.array_equal(integration_state(slow), integration_state(fast))
            a, b = slow.signals(), fast.signals()
            for key in ("contact_steps", "penetration", "other_contact_steps", "qvel", "rod_axial_load"):
                assert np.array_equal(a[key], b[key]), key
            touched += bool(a["contact_steps"].sum() + a["other_contact_steps"])
    finally:
        mujoco.mj_setState = real_set_state
    assert touched > 20  # both the obstacle and the floor were hit
    assert 0 < calls["redo"] <= touched  # a redo only where a physics step touched (each first such step)


def test_a_redone_control_step_counts_its_warnings_once() -> None:
    """A control step that touches (so it is redone one physics step at a time) and warns
    (an input of 1e12 N): the message counts the warnings as the plant that always steps one at a
    time does (the first pass's were counted as well before: x20 against x10)."""
    s = load_scenario("paper", {"plant.kind": "mujoco"})
    u = np.tile([3.5, 2.5, 2.0], 2)  # toward obstacle 2
    probe = MujocoPlant(s)
    first = next(k for k in range(300) if probe.step(u) is not None and probe.signals()["contact_steps"].sum())
    messages = []
    for always_one in (False, True):
        plant = MujocoPlant(s)
        for _ in range(first):
            plant._dirty = plant._dirty or always_one
            plant.step(u)
        plant._dirty = plant._dirty or always_one
        with pytest.raises(PlantDivergedError) as exc:
            plant.step(np.full(6, 1e12))
        messages.append(str(exc.value))
    assert "mjWARN_BADCTRL x10" in messages[1]
    assert messages[0] == messages[1]


@pytest.mark.parametrize(("kind", "short"), [("mujoco", 0.25), ("quadrotor", 0.5)])
def test_a_rod_shorter_than_the_drones_says_their_geometry_overlaps(
    kind: str, short: float, caplog: pytest.LogCaptureFixture
) -> None:
    """Drone-drone contact is never tested (only the transport against obstacles and floor), so a rod
    shorter than twice the drones' collision radius flew two drones through each other without a
    word; now one warning line says so. The paper's 1 m rod warns on neither plant."""
    from mj_transport.loop import simulate

    pose = {"center": [-3.5, -5.0, -5.0], "direction": [1.0, 0.0, 0.0]}
    goal = {"center": [3.5, 4.0, 4.0], "direction": [1.0, 0.0, 0.0]}
    for length, warned in ((short, True), (1.0, False)):
        caplog.clear()
        s = load_scenario(
            "paper",
            {
                "plant.kind": kind,
                "duration": 0.01,
                "transport.rod_length": length,
                "transport.start": pose,
                "transport.goal": goal,
            },
        )
        with caplog.at_level("WARNING", logger="mj_transport"):
            run = simulate(s)
        lines = [r.getMessage() for r in caplog.records if "overlap" in r.getMessage()]
        assert len(lines) == int(warned), lines
        if warned:
            assert f"{length:g} m" in lines[0] and f"{2 * run.collision_radius:.3f} m" in lines[0], lines


def test_the_drag_schedule_sets_the_actuator_bias_of_every_step() -> None:
    """The plant rewrites the actuators' drag bias only at the steps where the schedule changes it
    (a set of steps made once): during every step the bias is -theta of that step, with a value at
    t = 0, a return to the starting drag, past the scenario's steps and again after a reset."""
    drag = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
    sched = [[0.0, [0.4] * 6], [0.05, drag], [0.08, [0.7, 0.7, 0.7, 0.2, 0.2, 0.2]]]
    s = load_scenario(
        "paper", {"plant.kind": "mujoco", "duration": 0.1, "plant.drag": drag, "plant.drag_schedule": sched}
    )
    plant = MujocoPlant(s)
    theta = plant.disturbances.theta_steps
    assert sorted(plant.disturbances.drag_changes) == [0, 5, 8]
    bias = plant.model.actuator_biasprm[plant._act_slice, 2]
    for _ in range(2):
        plant.reset()
        assert np.array_equal(bias, -np.asarray(drag))
        for k in range(s.steps + 4):
            plant.step(np.zeros(6))
            assert np.array_equal(bias, -theta[min(k, s.steps - 1)]), k


class _OwnStepPlant(MujocoPlant):
    """A plant kind of one's own on the MuJoCo plant, whose step() is its own (the calls of the
    plant's one-step-at-a-time path): it saves no control step's start."""

    kind = "own_step"

    def step(self, u: np.ndarray) -> np.ndarray:
        u = self._begin_step(u)
        self.force_map(u, self._ctrl_view)
        self._physics(self.model, self.data, record=True)
        return self._end_step(u)


def test_a_subclass_with_its_own_step_logs_its_states_from_its_signals() -> None:
    """The saved starts feed the log's qpos and qvel only where MujocoPlant.step saved them: a
    subclass whose step() is its own logs them from signals() as before (the quadrotor's way),
    and run_signals' states are the plant's, not the unwritten rows of the starts' buffer."""
    s = load_scenario("paper", {"plant.kind": "mujoco", "duration": 0.2})
    plant = _OwnStepPlant(s)
    xs = [plant.reset()]
    logged: dict[str, list[np.ndarray]] = {}
    for name, value in plant.log_initial_signals().items():
        logged.setdefault(name, []).append(np.array(value))
    kept = {name: [value] for name, value in plant.initial_signals().items()}
    for _ in range(s.steps):
        xs.append(plant.step(np.tile([1.0, 0.5, 0.2], 2)))
        for name, value in plant.log_signals().items():
            logged.setdefault(name, []).append(np.array(value))
        for name in _STATES:
            kept[name].append(plant.signals()[name].copy())
    series = {"x": np.array(xs), **{name: np.array(rows) for name, rows in logged.items()}}
    out = {**series, **plant.run_signals(series)}
    for name in _STATES:
        np.testing.assert_array_equal(out[name], np.array(kept[name]), err_msg=name)
    assert MujocoPlant(s)._keeps_starts and not plant._keeps_starts
