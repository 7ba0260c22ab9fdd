r"""The MuJoCo model of a scenario, composed in code from ``models/scene.xml``.

``models/transport.xml`` holds the transport (rod on a free joint, two drones on ball joints at its
ends, six world-axis force actuators, sensors, cameras) with default numbers; ``models/scene.xml``
includes it and adds floor, sky and lights. :func:`build_spec` reads the scene into a
:class:`mujoco.MjSpec` and sets everything a scenario decides:

* rod length :math:`L` (drone bodies at :math:`\mp L/2` on the rod's x axis, rod geoms from
  :math:`-L/2` to :math:`L/2`), rod mass and inertia (uniform slender rod), drone masses;
* the true drag :math:`\theta` and the constant wind force :math:`w` as actuator bias, so the
  force on drone k along world axis i is :math:`f = \mathrm{ctrl} + w_i - \theta_{k,i} v_{k,i}`
  at every physics step;
* physics step, gravity :math:`(0, 0, -g)`;
* obstacles ``obstacle_0..`` (static collision spheres), goal markers ``goal1``/``goal2``
  (sites: visual only), the floor 1.5 m below the lowest point of interest;
* the start pose: drone 1 at ``transport.start[0]`` (rod's -x end), drone 2 at
  ``transport.start[1]`` (+x end); the rod's x axis points from drone 1 to drone 2. This is both
  ``qpos0`` and the keyframe ``rest`` (with hover thrust as ``ctrl``).

The per-scenario XML is never written to disk; :func:`scene_xml` serialises the spec for
dm_control. :class:`ForceMap` is the one place where the controller's accelerations become
actuator forces.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from mj_transport.plants.quadrotor import QuadrotorOptions
    from mj_transport.scenario import Scenario

__all__ = [
    "ACTUATOR_NAMES",
    "DRONE_BODIES",
    "DRONE_SITES",
    "FLOOR_BELOW",
    "MODELS_DIR",
    "QUADROTOR_XML",
    "ROTORS",
    "SCENE_XML",
    "TRANSPORT_COLLISION_GEOMS",
    "ForceMap",
    "build_model",
    "build_quadrotor_scene",
    "build_quadrotor_spec",
    "build_scene_model",
    "build_spec",
    "camera_names",
    "carried_masses",
    "collision_radius",
    "drop_drawing",
    "drop_textures",
    "quadrotor_spec",
    "rod_quaternion",
    "scene_xml",
    "start_qpos",
]

_log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

# An installed wheel carries models/ as the package data mj_transport/models (pyproject.toml's
# package-dir); a checkout has it at the top level, next to the package.
_PACKAGED_MODELS = Path(__file__).resolve().parent / "models"
MODELS_DIR = (
    _PACKAGED_MODELS if (_PACKAGED_MODELS / "scene.xml").is_file() else Path(__file__).resolve().parents[1] / "models"
)
SCENE_XML = MODELS_DIR / "scene.xml"
QUADROTOR_XML = MODELS_DIR / "quadrotor.xml"
ROTORS = 4
"""Rotors of a quadrotor: actuators and sites ``rotor1..4`` of ``models/quadrotor.xml``."""

DRONE_BODIES = ("drone1", "drone2")
DRONE_SITES = ("drone1_site", "drone2_site")
ACTUATOR_NAMES = tuple(f"drone{k}_f{a}" for k in (1, 2) for a in "xyz")
TRANSPORT_COLLISION_GEOMS = ("rod_collision", "drone1_collision", "drone2_collision")
FLOOR_BELOW = 1.5
"""Distance of the floor below the lowest start, goal or obstacle point [m]."""

_MIN_MASS = 1e-9  # [kg] MuJoCo rejects massless moving bodies; a zero rod mass is clamped to this
_MIN_INERTIA = 1e-12  # [kg m^2]
_DRONE_INERTIA_PER_KG = (0.01, 0.01, 0.018)  # [m^2] a small quadrotor's inertia per kg of mass
_GOAL_RADIUS = 0.08  # [m] size of the goal marker spheres


def carried_masses(scenario: Scenario) -> tuple[float, float]:
    r"""The mass each drone effectively carries: :math:`M_k = m_k + m_\mathrm{rod}/2` [kg].

    Exact for translation of the rigid transport (the total mass is :math:`M_1 + M_2`); the rod's
    rotational inertia differs from the split point-mass picture (see ``models/README.md``).
    """
    tr = scenario.transport
    half = 0.5 * tr.rod_mass
    return (tr.drone_mass[0] + half, tr.drone_mass[1] + half)


class ForceMap:
    r"""Accelerations of model (24) to actuator forces, with gravity compensated as a known term.

    .. math::

        \mathrm{ctrl}_k = M_k\,(u_k + g\,e_z),\qquad M_k = m_k + m_\mathrm{rod}/2

    The actuators add the true drag :math:`-\theta_k \odot v_k`, so drone k (with half the rod)
    obeys :math:`M_k \dot v_k = M_k u_k - \theta_k \odot v_k` in translation, model (24) with the
    model masses :math:`M_k`.

    Attributes:
        scale: :math:`M_k` per actuator [kg], shape (6,).
        offset: gravity compensation :math:`M_k g e_z` per actuator [N], shape (6,).
    """

    def __init__(self, masses: tuple[float, float], gravity: float) -> None:
        """Sets it up.

        Args:
            masses: carried masses :math:`(M_1, M_2)` [kg].
            gravity: magnitude of gravity along -z [m/s^2].
        """
        self.scale = np.repeat(np.asarray(masses, dtype=float), 3)
        self.offset = np.zeros(6)
        self.offset[2] = masses[0] * gravity
        self.offset[5] = masses[1] * gravity

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ForceMap:
        """The map of a scenario's transport and gravity, with the masses the controller believes.

        The force map is the flight stack's: it turns an acceleration into a force with the
        believed carried masses (``controller.model``, the truth by default), so a mass mismatch
        acts on the true rigid bodies as it would on real vehicles.
        """
        return cls(scenario.believed_masses(), scenario.plant.gravity)

    def __call__(self, u: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Forces for accelerations ``u`` (shape (6,), [m/s^2]); written into ``out`` if given [N]."""
        if out is None:
            return self.scale * u + self.offset
        np.multiply(self.scale, u, out=out)
        out += self.offset
        return out


