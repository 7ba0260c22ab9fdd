"""The one module that owns OSQP: set up once, then update and warm start.

A :class:`QpProblem` is a fixed-size QP

.. math::

    \\min_z \\tfrac12 z^T P z + q^T z \\quad\\text{s.t.}\\quad l \\le A z \\le u

whose sparsity pattern is fixed at construction (``A_mask``, ``P_mask``). Each call to
:meth:`QpProblem.solve` takes new numbers, scales every constraint row to unit norm, updates
OSQP, solves with warm start and returns a :class:`QpResult`: never a bare ``None``, never
an exception for a failed solve.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["ROW_FLOOR", "QpError", "QpProblem", "QpResult", "QpSettings"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ROW_FLOOR = 1e-9  # [-] a row is divided by max(its norm, ROW_FLOOR)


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
        check_termination: iterations between termination checks (OSQP's default is 25).
        row_floor: with ``normalize_rows``, rows are divided by max(norm, row_floor) [-].
    """

    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iter: int = 4000
    polishing: bool = True
    check_termination: int = 5
    row_floor: float = ROW_FLOOR


@dataclass(slots=True)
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

    def __init__(self, P_mask: BoolArray, A_mask: BoolArray, settings: QpSettings, normalize_rows: bool = True) -> None:
        """Sets OSQP up on the structure of the masks.

        Args:
            P_mask: entries of the cost matrix that may be non-zero, shape (n, n); the upper
                triangle is used.
            A_mask: entries of the constraint matrix that may be non-zero, shape (m, n).
            settings: solver settings.
            normalize_rows: scale every row to unit norm before each solve. OSQP equilibrates
                the data it is set up with, not the updates, so badly scaled rows (a CLF row of
                norm 1e-4 near the goal) stall it. Pass False only when the caller hands rows of
                norm about one already (:func:`controllers.safety_filter.unit_rows`).
        """
        # osqp (and the scipy.sparse it needs, ~0.13 s) is imported when a QP is first set up, so
        # importing the package (render workers, the CLI's other commands) does not pay for it.
        import osqp
        import scipy.sparse as sp

        self._solved = {int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)}
        self._inf = float(osqp.constant("OSQP_INFTY"))
        self.n = P_mask.shape[0]
        self.m = A_mask.shape[0]
        self.settings = settings
        self.normalize_rows = normalize_rows
        P_upper = np.triu(P_mask)
        self._P_pattern = sp.csc_matrix(P_upper.astype(float))
        self._A_pattern = sp.csc_matrix(A_mask.astype(float))
        # CSC stores column by column: these index the dense matrices in that order.
        self._P_idx = self._csc_indices(self._P_pattern)
        A_rows, A_cols = self._csc_indices(self._A_pattern)
        self._A_flat = A_rows * self.n + A_cols  # CSC order into the row-major dense A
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
                check_termination=settings.check_termination,
                warm_starting=True,
                verbose=False,
            )
        except (ValueError, TypeError) as exc:  # pragma: no cover - structure is fixed in code
            raise QpError(f"OSQP setup failed: {exc}") from exc
        # The public wrapper's solve() copies every info field into a namespace and its update()
        # refreshes a derivative cache: about 40 us per call through Python. The extension
        # object it wraps offers the same update and solve calls without that; fall back to the
        # public API if a future osqp release renames it.
        self._ext = getattr(self._solver, "_solver", None)
        if not all(hasattr(self._ext, a) for a in ("update_data_vec", "update_data_mat", "solve", "solution", "info")):
            self._ext = None

    @staticmethod
    def _csc_indices(mat: sp.csc_matrix) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        rows = mat.indices.astype(np.intp)
        cols = np.repeat(np.arange(mat.shape[1]), np.diff(mat.indptr)).astype(np.intp)
        return rows, cols

    def solve(
        self,
        q: FloatArray,
        A: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        fallback: FloatArray,
        P: FloatArray | None = None,
    ) -> QpResult:
        """Solves the QP with these numbers, rows scaled to unit norm, warm started.

        Args:
            q: cost vector, shape (n,).
            A: constraint matrix, shape (m, n), zero outside ``A_mask``.
            lower: lower bounds, shape (m,), ``-inf`` allowed.
            upper: upper bounds, shape (m,), ``inf`` allowed.
            fallback: returned as ``x`` when the solve fails, shape (n,).
            P: new cost matrix, shape (n, n), symmetric positive semi-definite; None keeps the
                last one (set it on the first call).

        Returns:
            The :class:`QpResult`.
        """
        start = time.perf_counter()
        scale: FloatArray | None = None
        if self.normalize_rows:
            scale = 1.0 / np.sqrt(np.maximum(np.einsum("ij,ij->i", A, A), self.settings.row_floor**2))
            lower, upper = lower * scale, upper * scale
            Ax = (A * scale[:, None]).take(self._A_flat)
        else:
            Ax = A.take(self._A_flat)
        lo = np.maximum(lower, -self._inf)
        hi = np.minimum(upper, self._inf)
        Px = None if P is None else np.ascontiguousarray(P[self._P_idx])
        if self._ext is not None:
            self._ext.update_data_vec(q=q, l=lo, u=hi)
            self._ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
            self._ext.solve()
            info = self._ext.info
            status_val, status, iters = int(info.status_val), str(info.status), int(info.iter)
            x, y = self._ext.solution.x, self._ext.solution.y
        else:  # pragma: no cover - public API path
            kwargs: dict[str, FloatArray] = {"q": q, "l": lo, "u": hi, "Ax": Ax}
            if Px is not None:
                kwargs["Px"] = Px
            self._solver.update(**kwargs)
            res = self._solver.solve(raise_error=False)
            status_val, status, iters = int(res.info.status_val), str(res.info.status), int(res.info.iter)
            x, y = res.x, res.y
        found = status_val in self._solved and x is not None and math.isfinite(float(x.sum()))
        elapsed = (time.perf_counter() - start) * 1e6
        if not found:
            return QpResult(False, np.array(fallback, dtype=float), status, iters, elapsed, np.zeros(self.m))
        return QpResult(True, np.array(x), status, iters, elapsed, y * scale if scale is not None else np.array(y))
