r"""Identification filters (3)-(4) and the bank of N identification models with update law (10).

Filters, shared by every model (:math:`M(x) = A_0 - \mu Y(x) Y(x)^T P`):

.. math::

    \dot\Omega_0 = M(x)(\Omega_0 - x) + f(x) + g(x)u,\qquad
    \dot\Omega^T = M(x)\,\Omega^T + Y(x)

with :math:`\Omega(0) = 0`, :math:`\Omega_0(0) = x_0` and :math:`P A_0 + A_0^T P = -I`.
Identification errors (5) and update law (10), for :math:`j = 1..N`:

.. math::

    \omega_j = x - \Omega_0 - \Omega^T\hat\theta_j,\qquad
    \dot{\hat\theta}_j = \frac{\Omega\,\omega_j}{1 + \rho\|\Omega\|_F^2}.

Both are integrated with forward Euler at the control step, the same scheme the point-mass
plant uses, so the filter error (6) :math:`\tilde\omega = x - \Omega_0 - \Omega^T\theta` obeys
:math:`\tilde\omega_{k+1} = (I + \Delta t\,M)\tilde\omega_k` and stays exactly zero there (9).

With the force columns (``disturbance = true``, :mod:`controllers.model`) nothing changes but the
parameter dimension p = 12: :math:`\Omega^T` is 12 x p, the estimates and S are p-dimensional,
and (9) holds for the extended truth :math:`[\theta, F_1, F_2]` when the plant's force is
constant (a zero-mean gust is outside the model and breaks (9) by its own size).

Structure used by the code (:math:`A_0 = a_0I`): :math:`M(x)` is diagonal, so column c of
:math:`\Omega^T` keeps its one non-zero entry in the velocity row of its input channel
:math:`i(c) = c \bmod 6` (the row where column c of Y lives). Hence :math:`\Omega^T` has at most
six non-zero rows, :math:`\Omega\Omega^T` (p x p) has the non-zero eigenvalues
:math:`s_i = \sum_{c:\,i(c)=i} (\Omega^T)_{r(i),c}^2` and p - 6 zeros. For p = 12 that means
:math:`\lambda_{min}(\Omega\Omega^T) = 0` at every instant: the drag and the force of one axis
are never told apart at one instant (they are, over time, as the velocity varies), so the
bound (11) stays at :math:`\|\tilde\vartheta\|` (sound, not informative; see error_bound).
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.kernels import Kernels
from controllers.model import N_PARAM, N_PARAM_DISTURBANCE, N_STATE, VEL_INDEX, TransportModel

__all__ = [
    "ERROR_BOUNDS",
    "EstimationParams",
    "IdentificationBank",
    "IdentificationDivergedError",
    "filter_euler_factors",
    "initial_estimates",
    "lyapunov",
]

ERROR_BOUNDS = ("paper", "per_axis")

FloatArray = NDArray[np.float64]


class IdentificationDivergedError(RuntimeError):
    """The bank's estimates or the bound are no longer finite; the message says why and what to change."""


def filter_euler_factors(
    velocities: FloatArray, inv_mass: FloatArray, params: EstimationParams, dt: float
) -> FloatArray:
    r"""The forward-Euler factors of the filters (3)-(4) on the six velocity rows.

    .. math::

        1 + \Delta t\,M_{ii},\qquad M_{ii} = a_0 - \mu p\,\Big(\frac{v_i}{m_i}\Big)^2
        \;\Big[-\,\frac{\mu p}{m_i^2}\ \text{with the force columns}\Big],\qquad p = -\frac{1}{2a_0}

    The filter error obeys :math:`\tilde\omega_{k+1} = (I + \Delta t M)\tilde\omega_k` and the
    filters grow with the same factors, so the discrete filters are stable only while every
    factor lies in :math:`[-1, 1]`: a fast enough transport pushes it below -1, where (3)-(4)
    diverge although the continuous-time law is stable. (The position rows' factor is
    :math:`1 + \Delta t a_0`.)

    Args:
        velocities: drone velocities [v1, v2], shape (..., 6) [m/s].
        inv_mass: :math:`1/m_i` per velocity component, shape (6,) [1/kg].
        params: the estimation settings (``a0``, ``mu``, ``disturbance``).
        dt: control step [s].

    Returns:
        The factors, shape (..., 6).
    """
    mu_p = params.mu / (-2.0 * params.a0)
    v = np.asarray(velocities, dtype=float) * inv_mass
    m = params.a0 - mu_p * v * v
    if params.disturbance:
        m = m - mu_p * inv_mass * inv_mass
    return 1.0 + dt * m