def rod_quaternion(p1: FloatArray, p2: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) turning the rod's x axis onto the direction p1 -> p2.

    The shortest rotation; a half turn about z when p2 - p1 points along -x.
    """
    a = np.asarray(p2, dtype=float) - np.asarray(p1, dtype=float)
    a = a / np.linalg.norm(a)
    ex = np.array([1.0, 0.0, 0.0])
    c = float(ex @ a)
    if c < -1.0 + 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    q = np.concatenate(([1.0 + c], np.cross(ex, a)))
    return q / np.linalg.norm(q)


def start_qpos(scenario: Scenario) -> FloatArray:
    """``qpos`` with the drones at ``transport.start`` and unrotated drones, shape (15,)."""
    p1, p2 = (np.asarray(p, dtype=float) for p in scenario.transport.start)
    q = rod_quaternion(p1, p2)
    return np.concatenate((0.5 * (p1 + p2), q, [1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]))


def _quat_to_mat(q: FloatArray) -> FloatArray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, dtype=float))
    return mat.reshape(3, 3)


def _look_at_xyaxes(eye: FloatArray, target: FloatArray) -> FloatArray:
    """Camera x and y axes (world frame) of a level camera at ``eye`` looking at ``target``."""
    z = eye - target
    z = z / np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.concatenate((x, y))


def _workspace(scenario: Scenario) -> tuple[FloatArray, float, float]:
    """Centre [m], radius [m] of a sphere around starts, goals and obstacles, and the lowest z [m]."""
    tr = scenario.transport
    pts = [np.asarray(p, dtype=float) for p in (*tr.start, *tr.goal)]
    radii = [0.0] * len(pts)
    for o in scenario.obstacles:
        pts.append(np.asarray(o.center, dtype=float))
        radii.append(o.radius)
    arr = np.array(pts)
    lo = (arr - np.array(radii)[:, None]).min(axis=0)
    hi = (arr + np.array(radii)[:, None]).max(axis=0)
    center = 0.5 * (lo + hi)
    radius = max(float(np.max(np.linalg.norm(arr - center, axis=1) + radii)), 1.0)
    return center, radius, float(lo[2])


def _set_rod(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """Physics step, gravity, and the rod: uniform slender rod, mass clamped away from zero."""
    tr = scenario.transport
    pl = scenario.plant
    half = 0.5 * tr.rod_length
    spec.option.timestep = pl.physics_dt
    spec.option.gravity = [0.0, 0.0, -pl.gravity]
    rod_mass = tr.rod_mass
    if rod_mass < _MIN_MASS:
        _log.info("rod mass %g kg clamped to %g kg (MuJoCo needs a massive moving body)", rod_mass, _MIN_MASS)
        rod_mass = _MIN_MASS
    rod_col = spec.geom("rod_collision")
    r_rod = float(rod_col.size[0])
    i_axial = max(0.5 * rod_mass * r_rod**2, _MIN_INERTIA)
    i_trans = max(rod_mass * (tr.rod_length**2 / 12.0 + r_rod**2 / 4.0), _MIN_INERTIA)
    rod = spec.body("rod")
    rod.mass = rod_mass
    rod.inertia = [i_axial, i_trans, i_trans]
    rod.ipos = [0.0, 0.0, 0.0]
    for name in ("rod_visual", "rod_collision"):
        spec.geom(name).fromto = [-half, 0.0, 0.0, half, 0.0, 0.0]


def _set_drag(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """True drag and wind as the bias of actuators ``droneK_fx/fy/fz``: force = ctrl + wind - theta * v."""
    wind = tuple(scenario.plant.wind) * 2  # the same force on both drones, per world axis
    for name, theta, w in zip(ACTUATOR_NAMES, scenario.plant.drag, wind, strict=True):
        act = spec.actuator(name)
        bias = np.zeros(10)
        bias[0] = w
        bias[2] = -theta
        act.biasprm = bias


def _set_world(
    spec: mujoco.MjSpec,
    scenario: Scenario,
    qpos: FloatArray,
    ctrl: FloatArray,
    act: FloatArray | None = None,
) -> None:
    """Start pose (``qpos0`` and keyframe ``rest``), cameras, floor, obstacles and goal markers."""
    tr = scenario.transport
    rod = spec.body("rod")
    rod.pos = qpos[0:3]
    rod.quat = qpos[3:7]
    key = spec.key("rest")
    key.qpos = qpos
    key.qvel = np.zeros(12)
    key.ctrl = ctrl
    if act is not None:
        key.act = act
    key.time = 0.0

    # Follow camera: keep its world-frame offset and orientation for any start orientation.
    rot = _quat_to_mat(qpos[3:7])
    follow = spec.camera("follow")
    # transport.xml places it for a level rod along x; keep that offset in the world frame.
    offset_world = np.array(follow.pos, dtype=float) * max(1.0, tr.rod_length)
    follow.pos = rot.T @ offset_world
    axes = _look_at_xyaxes(offset_world, np.zeros(3))
    follow.alt.xyaxes = np.concatenate((rot.T @ axes[:3], rot.T @ axes[3:]))

    # Overview camera framing starts, goals and obstacles.
    center, radius, z_low = _workspace(scenario)
    overview = spec.camera("overview")
    fovy = float(overview.fovy)
    dist = 1.1 * radius / np.sin(np.deg2rad(0.5 * fovy))
    direction = np.array([0.55, -0.72, 0.42])
    eye = center + dist * direction / np.linalg.norm(direction)
    overview.pos = eye
    overview.alt.xyaxes = _look_at_xyaxes(eye, center)
    spec.stat.center = center
    spec.stat.extent = 2.0 * radius

    spec.geom("floor").pos = [center[0], center[1], z_low - FLOOR_BELOW]

    for i, o in enumerate(scenario.obstacles):
        spec.worldbody.add_geom(
            name=f"obstacle_{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[o.radius, 0.0, 0.0],
            pos=list(o.center),
            material="obstacle",
            contype=1,
            conaffinity=1,
            group=1,
        )
    for k, g in enumerate(tr.goal, start=1):
        spec.worldbody.add_site(
            name=f"goal{k}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[_GOAL_RADIUS, 0.0, 0.0],
            pos=list(g),
            material="goal",
            group=1,
        )


def build_spec(scenario: Scenario) -> mujoco.MjSpec:
    """The scene of a scenario as an editable spec (see the module docstring for what is set)."""
    tr = scenario.transport
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    half = 0.5 * tr.rod_length
    _set_rod(spec, scenario)

    # Drones at the rod's ends.
    for k, (name, sign) in enumerate(zip(DRONE_BODIES, (-1.0, 1.0), strict=True)):
        body = spec.body(name)
        body.pos = [sign * half, 0.0, 0.0]
        m = tr.drone_mass[k]
        body.mass = m
        body.inertia = [m * c for c in _DRONE_INERTIA_PER_KG]

    _set_drag(spec, scenario)
    _set_world(spec, scenario, start_qpos(scenario), ForceMap.from_scenario(scenario)(np.zeros(6)))
    _collision_pairs(spec)
    return spec


def _collision_pairs(spec: mujoco.MjSpec) -> None:
    """Collisions only where the transport can touch the world: explicit ``<pair>`` elements.

    Each transport collision geom (:data:`TRANSPORT_COLLISION_GEOMS`) is paired with each other
    geom that collides (obstacles, floor), and every ``contype``/``conaffinity`` is then cleared,
    so MuJoCo's broad phase has nothing left to sweep: drone-drone, rod-drone and world-world
    pairs are never tested (about 0.8 us of a 4.3 us physics step on ``paper``). A pair's contact
    parameters are the ones MuJoCo would mix for the two geoms (equal priority): ``condim``,
    friction, margin and gap the larger, ``solref``/``solimp`` weighted by ``solmix``, so contacts
    behave as before (the ``collision`` scenario's contacts and log are unchanged bit for bit).
    """
    transport = [spec.geom(n) for n in TRANSPORT_COLLISION_GEOMS]
    world = [g for g in spec.geoms if g.name not in TRANSPORT_COLLISION_GEOMS and (g.contype or g.conaffinity)]
    for a in transport:
        for b in world:
            mix = _solmix_weight(a, b)
            fr = np.maximum(np.asarray(a.friction), np.asarray(b.friction))
            spec.add_pair(
                name=f"{a.name}__{b.name}",
                geomname1=a.name,
                geomname2=b.name,
                condim=max(a.condim, b.condim),
                friction=[fr[0], fr[0], fr[1], fr[2], fr[2]],
                solref=mix * np.asarray(a.solref) + (1.0 - mix) * np.asarray(b.solref),
                solimp=mix * np.asarray(a.solimp) + (1.0 - mix) * np.asarray(b.solimp),
                margin=max(a.margin, b.margin),
                gap=max(a.gap, b.gap),
            )
    for g in transport + world:
        g.contype = 0
        g.conaffinity = 0


def _solmix_weight(a: mujoco.MjsGeom, b: mujoco.MjsGeom) -> float:
    """Weight of geom ``a`` in a pair's ``solref``/``solimp``: ``solmix_a / (solmix_a + solmix_b)``.

    MuJoCo 4.2 dropped the geom attribute ``solmix``; without it (or with both zero) the two geoms
    weigh the same, which is also what the default ``solmix = 1`` of earlier versions gives.
    """
    sa, sb = getattr(a, "solmix", 1.0), getattr(b, "solmix", 1.0)
    return 0.5 if sa + sb == 0 else float(sa / (sa + sb))


def quadrotor_spec(options: QuadrotorOptions, mass: float) -> mujoco.MjSpec:
    """``models/quadrotor.xml`` with a scenario's numbers: a standalone quadrotor on its free joint.

    Sets mass, inertia, the rotor sites, propellers and arms at ``(±a, ±a)``, the collision box
    (reaching the propeller tips), the hook site ``hook_offset`` below the centre of mass, and per
    rotor the thrust limit (``ctrlrange`` and ``actrange``), the motor time constant (``dynprm``)
    and the signed yaw moment coefficient (``gear[5]``).
    """
    spec = mujoco.MjSpec.from_file(str(QUADROTOR_XML))
    a, h = options.arm_length, options.hook_offset
    body = spec.body("quadrotor")
    body.mass = mass
    body.inertia = list(options.inertia)
    body.ipos = [0.0, 0.0, 0.0]
    r_prop = 0.0
    for i in range(1, ROTORS + 1):
        site = spec.site(f"rotor{i}")
        sx, sy = np.sign(site.pos[0]), np.sign(site.pos[1])
        site.pos = [sx * a, sy * a, 0.0]
        prop = spec.geom(f"propeller{i}")
        prop.pos = [sx * a, sy * a, float(prop.pos[2])]
        r_prop = max(r_prop, float(prop.size[0]))
        act = spec.actuator(f"rotor{i}")
        act.ctrlrange = [0.0, options.max_thrust]
        act.actrange = [0.0, options.max_thrust]
        dynprm = np.zeros(10)
        dynprm[0] = options.motor_tau
        act.dynprm = dynprm
        gear = np.zeros(6)
        gear[2] = 1.0
        gear[5] = np.sign(act.gear[5]) * options.yaw_moment_coefficient
        act.gear = gear
    spec.geom("arm_a").fromto = [-a, -a, 0.0, a, a, 0.0]
    spec.geom("arm_b").fromto = [-a, a, 0.0, a, -a, 0.0]
    col = spec.geom("collision")
    col.size = [a + r_prop, a + r_prop, float(col.size[2])]
    spec.site("hook").pos = [0.0, 0.0, -h]
    hull_bottom = float(spec.geom("hull").size[2])
    hook_line = spec.geom("hook_line")
    if h > hull_bottom:
        hook_line.fromto = [0.0, 0.0, -hull_bottom, 0.0, 0.0, -h]
    else:
        spec.delete(hook_line)
    return spec


def build_quadrotor_spec(scenario: Scenario, options: QuadrotorOptions) -> mujoco.MjSpec:
    r"""The scene of a scenario with thrust-level quadrotors (plant kind ``quadrotor``).

    The rod as in :func:`build_spec`; drone k is :func:`quadrotor_spec` attached (``MjSpec``
    attach, prefix ``droneK_``) at the rod's end on a ball joint ``droneK_ball`` at its hook site
    ``droneK_hook``: the hook point is the rod's end, the centre of mass ``hook_offset`` above it.
    The state sensors ``droneK_pos``/``droneK_vel`` and the force sensor ``droneK_rod_force``
    read the hook site, so the controller's :math:`x_k` is the rod's end and the rod length is
    exact. The true drag and the wind act on each drone's centre of mass (site ``droneK_com``)
    along the world axes, as the bias of the actuators ``droneK_fx/fy/fz`` (control zero):
    :math:`f = w - \theta_k \odot v_{com,k}` at every physics step. Actuators: the eight rotors
    ``droneK_rotor1..4`` first, then the six drag actuators. Keyframe ``rest``: the drones level,
    every rotor at hover thrust :math:`M_k g / 4` (control and motor state). Collisions: the
    explicit pairs of :func:`_collision_pairs` (the rod and each drone's collision box against the
    obstacles and the floor), as on the MuJoCo plant.
    """
    tr = scenario.transport
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    half = 0.5 * tr.rod_length
    h = options.hook_offset
    _set_rod(spec, scenario)
    for name in DRONE_BODIES:  # the point drones, with their actuators and sensors
        spec.delete(spec.body(name))
    rod = spec.body("rod")
    for k, (name, sign) in enumerate(zip(DRONE_BODIES, (-1.0, 1.0), strict=True)):
        quad = quadrotor_spec(options, tr.drone_mass[k])
        quad.option.gravity = spec.option.gravity  # the same options: attach warns on a conflict
        quad.option.timestep = spec.option.timestep
        frame = rod.add_frame(pos=[sign * half, 0.0, h])
        body = frame.attach_body(quad.body("quadrotor"), f"{name}_", "")
        body.name = name
        body.pos = [0.0, 0.0, 0.0]  # the frame places it
        for joint in list(body.joints):
            spec.delete(joint)
        body.add_joint(name=f"{name}_ball", type=mujoco.mjtJoint.mjJNT_BALL, pos=[0.0, 0.0, -h])
        spec.geom(f"{name}_top").material = f"{name}_mark"
    for name in DRONE_BODIES:
        hook = f"{name}_hook"
        spec.add_sensor(
            name=f"{name}_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=hook
        )
        spec.add_sensor(
            name=f"{name}_vel", type=mujoco.mjtSensor.mjSENS_FRAMELINVEL, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=hook
        )
    for name in DRONE_BODIES:
        spec.add_sensor(
            name=f"{name}_rod_force",
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"{name}_hook",
        )
    thrust = spec.find_default("thrust")
    for name in ACTUATOR_NAMES:
        axis = np.zeros(6)
        axis["xyz".index(name[-1])] = 1.0
        spec.add_actuator(
            thrust,
            name=name,
            trntype=mujoco.mjtTrn.mjTRN_SITE,
            target=f"{name[:-3]}_com",
            refsite="world_ref",
            gear=axis,
        )
    _set_drag(spec, scenario)

    qpos = start_qpos(scenario)
    level = qpos[3:7] * np.array([1.0, -1.0, -1.0, -1.0])  # ball = rod^-1: drones level in the world
    qpos[7:11] = level
    qpos[11:15] = level
    hover = {
        f"{name}_rotor{i}": m * scenario.plant.gravity / ROTORS
        for name, m in zip(DRONE_BODIES, carried_masses(scenario), strict=True)
        for i in range(1, ROTORS + 1)
    }
    ctrl = np.array([hover.get(a.name, 0.0) for a in spec.actuators])
    act = np.array([hover[a.name] for a in spec.actuators if a.name in hover])
    _set_world(spec, scenario, qpos, ctrl, act)
    _collision_pairs(spec)  # rod and rotor boxes against obstacles and floor only
    return spec


def build_scene_model(scenario: Scenario) -> mujoco.MjModel:
    """The compiled scene the scenario's plant simulates: the plant kind's ``scene``
    (:class:`~mj_transport.plants.registry.PlantKind`; :func:`build_quadrotor_scene` for kind
    ``quadrotor``), the point drones of :func:`build_model` for a kind without one. Renders replay
    logged ``qpos`` in it."""
    from mj_transport.plants import registry

    kind = registry.get(scenario.plant.kind)
    if kind.scene is not None:
        model: mujoco.MjModel = registry.attribute(kind, "scene")(scenario)
        return model
    return build_model(scenario)


def build_quadrotor_scene(scenario: Scenario) -> mujoco.MjModel:
    """The compiled scene of thrust-level quadrotors (:func:`build_quadrotor_spec`), with the
    options of ``scenario.plant.options`` (the defaults where they are not
    :class:`~mj_transport.plants.quadrotor.QuadrotorOptions`): the ``scene`` of kind ``quadrotor``,
    and of a kind that wraps its plant."""
    from mj_transport.plants.quadrotor import QuadrotorOptions

    options = scenario.plant.options
    if not isinstance(options, QuadrotorOptions):
        options = QuadrotorOptions()
    return compile_spec(build_quadrotor_spec(scenario, options))


def camera_names(scenario: Scenario) -> list[str]:
    """The named cameras of the scenario's scene (a video's ``camera`` is one of them or ``free``)."""
    model = build_scene_model(scenario)
    return [model.camera(i).name for i in range(model.ncam)]


def compile_spec(spec: mujoco.MjSpec, drawn: bool = True) -> mujoco.MjModel:
    """``spec.compile()``, with MuJoCo's refusal as a :class:`~mj_transport.errors.ScenarioError`.

    The scenario parser checks each key's range; MuJoCo's compiler adds limits of its own
    (points of a geom closer than its tolerance, a mass or inertia below ``mjMINVAL``), which a
    valid but extreme scenario can reach: a rod of 1e-7 m, a drone of 1e-14 kg.

    Args:
        spec: what to compile.
        drawn: False removes first, in place, what only the renderer uses (:func:`drop_drawing`:
            textures, drawn-only geoms, cameras, lights): the model a plant simulates, not one
            that is drawn.
    """
    from mj_transport.errors import ScenarioError

    if not drawn:
        drop_drawing(spec)
    try:
        return spec.compile()
    except ValueError as exc:
        reason = str(exc).replace("\n", " ").strip()
        raise ScenarioError(
            "transport",
            "the MuJoCo model",
            f"MuJoCo cannot compile it ({reason}); a length, mass or inertia of the scenario is too small",
        ) from exc


def drop_drawing(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Removes, in place, what the physics never reads; returns the spec.

    Removed:

    - the textures (:func:`drop_textures`);
    - the cameras and the lights;
    - every geom that can enter no contact and weighs nothing:
      - it belongs to a body other than the world;
      - it has ``contype = conaffinity = 0`` and is in no explicit ``<pair>``, so no collision
        test of any physics step involves it;
      - its body has an explicit ``<inertial>`` (or the compiler takes no inertia from geoms),
        so its mass and inertia are the same without it;
      - no sensor is attached to it.

    ``paper``'s scene has 17 such drawn-only geoms: the drones' hulls, arms and rotors, and the
    rod's drawn capsule (19 on the quadrotors, with their hook lines). ``mj_kinematics`` places
    every geom at every physics step, so without them a control step's ten physics steps cost
    about 2.5 µs less (70.0 against 72.5 µs, medians of 30 alternated blocks on a loaded host).

    What stays is what the dynamics, the contacts and the sensors compute with: the bodies with
    their inertia, the joints, the actuators, the sensors and their sites, the collision geoms,
    the obstacles, the floor and the pairs. Every state, contact and sensor value is the same
    bits (the bundled runs' logs are unchanged; a test steps both models to equal states).
    Renders draw the full scene (:func:`build_scene_model`) at the logged ``qpos``.
    """
    drop_textures(spec)
    for camera in list(spec.cameras):
        spec.delete(camera)
    for light in list(spec.lights):
        spec.delete(light)
    paired = {name for pair in spec.pairs for name in (pair.geomname1, pair.geomname2)}
    sensed = {s.objname for s in spec.sensors if s.objtype == mujoco.mjtObj.mjOBJ_GEOM}
    mass_from_geoms = spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    for geom in list(spec.geoms):
        body = geom.parent
        if (
            body.name != "world"
            and geom.contype == 0
            and geom.conaffinity == 0
            and geom.name not in paired
            and geom.name not in sensed
            and body.explicitinertial
            and not mass_from_geoms
        ):
            spec.delete(geom)
    return spec


