"""Geometric attitude control and rotor allocation: convergence, round trips, saturation order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.attitude import (
    LIMITS,
    AttitudeLoop,
    AttitudeParams,
    GeometricAttitudeController,
    RotorMixer,
    attitude_error,
    desired_attitude,
    tilt_angle,
)

A = 0.17  # [m]
C = 0.02  # [m]
XY = np.array([[A, -A], [-A, A], [A, A], [-A, -A]])
YAW = np.array([-C, -C, C, C])
TMAX = 8.0  # [N]
J = (0.025, 0.025, 0.030)


def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _expm_so3(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    K = _hat(w)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * K @ K


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return _expm_so3(np.asarray(axis, dtype=float) / np.linalg.norm(axis) * angle)


def _simulate_attitude(
    R0: np.ndarray,
    W0: np.ndarray,
    params: AttitudeParams,
    T: float,
    mixer: RotorMixer | None = None,
    dt: float = 5e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid-body attitude dynamics J W' = M - W x J W, R' = R hat(W) (Lie-Euler, step dt [s]);
    hover command u = 0, so R_d = I. Returns the attitude error norm and tilt over time."""
    ctl = GeometricAttitudeController(params, [1.5], 9.81)
    Jv = np.asarray(params.inertia)
    R, W = R0.copy(), W0.astype(float).copy()
    err, tilt = [], []
    for _ in range(round(T / dt)):
        cmd = ctl(np.zeros((1, 3)), R[None], W[None])
        M = cmd.moment[0]
        if mixer is not None:
            thrusts, _ = mixer.allocate(cmd.thrust, cmd.moment)
            M = mixer.wrench(thrusts)[0, 1:]
        err.append(float(np.linalg.norm(cmd.e_rot[0])))
        tilt.append(float(tilt_angle(R[None])[0]))
        W = W + dt * (M - np.cross(W, Jv * W)) / Jv
        R = R @ _expm_so3(W * dt)
    return np.array(err), np.array(tilt)


@pytest.mark.parametrize("angle_deg", [30.0, 90.0, 150.0, 175.0])
def test_attitude_error_converges_from_large_tilts(angle_deg: float) -> None:
    params = AttitudeParams.from_bandwidth(J, 20.0, 1.0)
    R0 = _rot(np.array([1.0, 0.7, 0.0]), math.radians(angle_deg))
    err, tilt = _simulate_attitude(R0, np.array([0.5, -1.0, 0.3]), params, 1.5)
    assert tilt[0] == pytest.approx(math.radians(angle_deg))
    assert err[-1] < 1e-4 * max(err[0], 1e-3)
    assert tilt[-1] < 1e-3


def test_small_error_settles_at_the_design_bandwidth() -> None:
    # omega_n = 20, zeta = 1: critically damped, e(t) = e0 (1 + w t) exp(-w t) from rest.
    params = AttitudeParams.from_bandwidth((0.025, 0.025, 0.025), 20.0, 1.0)
    e0 = 0.05
    err, _ = _simulate_attitude(_rot(np.array([1.0, 0.0, 0.0]), e0), np.zeros(3), params, 0.3, dt=1e-4)
    t = np.arange(len(err)) * 1e-4
    expected = np.sin(e0) * (1 + 20 * t) * np.exp(-20 * t)  # |e_R| = sin(angle) for a single-axis error
    assert np.max(np.abs(err - expected)) < 2e-3 * e0


def test_converges_with_the_mixer_in_the_loop_and_saturating() -> None:
    params = AttitudeParams.from_bandwidth(J, 20.0, 1.0)
    mixer = RotorMixer(XY, YAW, TMAX)
    _, tilt = _simulate_attitude(_rot(np.array([0.0, 1.0, 0.0]), math.radians(120)), np.zeros(3), params, 2.0, mixer)
    assert tilt[-1] < 1e-3


def test_desired_attitude_points_b3_along_the_force_and_keeps_heading() -> None:
    F = np.array([[3.0, -2.0, 14.0], [0.0, 0.0, 5.0]])
    Rd = desired_attitude(F, yaw=0.4)
    for k in range(2):
        np.testing.assert_allclose(Rd[k].T @ Rd[k], np.eye(3), atol=1e-12)
        assert np.linalg.det(Rd[k]) == pytest.approx(1.0)
        np.testing.assert_allclose(Rd[k][:, 2], F[k] / np.linalg.norm(F[k]), atol=1e-12)
    # level force: heading exactly psi_d
    np.testing.assert_allclose(Rd[1][:, 0], [math.cos(0.4), math.sin(0.4), 0.0], atol=1e-12)
    # e_R of R_d against itself is zero; of a small rotation about x it is that rotation's angle
    assert np.abs(attitude_error(Rd, Rd)).max() < 1e-12
    R = Rd[1] @ _rot(np.array([1.0, 0.0, 0.0]), 1e-3)
    np.testing.assert_allclose(attitude_error(R[None], Rd[1:2])[0], [1e-3, 0, 0], atol=1e-9)


