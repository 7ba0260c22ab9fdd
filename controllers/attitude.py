r"""Geometric attitude control on SO(3) and rotor allocation with sequential desaturation.

The inner loop that turns the paper's commanded accelerations :math:`u_k` into rotor thrusts of a
quad-X quadrotor (Lee, Leok and McClamroch, "Geometric tracking control of a quadrotor UAV on
SE(3)", CDC 2010; the feed-forward terms of :math:`\dot\Omega_d` are dropped for slow references).
Every array carries the drones on its first axis, so one call serves both drones.

**Desired force.** Drone k carries its own mass and half the rod, :math:`M_k`; to give that mass
the acceleration :math:`u_k` against gravity it needs the world-frame force

.. math::

    F_k = M_k\,(u_k + g\,e_3).

**Thrust-vector prioritisation** (as PX4's position controller does, vertical first): with
the collective limit :math:`F_{max}` (all rotors at full thrust, :math:`4T_{max}`), the tilt
limit :math:`\beta_{max}` (PX4's ``MPC_TILTMAX_AIR``, 45° by default) and the floor
:math:`F_{min} = \epsilon M_k g` that keeps :math:`b_{3d}` in the upper half space,

.. math::

    F_z \leftarrow \min(\max(F_z, F_{min}), F_{max}),\qquad
    \|F_{xy}\| \le h_{max} = \min\bigl(F_z\tan\beta_{max},\ \sqrt{F_{max}^2 - F_z^2}\bigr),

the horizontal part scaled down (direction kept) when it asks for more. So a command the rotors
cannot give keeps its vertical part (altitude) and gives up horizontal acceleration, and the
drone never banks past :math:`\beta_{max}`. Each update says which of the three limits bit
(``tilt``, ``collective``, ``descent``); none is active unless the command asks for more.

**Desired attitude.** :math:`b_{3d} = F/\|F\|`; with the heading :math:`b_{1c} = (\cos\psi_d,
\sin\psi_d, 0)`, :math:`b_{2d} = b_{3d}\times b_{1c}/\|b_{3d}\times b_{1c}\|`,
:math:`b_{1d} = b_{2d}\times b_{3d}`, :math:`R_d = [b_{1d}\ b_{2d}\ b_{3d}]`.

**Collective thrust** along the current body axis :math:`R e_3`: :math:`f = F\cdot R e_3`.

**Errors and moments** (body frame, :math:`\Omega` the body rates, :math:`\Omega_d = 0`):

.. math::

    e_R = \tfrac12\,(R_d^T R - R^T R_d)^\vee,\qquad e_\Omega = \Omega - R^T R_d\,\Omega_d = \Omega,

    M = -k_R\,e_R - k_\Omega\,e_\Omega + \Omega\times J\Omega.

With :math:`e_R \approx \delta\phi` for small errors the closed loop per axis is
:math:`J\ddot{\delta\phi} + k_\Omega\dot{\delta\phi} + k_R\,\delta\phi = 0`, so
:math:`k_R = J\omega_n^2`, :math:`k_\Omega = 2\zeta\omega_n J` give natural frequency
:math:`\omega_n` and damping :math:`\zeta` (:meth:`AttitudeParams.from_bandwidth`, with the
roll/pitch inertia). Lee et al. prove exponential stability for attitude errors with
:math:`\Psi = \tfrac12\mathrm{tr}(I - R_d^T R) < 2`, i.e. any error short of a half turn.

**Allocation.** Rotor i at :math:`(x_i, y_i)` in the body frame pushes :math:`T_i` along
:math:`e_3` and makes the yaw moment :math:`c_i T_i` (:math:`c_i = \pm c`, the spin direction):

.. math::

    \begin{bmatrix} f \\ M_x \\ M_y \\ M_z \end{bmatrix} = A\,T,\qquad
    A = \begin{bmatrix} 1 & \cdots & 1 \\ y_1 & \cdots & y_4 \\ -x_1 & \cdots & -x_4 \\
    c_1 & \cdots & c_4 \end{bmatrix},\qquad T = A^{-1}\,[f, M]^T.

**Sequential desaturation** applies when :math:`A^{-1}[f, M]` leaves the limits (in the manner of
PX4's mixer; priorities roll/pitch, then collective thrust, then yaw), with
:math:`B = A^{-1} = [b_f\ b_x\ b_y\ b_z]` and limits :math:`0 \le T_i \le T_{max}`:

1. roll/pitch part :math:`p = b_x M_x + b_y M_y`; if its spread :math:`\max p - \min p` exceeds
   :math:`T_{max}`, scale :math:`p` down to spread :math:`T_{max}` (roll and pitch reduced in
   proportion, their direction kept);
2. :math:`T = b_f f + p`, then shift every rotor by the same amount (a change of collective thrust
   only, :math:`b_f` being uniform) just enough to bring all of them into :math:`[0, T_{max}]`;
3. yaw part :math:`y = b_z M_z` added with the largest :math:`\lambda \in [0, 1]` that keeps every
   rotor within its limits: yaw is what gives way.

``saturated`` flags drones whose unconstrained :math:`A^{-1}[f, M]` left :math:`[0, T_{max}]`.

**Both drones on Python floats.** :class:`AttitudeLoop` runs one attitude update of every drone
(errors, moments, allocation, desaturation) on Python floats: for two drones and four rotors
numpy's cost per call (about a microsecond, whatever the size) would dominate. It computes
exactly what :meth:`GeometricAttitudeController.thrust_and_moments` and
:meth:`RotorMixer.allocate` compute (tested to 1e-12), with the body rates from the world-frame
angular velocity, :math:`\Omega = R^T\omega`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LIMITS",
    "AttitudeCommand",
    "AttitudeLoop",
    "AttitudeParams",
    "GeometricAttitudeController",
    "RotorMixer",
    "attitude_error",
    "desired_attitude",
    "tilt_angle",
    "vee",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_E3 = np.array([0.0, 0.0, 1.0])
_SAT_TOL = 1e-9  # [N] a rotor within this of a limit counts as inside it
PX4_TILT_MAX_DEG = 45.0
"""PX4's default tilt limit ``MPC_TILTMAX_AIR`` [deg] (PX4 parameter reference, multicopter
position control)."""
LIMITS = ("tilt", "collective", "descent")
"""The limits of the desired force, in the order of the columns of its flags."""


@dataclass(frozen=True)
class AttitudeParams:
    r"""Gains and limits of the geometric attitude controller.

    Attributes:
        inertia: body inertia diag(J) [kg m^2].
        k_r: attitude gain :math:`k_R` [N m/rad].
        k_omega: angular-rate gain :math:`k_\Omega` [N m s/rad].
        yaw: desired heading psi_d [rad].
        max_tilt: largest angle between the desired force and the vertical [rad] (PX4's
            ``MPC_TILTMAX_AIR``, 45°, by default).
        min_vertical: least vertical part of the desired force, as a fraction of the carried
            weight [-] (keeps b3d in the upper half space).
    """

    inertia: tuple[float, float, float] = (0.025, 0.025, 0.030)
    k_r: float = 10.0
    k_omega: float = 1.0
    yaw: float = 0.0
    max_tilt: float = math.radians(PX4_TILT_MAX_DEG)
    min_vertical: float = 0.1

    def __post_init__(self) -> None:
        if len(self.inertia) != 3 or min(self.inertia) <= 0:
            raise ValueError("inertia must be three positive numbers [kg m^2]")
        if self.k_r <= 0 or self.k_omega <= 0:
            raise ValueError("k_r and k_omega must be positive")
        if not 0 < self.max_tilt < math.pi / 2:
            raise ValueError("max_tilt must lie in (0, pi/2) [rad]")
        if not 0 < self.min_vertical <= 1:
            raise ValueError("min_vertical must lie in (0, 1]")

    @classmethod
    def from_bandwidth(
        cls, inertia: tuple[float, float, float], omega_n: float = 20.0, zeta: float = 1.0
    ) -> AttitudeParams:
        r"""Gains :math:`k_R = J\omega_n^2`, :math:`k_\Omega = 2\zeta\omega_n J` with the roll/pitch
        inertia :math:`J = (J_{xx} + J_{yy})/2`.

        Args:
            inertia: diag(J) [kg m^2].
            omega_n: natural frequency of the attitude error [rad/s].
            zeta: damping ratio [-].
        """
        j = 0.5 * (inertia[0] + inertia[1])
        return cls(inertia=tuple(inertia), k_r=j * omega_n**2, k_omega=2.0 * zeta * omega_n * j)  # type: ignore[arg-type]


def vee(S: FloatArray) -> FloatArray:
    r"""The vector of skew-symmetric matrices :math:`S = \hat s`, shape (..., 3, 3) -> (..., 3)."""
    return np.stack((S[..., 2, 1], S[..., 0, 2], S[..., 1, 0]), axis=-1)


def desired_attitude(F: FloatArray, yaw: float = 0.0) -> FloatArray:
    r""":math:`R_d = [b_{1d}\ b_{2d}\ b_{3d}]` of desired forces ``F`` (n, 3) -> (n, 3, 3)."""
    n = F.shape[0]
    Rd = np.empty((n, 3, 3))
    b3 = F / np.sqrt((F * F).sum(axis=1))[:, None]
    c, s = math.cos(yaw), math.sin(yaw)
    # b2 = b3 x b1c with b1c = (c, s, 0)
    b2 = Rd[:, :, 1]
    b2[:, 0] = -s * b3[:, 2]
    b2[:, 1] = c * b3[:, 2]
    b2[:, 2] = s * b3[:, 0] - c * b3[:, 1]
    b2 /= np.sqrt((b2 * b2).sum(axis=1))[:, None]
    Rd[:, :, 0] = _cross(b2, b3)
    Rd[:, :, 2] = b3
    return Rd


# Index arrays for ``take`` (several times cheaper than np.cross or fancy indexing with lists for
# a few rows; each numpy call costs microseconds whatever the size).
_P1 = np.array([1, 2, 0])
_P2 = np.array([2, 0, 1])
_VEE_PLUS = np.array([7, 2, 3])  # (2, 1), (0, 2), (1, 0) of a row-major 3x3
_VEE_MINUS = np.array([5, 6, 1])  # (1, 2), (2, 0), (0, 1)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (n, 3) arrays."""
    return a.take(_P1, axis=1) * b.take(_P2, axis=1) - a.take(_P2, axis=1) * b.take(_P1, axis=1)


