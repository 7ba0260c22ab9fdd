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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.model import N_PARAM, N_PARAM_DISTURBANCE, N_STATE, VEL_INDEX, TransportModel

__all__ = ["ERROR_BOUNDS", "EstimationParams", "IdentificationBank", "initial_estimates", "lyapunov"]

ERROR_BOUNDS = ("paper", "per_axis")

FloatArray = NDArray[np.float64]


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

    def __init__(self, model: TransportModel, params: EstimationParams, x0: FloatArray) -> None:
        self.model = model
        self.params = params
        self.A0 = params.a0 * np.eye(N_STATE)
        self.P = lyapunov(self.A0, np.eye(N_STATE))  # P A0 + A0^T P = -I
        self.omega0 = np.array(x0, dtype=float)  # Omega_0(0) = x0
        if model.n_param != params.n_param:
            raise ValueError(f"model has {model.n_param} parameters, estimation settings {params.n_param}")
        self.n_param = params.n_param
        self.omega_t = np.zeros((N_STATE, self.n_param))  # Omega^T(0) = 0
        self.theta_hat = initial_estimates(params)  # (N, p)
        # A0 = a0 I gives P = I / (-2 a0); Y has one entry per velocity row, so Y Y^T and hence
        # M(x) are diagonal. The filters use that structure instead of 12x12 products.
        self._p = -1.0 / (2.0 * params.a0)
        self._vel_rows = VEL_INDEX
        self._cols = np.arange(N_PARAM)
        self._force_cols = np.arange(N_PARAM, self.n_param)  # empty without the force
        self._inv_m = model.inv_mass_per_param
        self._inv_m_sq = self._inv_m * self._inv_m
        self._mu_p = params.mu * self._p
        self._m_base = np.full(N_STATE, params.a0)
        self._f_index = np.r_[3:6, 3:6, 9:12, 9:12]  # x[f_index] puts v_k in the position rows

    def gram_spectrum(self) -> tuple[float, float, float]:
        r"""Least and largest eigenvalue of :math:`\Omega\Omega^T` and :math:`\|\Omega\|_F^2`.

        With :math:`A_0 = a_0 I`, :math:`M(x)` is diagonal and column i of :math:`Y(x)` has its
        one non-zero in velocity row i, so (4) keeps column i of :math:`\Omega^T` in that row:
        :math:`\Omega\Omega^T = \mathrm{diag}(w_i^2)` with :math:`w_i` those entries (a test
        checks this against ``eigvalsh`` over a run). With the force, column 6 + i shares row i
        (entry :math:`z_i`): the non-zero eigenvalues are :math:`w_i^2 + z_i^2` and six are zero.
        """
        w = self.omega_t[self._vel_rows, self._cols].tolist()
        sq = [v * v for v in w]
        if self.n_param == N_PARAM:
            return min(sq), max(sq), sum(sq)
        z = self.omega_t[self._vel_rows, self._force_cols].tolist()
        s = [a + b * b for a, b in zip(sq, z, strict=True)]
        return 0.0, max(s), sum(s)

    def axis_entries(self) -> FloatArray:
        r"""The entries of :math:`\Omega^T` in each velocity row, its drag then its force column, (6, p/6)."""
        w = self.omega_t[self._vel_rows, self._cols]
        if self.n_param == N_PARAM:
            return w[:, None]
        return np.stack((w, self.omega_t[self._vel_rows, self._force_cols]), axis=1)

    def errors(self, x: FloatArray) -> FloatArray:
        r"""Identification errors (5) :math:`\omega_j = x - \Omega_0 - \Omega^T\hat\theta_j`, (N, 12).

        ``theta`` of :meth:`filter_error` and the estimates have p components."""
        return (x - self.omega0)[None, :] - self.theta_hat @ self.omega_t.T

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

    def advance(self, x: FloatArray, u: FloatArray, dt: float, errors: FloatArray) -> None:
        r"""One forward-Euler step of the filters (3)-(4) and of the update law (10).

        Args:
            x: state at the start of the step, shape (12,).
            u: input applied over the step, shape (6,).
            dt: control step [s].
            errors: :math:`\omega_j` at ``x`` from :meth:`errors`, shape (N, 12).
        """
        omega_t = self.omega_t
        gain = dt
        if self.params.rho > 0.0:
            gain = dt / (1.0 + self.params.rho * float(np.einsum("ij,ij->", omega_t, omega_t)))
        # theta_hat_j += dt * Omega omega_j / (1 + rho ||Omega||_F^2)
        self.theta_hat = self.theta_hat + gain * (errors @ omega_t)
        m = self.M_diagonal(x)
        drift = x[self._f_index]  # f(x) + g(x) u = [v1, u1, v2, u2]
        drift[self._vel_rows] = u
        self.omega0 = self.omega0 + dt * (m * (self.omega0 - x) + drift)
        new = omega_t * (1.0 + dt * m)[:, None]
        # Y(x) holds -v_i / m_i in (velocity row i, column i) and zeros elsewhere.
        new[self._vel_rows, self._cols] -= dt * (x[self._vel_rows] * self._inv_m)
        if self.n_param > N_PARAM:  # and 1 / m_i in (velocity row i, column 6 + i)
            new[self._vel_rows, self._force_cols] += dt * self._inv_m
        self.omega_t = new

    def restart(self, x: FloatArray, theta_hat: FloatArray) -> None:
        r"""Restarts the filters and the estimates at the current state, as at t = 0.

        :math:`\Omega_0 = x`, :math:`\Omega^T = 0`, :math:`\hat\theta_j = ` ``theta_hat``
        (N, p), all inside S. From here on (9) and Lemma 1 hold exactly as from t = 0 if the
        truth is constant from here on (used by the re-seeding of :mod:`controllers.switching`).
        """
        self.omega0 = np.array(x, dtype=float)
        self.omega_t = np.zeros((N_STATE, self.n_param))
        self.theta_hat = np.array(theta_hat, dtype=float)
