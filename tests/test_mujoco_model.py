"""The MJCF model: compiles, is fully named, is stable, keeps the rod rigid, applies the true drag."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mj_transport.mjcf_model import (
    ACTUATOR_NAMES,
    FLOOR_BELOW,
    SCENE_XML,
    TRANSPORT_COLLISION_GEOMS,
    ForceMap,
    build_model,
    build_spec,
    carried_masses,
    collision_radius,
    rod_quaternion,
    scene_xml,
)
from mj_transport.scenario import load_scenario

_OBJ_COUNTS = {
    mujoco.mjtObj.mjOBJ_BODY: "nbody",
    mujoco.mjtObj.mjOBJ_JOINT: "njnt",
    mujoco.mjtObj.mjOBJ_GEOM: "ngeom",
    mujoco.mjtObj.mjOBJ_SITE: "nsite",
    mujoco.mjtObj.mjOBJ_ACTUATOR: "nu",
    mujoco.mjtObj.mjOBJ_SENSOR: "nsensor",
    mujoco.mjtObj.mjOBJ_CAMERA: "ncam",
    mujoco.mjtObj.mjOBJ_LIGHT: "nlight",
    mujoco.mjtObj.mjOBJ_KEY: "nkey",
}


@pytest.fixture(scope="module")
def scenario():  # type: ignore[no-untyped-def]
    return load_scenario("paper", {"plant.kind": "mujoco"})


@pytest.fixture(scope="module")
def model(scenario) -> mujoco.MjModel:  # type: ignore[no-untyped-def]
    return build_model(scenario)


def _drone_gap(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    a = data.site("drone1_site").xpos
    b = data.site("drone2_site").xpos
    return float(np.linalg.norm(a - b))


def test_bare_scene_compiles_and_steps_without_warnings() -> None:
    model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("rest").id)
    mujoco.mj_step(model, data, 1000)
    assert not data.warning.number.any()
    assert model.opt.density == 0.0 and model.opt.viscosity == 0.0
    assert model.vis.global_.offwidth >= 1920 and model.vis.global_.offheight >= 1080


def test_every_element_is_named(model: mujoco.MjModel) -> None:
    for obj, count in _OBJ_COUNTS.items():
        names = [mujoco.mj_id2name(model, obj, i) for i in range(getattr(model, count))]
        assert all(names), f"unnamed {obj.name}: {names}"
        assert len(set(names)) == len(names), f"duplicate {obj.name} names"


def test_cameras(model: mujoco.MjModel) -> None:
    assert model.ncam >= 2
    assert model.camera("follow").mode == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    assert model.camera("overview").mode == mujoco.mjtCamLight.mjCAMLIGHT_FIXED


def test_scenario_values(model: mujoco.MjModel, scenario) -> None:  # type: ignore[no-untyped-def]
    tr = scenario.transport
    assert model.opt.timestep == scenario.plant.physics_dt
    np.testing.assert_allclose(model.opt.gravity, [0, 0, -scenario.plant.gravity])
    assert model.body("rod").mass[0] == pytest.approx(tr.rod_mass)
    assert model.body("drone1").mass[0] == pytest.approx(tr.drone_mass[0])
    assert model.body("drone2").mass[0] == pytest.approx(tr.drone_mass[1])
    np.testing.assert_allclose(model.actuator_biasprm[:, 2], -np.asarray(scenario.plant.drag))
    assert [model.actuator(i).name for i in range(6)] == list(ACTUATOR_NAMES)
    n_obs = len(scenario.obstacles)
    for i, o in enumerate(scenario.obstacles):
        g = model.geom(f"obstacle_{i}")
        assert g.size[0] == pytest.approx(o.radius)
        np.testing.assert_allclose(g.pos, o.center)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_{n_obs}") == -1
    # Collisions: exactly transport collision geom x (obstacle or floor), by explicit pairs.
    transport = {model.geom(n).id for n in TRANSPORT_COLLISION_GEOMS}
    world = {model.geom(f"obstacle_{i}").id for i in range(n_obs)} | {model.geom("floor").id}
    pairs = {frozenset((int(a), int(b))) for a, b in zip(model.pair_geom1, model.pair_geom2, strict=True)}
    assert pairs == {frozenset((a, b)) for a in transport for b in world}
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()  # no broad phase
    assert set(model.pair_dim) == {3}
    np.testing.assert_allclose(model.site("goal1").pos, tr.goal[0])
    np.testing.assert_allclose(model.site("goal2").pos, tr.goal[1])
    lowest = min(min(p[2] for p in (*tr.start, *tr.goal)), min(o.center[2] - o.radius for o in scenario.obstacles))
    assert model.geom("floor").pos[2] == pytest.approx(lowest - FLOOR_BELOW)


def test_rest_pose_is_the_start(model: mujoco.MjModel, scenario) -> None:  # type: ignore[no-untyped-def]
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("rest").id)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.site("drone1_site").xpos, scenario.transport.start[0], atol=1e-12)
    np.testing.assert_allclose(data.site("drone2_site").xpos, scenario.transport.start[1], atol=1e-12)
    np.testing.assert_allclose(model.key("rest").qpos, model.qpos0)


@pytest.mark.parametrize("direction", [(1, 0, 0), (-1, 0, 0), (0, 0, 1), (0.3, -0.5, 0.8)])
def test_start_in_any_direction(direction: tuple[float, float, float]) -> None:
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    p1 = np.array([-4.0, -5.0, -5.0])
    p2 = p1 + d
    s = load_scenario("paper", {"transport.start": [p1.tolist(), p2.tolist()]})
    model = build_model(s)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.site("drone1_site").xpos, p1, atol=1e-9)
    np.testing.assert_allclose(data.site("drone2_site").xpos, p2, atol=1e-9)
    q = rod_quaternion(p1, p2)
    assert np.linalg.norm(q) == pytest.approx(1.0)


def test_steps_without_warnings_and_rod_length_is_exact(model: mujoco.MjModel, scenario) -> None:  # type: ignore[no-untyped-def]
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("rest").id)
    rng = np.random.default_rng(0)
    gaps = []
    for k in range(1000):
        if k % 50 == 0:
            data.ctrl[:] = model.key("rest").ctrl + rng.normal(0.0, 5.0, 6)
        mujoco.mj_step(model, data)
        gaps.append(_drone_gap(model, data))
    assert not data.warning.number.any()
    assert np.max(np.abs(np.asarray(gaps) - scenario.transport.rod_length)) < 1e-9
    # The random forces did turn the rod, so rigidity was tested, not trivially met.
    assert np.linalg.norm(data.qvel[3:6]) > 1e-2


def test_drag_terminal_velocity_is_force_over_theta() -> None:
    theta = (0.5, 1.0, 1.5, 2.0, 0.8, 1.2)
    s = load_scenario("paper", {"plant.drag": list(theta), "plant.gravity": 0.0})
    model = build_model(s)
    data = mujoco.MjData(model)
    force = np.array([1.0, -2.0, 0.5])
    # Same force on both drones, split by drag so the rod translates: F_k = theta_k * v per axis.
    v_target = force / (np.asarray(theta[:3]) + np.asarray(theta[3:]))
    data.ctrl[:3] = np.asarray(theta[:3]) * v_target
    data.ctrl[3:] = np.asarray(theta[3:]) * v_target
    mujoco.mj_step(model, data, 30000)  # 30 s, many time constants M/theta
    mujoco.mj_forward(model, data)
    v1 = data.sensor("drone1_vel").data
    v2 = data.sensor("drone2_vel").data
    np.testing.assert_allclose(v1, data.ctrl[:3] / np.asarray(theta[:3]), rtol=1e-2)
    np.testing.assert_allclose(v2, data.ctrl[3:] / np.asarray(theta[3:]), rtol=1e-2)
    np.testing.assert_allclose(data.actuator_velocity, np.concatenate((v1, v2)), atol=1e-12)


def test_collision_radius_from_the_model(model: mujoco.MjModel) -> None:
    r = collision_radius(model)
    assert r == pytest.approx(model.geom("drone1_collision").size[0])
    spec = build_spec(load_scenario("paper"))
    spec.geom("drone1_collision").size = [0.2, 0, 0]
    assert collision_radius(spec.compile()) == pytest.approx(0.2)


def test_force_map_compensates_gravity(scenario) -> None:  # type: ignore[no-untyped-def]
    fm = ForceMap.from_scenario(scenario)
    m1, m2 = carried_masses(scenario)
    g = scenario.plant.gravity
    np.testing.assert_allclose(fm(np.zeros(6)), [0, 0, m1 * g, 0, 0, m2 * g])
    u = np.arange(6.0)
    out = np.empty(6)
    np.testing.assert_allclose(fm(u, out), np.repeat([m1, m2], 3) * u + fm(np.zeros(6)))


def test_scene_xml_round_trips(scenario) -> None:  # type: ignore[no-untyped-def]
    model = mujoco.MjModel.from_xml_string(scene_xml(scenario))
    ref = build_model(scenario)
    assert (model.nq, model.nv, model.nu, model.ngeom, model.nsensor) == (
        ref.nq,
        ref.nv,
        ref.nu,
        ref.ngeom,
        ref.nsensor,
    )
    np.testing.assert_allclose(model.qpos0, ref.qpos0)


@pytest.mark.parametrize("kind", ["mujoco", "quadrotor"])
def test_the_simulated_model_has_nothing_drawn_only_and_steps_to_the_same_bits(kind: str) -> None:
    """The plants compile their scene without textures, cameras, lights and drawn-only geoms
    (what the renderer alone uses); the drawn scene keeps them, and both step to the same bits."""
    from mj_transport.mjcf_model import build_scene_model
    from mj_transport.plants import make_plant

    scenario = load_scenario("paper_quadrotor" if kind == "quadrotor" else "paper", {"plant.kind": kind})
    plant = make_plant(scenario)
    lean, drawn = plant.model, build_scene_model(scenario)
    assert lean.ntex == 0 and (lean.mat_texid == -1).all()
    assert drawn.ntex == 2 and (drawn.mat_texid >= 0).any()  # the sky and the floor's checker
    assert (lean.ncam, lean.nlight, drawn.ncam, drawn.nlight) == (0, 0, 2, 2)
    # The drawn-only geoms (17 on the point drones: hulls, arms, rotors, the rod's capsule; 19
    # with the quadrotors' hook lines) are gone; every geom that can touch is kept, under its name.
    assert drawn.ngeom - lean.ngeom == (19 if kind == "quadrotor" else 17)
    assert {lean.geom(i).name for i in range(lean.ngeom)} == {
        drawn.geom(i).name for i in range(drawn.ngeom) if drawn.geom(i).name in {*TRANSPORT_COLLISION_GEOMS, "floor"}
    } | {f"obstacle_{i}" for i in range(4)}
    assert (lean.nbody, lean.nu, lean.nsensor, lean.npair) == (drawn.nbody, drawn.nu, drawn.nsensor, drawn.npair)
    assert np.array_equal(lean.body_mass, drawn.body_mass) and np.array_equal(lean.body_inertia, drawn.body_inertia)
    data = [mujoco.MjData(m) for m in (lean, drawn)]
    for m, d in zip((lean, drawn), data, strict=True):
        mujoco.mj_resetDataKeyframe(m, d, m.key("rest").id)
        d.ctrl[:] = d.ctrl * 1.01  # a little above hover: the transport moves
        mujoco.mj_step(m, d, 500)
    assert data[0].time == data[1].time == pytest.approx(0.5)
    for name in ("qpos", "qvel", "qacc", "act", "sensordata", "cfrc_int"):
        assert np.array_equal(getattr(data[0], name), getattr(data[1], name)), name


def test_drop_drawing_keeps_what_weighs_touches_or_is_sensed() -> None:
    """A geom goes only when it can enter no contact, weighs nothing and no sensor reads it."""
    from mj_transport.mjcf_model import drop_drawing

    spec = mujoco.MjSpec.from_string(
        """<mujoco>
          <worldbody>
            <geom name="ground" type="plane" size="1 1 0.1" contype="0" conaffinity="0"/>
            <camera name="c"/><light name="l"/>
            <body name="a"><freejoint/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
              <geom name="drawn" size="0.1" contype="0" conaffinity="0"/>
              <geom name="paired" size="0.1" contype="0" conaffinity="0"/>
              <geom name="colliding" size="0.1"/>
              <geom name="sensed" size="0.1" contype="0" conaffinity="0"/>
            </body>
            <body name="b" pos="1 0 0"><freejoint/>
              <geom name="weighing" size="0.1" contype="0" conaffinity="0"/>
            </body>
          </worldbody>
          <contact><pair geom1="paired" geom2="ground"/></contact>
          <sensor><distance geom1="sensed" geom2="ground"/></sensor>
        </mujoco>"""
    )
    drop_drawing(spec)
    model = spec.compile()
    names = {model.geom(i).name for i in range(model.ngeom)}
    assert names == {"ground", "paired", "colliding", "sensed", "weighing"}
    assert (model.ncam, model.nlight) == (0, 0)
