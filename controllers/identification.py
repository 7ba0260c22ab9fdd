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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.model import N_PARAM, N_STATE, VEL_INDEX, TransportModel

__all__ = ["EstimationParams", "IdentificationBank", "initial_estimates", "lyapunov"]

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
    """

    models: int = 101
    theta_min: tuple[float, ...] = (0.0,) * 6
    theta_max: tuple[float, ...] = (2.0,) * 6
    init: str = "grid"
    seed: int = 0
    mu: float = 2.0
    rho: float = 0.0
    a0: float = -1.0

    def __post_init__(self) -> None:
        if self.models < 1:
            raise ValueError(f"models must be at least 1, got {self.models}")
        if len(self.theta_min) != N_PARAM or len(self.theta_max) != N_PARAM:
            raise ValueError("theta_min and theta_max must have 6 components")
        if any(lo > hi for lo, hi in zip(self.theta_min, self.theta_max, strict=True)):
            raise ValueError("theta_min must not exceed theta_max")
        if self.init not in ("grid", "random"):
            raise ValueError(f"init must be 'grid' or 'random', got {self.init!r}")
        if self.a0 >= 0.0:
            raise ValueError(f"a0 must be negative (A0 = a0 I Hurwitz), got {self.a0}")
        if self.mu <= 0.0 or self.rho < 0.0:
            raise ValueError("mu must be positive and rho non-negative")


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
    r"""Initial estimates :math:`\hat\theta_j(0)`, shape (N, 6), all inside S.

    ``grid``: :math:`\hat\theta_j(0) = \theta_{min} + \frac{j-1}{N-1}(\theta_{max}-\theta_{min})`,
    the diagonal reading of "uniformly distributed in S" under which model 1 is the zero estimate
    of the paper's no-switching case. ``random``: i.i.d. uniform samples in S from
    ``numpy.random.default_rng(seed)``.
    """
    lo = np.asarray(params.theta_min, dtype=float)
    hi = np.asarray(params.theta_max, dtype=float)
    n = params.models
    if params.init == "grid":
        s = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
        return lo + s[:, None] * (hi - lo)
    rng = np.random.default_rng(params.seed)
    return lo + rng.random((n, N_PARAM)) * (hi - lo)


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
        self.omega_t = np.zeros((N_STATE, N_PARAM))  # Omega^T(0) = 0
        self.theta_hat = initial_estimates(params)  # (N, 6)
        # A0 = a0 I gives P = I / (-2 a0); Y has one entry per velocity row, so Y Y^T and hence
        # M(x) are diagonal. The filters use that structure instead of 12x12 products.
        self._p = -1.0 / (2.0 * params.a0)
        self._vel_rows = VEL_INDEX
        self._cols = np.arange(N_PARAM)
        self._inv_m = model.inv_mass_per_param
        self._mu_p = params.mu * self._p
        self._m_base = np.full(N_STATE, params.a0)
        self._f_index = np.r_[3:6, 3:6, 9:12, 9:12]  # x[f_index] puts v_k in the position rows

    def gram_spectrum(self) -> tuple[float, float, float]:
        r"""Least and largest eigenvalue of :math:`\Omega\Omega^T` and :math:`\|\Omega\|_F^2`.

        With :math:`A_0 = a_0 I`, :math:`M(x)` is diagonal and column i of :math:`Y(x)` has its
        one non-zero in velocity row i, so (4) keeps column i of :math:`\Omega^T` in that row:
        :math:`\Omega\Omega^T = \mathrm{diag}(w_i^2)` with :math:`w_i` those entries (a test
        checks this against ``eigvalsh`` over a run).
        """
        w = self.omega_t[self._vel_rows, self._cols].tolist()
        sq = [v * v for v in w]
        return min(sq), max(sq), sum(sq)

    def errors(self, x: FloatArray) -> FloatArray:
        r"""Identification errors (5) :math:`\omega_j = x - \Omega_0 - \Omega^T\hat\theta_j`, (N, 12)."""
        return (x - self.omega0)[None, :] - self.theta_hat @ self.omega_t.T

    def filter_error(self, x: FloatArray, theta: FloatArray) -> FloatArray:
        r"""Filter error (6) :math:`\tilde\omega = x - \Omega_0 - \Omega^T\theta`, shape (12,)."""
        return x - self.omega0 - self.omega_t @ theta

    def M_diagonal(self, x: FloatArray) -> FloatArray:
        r"""Diagonal of :math:`M(x) = A_0 - \mu Y Y^T P` (M is diagonal here), shape (12,)."""
        m = self._m_base.copy()
        v = x[self._vel_rows] * self._inv_m
        m[self._vel_rows] -= self._mu_p * v * v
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
        self.omega_t = new
