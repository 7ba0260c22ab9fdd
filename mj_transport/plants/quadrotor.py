r"""The transport with thrust-level quadrotors: the paper's accelerations through an attitude loop.

The rod, its free joint, the contacts and the sensors are those of the MuJoCo plant
(:class:`~mj_transport.plants.mujoco_plant.MujocoPlant`, whose bookkeeping this plant reuses);
each drone is ``models/quadrotor.xml`` on a ball joint at its hook point
(:func:`~mj_transport.mjcf_model.build_quadrotor_spec`). A drone can only push along its own
thrust axis, so the controller's input :math:`u = [u_1, u_2]` [m/s^2], held over a control step,
goes through the geometric attitude loop of :mod:`controllers.attitude`, run inside the plant
every :math:`n_a = 1/(f_a\,\Delta t_p)` physics steps (``plant.quadrotor.attitude_rate``
:math:`f_a`):

.. math::

    F_k = M_k (u_k + g e_3) \;\to\; (f_k, M_k^{body}) \;\to\; T_k \in [0, T_{max}]^4
    \;\to\; \text{ctrl of rotors } 1..4,

read from the drones' attitude (``xmat``) and angular velocity (the rotational part of ``cvel``,
world frame; the drones have no free joint), with the desired force after thrust-vector
prioritisation (vertical first, tilt limit ``plant.quadrotor.max_tilt``, collective limit
:math:`4T_{max}`; :mod:`controllers.attitude`). The rotors' first-order lag is MuJoCo's (filter
dynamics of the actuators), the true drag and the wind act on each drone's centre of mass at
every physics step as actuator bias, with no Python per physics step beyond the attitude loop
(on Python floats, :class:`~controllers.attitude.AttitudeLoop`) and a contact check; sensors are
computed in the last physics step of a control step only.

**Input bound.** The kind declares the per-axis acceleration box its rotors and tilt limit can
realise (:func:`input_bound`, from :func:`fitting_u_max`); with ``plant.quadrotor.limit_u_max``
(the default) the scenario parser lowers ``controller.u_max`` to it and records both figures in
``scenario.input_bound``.

Disturbances (:mod:`mj_transport.disturbances`) act as on the MuJoCo plant: the command passes
delay and lag before the attitude loop; the drag schedule rewrites the bias of the drag actuators;
the gust force is their control (held over the step); wind is in their bias.

The state handed to the controller is the same 12-vector ``[x1, v1, x2, v2]`` as on the other
plants: the hook points (the rod's ends), world frame.

Per-step signals beyond the MuJoCo plant's: ``drone_quat`` (8,) [w x y z per drone] and
``body_rates`` (6,) [rad/s] at the end of the step, ``tilt`` (2,) [rad] (angle of each body z axis
from the vertical at the end of the step), ``tilt_max`` (2,) [rad] (largest at the attitude
updates of the step), ``rotor_thrust`` (8,) [N] (the actuators' state: the thrust the lagging
motors deliver, end of step), ``rotor_command`` (8,) [N], ``rotor_saturation`` (2,) (fraction of
the step's attitude updates whose allocation saturated), ``u_realised`` (6,) [m/s^2] (the
acceleration the rotors give the carried mass, :math:`R_k e_3 \sum_i T_{k,i} / M_k - g e_3`,
averaged over the step's attitude updates: what the inner loop made of the command ``u``),
``tilt_limited``, ``collective_limited``, ``descent_limited`` (2,) (1 where the prioritisation
cut that drone's desired force at the tilt limit, at the collective limit, or raised it to its
vertical floor, for the step's held command).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from controllers.attitude import (
    LIMITS,
    PX4_TILT_MAX_DEG,
    AttitudeLoop,
    AttitudeParams,
    GeometricAttitudeController,
    RotorMixer,
)
from mj_transport.errors import ScenarioError
from mj_transport.mjcf_model import (
    DRONE_BODIES,
    ROTORS,
    build_quadrotor_spec,
    carried_masses,
    collision_radius,
    compile_spec,
)
from mj_transport.plants import registry
from mj_transport.plants.extent import check_extent
from mj_transport.plants.mujoco_plant import MujocoPlant, _id
from mj_transport.scenario import Scenario, _check_keys, _float, _vector

__all__ = [
    "QUADROTOR_KEYS",
    "QuadrotorOptions",
    "QuadrotorPlant",
    "attitude_loop",
    "check_quadrotor",
    "fitting_u_max",
    "hover_thrust",
    "input_bound",
    "parse_quadrotor_options",
]

FloatArray = NDArray[np.float64]

QUADROTOR_KEYS = registry.get("quadrotor").keys  # the table's keys are declared once, with the kind
_OMEGA_N = 20.0  # [rad/s] natural frequency of the default attitude gains
_ZETA = 1.0  # [-] their damping


@dataclass(frozen=True)
class QuadrotorOptions:
    """The quadrotors of plant kind ``quadrotor`` (table ``[plant.quadrotor]``).

    Defaults: a 1 kg drone carrying half of a 1 kg rod (PX4-SIH quad-X; see FINDINGS §6).

    Attributes:
        arm_length: rotor offset along body x and y; the rotors sit at (±a, ±a) [m].
        inertia: diag(J) of each drone [kg m^2].
        max_thrust: thrust limit per rotor [N].
        motor_tau: motor time constant [s].
        yaw_moment_coefficient: yaw moment per newton of rotor thrust [m].
        hook_offset: hook (rod end) below the centre of mass [m]; 0 puts it at the centre.
        attitude_gains: (k_R [N m/rad], k_Omega [N m s/rad]).
        attitude_rate: rate of the attitude loop [Hz].
        max_tilt: tilt limit of the desired thrust direction [deg] (PX4's ``MPC_TILTMAX_AIR``).
        limit_u_max: lower ``controller.u_max`` to what the rotors and the tilt limit can realise
            (:func:`fitting_u_max`); the scenario's ``input_bound`` records it.
    """

    arm_length: float = 0.17
    inertia: tuple[float, float, float] = (0.025, 0.025, 0.030)
    max_thrust: float = 8.0
    motor_tau: float = 0.03
    yaw_moment_coefficient: float = 0.02
    hook_offset: float = 0.05
    attitude_gains: tuple[float, float] = (10.0, 1.0)
    attitude_rate: float = 500.0
    max_tilt: float = PX4_TILT_MAX_DEG
    limit_u_max: bool = True

    @property
    def attitude_params(self) -> AttitudeParams:
        """The attitude controller's parameters."""
        return AttitudeParams(
            inertia=self.inertia,
            k_r=self.attitude_gains[0],
            k_omega=self.attitude_gains[1],
            max_tilt=math.radians(self.max_tilt),
        )


def parse_quadrotor_options(raw: Mapping[str, Any], path: str) -> QuadrotorOptions:
    """Reads the ``[plant.quadrotor]`` table (``path`` prefixes the field names of errors).

    Unset ``attitude_gains`` follow the inertia: :math:`k_R = J\\omega_n^2`, :math:`k_\\Omega =
    2\\zeta\\omega_n J` with :math:`\\omega_n` = 20 rad/s, :math:`\\zeta` = 1 and the roll/pitch
    inertia.

    Raises:
        ScenarioError: an unknown key, or a value of the wrong type or range.
    """
    if not isinstance(raw, Mapping):
        raise ScenarioError(path, raw, "expected a table")
    _check_keys(raw, set(QUADROTOR_KEYS), path)
    d = QuadrotorOptions()
    arm = _float(raw, "arm_length", path, d.arm_length, positive=True, unit=" [m]")
    inertia = _vector(raw, "inertia", path, 3, d.inertia, unit=" [kg m^2]")
    if min(inertia) <= 0 or 2 * max(inertia) > sum(inertia):
        raise ScenarioError(
            f"{path}.inertia",
            list(inertia),
            "expected three positive principal moments [kg m^2], none larger than the sum of the other two",
        )
    max_thrust = _float(raw, "max_thrust", path, d.max_thrust, positive=True, unit=" [N]")
    tau = _float(raw, "motor_tau", path, d.motor_tau, positive=True, unit=" [s]")
    c = _float(raw, "yaw_moment_coefficient", path, d.yaw_moment_coefficient, positive=True, unit=" [m]")
    hook = _float(raw, "hook_offset", path, d.hook_offset, nonneg=True, unit=" [m]")
    default_gains = AttitudeParams.from_bandwidth((inertia[0], inertia[1], inertia[2]), _OMEGA_N, _ZETA)
    gains = _vector(raw, "attitude_gains", path, 2, (default_gains.k_r, default_gains.k_omega), unit="")
    if min(gains) <= 0:
        raise ScenarioError(f"{path}.attitude_gains", list(gains), "expected two positive gains [k_R, k_Omega]")
    rate = _float(raw, "attitude_rate", path, d.attitude_rate, positive=True, unit=" [Hz]")
    tilt = _float(raw, "max_tilt", path, d.max_tilt, positive=True, unit=" [deg]")
    if tilt >= 90.0:
        raise ScenarioError(f"{path}.max_tilt", tilt, "expected a tilt limit in (0, 90) [deg], e.g. PX4's 45")
    limit = raw.get("limit_u_max", d.limit_u_max)
    if not isinstance(limit, bool):
        raise ScenarioError(f"{path}.limit_u_max", limit, "expected true or false")
    return QuadrotorOptions(
        arm_length=arm,
        inertia=(inertia[0], inertia[1], inertia[2]),
        max_thrust=max_thrust,
        motor_tau=tau,
        yaw_moment_coefficient=c,
        hook_offset=hook,
        attitude_gains=(gains[0], gains[1]),
        attitude_rate=rate,
        max_tilt=tilt,
        limit_u_max=limit,
    )


def hover_thrust(scenario: Scenario) -> tuple[float, float]:
    """Per-rotor thrust that holds each drone with half the rod, :math:`M_k g / 4` [N]."""
    m1, m2 = carried_masses(scenario)
    g = scenario.plant.gravity
    return (m1 * g / ROTORS, m2 * g / ROTORS)


def fitting_u_max(scenario: Scenario) -> float:
    r"""The largest per-axis input bound ``controller.u_max`` the quadrotors can realise [m/s^2].

    The controller may ask for any :math:`u_k` in the box :math:`|u_{k,i}| \le a`; the attitude loop
    realises it while (1) the collective thrust suffices at the box's worst corner,
    :math:`M_k \sqrt{2a^2 + (a + g)^2} \le 4 T_{max}`, i.e.
    :math:`a \le (\sqrt{3c^2 - 2g^2} - g)/3` with :math:`c = 4T_{max}/M_k`; (2) the tilt limit
    :math:`\beta_{max}` is not reached when falling and accelerating sideways at once,
    :math:`\sqrt2\,a \le \tan\beta_{max}\,(g - a)`, i.e. :math:`a \le g\tan\beta_{max}/(\sqrt2 +
    \tan\beta_{max})`; (3) the vertical force stays above its floor, :math:`a \le (1 - \epsilon) g`.
    The minimum over both drones; no headroom is kept for the attitude moments, so expect some
    saturation even below it.
    """
    options = _options(scenario)
    params = options.attitude_params
    g = scenario.plant.gravity
    tan_b = math.tan(params.max_tilt)
    bounds = [g * tan_b / (math.sqrt(2.0) + tan_b), (1.0 - params.min_vertical) * g]
    for m in carried_masses(scenario):
        c = ROTORS * options.max_thrust / m
        bounds.append((math.sqrt(max(3.0 * c * c - 2.0 * g * g, 0.0)) - g) / 3.0)
    return max(min(bounds), 0.0)


def input_bound(scenario: Scenario) -> tuple[float, str] | None:
    """The input bound the quadrotors declare (``PlantKind.input_bound``): :func:`fitting_u_max`
    rounded down to 0.01 m/s^2, and why; None with ``plant.quadrotor.limit_u_max = false``."""
    _require_gravity(scenario)
    options = _options(scenario)
    if not options.limit_u_max:
        return None
    bound = math.floor(100.0 * fitting_u_max(scenario)) / 100.0
    mass = max(carried_masses(scenario))
    if bound <= 0.0:  # no box is left to command: name the limit that closes it
        g, a = scenario.plant.gravity, 0.01
        tan_b = math.tan(options.attitude_params.max_tilt)
        if g * tan_b / (math.sqrt(2.0) + tan_b) < a:  # the tilt limit (fitting_u_max, bound 2)
            need_tilt = math.degrees(math.atan(math.sqrt(2.0) * a / (g - a)))
            raise ScenarioError(
                "plant.quadrotor.max_tilt",
                options.max_tilt,
                f"leaves no input bound above 0 m/s^2; expected at least {math.ceil(need_tilt * 1000) / 1000:.3f} deg "
                "(0.01 m/s^2), or plant.quadrotor.limit_u_max = false",
            )
        needed = mass * math.sqrt(((g + 3.0 * a) ** 2 + 2.0 * g * g) / 3.0) / ROTORS  # bound 1 at a = 0.01
        needed = math.ceil(needed * 1000.0) / 1000.0  # rounded up: the figure printed suffices
        raise ScenarioError(
            "plant.quadrotor.max_thrust",
            options.max_thrust,
            f"leaves no input bound above 0 m/s^2 for {mass:.3g} kg carried; expected at least {needed:.3f} N per "
            "rotor (0.01 m/s^2), or plant.quadrotor.limit_u_max = false",
        )
    reason = (
        f"what {ROTORS} x {options.max_thrust:g} N per drone and the {options.max_tilt:g} deg tilt limit can "
        f"realise for {mass:.3g} kg carried (plant.quadrotor.limit_u_max = false keeps the scenario's)"
    )
    return bound, reason


def _require_gravity(scenario: Scenario) -> None:
    """A quadrotor's thrust only points up its body axis: its attitude follows the force
    :math:`M_k (u_k + g e_z)`, which needs gravity to hover, descend and lean."""
    if not scenario.plant.gravity > 0.0:
        raise ScenarioError(
            "plant.gravity",
            scenario.plant.gravity,
            "the quadrotor plant needs gravity > 0 (its attitude follows the thrust M (u + g e_z)); "
            "use plant.kind = mujoco or pointmass for a transport without gravity",
        )


def check_quadrotor(scenario: Scenario) -> None:
    """Cross-field checks of a quadrotor scenario (options in ``scenario.plant.options``).

    Raises:
        ScenarioError: a point beyond MuJoCo's reach (:func:`~mj_transport.plants.extent.check_extent`),
            the rotors cannot hover a drone with half the rod, or the attitude loop's period is not
            a whole number of physics steps dividing the control step.
    """
    check_extent(scenario)
    _require_gravity(scenario)
    options = _options(scenario)
    path = "plant.quadrotor"
    need = max(hover_thrust(scenario))
    if options.max_thrust <= need:
        raise ScenarioError(
            f"{path}.max_thrust",
            options.max_thrust,
            f"the rotors cannot hover the drone with half the rod: need more than {need:.3f} N per rotor "
            f"(M_k g / 4 with M_k = drone + half rod); 2x that ({2 * need:.2f} N) leaves room to manoeuvre",
        )
    pdt, cdt = scenario.plant.physics_dt, scenario.control_dt
    n_att = 1.0 / (options.attitude_rate * pdt)
    n_sub = cdt / pdt
    if (
        n_att < 1 - 1e-9
        or abs(n_att - round(n_att)) > 1e-6 * n_att
        or abs(n_sub / round(n_att) - round(n_sub / round(n_att))) > 1e-6 * n_sub
    ):
        raise ScenarioError(
            f"{path}.attitude_rate",
            options.attitude_rate,
            f"expected a rate whose period is a whole number of physics steps ({pdt} s) dividing control_dt "
            f"({cdt} s), e.g. {1.0 / pdt:g} or {0.5 / pdt:g} Hz",
        )


def attitude_loop(model: mujoco.MjModel, scenario: Scenario, options: QuadrotorOptions) -> tuple[AttitudeLoop, slice]:
    """The flight stack of both drones for a compiled quadrotor scene, and its rotor actuators.

    The attitude controller turns accelerations into forces with the masses the controller
    believes; the mixer is read from the model itself (rotor sites in the body frame, signed yaw
    gears); the collective limit is all four rotors at ``max_thrust``.

    Raises:
        ValueError: the rotor actuators ``droneK_rotor1..4`` are not consecutive in the model.
    """
    m = model
    names = [f"{b}_rotor{i}" for b in DRONE_BODIES for i in range(1, ROTORS + 1)]
    rotors = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in names]
    if rotors != list(range(rotors[0], rotors[0] + 2 * ROTORS)):
        raise ValueError(f"rotor actuators {names} must be consecutive in the model")
    controller = GeometricAttitudeController(
        options.attitude_params,
        scenario.believed_masses(),
        scenario.plant.gravity,
        max_collective=ROTORS * options.max_thrust,
    )
    sites = [int(m.actuator_trnid[i, 0]) for i in rotors[:ROTORS]]
    xy = np.array([m.site_pos[s, 0:2] for s in sites])
    yaw = np.array([m.actuator_gear[i, 5] for i in rotors[:ROTORS]])
    mixer = RotorMixer(xy, yaw, options.max_thrust)
    return AttitudeLoop(controller, mixer), slice(rotors[0], rotors[0] + 2 * ROTORS)