@dataclass(frozen=True)
class EstimationParams:
    """Settings of the filters and of the bank of identification models.

    Attributes:
        models: number N of identification models.
        theta_min: lower corner of the box S, shape (6,) [N s/m].
        theta_max: upper corner of the box S, shape (6,) [N s/m].
        init: ``"grid"`` (diagonal grid of S) or ``"random"`` (seeded uniform samples in S).
        seed: seed of the random initial estimates.
        mu: filter gain mu of (3)-(4) [-].
        rho: normalisation rho of (10) [-].
        a0: A0 = a0 * I_12, Hurwitz, so a0 < 0 [1/s].
        disturbance: also estimate a constant force per drone and axis (theta of 12
            components, :mod:`controllers.model`); False is the paper's method.
        disturbance_min: lower corner of the force part of S, drone 1 then drone 2, x y z,
            shape (6,) [N] (used with ``disturbance``).
        disturbance_max: upper corner of the force part of S, shape (6,) [N].
        bound: ``"paper"`` (phi of (11)) or ``"per_axis"`` (the tighter bound of
            :class:`~controllers.error_bound.AxisErrorBound`, beyond the paper).
    """

    models: int = 101
    theta_min: tuple[float, ...] = (0.0,) * 6
    theta_max: tuple[float, ...] = (2.0,) * 6
    init: str = "grid"
    seed: int = 0
    mu: float = 2.0
    rho: float = 0.0
    a0: float = -1.0
    disturbance: bool = False
    disturbance_min: tuple[float, ...] = (-1.0,) * 6
    disturbance_max: tuple[float, ...] = (1.0,) * 6
    bound: str = "paper"

    def __post_init__(self) -> None:
        if self.models < 1:
            raise ValueError(f"models must be at least 1, got {self.models}")
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed}")
        if len(self.theta_min) != N_PARAM or len(self.theta_max) != N_PARAM:
            raise ValueError("theta_min and theta_max must have 6 components")
        if any(lo > hi for lo, hi in zip(self.theta_min, self.theta_max, strict=True)):
            raise ValueError("theta_min must not exceed theta_max")
        if len(self.disturbance_min) != 6 or len(self.disturbance_max) != 6:
            raise ValueError("disturbance_min and disturbance_max must have 6 components")
        if any(lo > hi for lo, hi in zip(self.disturbance_min, self.disturbance_max, strict=True)):
            raise ValueError("disturbance_min must not exceed disturbance_max")
        if self.init not in ("grid", "random"):
            raise ValueError(f"init must be 'grid' or 'random', got {self.init!r}")
        if self.bound not in ERROR_BOUNDS:
            raise ValueError(f"bound must be one of {ERROR_BOUNDS}, got {self.bound!r}")
        if self.a0 >= 0.0:
            raise ValueError(f"a0 must be negative (A0 = a0 I Hurwitz), got {self.a0}")
        if self.mu <= 0.0 or self.rho < 0.0:
            raise ValueError("mu must be positive and rho non-negative")

    @property
    def n_param(self) -> int:
        """Parameter dimension p: 6 (drag) or 12 (drag, then the force of drone 1 and 2)."""
        return N_PARAM_DISTURBANCE if self.disturbance else N_PARAM

    def box(self) -> tuple[FloatArray, FloatArray]:
        """Lower and upper corner of S, each of shape (p,) (drag [N s/m], then force [N])."""
        lo, hi = list(self.theta_min), list(self.theta_max)
        if self.disturbance:
            lo += list(self.disturbance_min)
            hi += list(self.disturbance_max)
        return np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)