def test_desired_force_compensates_gravity_and_limits_tilt() -> None:
    params = AttitudeParams(max_tilt=math.radians(45))
    ctl = GeometricAttitudeController(params, [1.5, 2.0], 9.81)
    F = ctl.desired_force(np.array([[1.0, -2.0, 0.5], [40.0, 0.0, 0.0]]))
    np.testing.assert_allclose(F[0], 1.5 * np.array([1.0, -2.0, 0.5 + 9.81]))
    assert F[1, 2] == pytest.approx(2.0 * 9.81)
    assert math.atan2(np.hypot(F[1, 0], F[1, 1]), F[1, 2]) == pytest.approx(math.radians(45))
    down = ctl.desired_force(np.array([[0.0, 0.0, -30.0], [0.0, 0.0, 0.0]]))
    assert down[0, 2] == pytest.approx(0.1 * 1.5 * 9.81)  # b3d stays in the upper half space


def test_thrust_vector_prioritisation_keeps_the_vertical_part_first() -> None:
    assert LIMITS == ("tilt", "collective", "descent")
    assert math.degrees(AttitudeParams().max_tilt) == pytest.approx(45.0)  # PX4's MPC_TILTMAX_AIR
    M, g, fmax = 1.5, 9.81, 32.0
    ctl = GeometricAttitudeController(AttitudeParams(), [M] * 5, g, max_collective=fmax)
    u = np.array([[5.0, 0.0, 10.0], [20.0, 0.0, 5.0], [0.0, 8.0, 10.0], [0.0, 0.0, 15.0], [3.0, 4.0, -12.0]])
    F, flags = ctl.limited_force(u)
    want = M * (u + np.array([0.0, 0.0, g]))
    # 1. inside every limit: the command's force
    np.testing.assert_allclose(F[0], want[0])
    assert not flags[0].any()
    # 2. leaning past 45 deg within the thrust: vertical kept, horizontal cut to the tilt limit
    assert F[1, 2] == pytest.approx(want[1, 2]) and F[1, 0] == pytest.approx(want[1, 2])
    assert flags[1].tolist() == [True, False, False]
    # 3. inside the tilt but more than 4 T_max in all: vertical kept, horizontal to the rest
    assert F[2, 2] == pytest.approx(want[2, 2]) and np.linalg.norm(F[2]) == pytest.approx(fmax)
    assert F[2, 0] == 0.0 and F[2, 1] > 0.0
    assert flags[2].tolist() == [False, True, False]
    # 4. climbing faster than the rotors allow: all of 4 T_max straight up
    np.testing.assert_allclose(F[3], [0.0, 0.0, fmax])
    assert flags[3].tolist() == [False, True, False]
    # 5. falling faster than 0.9 g: the vertical floor, the horizontal within the tilt limit of it
    assert F[4, 2] == pytest.approx(0.1 * M * g)
    assert np.hypot(F[4, 0], F[4, 1]) == pytest.approx(0.1 * M * g)  # tan 45 = 1
    assert F[4, 0] / F[4, 1] == pytest.approx(3.0 / 4.0)  # direction kept
    assert flags[4].tolist() == [True, False, True]
    with pytest.raises(ValueError, match="max_collective"):
        GeometricAttitudeController(AttitudeParams(), [M], g, max_collective=0.1)