def attitude_error(R: FloatArray, Rd: FloatArray) -> FloatArray:
    r""":math:`e_R = \frac12 (R_d^T R - R^T R_d)^\vee`, shape (n, 3)."""
    E = (np.swapaxes(Rd, -1, -2) @ R).reshape(-1, 9)
    return 0.5 * (E.take(_VEE_PLUS, axis=1) - E.take(_VEE_MINUS, axis=1))


def tilt_angle(R: FloatArray) -> FloatArray:
    r"""Angle between the body z axis and the world vertical [rad]: :math:`\arccos(R_{33})`."""
    return np.arccos(np.clip(R[..., 2, 2], -1.0, 1.0))


@dataclass
class AttitudeCommand:
    """What one attitude update decided, per drone.

    Attributes:
        force: desired force F after prioritisation (n, 3) [N].
        R_d: desired attitude (n, 3, 3).
        e_rot: attitude error :math:`e_R` (n, 3) [-].
        thrust: collective thrust f (n,) [N].
        moment: body moments M (n, 3) [N m].
    """

    force: FloatArray
    R_d: FloatArray
    e_rot: FloatArray
    thrust: FloatArray
    moment: FloatArray


class GeometricAttitudeController:
    r"""Commanded accelerations to collective thrust and body moments (Lee et al. 2010)."""

    def __init__(
        self, params: AttitudeParams, masses: ArrayLike, gravity: float, max_collective: float = math.inf
    ) -> None:
        """Sets it up.

        Args:
            params: gains and limits.
            masses: mass each drone carries, :math:`M_k` [kg], shape (n,).
            gravity: magnitude of gravity along -z [m/s^2].
            max_collective: the largest collective thrust :math:`F_{max}` [N] (all rotors at
                their limit); infinite: no thrust-vector prioritisation, the tilt limit alone.
        """
        if not max_collective > 0:
            raise ValueError("max_collective must be positive [N]")
        self.params = params
        self.masses = np.asarray(masses, dtype=float)
        self.gravity = float(gravity)
        self.J = np.asarray(params.inertia, dtype=float)
        self._j_gyro = self.J.take(_P2) - self.J.take(_P1)
        self._tan_tilt = math.tan(params.max_tilt)
        self._fz_min = params.min_vertical * self.masses * self.gravity
        self._k_r = params.k_r
        self._m_col = self.masses[:, None]
        self._weight = self.masses * self.gravity
        self._k_omega = params.k_omega
        self.max_collective = float(max_collective)
        if np.any(self._fz_min >= self.max_collective):
            raise ValueError("max_collective must exceed the vertical floor min_vertical * M g [N]")

    def desired_force(self, u: FloatArray) -> FloatArray:
        r""":math:`F = M(u + g e_3)` after prioritisation, ``u`` (n, 3) [m/s^2] -> (n, 3) [N]."""
        return self.limited_force(u)[0]

    def limited_force(self, u: FloatArray) -> tuple[FloatArray, BoolArray]:
        r""":math:`F = M(u + g e_3)` after thrust-vector prioritisation (module docstring) and which
        limits bit, ``u`` (n, 3) [m/s^2] -> F (n, 3) [N], flags (n, 3) in the order of
        :data:`LIMITS`."""
        F = self._m_col * np.asarray(u, dtype=float)
        F[:, 2] += self._weight
        flags = np.zeros((F.shape[0], 3), dtype=bool)
        fz = F[:, 2]
        flags[:, 2] = fz < self._fz_min
        flags[:, 1] = fz > self.max_collective
        np.clip(fz, self._fz_min, self.max_collective, out=fz)
        h2 = F[:, 0] * F[:, 0] + F[:, 1] * F[:, 1]
        h_tilt = fz * self._tan_tilt
        h_thrust = np.sqrt(np.maximum(self.max_collective**2 - fz * fz, 0.0))
        tilt_bites = h2 > h_tilt * h_tilt
        thrust_bites = h2 > h_thrust * h_thrust
        flags[:, 0] = tilt_bites & (h_tilt <= h_thrust)
        flags[:, 1] |= thrust_bites & (h_thrust < h_tilt)
        over = tilt_bites | thrust_bites
        if over.any():
            h_max = np.minimum(h_tilt, h_thrust)
            F[over, 0:2] *= (h_max[over] / np.sqrt(h2[over]))[:, None]
        return F, flags

    def __call__(self, u: FloatArray, R: FloatArray, Omega: FloatArray) -> AttitudeCommand:
        """One attitude update.

        Args:
            u: commanded accelerations (n, 3) [m/s^2].
            R: body-to-world rotations (n, 3, 3).
            Omega: body rates in the body frame (n, 3) [rad/s].
        """
        F, Rd, _ = self.desired(u)
        e_R, f, M = self.thrust_and_moments(F, Rd, R, Omega)
        return AttitudeCommand(F, Rd, e_R, f, M)

    def desired(self, u: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Desired force (n, 3) [N], attitude (n, 3, 3) and the limits that bit (n, 3) (see
        :meth:`limited_force`) of commanded accelerations ``u`` (n, 3) [m/s^2].

        They depend on ``u`` alone: a command held over several attitude updates needs them once.
        """
        F, flags = self.limited_force(u)
        return F, desired_attitude(F, self.params.yaw), flags

    def thrust_and_moments(
        self, F: FloatArray, Rd: FloatArray, R: FloatArray, Omega: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Attitude error (n, 3), collective thrust (n,) [N] and body moments (n, 3) [N m] at attitude
        ``R`` (n, 3, 3) and body rates ``Omega`` (n, 3) [rad/s] for a desired force and attitude."""
        e_R = attitude_error(R, Rd)
        f = np.einsum("ni,ni->n", F, R[:, :, 2])
        # Omega x J Omega for a diagonal J: ((J3 - J2) W2 W3, (J1 - J3) W3 W1, (J2 - J1) W1 W2)
        M = self._j_gyro * Omega.take(_P1, axis=1) * Omega.take(_P2, axis=1)
        M -= self._k_r * e_R
        M -= self._k_omega * Omega
        return e_R, f, M


class RotorMixer:
    r"""Allocation of collective thrust and moments to rotor thrusts, with sequential desaturation."""

    def __init__(self, rotor_xy: ArrayLike, yaw_coefficients: ArrayLike, max_thrust: float) -> None:
        """Sets it up.

        Args:
            rotor_xy: rotor positions in the body frame, shape (4, 2) [m].
            yaw_coefficients: signed yaw moment per newton of thrust c_i, shape (4,) [m].
            max_thrust: per-rotor thrust limit T_max [N].

        Raises:
            ValueError: the layout is singular or its thrust column is not uniform.
        """
        xy = np.asarray(rotor_xy, dtype=float)
        c = np.asarray(yaw_coefficients, dtype=float)
        if xy.shape != (4, 2) or c.shape != (4,):
            raise ValueError("rotor_xy must have shape (4, 2) and yaw_coefficients shape (4,)")
        if max_thrust <= 0:
            raise ValueError("max_thrust must be positive [N]")
        self.A = np.vstack((np.ones(4), xy[:, 1], -xy[:, 0], c))
        if abs(np.linalg.det(self.A)) < 1e-12:
            raise ValueError("the rotor layout cannot make every thrust and moment (A is singular)")
        self.B = np.linalg.inv(self.A)
        if not np.allclose(self.B[:, 0], self.B[0, 0]):
            raise ValueError("the thrust column of A^-1 must be uniform (a symmetric layout)")
        self.max_thrust = float(max_thrust)
        self._b_m_t = np.ascontiguousarray(self.B[:, 1:].T)  # (3, 4): moments to thrusts
        self._b_f = self.B[:, 0].copy()  # collective thrust to thrusts
        self._b_rp_rows = [(float(r[0]), float(r[1])) for r in self.B[:, 1:3]]  # roll/pitch to each rotor
        self._b_z_list = [float(v) for v in self.B[:, 3]]
        self._b_f0 = float(self.B[0, 0])

    def wrench(self, T: FloatArray) -> FloatArray:
        """Collective thrust and moments ``[f, Mx, My, Mz]`` of rotor thrusts ``T`` (n, 4) -> (n, 4)."""
        return np.asarray(T) @ self.A.T

    def unconstrained(self, f: FloatArray, M: FloatArray) -> FloatArray:
        """:math:`A^{-1}[f, M]` (n, 4) [N], limits ignored."""
        T = np.asarray(M, dtype=float) @ self._b_m_t
        T += np.asarray(f, dtype=float)[:, None] * self._b_f
        return T

    def allocate(self, f: FloatArray, M: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Rotor thrusts within ``[0, T_max]`` (see the module docstring for the order).

        Args:
            f: collective thrust (n,) [N].
            M: body moments (n, 3) [N m].

        Returns:
            Thrusts (n, 4) [N] and a flag per drone: the unconstrained allocation was out of limits.
        """
        tmax = self.max_thrust
        unc = self.unconstrained(f, M)
        if unc.min() >= -_SAT_TOL and unc.max() <= tmax + _SAT_TOL:  # the usual case: nothing to do
            return unc, np.zeros(unc.shape[0], dtype=bool)
        lo, hi = unc.min(axis=1), unc.max(axis=1)
        saturated: BoolArray = (lo < -_SAT_TOL) | (hi > tmax + _SAT_TOL)
        T = unc.copy()
        for k in np.flatnonzero(saturated):
            mx, my, mz = M[k].tolist()
            T[k] = self._desaturate(float(f[k]), mx, my, mz)
        return T, saturated

    def _desaturate(self, f: float, mx: float, my: float, mz: float) -> list[float]:
        """Sequential desaturation of one drone (module docstring, steps 1-3), on Python floats
        written out for the four rotors: numpy's cost per call would dominate."""
        tmax = self.max_thrust
        (bx0, by0), (bx1, by1), (bx2, by2), (bx3, by3) = self._b_rp_rows
        # 1. roll/pitch, scaled down when no collective thrust can fit them.
        p0, p1, p2, p3 = bx0 * mx + by0 * my, bx1 * mx + by1 * my, bx2 * mx + by2 * my, bx3 * mx + by3 * my
        spread = max(p0, p1, p2, p3) - min(p0, p1, p2, p3)
        if spread > tmax:
            scale = tmax / spread
            p0, p1, p2, p3 = p0 * scale, p1 * scale, p2 * scale, p3 * scale
        # 2. collective thrust, shifted just enough to bring every rotor into its limits.
        base = self._b_f0 * f
        t0, t1, t2, t3 = base + p0, base + p1, base + p2, base + p3
        shift = max(-min(t0, t1, t2, t3), 0.0) - max(max(t0, t1, t2, t3) - tmax, 0.0)
        t0, t1, t2, t3 = t0 + shift, t1 + shift, t2 + shift, t3 + shift
        # 3. yaw, with the largest fraction that fits: each rotor's headroom along its yaw share.
        bz0, bz1, bz2, bz3 = self._b_z_list
        y0, y1, y2, y3 = bz0 * mz, bz1 * mz, bz2 * mz, bz3 * mz
        lam = 1.0
        for t, yi in ((t0, y0), (t1, y1), (t2, y2), (t3, y3)):
            if yi > 0.0:
                lam = min(lam, (tmax - t) / yi)
            elif yi < 0.0:
                lam = min(lam, -t / yi)
        lam = max(lam, 0.0)
        return [
            min(max(t0 + lam * y0, 0.0), tmax),
            min(max(t1 + lam * y1, 0.0), tmax),
            min(max(t2 + lam * y2, 0.0), tmax),
            min(max(t3 + lam * y3, 0.0), tmax),
        ]


class AttitudeLoop:
    r"""One attitude update of every drone on Python floats: moments, allocation, desaturation.

    The same numbers as :meth:`GeometricAttitudeController.thrust_and_moments` followed by
    :meth:`RotorMixer.allocate`, fused and written out per drone (module docstring), with the body
    rates from the world-frame angular velocity, :math:`\Omega = R^T\omega`.
    """

    def __init__(self, controller: GeometricAttitudeController, mixer: RotorMixer) -> None:
        """Sets it up from the controller (gains, inertia) and the mixer (allocation, limits)."""
        self.controller = controller
        self.mixer = mixer
        self.n = len(controller.masses)
        j1, j2, j3 = (float(v) for v in controller.J)
        self._gyro = (j3 - j2, j1 - j3, j2 - j1)  # Omega x J Omega = (g1 W2 W3, g2 W3 W1, g3 W1 W2)
        self._half_k_r = 0.5 * float(controller.params.k_r)
        self._k_w = float(controller.params.k_omega)
        self._b = tuple(float(v) for v in mixer.B.ravel())  # rotor i: B[i] = (b_f, b_x, b_y, b_z)
        self._tmax = mixer.max_thrust
        self._masses = [float(v) for v in controller.masses]
        self._g = controller.gravity
        self._fz_min = [float(v) for v in controller._fz_min]
        self._f_max = controller.max_collective
        self._tan_tilt = controller._tan_tilt
        yaw = controller.params.yaw
        self._heading = (math.cos(yaw), math.sin(yaw))

    def desired(self, u: list[float]) -> tuple[list[float], list[float], list[bool]]:
        """:meth:`GeometricAttitudeController.desired` on floats: desired forces (3 n) [N], attitudes
        (9 n, row-major) and the limit flags (3 n, in the order of :data:`LIMITS`) of commanded
        accelerations ``u`` (3 n) [m/s^2]."""
        c, s = self._heading
        tan_b, f_max, g = self._tan_tilt, self._f_max, self._g
        F: list[float] = []
        Rd: list[float] = []
        flags: list[bool] = []
        for k in range(self.n):
            mk, fz_min = self._masses[k], self._fz_min[k]
            fx, fy, fz = mk * u[3 * k], mk * u[3 * k + 1], mk * (u[3 * k + 2] + g)
            descent, collective = fz < fz_min, fz > f_max
            fz = min(max(fz, fz_min), f_max)
            h2 = fx * fx + fy * fy
            h_tilt = fz * tan_b
            h_thrust = math.sqrt(max(f_max * f_max - fz * fz, 0.0))
            tilt_bites, thrust_bites = h2 > h_tilt * h_tilt, h2 > h_thrust * h_thrust
            if tilt_bites or thrust_bites:
                scale = min(h_tilt, h_thrust) / math.sqrt(h2)
                fx, fy = fx * scale, fy * scale
            flags += (tilt_bites and h_tilt <= h_thrust, collective or (thrust_bites and h_thrust < h_tilt), descent)
            F += (fx, fy, fz)
            # b3 = F / |F|, b2 = b3 x b1c / |.| with b1c = (c, s, 0), b1 = b2 x b3.
            n3 = math.sqrt(fx * fx + fy * fy + fz * fz)
            b3x, b3y, b3z = fx / n3, fy / n3, fz / n3
            b2x, b2y, b2z = -s * b3z, c * b3z, s * b3x - c * b3y
            n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
            b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
            b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
            Rd += (b1x, b2x, b3x, b1y, b2y, b3y, b1z, b2z, b3z)
        return F, Rd, flags

    def update(
        self, F: list[float], Rd: list[float], R: list[float], omega: list[float]
    ) -> tuple[list[float], list[bool]]:
        """Rotor thrusts of every drone for its desired force and attitude at its attitude and rates.

        Args:
            F: desired forces, drone after drone, 3 n values [N].
            Rd: desired attitudes, row-major 3x3 per drone, 9 n values.
            R: attitudes (body to world), row-major 3x3 per drone, 9 n values.
            omega: angular velocities in the world frame, 3 n values [rad/s].

        Returns:
            Rotor thrusts within ``[0, T_max]``, 4 per drone [N], and a flag per drone: its
            unconstrained allocation was out of limits (sequential desaturation applied).
        """
        g1, g2, g3 = self._gyro
        hk, k_w, tmax = self._half_k_r, self._k_w, self._tmax
        f0, x0, y0, z0, f1, x1, y1, z1, f2, x2, y2, z2, f3, x3, y3, z3 = self._b
        lo, hi = -_SAT_TOL, tmax + _SAT_TOL
        thrusts: list[float] = []
        saturated: list[bool] = []
        for k in range(self.n):
            r11, r12, r13, r21, r22, r23, r31, r32, r33 = R[9 * k : 9 * k + 9]
            d11, d12, d13, d21, d22, d23, d31, d32, d33 = Rd[9 * k : 9 * k + 9]
            wx, wy, wz = omega[3 * k : 3 * k + 3]
            # Body rates W = R^T w.
            w1 = r11 * wx + r21 * wy + r31 * wz
            w2 = r12 * wx + r22 * wy + r32 * wz
            w3 = r13 * wx + r23 * wy + r33 * wz
            # e_R = (E32 - E23, E13 - E31, E21 - E12) / 2 with E = Rd^T R, E_ij = (column i of Rd) . (column j of R);
            # M = W x J W - k_R e_R - k_W W.
            mx = g1 * w2 * w3 - k_w * w1
            mx -= hk * (d13 * r12 + d23 * r22 + d33 * r32 - d12 * r13 - d22 * r23 - d32 * r33)
            my = g2 * w3 * w1 - k_w * w2
            my -= hk * (d11 * r13 + d21 * r23 + d31 * r33 - d13 * r11 - d23 * r21 - d33 * r31)
            mz = g3 * w1 * w2 - k_w * w3
            mz -= hk * (d12 * r11 + d22 * r21 + d32 * r31 - d11 * r12 - d21 * r22 - d31 * r32)
            f = F[3 * k] * r13 + F[3 * k + 1] * r23 + F[3 * k + 2] * r33  # F . R e3
            t0 = f0 * f + x0 * mx + y0 * my + z0 * mz
            t1 = f1 * f + x1 * mx + y1 * my + z1 * mz
            t2 = f2 * f + x2 * mx + y2 * my + z2 * mz
            t3 = f3 * f + x3 * mx + y3 * my + z3 * mz
            if min(t0, t1, t2, t3) < lo or max(t0, t1, t2, t3) > hi:
                thrusts += self.mixer._desaturate(f, mx, my, mz)
                saturated.append(True)
            else:
                thrusts += (t0, t1, t2, t3)
                saturated.append(False)
        return thrusts, saturated
