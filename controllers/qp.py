"""The one module that owns OSQP: set up once, then update and warm start.

A :class:`QpProblem` is a fixed-size QP

.. math::

    \\min_z \\tfrac12 z^T P z + q^T z \\quad\\text{s.t.}\\quad l \\le A z \\le u

whose sparsity pattern is fixed at construction (``A_mask``, ``P_mask``). Each call to
:meth:`QpProblem.solve` takes new numbers, scales every constraint row to unit norm (rows that
are numerically zero are left as they are), updates OSQP, solves with warm start and returns a
:class:`QpResult`: never a bare ``None``, never an exception for a failed solve.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = ["QpError", "QpProblem", "QpResult", "QpSettings"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_SOLVED = {int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)}
_INF = float(osqp.constant("OSQP_INFTY"))


class QpError(RuntimeError):
    """OSQP could not be set up (a programming error, not an infeasible instance)."""


@dataclass(frozen=True)
class QpSettings:
    """OSQP settings used by every QP of the stack.

    Attributes:
        eps_abs: absolute tolerance [-].
        eps_rel: relative tolerance [-].
        max_iter: iteration limit.
        polishing: polish the solution (accurate active sets).
        row_floor: rows with a norm below this are not scaled [-].
    """

    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iter: int = 4000
    polishing: bool = True
    row_floor: float = 1e-9


@dataclass
class QpResult:
    """Outcome of one solve.

    Attributes:
        found: True when OSQP reports solved (or solved inaccurate) and x is finite.
        x: the solution, or the fallback given to :meth:`QpProblem.solve` when not found.
        status: OSQP's status string.
        iterations: ADMM iterations.
        solve_time_us: wall time of update + solve [us].
        duals: constraint multipliers (zeros when not found).
    """

    found: bool
    x: FloatArray
    status: str
    iterations: int
    solve_time_us: float
    duals: FloatArray = field(default_factory=lambda: np.zeros(0))


class QpProblem:
    """A QP of fixed structure solved repeatedly by one OSQP instance."""

    def __init__(self, P_mask: BoolArray, A_mask: BoolArray, settings: QpSettings) -> None:
        """Sets OSQP up on the structure of the masks.

        Args:
            P_mask: entries of the cost matrix that may be non-zero, shape (n, n); the upper
                triangle is used.
            A_mask: entries of the constraint matrix that may be non-zero, shape (m, n).
            settings: solver settings.
        """
        self.n = P_mask.shape[0]
        self.m = A_mask.shape[0]
        self.settings = settings
        P_upper = np.triu(P_mask)
        self._P_pattern = sp.csc_matrix(P_upper.astype(float))
        self._A_pattern = sp.csc_matrix(A_mask.astype(float))
        # CSC stores column by column: these index the dense matrices in that order.
        self._P_idx = self._csc_indices(self._P_pattern)
        self._A_idx = self._csc_indices(self._A_pattern)
        self._solver = osqp.OSQP()
        try:
            self._solver.setup(
                P=self._P_pattern,
                q=np.zeros(self.n),
                A=self._A_pattern,
                l=-np.ones(self.m),
                u=np.ones(self.m),
                eps_abs=settings.eps_abs,
                eps_rel=settings.eps_rel,
                max_iter=settings.max_iter,
                polishing=settings.polishing,
                warm_starting=True,
                verbose=False,
            )
        except (ValueError, TypeError) as exc:  # pragma: no cover - structure is fixed in code
            raise QpError(f"OSQP setup failed: {exc}") from exc
        self._P_dense_last: FloatArray | None = None

    @staticmethod
    def _csc_indices(mat: sp.csc_matrix) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        rows = mat.indices.astype(np.intp)
        cols = np.repeat(np.arange(mat.shape[1]), np.diff(mat.indptr)).astype(np.intp)
        return rows, cols

    def solve(
        self,
        P: FloatArray,
        q: FloatArray,
        A: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        fallback: FloatArray,
    ) -> QpResult:
        """Solves the QP with these numbers, rows scaled to unit norm, warm started.

        Args:
            P: cost matrix, shape (n, n), symmetric positive semi-definite.
            q: cost vector, shape (n,).
            A: constraint matrix, shape (m, n), zero outside ``A_mask``.
            lower: lower bounds, shape (m,), ``-inf`` allowed.
            upper: upper bounds, shape (m,), ``inf`` allowed.
            fallback: returned as ``x`` when the solve fails, shape (n,).

        Returns:
            The :class:`QpResult`.
        """
        start = time.perf_counter()
        norms = np.sqrt(np.einsum("ij,ij->i", A, A))
        scale = np.where(norms > self.settings.row_floor, 1.0 / np.maximum(norms, 1e-300), 1.0)
        As = A * scale[:, None]
        lo = np.clip(lower * scale, -_INF, None)
        hi = np.clip(upper * scale, None, _INF)
        kwargs: dict[str, FloatArray] = {
            "q": q,
            "l": lo,
            "u": hi,
            "Ax": As[self._A_idx],
        }
        if self._P_dense_last is None or not np.array_equal(P, self._P_dense_last):
            kwargs["Px"] = P[self._P_idx]
            self._P_dense_last = P.copy()
        self._solver.update(**kwargs)
        res = self._solver.solve(raise_error=False)
        elapsed = (time.perf_counter() - start) * 1e6
        status = str(res.info.status)
        x = res.x
        found = int(res.info.status_val) in _SOLVED and x is not None
        found = bool(found and np.all(np.isfinite(x)))
        if not found:
            return QpResult(False, np.array(fallback, dtype=float), status, int(res.info.iter), elapsed,
                            np.zeros(self.m))
        return QpResult(True, np.array(x, dtype=float), status, int(res.info.iter), elapsed,
                        np.array(res.y, dtype=float) * scale)