def test_the_float_loop_is_the_vectorised_controller_and_mixer() -> None:
    rng = np.random.default_rng(3)
    ctl = GeometricAttitudeController(AttitudeParams.from_bandwidth((0.02, 0.025, 0.03)), [1.5, 1.7], 9.81, 32.0)
    mixer = RotorMixer(XY, YAW, TMAX)
    loop = AttitudeLoop(ctl, mixer)
    saturated = 0
    for _ in range(300):
        F, Rd, _ = ctl.desired(rng.normal(size=(2, 3)) * rng.uniform(0.0, 12.0))
        R = np.stack([Rd[k] @ _rot(rng.normal(size=3), rng.uniform(0.0, 0.2)) for k in range(2)])
        omega = rng.normal(size=(2, 3)) * rng.uniform(0.0, 1.0)  # world frame
        _, f, M = ctl.thrust_and_moments(F, Rd, R, np.einsum("nji,nj->ni", R, omega))
        T, sat = mixer.allocate(f, M)
        T2, sat2 = loop.update(F.ravel().tolist(), Rd.ravel().tolist(), R.ravel().tolist(), omega.ravel().tolist())
        np.testing.assert_allclose(np.reshape(T2, (2, 4)), T, atol=1e-12)
        assert sat2 == sat.tolist()
        saturated += int(sat.sum())
    assert 50 < saturated < 550  # both branches ran


def test_the_float_loop_moments_are_lees_law_and_cancel_the_gyroscopic_torque() -> None:
    """The moments the float loop's rotor thrusts make (A T, unsaturated) are Lee's law written out,
    M = -k_R e_R - k_W W + W x J W with W = R^T omega (body rates of the world-frame angular velocity).

    And at R = R_d (e_R = 0) Euler's equation J W' = M - W x J W leaves J W' = -k_W W: the moment
    cancels the gyroscopic torque of a spinning body exactly, no cross-axis coupling is left.
    """
    inertia = (0.02, 0.03, 0.05)  # all different: every component of W x J W is non-zero
    k_r, k_w = 0.6, 0.05
    ctl = GeometricAttitudeController(AttitudeParams(inertia=inertia, k_r=k_r, k_omega=k_w), [1.5, 1.2], 9.81, 32.0)
    mixer = RotorMixer(XY, 3.0 * YAW, TMAX)  # a stiffer yaw: the test's yaw moments stay unsaturated
    loop = AttitudeLoop(ctl, mixer)
    Jv = np.array(inertia)
    rng = np.random.default_rng(11)
    for tilt in (0.25, 0.0):  # an attitude error, then R = R_d
        for _ in range(20):
            F, Rd, _ = loop.desired(rng.normal(size=6).tolist())
            Rd_m = np.reshape(Rd, (2, 3, 3))
            R = np.stack([Rd_m[k] @ _rot(rng.normal(size=3), tilt) for k in range(2)])
            omega = rng.normal(size=(2, 3)) * 2.5  # [rad/s], world frame
            T, saturated = loop.update(F, Rd, R.ravel().tolist(), omega.ravel().tolist())
            assert saturated == [False, False]
            M = mixer.wrench(np.reshape(T, (2, 4)))[:, 1:]
            for k in range(2):
                W = R[k].T @ omega[k]
                E = Rd_m[k].T @ R[k]
                e_R = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
                gyro = np.cross(W, Jv * W)
                assert np.linalg.norm(gyro) > 1e-3  # far above the tolerance: its sign is seen
                np.testing.assert_allclose(M[k], -k_r * e_R - k_w * W + gyro, rtol=1e-9, atol=1e-12)
                if tilt == 0.0:
                    W_dot = (M[k] - gyro) / Jv  # Euler's equation
                    np.testing.assert_allclose(W_dot, -k_w * W / Jv, rtol=1e-9, atol=1e-9)


def test_allocation_round_trips_within_limits() -> None:
    mixer = RotorMixer(XY, YAW, TMAX)
    rng = np.random.default_rng(0)
    T = rng.uniform(0.5, 7.5, size=(50, 4))
    w = mixer.wrench(T)
    np.testing.assert_allclose(mixer.unconstrained(w[:, 0], w[:, 1:]), T, atol=1e-12)
    T2, sat = mixer.allocate(w[:, 0], w[:, 1:])
    np.testing.assert_allclose(T2, T, atol=1e-12)
    assert not sat.any()
    # the geometry: rotor 3 (front-left, +x +y) alone rolls right-side up (+Mx) and pitches nose down (-My)
    w3 = mixer.wrench(np.array([[0.0, 0.0, 1.0, 0.0]]))[0]
    np.testing.assert_allclose(w3, [1.0, A, -A, C])