def drop_textures(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Removes the spec's textures and the materials' references to them, in place; returns it.

    Textures are pixels for the renderer, and MuJoCo makes the builtin ones of the scene (a
    512 x 512 gradient on each of the sky's six faces, the floor's 300 x 300 checker) when it
    compiles: about 95 % of compiling ``paper``'s scene (21-54 ms with them, 1.4-2.1 ms without,
    in a loaded hour). Nothing the physics computes reads a texture, so a model compiled
    without them steps to the same bits (the bundled runs' logs are unchanged).
    """
    for material in spec.materials:
        material.textures = [""] * len(material.textures)
    for texture in list(spec.textures):
        spec.delete(texture)
    return spec


def build_model(scenario: Scenario, drawn: bool = True) -> mujoco.MjModel:
    """The compiled scene of a scenario; ``drawn`` False: without what only the renderer uses
    (:func:`drop_drawing`), the model the MuJoCo plant simulates."""
    return compile_spec(build_spec(scenario), drawn)


def scene_xml(scenario: Scenario) -> str:
    """The scene of a scenario as one self-contained MJCF string (for dm_control)."""
    spec = build_spec(scenario)
    compile_spec(spec)
    return str(spec.to_xml())


def _segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> float:
    d = b - a
    q = float(d @ d)
    t = 0.0 if q == 0.0 else float(np.clip((p - a) @ d / q, 0.0, 1.0))
    return float(np.linalg.norm(a + t * d - p))


def collision_radius(model: mujoco.MjModel) -> float:
    """How far the transport's collision geoms reach beyond the segment between the drone centres [m].

    The segment's ends are the sites of the state sensors ``drone1_pos``/``drone2_pos``.

    Measured at ``qpos0`` from the compiled model: a sphere reaches its centre's distance to the
    segment plus its radius; a capsule the larger such distance of its two end points plus its
    radius (a capsule is the hull of its end spheres); a box the largest distance of its corners;
    any other geom its centre's distance plus
    its bounding radius ``geom_rbound`` (conservative).
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    # The segment between the points the state sensors droneK_pos measure (the drone sites, or the
    # hooks of quadrotors).
    ends: list[FloatArray] = []
    for name in ("drone1_pos", "drone2_pos"):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if sid < 0:
            raise KeyError(f"state sensor {name!r} not in the model")
        ends.append(data.site_xpos[int(model.sensor_objid[sid])])
    a, b = ends
    reach = 0.0
    for name in TRANSPORT_COLLISION_GEOMS:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            raise KeyError(f"collision geom {name!r} not in the model")
        p = data.geom_xpos[gid]
        gtype = model.geom_type[gid]
        size = model.geom_size[gid]
        if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
            r = _segment_distance(p, a, b) + size[0]
        elif gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = data.geom_xmat[gid].reshape(3, 3)[:, 2]
            tips = (p + size[1] * axis, p - size[1] * axis)
            r = max(_segment_distance(e, a, b) for e in tips) + size[0]
        elif gtype == mujoco.mjtGeom.mjGEOM_BOX:  # the hull of its corners; distance is convex
            rot = data.geom_xmat[gid].reshape(3, 3)
            signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
            r = max(_segment_distance(c, a, b) for c in p + (signs * size) @ rot.T)
        else:
            r = _segment_distance(p, a, b) + model.geom_rbound[gid]
        reach = max(reach, float(r))
    return reach