def lyapunov(A: FloatArray, Q: FloatArray) -> FloatArray:
    r"""The solution :math:`P` of :math:`PA + A^TP = -Q` (A Hurwitz: P is unique), shape (n, n).

    For a diagonal :math:`A` (the filters' :math:`A_0 = a_0 I`) entry by entry:
    :math:`P_{ij} = -Q_{ij} / (a_i + a_j)`, so :math:`P = Q / (-2a_0)` for :math:`A = a_0 I`.
    Otherwise one linear system in :math:`\mathrm{vec}(P)` (row-major):
    :math:`(A^T \otimes I + I \otimes A^T)\,\mathrm{vec}(P) = -\mathrm{vec}(Q)`,
    :math:`n^2` unknowns. Either way the package needs no scipy.linalg.

    Args:
        A: Hurwitz matrix, shape (n, n).
        Q: right-hand side, shape (n, n), symmetric.
    """
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = A.shape[0]
    a = np.diag(A)
    if np.array_equal(A, np.diag(a)):
        return -Q / (a[:, None] + a[None, :])
    eye = np.eye(n)
    K = np.kron(A.T, eye) + np.kron(eye, A.T)
    P = np.linalg.solve(K, -Q.reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


def initial_estimates(params: EstimationParams) -> FloatArray:
    r"""Initial estimates :math:`\hat\theta_j(0)`, shape (N, p), all inside S (the larger S with the force).

    ``grid``: :math:`\hat\theta_j(0) = \theta_{min} + \frac{j-1}{N-1}(\theta_{max}-\theta_{min})`,
    the diagonal reading of "uniformly distributed in S" under which model 1 is the zero estimate
    of the paper's no-switching case. ``random``: i.i.d. uniform samples in S from
    ``numpy.random.default_rng(seed)``.
    """
    lo, hi = params.box()
    n = params.models
    if params.init == "grid":
        s = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
        return lo + s[:, None] * (hi - lo)
    rng = np.random.default_rng(params.seed)
    return lo + rng.random((n, params.n_param)) * (hi - lo)


class IdentificationBank:
    r"""The shared filters (3)-(4) and N estimates :math:`\hat\theta_j` updated by (10).

    Call :meth:`errors` for the identification errors (5) at the current state, then
    :meth:`advance` once per control step with the input that was applied.
    """

    def __init__(
        self, model: TransportModel, params: EstimationParams, x0: FloatArray, kernels: Kernels | None = None
    ) -> None:
        """Sets the filters and the estimates up at the initial state.

        Args:
            model: model (24).
            params: estimation settings.
            x0: initial state, shape (12,).
            kernels: compiled kernels (:mod:`controllers.kernels`): :meth:`squared_errors` and
                :meth:`advance` (update law and filters) compiled, the same bits.
        """
        self.model = model
        self._kernels = kernels
        self.params = params
        self.A0 = params.a0 * np.eye(N_STATE)
        self.P = lyapunov(self.A0, np.eye(N_STATE))  # P A0 + A0^T P = -I
        if model.n_param != params.n_param:
            raise ValueError(f"model has {model.n_param} parameters, estimation settings {params.n_param}")
        self.n_param = params.n_param
        # The estimates, model by model along the last axis: (p, N), so every product over the
        # bank runs along N in one pass (a (N, p) layout loops over N rows of p numbers).
        self._theta_t = np.ascontiguousarray(initial_estimates(params).T)
        # A0 = a0 I gives P = I / (-2 a0); Y has one entry per velocity row, so Y Y^T and hence
        # M(x) are diagonal, and Omega^T keeps one entry per column, in the velocity row of its
        # input channel (module docstring). The filters are kept as those numbers, Python floats:
        # Omega_0 (12), the drag column entries w (6) and the force column entries z (6, with the
        # force); omega0 and omega_t build the arrays on demand.
        self._p = -1.0 / (2.0 * params.a0)
        self._vel_rows = VEL_INDEX
        self._vel = VEL_INDEX.tolist()
        self._cols = np.arange(N_PARAM)
        self._force_cols = np.arange(N_PARAM, self.n_param)  # empty without the force
        self._force = self.n_param > N_PARAM
        self._chan = np.arange(self.n_param) % N_PARAM  # input channel i(c) of column c
        self._inv_m = model.inv_mass_per_param
        self._inv_m_list = self._inv_m.tolist()
        self._inv_m_sq = self._inv_m * self._inv_m
        self._mu_p = params.mu * self._p
        self._m_base = np.full(N_STATE, params.a0)
        self._o0: list[float] = []  # set by restart, as are the next two
        self._w: list[float] = []
        self._z: list[float] = []
        self._no_z = np.zeros(0)
        # Without kernels: the entries of Omega^T spread over the models, row c holding entry c
        # (w, then z) N times, rewritten at each step. A product with a (p, N) array runs numpy's
        # vectorised loop; one with the (p, 1) column broadcast runs about 2.5 times slower.
        self._entries = np.empty((self.n_param, params.models))
        self._entries_t = self._entries.T  # written through: one row of p per model, no broadcast
        # The velocity part of x - Omega_0 spread over the models the same way, for the errors.
        self._dv = np.empty((N_PARAM, params.models))
        self._dv_t = self._dv.T
        self.restart(np.asarray(x0, dtype=float), self.theta_hat)

    @property
    def theta_hat(self) -> FloatArray:
        r"""The estimates :math:`\hat\theta_j`, shape (N, p) (a view of the bank's (p, N) array).

        :meth:`advance` replaces that array, never writes into it, so a view read before an
        advance keeps the estimates of its step.
        """
        return self._theta_t.T

    @property
    def omega0(self) -> FloatArray:
        r""":math:`\Omega_0`, shape (12,) (a fresh array)."""
        return np.array(self._o0)

    @property
    def omega_t(self) -> FloatArray:
        r""":math:`\Omega^T`, shape (12, p) (a fresh array: one entry per column, module docstring)."""
        out = np.zeros((N_STATE, self.n_param))
        out[self._vel_rows, self._cols] = self._w
        if self._force:
            out[self._vel_rows, self._force_cols] = self._z
        return out

    def gram_spectrum(self) -> tuple[float, float, float]:
        r"""Least and largest eigenvalue of :math:`\Omega\Omega^T` and :math:`\|\Omega\|_F^2`.

        With :math:`A_0 = a_0 I`, :math:`M(x)` is diagonal and column i of :math:`Y(x)` has its
        one non-zero in velocity row i, so (4) keeps column i of :math:`\Omega^T` in that row:
        :math:`\Omega\Omega^T = \mathrm{diag}(w_i^2)` with :math:`w_i` those entries (a test
        checks this against ``eigvalsh`` over a run). With the force, column 6 + i shares row i
        (entry :math:`z_i`): the non-zero eigenvalues are :math:`w_i^2 + z_i^2` and six are zero.
        """
        if not self._force:  # the six squares as a tuple: min, max and sum over it as over the list
            w1, w2, w3, w4, w5, w6 = self._w
            sq6 = (w1 * w1, w2 * w2, w3 * w3, w4 * w4, w5 * w5, w6 * w6)
            return min(sq6), max(sq6), sum(sq6)
        sq = [v * v for v in self._w]
        s = [a + b * b for a, b in zip(sq, self._z, strict=True)]
        return 0.0, max(s), sum(s)

    def axis_entries(self) -> FloatArray:
        r"""The entries of :math:`\Omega^T` in each velocity row, its drag then its force column, (6, p/6)."""
        if not self._force:
            return np.array(self._w)[:, None]
        return np.array((self._w, self._z)).T

    def errors(self, x: FloatArray) -> FloatArray:
        r"""Identification errors (5) :math:`\omega_j = x - \Omega_0 - \Omega^T\hat\theta_j`, (N, 12).

        The plain matrix product; the controller's step uses :meth:`squared_errors`, which a test
        checks against this. ``theta`` of :meth:`filter_error` and the estimates have p components."""
        return (x - self.omega0)[None, :] - self.theta_hat @ self.omega_t.T

    def squared_errors(self, x: FloatArray, x_list: list[float] | None = None) -> tuple[FloatArray, FloatArray]:
        r""":math:`\|\omega_j\|^2` of every model, shape (N,), and the velocity part of
        :math:`\omega_j`, model by model along the last axis, shape (6, N), from the structure of
        :math:`\Omega^T`.

        :math:`\Omega^T` has no entry in a position row, so the position part of every
        :math:`\omega_j` is that of :math:`d = x - \Omega_0`; velocity row i holds
        :math:`d_{v,i} - w_i\hat\theta_{j,i}` (:math:`- z_i\hat\theta_{j,6+i}` with the force).
        Hence :math:`\|\omega_j\|^2 = \|d_{pos}\|^2 + \|\omega_{j,v}\|^2`: N x 6 numbers instead
        of the N x 12 product of :meth:`errors` (equal to it to rounding; a test checks 1e-12),
        the six squares summed in axis order. ``x_list``: ``x.tolist()`` where the caller has it
        (the controller's step converts x once for every scalar path of the step).
        """
        if self._kernels is not None:
            n = self._theta_t.shape[1]
            sq_out, ev_out = np.empty(n), np.empty((N_PARAM, n))
            self._kernels.bank_errors(x, self._o0_arr, self._w_vec, self._z_vec, self._theta_t, sq_out, ev_out)
            return sq_out, ev_out
        o = self._o0
        d = list(map(operator.sub, x.tolist() if x_list is None else x_list, o))  # x - Omega_0, twelve numbers
        pos_sq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + d[6] * d[6] + d[7] * d[7] + d[8] * d[8]
        self._dv_t[...] = (d[3], d[4], d[5], d[9], d[10], d[11])  # (N, 6) rows: no (6, 1) broadcast below
        theta = self._theta_t
        # Fresh temporaries are written in place: the same operations, fewer (N, 6) allocations.
        entries = self._entries  # w_i (then z_i) along each row: no broadcast in the products
        if self._force:
            ev = theta[:N_PARAM] * entries[:N_PARAM]
            ev += theta[N_PARAM:] * entries[N_PARAM:]
        else:
            ev = theta * entries
        np.subtract(self._dv, ev, out=ev)
        sq = (ev * ev).sum(axis=0)
        sq += pos_sq
        return sq, ev

    def filter_error(self, x: FloatArray, theta: FloatArray) -> FloatArray:
        r"""Filter error (6) :math:`\tilde\omega = x - \Omega_0 - \Omega^T\theta`, shape (12,)."""
        return x - self.omega0 - self.omega_t @ theta

    def M_diagonal(self, x: FloatArray) -> FloatArray:
        r"""Diagonal of :math:`M(x) = A_0 - \mu Y Y^T P` (M is diagonal here), shape (12,)."""
        m = self._m_base.copy()
        v = x[self._vel_rows] * self._inv_m
        m[self._vel_rows] -= self._mu_p * v * v
        if self.n_param > N_PARAM:  # the force columns add 1/m_i^2 to (Y Y^T)_ii
            m[self._vel_rows] -= self._mu_p * self._inv_m_sq
        return m

    def divergence_message(self, x: FloatArray, dt: float, selected: int) -> str:
        """Why the estimates of model ``selected`` (0-based) stopped being finite, and what to change
        (the filters' Euler factors at x, :func:`filter_euler_factors`)."""
        factors = filter_euler_factors(x[self._vel_rows], self._inv_m, self.params, dt)
        worst = int(factors.argmin())
        speed = float(np.abs(x[self._vel_rows]).max())
        text = (
            f"identification diverged: the estimate of model {selected + 1} or the bound phi is not "
            f"finite (largest speed now {speed:.3g} m/s)"
        )
        if factors[worst] < -1.0:
            return (
                f"{text}; the Euler step of the filters (3)-(4) is unstable: 1 + dt M = {factors[worst]:.3f} "
                f"on drone {1 + worst // 3}'s {'xyz'[worst % 3]} velocity (stable in [-1, 1]), "
                "M = a0 - mu (v/m)^2 / (-2 a0); lower control_dt "
                f"(now {dt:g} s), controller.estimation.mu or the speed (controller.u_max)"
            )
        return f"{text}; lower control_dt (now {dt:g} s) or check controller.estimation"

    def advance(
        self, x: FloatArray, u: FloatArray, dt: float, errors: FloatArray, x_list: list[float] | None = None
    ) -> None:
        r"""One forward-Euler step of the filters (3)-(4) and of the update law (10).

        Args:
            x: state at the start of the step, shape (12,).
            u: input applied over the step, shape (6,).
            dt: control step [s].
            errors: the velocity part of :math:`\omega_j` at ``x``, model by model along the last
                axis, shape (6, N), as :meth:`squared_errors` returns it (the update law reads no
                more; from :meth:`errors`, that is ``errors(x)[:, VEL_INDEX].T``).
            x_list: ``x.tolist()`` where the caller has it (as in :meth:`squared_errors`).
        """
        ev = errors
        gain = dt
        if self.params.rho > 0.0:
            gain = dt / (1.0 + self.params.rho * self.gram_spectrum()[2])
        # theta_hat_j += dt * Omega omega_j / (1 + rho ||Omega||_F^2); column c of Omega^T has its
        # one entry in velocity row i(c), so (Omega omega_j)_c = omega_j,i(c) times that entry.
        if self._kernels is not None:
            self._advance_compiled(x, u, dt, ev, gain)
            return
        step = ev[self._chan] * self._entries if self._force else ev * self._entries
        step *= gain
        step += self._theta_t  # a new array: views of the old estimates keep their step's values
        self._theta_t = step
        if not self._force:
            self._advance_drag_filters(x.tolist() if x_list is None else x_list, u, dt)
            return
        # The filters entry by entry (M diagonal): Omega_0 += dt (M (Omega_0 - x) + f + g u);
        # Omega^T += dt (M Omega^T + Y), Y holding -v_i / m_i in (row i, column i) and, with the
        # force, 1 / m_i in (row i, column 6 + i).
        xs = x.tolist() if x_list is None else x_list
        us = u.tolist()
        o = self._o0
        a0 = self.params.a0
        mu_p = self._mu_p
        new_o = o.copy()  # position rows with f(x) = [v1, ., v2, .]; the velocity rows below
        for r in (0, 1, 2, 6, 7, 8):
            new_o[r] = o[r] + dt * (a0 * (o[r] - xs[r]) + xs[r + 3])
        w, z = self._w, self._z
        for i, r in enumerate(self._vel):
            im = self._inv_m_list[i]
            v = xs[r] * im
            m = a0 - mu_p * v * v
            if self._force:
                m = m - mu_p * (im * im)
            new_o[r] = o[r] + dt * (m * (o[r] - xs[r]) + us[i])
            w[i] = w[i] * (1.0 + dt * m) - dt * v
            if self._force:
                z[i] = z[i] * (1.0 + dt * m) + dt * im
        self._o0 = new_o
        self._arrays()

    def _advance_drag_filters(self, x: list[float], u: FloatArray, dt: float) -> None:
        """The filters' step of :meth:`advance` without the force columns, its two loops written out
        row by row: the same operations in the same order (so the same bits), without the loops'
        indexing. Position rows: o + dt (a0 (o - x) + v); velocity row i (entry w_i, speed v_i,
        1 / m_i): m = a0 - mu p (v_i / m_i)^2, o + dt (m (o - v_i) + u_i), w_i (1 + dt m) - dt v_i / m_i.
        ``x``: the state as a list (``x.tolist()``)."""
        x1, x2, x3, v1, v2, v3, x4, x5, x6, v4, v5, v6 = x
        u1, u2, u3, u4, u5, u6 = u.tolist()
        o1, o2, o3, o4, o5, o6, o7, o8, o9, o10, o11, o12 = self._o0
        w1, w2, w3, w4, w5, w6 = self._w
        i1, i2, i3, i4, i5, i6 = self._inv_m_list
        a0 = self.params.a0
        mu_p = self._mu_p
        s1, s2, s3, s4, s5, s6 = v1 * i1, v2 * i2, v3 * i3, v4 * i4, v5 * i5, v6 * i6  # v_i / m_i
        m1, m2, m3 = a0 - mu_p * s1 * s1, a0 - mu_p * s2 * s2, a0 - mu_p * s3 * s3  # diagonal of M
        m4, m5, m6 = a0 - mu_p * s4 * s4, a0 - mu_p * s5 * s5, a0 - mu_p * s6 * s6
        self._o0 = [
            o1 + dt * (a0 * (o1 - x1) + v1), o2 + dt * (a0 * (o2 - x2) + v2), o3 + dt * (a0 * (o3 - x3) + v3),
            o4 + dt * (m1 * (o4 - v1) + u1), o5 + dt * (m2 * (o5 - v2) + u2), o6 + dt * (m3 * (o6 - v3) + u3),
            o7 + dt * (a0 * (o7 - x4) + v4), o8 + dt * (a0 * (o8 - x5) + v5), o9 + dt * (a0 * (o9 - x6) + v6),
            o10 + dt * (m4 * (o10 - v4) + u4), o11 + dt * (m5 * (o11 - v5) + u5), o12 + dt * (m6 * (o12 - v6) + u6),
        ]  # fmt: skip
        self._w = [
            w1 * (1.0 + dt * m1) - dt * s1, w2 * (1.0 + dt * m2) - dt * s2, w3 * (1.0 + dt * m3) - dt * s3,
            w4 * (1.0 + dt * m4) - dt * s4, w5 * (1.0 + dt * m5) - dt * s5, w6 * (1.0 + dt * m6) - dt * s6,
        ]  # fmt: skip
        self._arrays()

    def _advance_compiled(self, x: FloatArray, u: FloatArray, dt: float, ev: FloatArray, gain: float) -> None:
        """:meth:`advance` by the compiled kernel (the same bits, :mod:`controllers.kernels`): new
        estimates (views of the old keep their step's values), the filter arrays advanced in place
        (only the bank reads them) and the lists made from them."""
        assert self._kernels is not None
        theta = np.empty(self._theta_t.shape)
        self._kernels.bank_advance(
            x, u, dt, self._o0_arr, self._w_vec, self._z_vec, self._theta_t, ev, gain, self.params.a0, self._mu_p,
            self._inv_m, theta,
        )  # fmt: skip
        self._theta_t = theta
        self._o0, self._w = self._o0_arr.tolist(), self._w_vec.tolist()
        if self._force:
            self._z = self._z_vec.tolist()

    def restart(self, x: FloatArray, theta_hat: FloatArray) -> None:
        r"""Restarts the filters and the estimates at the current state, as at t = 0.

        :math:`\Omega_0 = x`, :math:`\Omega^T = 0`, :math:`\hat\theta_j = ` ``theta_hat``
        (N, p), all inside S. From here on (9) and Lemma 1 hold exactly as from t = 0 if the
        truth is constant from here on (used by the re-seeding of :mod:`controllers.switching`).
        """
        self._o0 = np.asarray(x, dtype=float).tolist()
        self._w = [0.0] * N_PARAM
        self._z = [0.0] * N_PARAM if self._force else []
        self._theta_t = np.array(np.asarray(theta_hat, dtype=float).T, order="C")
        self._arrays()

    def _arrays(self) -> None:
        """The entries of Omega^T as the arrays the bank's products take, from the lists: the drag
        entries w (6,) and, with the force, z; all p entries in column order (p,); without
        kernels, all p spread over the models, (p, N); with kernels, Omega_0 (12,) (the kernels
        then advance w, z and Omega_0 in place)."""
        self._w_vec = np.array(self._w)
        self._wz = self._w_vec
        self._z_vec = self._no_z  # empty without the force columns
        if self._force:
            self._z_vec = np.array(self._z)
            self._wz = np.concatenate((self._w_vec, self._z_vec))
        if self._kernels is None:
            self._entries_t[...] = self._wz  # (N, p) rows from (p,): a third of copyto's (p, 1) broadcast
        else:
            self._o0_arr = np.array(self._o0)
