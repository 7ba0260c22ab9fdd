r"""The hot loops of the controller step as numba kernels (``controller.kernels = "numba"``).

Each kernel is the Python-float arithmetic of its module, operation for operation, over arrays:

- :func:`barrier_table`: the ACBF rows (30)-(36) of :meth:`controllers.acbf.ObstacleBarriers.rows`
  and the right-hand side of (36), obstacle by obstacle;
- :func:`clf_row`: the CLF row (28) of :meth:`controllers.aclf.QuadraticClf.constraint`;
- :func:`bank_errors`: :math:`\|\omega_j\|^2` and the velocity part of :math:`\omega_j` (5) of
  every model, :meth:`controllers.identification.IdentificationBank.squared_errors`;
- :func:`bank_advance`: the Euler step of the update law (10) of every model and of the filters
  (3)-(4), entry by entry;
- :func:`index_value` and :func:`index_advance`: the performance index (16) of every model and
  the rectangle step of its integral, :class:`controllers.switching.PerformanceIndex` (one loop
  each instead of two or three numpy calls, whose cost is per call).

The math is written out in those modules; here it is only compiled. The kernels write their
results into arrays the caller passes (or update the bank's filter arrays in place): an array
allocated and returned by a kernel costs about 0.45 us more per array to box than one made by
``numpy.empty`` and written into. Without ``fastmath`` LLVM
keeps IEEE order (no reassociation, no fused multiply-add), so each kernel returns the same bits
as the code it replaces: a test checks equality, not closeness, on random inputs. numba is
imported by :func:`compiled` only, the first time a controller asks for the kernels; the
compiled code is cached on disk, so a process pays the import and the cache load (about 0.66 s
on the 2-core machine) but not the compilation, after the first. :func:`compiled` calls each
kernel once, so that cost falls on building the first controller, not on its first step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "KERNELS",
    "Kernels",
    "bank_advance",
    "bank_errors",
    "barrier_table",
    "clf_row",
    "compiled",
    "index_advance",
    "index_value",
]

KERNELS = ("python", "numba")

FloatArray = NDArray[np.float64]


def barrier_table(
    x: FloatArray,
    centers: FloatArray,
    radii: FloatArray,
    inv_m1: float,
    inv_m2: float,
    gamma: float,
    alpha: float,
    with_rate: bool,
    theta: FloatArray,
    phi: float,
    out: FloatArray,
) -> None:
    """Writes per obstacle eps, h, h1, L_f h1, L_g h1 (6), L_Y h1 (6), b of (36), G = -L_g h1 (6)
    into ``out``, shape (n, 23).

    ``theta`` is the drag estimate, shape (6,) (the rows without the force columns).
    """
    n = centers.shape[0]
    x1x, x1y, x1z, v1x, v1y, v1z = x[0], x[1], x[2], x[3], x[4], x[5]
    x2x, x2y, x2z, v2x, v2y, v2z = x[6], x[7], x[8], x[9], x[10], x[11]
    ax, ay, az = x1x - x2x, x1y - x2y, x1z - x2z
    bx, by, bz = v1x - v2x, v1y - v2y, v1z - v2z
    q = ax * ax + ay * ay + az * az
    qdot = 2.0 * (ax * bx + ay * by + az * bz)
    v2_x12 = v2x * ax + v2y * ay + v2z * az
    y1x, y1y, y1z = -v1x * inv_m1, -v1y * inv_m1, -v1z * inv_m1
    y2x, y2y, y2z = -v2x * inv_m2, -v2y * inv_m2, -v2z * inv_m2
    t1x, t1y, t1z, t2x, t2y, t2z = theta[0], theta[1], theta[2], theta[3], theta[4], theta[5]
    for i in range(n):
        wx, wy, wz = centers[i, 0] - x2x, centers[i, 1] - x2y, centers[i, 2] - x2z
        s_ = wx * ax + wy * ay + wz * az
        raw = s_ / q if q > 0.0 else 0.0  # drones at one point: the segment is that point (eps = 0)
        eps = 0.0 if raw <= 0.0 else (1.0 if raw >= 1.0 else raw)
        dx, dy, dz = eps * ax - wx, eps * ay - wy, eps * az - wz
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        nx, ny, nz = dx / dist, dy / dist, dz / dist
        ex, ey, ez = v2x + eps * bx, v2y + eps * by, v2z + eps * bz
        hdot = nx * ex + ny * ey + nz * ez
        h = dist - radii[i]
        lf = (ex * ex + ey * ey + ez * ez - hdot * hdot) / dist + gamma * hdot
        if with_rate and 0.0 < raw < 1.0:
            sdot = -v2_x12 + wx * bx + wy * by + wz * bz
            eps_dot = (sdot * q - s_ * qdot) / (q * q)
            n_x12 = nx * ax + ny * ay + nz * az
            px, py, pz = ax - n_x12 * nx, ay - n_x12 * ny, az - n_x12 * nz
            lf += eps_dot * (nx * bx + ny * by + nz * bz + (px * ex + py * ey + pz * ez) / dist)
        g1x, g1y, g1z = eps * nx, eps * ny, eps * nz
        g2x, g2y, g2z = nx - g1x, ny - g1y, nz - g1z
        l1x, l1y, l1z, l2x, l2y, l2z = g1x * y1x, g1y * y1y, g1z * y1z, g2x * y2x, g2y * y2y, g2z * y2z
        h1 = hdot + gamma * h
        ly_theta = l1x * t1x + l1y * t1y + l1z * t1z + l2x * t2x + l2y * t2y + l2z * t2z
        ly_norm = math.sqrt(l1x * l1x + l1y * l1y + l1z * l1z + l2x * l2x + l2y * l2y + l2z * l2z)
        row = out[i]
        row[0], row[1], row[2], row[3] = eps, h, h1, lf
        row[4], row[5], row[6], row[7], row[8], row[9] = g1x, g1y, g1z, g2x, g2y, g2z
        row[10], row[11], row[12], row[13], row[14], row[15] = l1x, l1y, l1z, l2x, l2y, l2z
        row[16] = lf + ly_theta - ly_norm * phi + alpha * h1
        row[17], row[18], row[19], row[20], row[21], row[22] = -g1x, -g1y, -g1z, -g2x, -g2y, -g2z


def clf_row(
    x: FloatArray,
    goal: FloatArray,
    inv_m: FloatArray,
    p11: float,
    p12: float,
    p22: float,
    c3: float,
    theta: FloatArray,
    phi: float,
    lg: FloatArray,
) -> float:
    """The CLF row (28): writes :math:`L_gV` into ``lg`` (shape (6,)) and returns b.

    ``goal`` is shape (6,) (drone 1, then drone 2), ``inv_m`` the inverse mass per input channel
    (6,), ``theta`` the estimate (6 or 12 components: with 12, the force columns are included).
    """
    V = 0.0
    LfV = 0.0
    ly = np.empty(theta.shape[0])
    for k in range(6):
        r = k if k < 3 else k + 3  # position row of axis k
        pos, v = x[r], x[r + 3]
        e = pos - goal[k]
        ge = p11 * e + p12 * v
        gv = p12 * e + p22 * v
        V += e * ge + v * gv
        LfV += 2.0 * ge * v
        lg[k] = 2.0 * gv
        ly[k] = -2.0 * gv * v * inv_m[k]
    if theta.shape[0] > 6:
        for k in range(6):
            ly[6 + k] = lg[k] * inv_m[k]
    ly_theta = 0.0
    ly_sq = 0.0
    for c in range(theta.shape[0]):
        ly_theta += ly[c] * theta[c]
        ly_sq += ly[c] * ly[c]
    return -c3 * V - LfV - ly_theta - math.sqrt(ly_sq) * phi


def bank_errors(
    x: FloatArray, o0: FloatArray, w: FloatArray, z: FloatArray, theta_t: FloatArray, sq: FloatArray, ev: FloatArray
) -> None:
    r"""Writes :math:`\|\omega_j\|^2` into ``sq`` (N,) and the velocity errors into ``ev`` (6, N).

    ``o0`` is :math:`\Omega_0` (12,), ``w`` and ``z`` the drag and force entries of
    :math:`\Omega^T` (6,) (``z`` unused without the force), ``theta_t`` the estimates (p, N).
    """
    d0, d1, d2 = x[0] - o0[0], x[1] - o0[1], x[2] - o0[2]
    d6, d7, d8 = x[6] - o0[6], x[7] - o0[7], x[8] - o0[8]
    pos_sq = d0 * d0 + d1 * d1 + d2 * d2 + d6 * d6 + d7 * d7 + d8 * d8
    dv = np.empty(6)
    for i in range(6):
        r = 3 + i if i < 3 else 6 + i
        dv[i] = x[r] - o0[r]
    n = theta_t.shape[1]
    force = theta_t.shape[0] > 6
    # Row by row, the models innermost: contiguous runs over N that LLVM vectorises (each model's
    # sum still adds the six squares in axis order, then the position part).
    for i in range(6):
        wi, dvi = w[i], dv[i]
        zi = z[i] if force else 0.0
        for j in range(n):
            m = theta_t[i, j] * wi
            if force:
                m = m + theta_t[6 + i, j] * zi
            e = dvi - m
            ev[i, j] = e
            sq[j] = e * e if i == 0 else sq[j] + e * e
    for j in range(n):
        sq[j] = sq[j] + pos_sq


def bank_advance(
    x: FloatArray,
    u: FloatArray,
    dt: float,
    o0: FloatArray,
    w: FloatArray,
    z: FloatArray,
    theta_t: FloatArray,
    ev: FloatArray,
    gain: float,
    a0: float,
    mu_p: float,
    inv_m: FloatArray,
    theta: FloatArray,
) -> None:
    r"""One step of :meth:`controllers.identification.IdentificationBank.advance`: the update law
    (10) into ``theta``, then the filters (3)-(4) entry by entry (Euler, :math:`M` diagonal), in
    place (each entry of ``o0``, ``w`` and ``z`` is read only by its own update).

    Args:
        x: state at the start of the step (12,).
        u: input over the step (6,).
        dt: control step [s].
        o0: :math:`\Omega_0` (12,), advanced in place.
        w: drag entries of :math:`\Omega^T` (6,), advanced in place.
        z: force entries (6,), advanced in place; empty without the force.
        theta_t: estimates (p, N); p = 12 with the force columns.
        ev: velocity errors (6, N) of :func:`bank_errors`.
        gain: :math:`\Delta t / (1 + \rho\|\Omega\|_F^2)`.
        a0: :math:`a_0` of :math:`A_0 = a_0I`.
        mu_p: :math:`\mu p` with :math:`P = pI`.
        inv_m: :math:`1/m` per input channel (6,).
        theta: written with the new estimates (p, N) (column c of :math:`\Omega^T` has its entry in
            velocity row c mod 6: ``w[c]``, then ``z[c - 6]``); not ``theta_t``.
    """
    p, n = theta_t.shape
    force = p > 6
    for c in range(p):
        i = c % 6
        entry = w[i] if c < 6 else z[i]
        for j in range(n):
            theta[c, j] = ev[i, j] * entry * gain + theta_t[c, j]
    for r in (0, 1, 2, 6, 7, 8):  # position rows: f(x) = [v1, ., v2, .]
        o0[r] = o0[r] + dt * (a0 * (o0[r] - x[r]) + x[r + 3])
    for i in range(6):  # velocity rows
        r = 3 + i if i < 3 else 6 + i
        im = inv_m[i]
        v = x[r] * im
        m = a0 - mu_p * v * v
        if force:
            m = m - mu_p * (im * im)
        o0[r] = o0[r] + dt * (m * (o0[r] - x[r]) + u[i])
        w[i] = w[i] * (1.0 + dt * m) - dt * v
        if force:
            z[i] = z[i] * (1.0 + dt * m) + dt * im


def index_value(sq: FloatArray, integral: FloatArray, alpha: float, beta: float, J: FloatArray) -> None:
    r"""Writes :math:`J_j = \alpha\|\omega_j\|^2 + \beta I_j` of every model into ``J`` (all three (N,))."""
    for j in range(sq.shape[0]):
        J[j] = alpha * sq[j] + beta * integral[j]


def index_advance(integral: FloatArray, sq: FloatArray, dt: float) -> None:
    r""":math:`I_j \leftarrow I_j + \|\omega_j\|^2\Delta t` in place (the paper's (16), no forgetting)."""
    for j in range(sq.shape[0]):
        integral[j] += sq[j] * dt


@dataclass(frozen=True)
class Kernels:
    """The compiled kernels (see the module docstring)."""

    barrier_table: Any
    clf_row: Any
    bank_errors: Any
    bank_advance: Any
    index_value: Any
    index_advance: Any


@cache
def compiled() -> Kernels:
    """The kernels compiled by numba (cached on disk), made once per process.

    Raises:
        ImportError: numba is not installed.
    """
    import numba

    def jit(f: Any) -> Any:
        return numba.njit(cache=True, nogil=True)(f)

    kernels = Kernels(
        *(jit(f) for f in (barrier_table, clf_row, bank_errors, bank_advance, index_value, index_advance))
    )
    _warm(kernels)
    return kernels


def _warm(k: Kernels) -> None:
    """Calls each kernel once on small inputs of the types the controller passes.

    numba loads (or compiles) a kernel at its first call, and its first call of all starts its
    runtime: 0.26 s inside the first control step of a run before, which the step's timings and
    the loop's wall time then carried. Paid here, it is part of building the controller.
    """
    x = np.zeros(12)
    x[6] = 1.0  # drone 2 one metre from drone 1, both at rest
    k.barrier_table(x, np.full((1, 3), 5.0), np.ones(1), 1.0, 1.0, 1.0, 1.0, False, np.zeros(6), 1.0, np.empty((1, 23)))
    k.clf_row(x, np.ones(6), np.ones(6), 1.0, 0.5, 1.0, 1.0, np.zeros(6), 1.0, np.empty(6))
    ev = np.empty((6, 2))
    k.bank_errors(x, np.zeros(12), np.ones(6), np.zeros(0), np.zeros((6, 2)), np.empty(2), ev)
    k.bank_advance(
        x, np.zeros(6), 0.01, np.zeros(12), np.ones(6), np.zeros(0), np.zeros((6, 2)), ev, 0.01, 1.0, 1.0, np.ones(6),
        np.empty((6, 2)),
    )  # fmt: skip
    k.index_value(np.ones(2), np.zeros(2), 1.0, 1.0, np.empty(2))
    k.index_advance(np.zeros(2), np.ones(2), 0.01)