def test_yaw_gives_way_first() -> None:
    mixer = RotorMixer(XY, YAW, TMAX)
    f, Mrp = 16.0, np.array([0.3, -0.2])
    T, sat = mixer.allocate(np.array([f]), np.array([[*Mrp, 1.0]]))  # 1 N m of yaw cannot fit
    w = mixer.wrench(T)[0]
    assert sat[0]
    assert w[0] == pytest.approx(f) and np.allclose(w[1:3], Mrp)
    assert 0.0 < w[3] < 1.0  # yaw reduced, not dropped
    assert T.min() >= 0 and T.max() <= TMAX
    assert np.isclose(T, TMAX).any() or np.isclose(T, 0.0).any()  # as much yaw as fits


def test_collective_thrust_gives_way_before_roll_and_pitch() -> None:
    mixer = RotorMixer(XY, YAW, TMAX)
    Mrp = np.array([1.0, 0.5])  # fits within the spread of one rotor's range
    T, sat = mixer.allocate(np.array([31.0]), np.array([[*Mrp, 0.0]]))
    w = mixer.wrench(T)[0]
    assert sat[0]
    np.testing.assert_allclose(w[1:3], Mrp, atol=1e-12)
    assert w[0] < 31.0 and T.max() == pytest.approx(TMAX)
    T, _ = mixer.allocate(np.array([0.5]), np.array([[*Mrp, 0.0]]))  # near zero thrust: raised
    w = mixer.wrench(T)[0]
    np.testing.assert_allclose(w[1:3], Mrp, atol=1e-12)
    assert w[0] > 0.5 and T.min() == pytest.approx(0.0)


def test_roll_and_pitch_scaled_keeping_direction_when_nothing_fits() -> None:
    mixer = RotorMixer(XY, YAW, TMAX)
    Mrp = np.array([4.0, -3.0])  # more than any thrust can give
    T, sat = mixer.allocate(np.array([14.0]), np.array([[*Mrp, 0.5]]))
    w = mixer.wrench(T)[0]
    assert sat[0]
    assert T.min() == pytest.approx(0.0) and T.max() == pytest.approx(TMAX)
    assert w[1] / w[2] == pytest.approx(Mrp[0] / Mrp[1])
    assert np.linalg.norm(w[1:3]) < np.linalg.norm(Mrp)
    assert w[3] == pytest.approx(0.0, abs=1e-12)  # no room left for yaw


def test_bad_params_are_rejected() -> None:
    with pytest.raises(ValueError):
        AttitudeParams(k_r=0.0)
    with pytest.raises(ValueError):
        AttitudeParams(inertia=(0.1, -0.1, 0.1))
    with pytest.raises(ValueError):
        RotorMixer(np.zeros((4, 2)), YAW, TMAX)


def test_moments_are_lees_law() -> None:
    params = AttitudeParams(inertia=(0.02, 0.03, 0.05), k_r=7.0, k_omega=0.8)
    ctl = GeometricAttitudeController(params, [1.5, 1.2], 9.81)
    rng = np.random.default_rng(3)
    u = rng.normal(size=(2, 3))
    R = np.stack([_rot(rng.normal(size=3), 0.7), _rot(rng.normal(size=3), 1.9)])
    W = rng.normal(size=(2, 3))
    cmd = ctl(u, R, W)
    J = np.array(params.inertia)
    e_R = np.stack(
        [
            0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
            for E in cmd.R_d.transpose(0, 2, 1) @ R
        ]
    )
    np.testing.assert_allclose(cmd.e_rot, e_R, atol=1e-14)
    np.testing.assert_allclose(cmd.moment, -7.0 * e_R - 0.8 * W + np.cross(W, J * W), atol=1e-14)
    np.testing.assert_allclose(cmd.thrust, np.einsum("ni,ni->n", cmd.force, R[:, :, 2]), atol=1e-14)


def test_the_float_desired_force_and_attitude_are_the_vectorised_ones() -> None:
    rng = np.random.default_rng(4)
    ctl = GeometricAttitudeController(AttitudeParams(yaw=0.3), [1.5, 1.7], 9.81, 32.0)
    loop = AttitudeLoop(ctl, RotorMixer(XY, YAW, TMAX))
    bitten = np.zeros(3, dtype=int)
    for _ in range(400):
        u = rng.normal(size=(2, 3)) * rng.uniform(0.0, 25.0)
        F, Rd, flags = ctl.desired(u)
        F2, Rd2, flags2 = loop.desired(u.ravel().tolist())
        np.testing.assert_allclose(F2, F.ravel(), rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(Rd2, Rd.ravel(), atol=1e-14)
        assert flags2 == flags.ravel().tolist()
        bitten += flags.any(axis=0)
    assert (bitten > 10).all()  # every limit was exercised