def _options(scenario: Scenario) -> QuadrotorOptions:
    options = scenario.plant.options
    return options if isinstance(options, QuadrotorOptions) else QuadrotorOptions()


class QuadrotorPlant(MujocoPlant):
    """The quadrotor plant of a scenario (implements :class:`mj_transport.plants.base.Plant`).

    Attributes:
        kind: ``"quadrotor"``.
        options: the quadrotors' options.
        attitude: the geometric attitude controller of both drones.
        mixer: the rotor allocation (from the compiled model's rotor sites and gears).
        n_att: physics steps per attitude update.
    """

    kind = "quadrotor"
    _keeps_starts = False  # its step() saves no start: log_signals keeps qpos and qvel in its own rows
    _keeps_load_forces = False  # nor the MuJoCo plant's rod-force rows: the rod load's forces are in its rows

    def __init__(self, scenario: Scenario, options: QuadrotorOptions | None = None) -> None:
        """Sets it up.

        Args:
            scenario: the scenario.
            options: the quadrotors (default: ``scenario.plant.options``, the parsed
                ``[plant.quadrotor]``).

        Raises:
            ScenarioError: see :func:`check_quadrotor`.
        """
        options = _options(scenario) if options is None else options
        if scenario.plant.options != options:
            scenario = dataclasses.replace(scenario, plant=dataclasses.replace(scenario.plant, options=options))
        check_quadrotor(scenario)
        self.options = options
        super().__init__(scenario, compile_spec(build_quadrotor_spec(scenario, options), drawn=False))
        m, d = self.model, self.data
        self.collision_radius = collision_radius(m)
        self.n_att = round(1.0 / (options.attitude_rate * scenario.plant.physics_dt))
        self.loop, self._rotor_slice = attitude_loop(m, scenario, options)
        self.attitude, self.mixer = self.loop.controller, self.loop.mixer
        rotor_slice = self._rotor_slice
        act_adr = [int(m.actuator_actadr[i]) for i in range(rotor_slice.start, rotor_slice.stop)]
        if act_adr != list(range(act_adr[0], act_adr[0] + 2 * ROTORS)):
            raise ValueError("rotor actuator states must be consecutive in the model")
        gyro = [int(m.sensor_adr[_id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{b}_gyro")]) for b in DRONE_BODIES]
        if gyro[1] != gyro[0] + 3:
            raise ValueError("gyro sensors must be consecutive in the model")
        self._gyro_view = d.sensordata[gyro[0] : gyro[0] + 6].reshape(2, 3)
        self._gyro_flat = d.sensordata[gyro[0] : gyro[0] + 6]
        self._rotor_ctrl = d.ctrl[rotor_slice]
        self._rotor_act = d.act[act_adr[0] : act_adr[0] + 2 * ROTORS]
        self._rotor_force = d.actuator_force[rotor_slice]
        b1, b2 = (int(b) for b in self._drone_bodies)
        if b2 != b1 + 1:
            raise ValueError("the drone bodies must be consecutive in the model")
        # Views into MjData, made once (its buffers do not move): attitudes and angular velocities
        # (world frame: the rotational part of cvel) of both drones, flat.
        self._R_flat = d.xmat[b1 : b1 + 2].reshape(18)
        self._omega_view = d.cvel[b1 : b1 + 2, 0:3]
        self._quat_flat = d.xquat[b1 : b1 + 2].reshape(8)
        self._force_ctrl = d.ctrl[self._act_slice]  # the drag actuators: control = gust force
        self._g = scenario.plant.gravity
        self._carried = carried_masses(scenario)  # the true carried masses [kg]
        self._updates = self.n_sub // self.n_att
        self._limited = [False] * (2 * len(LIMITS))  # drone after drone, in the order of LIMITS
        # What step() computes of the step, one buffer written at once: rotor_saturation, tilt_max,
        # u_realised, the limit flags (as self._limited, 1.0 where True).
        self._step_values = np.zeros(10 + 2 * len(LIMITS))
        self._sat = self._step_values[0:2]
        self._tilt_max = self._step_values[2:4]
        self._u_realised = self._step_values[4:10]
        # What log_signals keeps of each step, for run_signals (rows grown as needed): the MjData
        # numbers below, copied into one row by one concatenate (1-D views of MjData's buffers,
        # which do not move), and the row of self._step_values. From them run_signals makes the
        # state, the drones' and rotors' signals, tilt and the rod load; the contact rows are the
        # MuJoCo plant's.
        # Where a subclass has its own signals() or rod_axial_load(), log_signals is signals().
        self._logs_rows = (
            type(self).signals is QuadrotorPlant.signals and type(self).rod_axial_load is QuadrotorPlant.rod_axial_load
        )
        kept = {
            "qpos": self._qpos,
            "qvel": self._qvel,
            "drone_quat": self._quat_flat,
            "body_rates": self._gyro_flat,
            "rotor_thrust": self._rotor_act,
            "rotor_command": self._rotor_ctrl,
            "thrust_axis": self._R_flat[2::3],  # R e3 of each drone: R[2], R[5], R[8], R[11], ...
            "rotor_force": self._rotor_force,
            "act_force": self._act_force,
            "f_int1": self._cfrc_drones[0],
            "f_int2": self._cfrc_drones[1],
        }
        self._log_views = tuple(kept.values())
        self._log_cols: dict[str, slice] = {}
        col = 0
        for name, view in kept.items():
            if view.ndim != 1:
                raise ValueError(f"{name}: expected a 1-D view of the MjData buffers")
            self._log_cols[name] = slice(col, col + view.size)
            col += view.size
        self._log_rows = np.empty((scenario.steps, col))
        self._step_rows = np.empty((scenario.steps, len(self._step_values)))

    def step(self, u: FloatArray) -> FloatArray:
        """Holds ``u`` (shape (6,), [m/s^2]) for one control step through the attitude loop.

        Per attitude period of ``n_att`` physics steps: the attitude update (the state after the
        last ``mj_step1``: positions, velocities), ``mj_step2``, then ``n_att - 1`` whole
        ``mj_step`` and an ``mj_step1``: the calls of ``n_att`` split steps in their order.
        Contacts are read after every call that ran collision detection, so every physics step's
        contacts are seen. Sensors feed nothing back (the attitude loop reads ``xmat`` and
        ``cvel``), so they are computed in the last physics step only, as on the MuJoCo plant.

        Raises:
            PlantDivergedError: ``u`` is not finite, MuJoCo warned, or the state is not finite.
        """
        m, d = self.model, self.data
        u = self._begin_step(u)
        if self._gust is not None:
            self._force_ctrl[:] = self._gust[min(self._step_index, len(self._gust) - 1)]
        f_list, rd_list, self._limited = self.loop.desired(u.tolist())  # the command is held over the step
        step1, step2, mj_step = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_step
        update, opt = self.loop.update, m.opt
        rotor_ctrl, rotor_act, R_flat, omega = self._rotor_ctrl, self._rotor_act, self._R_flat, self._omega_view
        n_mid, last = self.n_att - 1, self._updates - 1
        cos_min1 = cos_min2 = 1.0
        sat1 = sat2 = 0
        t1x = t1y = t1z = t2x = t2y = t2z = 0.0  # sums over the updates of R e3 * sum(rotor thrust)
        opt.disableflags = self._flags_no_sensors
        for i in range(self._updates):
            R = R_flat.tolist()
            thrusts, saturated = update(f_list, rd_list, R, omega.ravel().tolist())
            act = rotor_act.tolist()
            rotor_ctrl[:] = thrusts
            s1, s2 = act[0] + act[1] + act[2] + act[3], act[4] + act[5] + act[6] + act[7]
            t1x += R[2] * s1
            t1y += R[5] * s1
            t1z += R[8] * s1
            t2x += R[11] * s2
            t2y += R[14] * s2
            t2z += R[17] * s2
            cos_min1 = min(cos_min1, R[8])
            cos_min2 = min(cos_min2, R[17])
            sat1 += saturated[0]
            sat2 += saturated[1]
            if i == last:  # the last physics step computes the sensors: state, rod forces
                opt.disableflags = self._flags if n_mid == 0 else self._flags_no_sensors
            step2(m, d)
            for j in range(n_mid):
                if i == last and j == n_mid - 1:
                    opt.disableflags = self._flags
                mj_step(m, d)
                if d.ncon:
                    self._record_contacts()
            step1(m, d)
            if d.ncon:
                self._record_contacts()
        opt.disableflags = self._flags
        n = float(self._updates)
        M1, M2, g = n * self._carried[0], n * self._carried[1], self._g
        self._step_values[:] = (
            sat1 / n,
            sat2 / n,
            _tilt(cos_min1),
            _tilt(cos_min2),
            t1x / M1,
            t1y / M1,
            t1z / M1 - g,
            t2x / M2,
            t2y / M2,
            t2z / M2 - g,
            *self._limited,
        )
        return self._end_step(u)

    def signals(self) -> dict[str, FloatArray]:
        """The MuJoCo plant's signals (see :meth:`MujocoPlant.signals`) and the quadrotors' (module
        docstring); like those, views of the plant's buffers, valid until the next :meth:`step`."""
        out = super().signals()
        out["drone_quat"] = self._quat_flat
        out["body_rates"] = self._gyro_flat  # the gyros: computed in the last physics step
        c1, c2 = self._R_flat[8], self._R_flat[17]
        out["tilt"] = np.array([_tilt(c1), _tilt(c2)])
        out["tilt_max"] = self._tilt_max
        out["rotor_thrust"] = self._rotor_act
        out["rotor_command"] = self._rotor_ctrl
        out["rotor_saturation"] = self._sat
        out["u_realised"] = self._u_realised
        for j, name in enumerate(LIMITS):
            out[f"{name}_limited"] = np.array(self._limited[j :: len(LIMITS)], dtype=float)
        return out

    def log_signals(self) -> dict[str, FloatArray]:
        """:meth:`signals` for the loop's log, less what :meth:`run_signals` gives after the run
        from what is kept here: all of them. Each step keeps one row of the MjData numbers behind
        them (one concatenate) and one of what :meth:`step` computed; contacts as on the
        MuJoCo plant (rows of zeros written only after a step with one). Where a subclass has
        its own :meth:`signals` or :meth:`rod_axial_load`, it is :meth:`signals`, as before.
        """
        if not self._logs_rows:
            return self.signals()
        i = self._load_rows
        if i == len(self._log_rows):  # more steps than the scenario's (the loop takes exactly those)
            self._grow_log_rows(max(i, 1))
        np.concatenate(self._log_views, out=self._log_rows[i])
        self._step_rows[i] = self._step_values
        if self._dirty:  # a transport contact in this step (a step without one leaves them all zero)
            self._log_contacts(i)
        self._load_rows = i + 1
        return {}

    def log_initial_signals(self) -> dict[str, FloatArray]:
        """Nothing: :meth:`run_signals` gives ``qpos`` and ``qvel`` of every state, the start's
        saved at :meth:`reset` (where a subclass logs :meth:`signals`, :meth:`initial_signals`)."""
        return {} if self._logs_rows else self.initial_signals()

    def run_signals(self, series: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """The MuJoCo plant's (:meth:`MujocoPlant.run_signals`) and, from the rows
        :meth:`log_signals` kept since :meth:`reset`, every signal of :meth:`signals` of those K
        steps: ``qpos`` (K + 1, nq) and ``qvel`` (K + 1, nv) with the start's first, each per-step
        signal (K, width), ``tilt`` of each step from its attitude and ``rod_axial_load`` as
        :meth:`rod_axial_load` computes it, the same operations in the same order on the same
        numbers, so the same bits.
        """
        if not self._logs_rows:
            return super().run_signals(series)
        n = self._load_rows
        rows = self._log_rows[:n]
        cols = self._log_cols
        start = self._starts[0]  # saved at reset
        states = {
            "qpos": np.concatenate((start[None, self._qpos_cols], rows[:, cols["qpos"]])),
            "qvel": np.concatenate((start[None, self._qvel_cols], rows[:, cols["qvel"]])),
        }
        out = {**states, **super().run_signals({**series, **states})}
        if not n:
            return out
        for name in ("drone_quat", "body_rates"):
            out[name] = rows[:, cols[name]].copy()
        axis = rows[:, cols["thrust_axis"]]
        out["tilt"] = np.array([[_tilt(c1), _tilt(c2)] for c1, c2 in axis[:, [2, 5]].tolist()])
        values = self._step_rows[:n]
        out["tilt_max"] = values[:, 2:4].copy()
        out["rotor_thrust"] = rows[:, cols["rotor_thrust"]].copy()
        out["rotor_command"] = rows[:, cols["rotor_command"]].copy()
        out["rotor_saturation"] = values[:, 0:2].copy()
        out["u_realised"] = values[:, 4:10].copy()
        for j, name in enumerate(LIMITS):
            out[f"{name}_limited"] = values[:, 10 + j :: len(LIMITS)].copy()
        return out

    def _grow_log_rows(self, more: int) -> None:
        """``more`` rows more of everything :meth:`log_signals` keeps per step."""
        super()._grow_log_rows(more)
        self._log_rows = np.concatenate((self._log_rows, np.empty((more, self._log_rows.shape[1]))))
        self._step_rows = np.concatenate((self._step_rows, np.empty((more, self._step_rows.shape[1]))))

    def _rod_axial_loads(self, states: FloatArray) -> FloatArray:
        """:meth:`rod_axial_load` of the first n steps kept, from the states ``x`` (n, 12) after
        each: the same operations in the same order on arrays (each one IEEE operation per
        element), so the same bits, shape (n, 2) [N]."""
        rows = self._log_rows[: len(states)]
        cols = self._log_cols
        x, R, T = states, rows[:, cols["thrust_axis"]], rows[:, cols["rotor_force"]]
        fa, c1, c2 = rows[:, cols["act_force"]], rows[:, cols["f_int1"]], rows[:, cols["f_int2"]]
        s1, s2 = T[:, 0] + T[:, 1] + T[:, 2] + T[:, 3], T[:, 4] + T[:, 5] + T[:, 6] + T[:, 7]
        a = (x[:, 6] - x[:, 0], x[:, 7] - x[:, 1], x[:, 8] - x[:, 2])
        f1 = (fa[:, 0] + R[:, 0] * s1, fa[:, 1] + R[:, 1] * s1, fa[:, 2] + R[:, 2] * s1)
        f2 = (fa[:, 3] + R[:, 3] * s2, fa[:, 4] + R[:, 4] * s2, fa[:, 5] + R[:, 5] * s2)
        t1 = a[0] * (c1[:, 0] - f1[0]) + a[1] * (c1[:, 1] - f1[1]) + a[2] * (c1[:, 2] - f1[2])
        t2 = -(a[0] * (c2[:, 0] - f2[0]) + a[1] * (c2[:, 1] - f2[1]) + a[2] * (c2[:, 2] - f2[2]))
        n = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        return np.stack((t1 / n, t2 / n), axis=1)

    def rod_axial_load(self) -> FloatArray:
        """Axial force of the rod at each end in the last physics step [N], tension positive, (2,).

        :func:`~mj_transport.plants.mujoco_plant.rod_axial_load` with each drone's actuator force
        the drag actuators' plus its rotors' thrust along the body z axis (world frame), written out on floats.
        """
        x = self._state_view.tolist()
        R = self._R_flat.tolist()
        T = self._rotor_force.tolist()
        fa = self._act_force.tolist()
        c1, c2 = self._cfrc_drones[0].tolist(), self._cfrc_drones[1].tolist()
        s1, s2 = T[0] + T[1] + T[2] + T[3], T[4] + T[5] + T[6] + T[7]
        a = (x[6] - x[0], x[7] - x[1], x[8] - x[2])
        f1 = (fa[0] + R[2] * s1, fa[1] + R[5] * s1, fa[2] + R[8] * s1)  # drone 1's actuator force
        f2 = (fa[3] + R[11] * s2, fa[4] + R[14] * s2, fa[5] + R[17] * s2)
        t1 = a[0] * (c1[0] - f1[0]) + a[1] * (c1[1] - f1[1]) + a[2] * (c1[2] - f1[2])
        t2 = -(a[0] * (c2[0] - f2[0]) + a[1] * (c2[1] - f2[1]) + a[2] * (c2[2] - f2[2]))
        n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        return np.array([t1 / n, t2 / n])


def _tilt(cos_tilt: float) -> float:
    """The angle [rad] whose cosine is ``cos_tilt``, clipped to [-1, 1] first (rounding)."""
    return math.acos(max(min(cos_tilt, 1.0), -1.0))
