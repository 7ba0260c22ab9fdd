"""The one module that owns OSQP: set up once, then update and warm start.

A :class:`QpProblem` is a fixed-size QP

.. math::

    \\min_z \\tfrac12 z^T P z + q^T z \\quad\\text{s.t.}\\quad l \\le A z \\le u

whose sparsity pattern is fixed at construction (``A_mask``, ``P_mask``), set up through OSQP's
compiled extension (:func:`osqp_extension`). Each call to
:meth:`QpProblem.solve` takes new numbers, scales every constraint row to unit norm, updates
OSQP, solves with warm start and returns a :class:`QpResult`: never a bare ``None``, never
an exception for a failed solve. Data with a NaN (or an infinity in the cost or the matrix)
is not handed to OSQP, which would reject it with a message on standard output: the result is
then not found, status :data:`NON_FINITE`.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from importlib import machinery, util
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["NON_FINITE", "ROW_FLOOR", "QpError", "QpProblem", "QpResult", "QpSettings", "osqp_extension"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ROW_FLOOR = 1e-9  # [-] a row is divided by max(its norm, ROW_FLOOR)
NON_FINITE = "non-finite data"  # QpResult.status when a number handed in is NaN or infinite (beyond OSQP_INFTY)


class QpError(RuntimeError):
    """OSQP could not be set up (a programming error, not an infeasible instance)."""


_EXTENSION = "osqp.ext_builtin"  # OSQP's compiled solver (its "builtin" algebra)


def osqp_extension() -> ModuleType:
    """OSQP's compiled extension, loaded without running the ``osqp`` package's ``__init__``.

    The package's Python wrapper imports ``scipy.sparse`` and ``jinja2`` (for code generation):
    0.12-0.15 s of start-up on the 2-core machine, for a solver this module sets up and calls
    through the extension alone. The extension is loaded from the package's directory and
    registered under its own name, so a later ``import osqp`` finds and uses the same module.
    Where the package's layout differs (a future release), it is imported the ordinary way.
    """
    loaded = sys.modules.get(_EXTENSION)
    if loaded is not None:
        return loaded
    package = util.find_spec("osqp")
    places = [] if package is None or package.submodule_search_locations is None else package.submodule_search_locations
    for place in places:
        for suffix in machinery.EXTENSION_SUFFIXES:
            path = Path(place) / f"ext_builtin{suffix}"
            spec = util.spec_from_file_location(_EXTENSION, path) if path.is_file() else None
            if spec is not None and spec.loader is not None:
                module = util.module_from_spec(spec)
                sys.modules[_EXTENSION] = module
                try:
                    spec.loader.exec_module(module)
                except ImportError:  # pragma: no cover - a layout this loader does not know
                    del sys.modules[_EXTENSION]
                    break
                return module
    import osqp.ext_builtin  # pragma: no cover - the ordinary import, wrapper included

    return osqp.ext_builtin  # pragma: no cover


@dataclass(frozen=True)
class _CscData:
    """The attributes OSQP's ``CSC`` reads (those of a ``scipy.sparse.csc_matrix``)."""

    shape: tuple[int, int]
    nnz: int
    data: FloatArray
    indices: NDArray[np.integer[Any]]
    indptr: NDArray[np.integer[Any]]


def _csc_layout(mask: NDArray[np.bool_]) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """Row and column of every entry of ``mask`` in compressed-sparse-column order, and the
    column pointers (entries of column j at ``indptr[j]:indptr[j + 1]``)."""
    cols, rows = np.nonzero(mask.T)  # row-major over the transpose: column by column, rows ascending
    indptr = np.concatenate(([0], np.cumsum(np.bincount(cols, minlength=mask.shape[1]))))
    return rows.astype(np.intp), cols.astype(np.intp), indptr.astype(np.intp)


def _csc(ext: ModuleType, shape: tuple[int, int], rows: NDArray[np.intp], indptr: NDArray[np.intp]) -> Any:
    """OSQP's CSC matrix with ones on the entries ``rows``/``indptr`` (the pattern it is set up with)."""
    index = np.int64 if ext.OSQP_USE_LONG else np.int32
    matrix = _CscData(shape, len(rows), np.ones(len(rows)), rows.astype(index), indptr.astype(index))
    return ext.CSC(matrix)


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

    def __post_init__(self) -> None:
        if not (math.isfinite(self.eps_abs) and self.eps_abs >= 0.0):
            raise ValueError(f"eps_abs must be a finite number >= 0, got {self.eps_abs}")
        if not (math.isfinite(self.eps_rel) and self.eps_rel >= 0.0):
            raise ValueError(f"eps_rel must be a finite number >= 0, got {self.eps_rel}")
        if self.eps_abs == 0.0 and self.eps_rel == 0.0:
            raise ValueError("eps_abs and eps_rel must not both be 0 (OSQP could never stop)")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be at least 1, got {self.max_iter}")
        if self.check_termination < 0:
            raise ValueError(f"check_termination must be >= 0 (0: never check), got {self.check_termination}")
        if not (math.isfinite(self.row_floor) and self.row_floor > 0.0):
            raise ValueError(f"row_floor must be a positive number, got {self.row_floor}")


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
        setup_us: OSQP's one-time set-up done in this call (the first solve of a QP that needs
            OSQP: its matrices, and in a fresh process the import of ``scipy.sparse``) [us], 0
            otherwise; never part of ``solve_time_us``.
    """

    found: bool
    x: FloatArray
    status: str
    iterations: int
    solve_time_us: float
    duals: FloatArray = field(default_factory=lambda: np.zeros(0))
    setup_us: float = 0.0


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
        ext = osqp_extension()
        solved = (ext.osqp_status_type.OSQP_SOLVED, ext.osqp_status_type.OSQP_SOLVED_INACCURATE)
        self._solved = {int(v) for v in solved}
        self._inf = float(ext.OSQP_INFTY)
        self.n = P_mask.shape[0]
        self.m = A_mask.shape[0]
        self.settings = settings
        self.normalize_rows = normalize_rows
        P_rows, P_cols, P_ptr = _csc_layout(np.triu(P_mask))
        A_rows, A_cols, A_ptr = _csc_layout(A_mask)
        P_pattern = _csc(ext, (self.n, self.n), P_rows, P_ptr)
        A_pattern = _csc(ext, (self.m, self.n), A_rows, A_ptr)
        # CSC stores column by column: these index the dense matrices in that order.
        self._P_idx = (P_rows, P_cols)
        self._A_flat = A_rows * self.n + A_cols  # CSC order into the row-major dense A
        options = ext.OSQPSettings()
        ext.osqp_set_default_settings(options)
        options.eps_abs = settings.eps_abs
        options.eps_rel = settings.eps_rel
        options.max_iter = settings.max_iter
        options.polishing = settings.polishing
        options.check_termination = settings.check_termination
        options.warm_starting = True
        options.verbose = False
        try:
            self._solver = ext.OSQPSolver(
                P_pattern, np.zeros(self.n), A_pattern, -np.ones(self.m), np.ones(self.m), self.m, self.n, options
            )
        except (ValueError, TypeError) as exc:  # pragma: no cover - structure is fixed in code
            raise QpError(f"OSQP setup failed: {exc}") from exc

    def solve(
        self,
        q: FloatArray,
        A: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        fallback: FloatArray,
        P: FloatArray | None = None,
        warm: tuple[FloatArray, FloatArray | None] | None = None,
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
            warm: ``(x, y)`` to start from, the primal (n,) and dual (m,) points (y None: OSQP's
                own; y as :attr:`QpResult.duals` gives it, for the rows as passed); None starts
                from OSQP's last iterate. A caller that answered the steps
                since OSQP's last solve by other means hands its last answer here.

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
        # Into OSQP's range [-OSQP_INFTY, OSQP_INFTY], both bounds (a finite bound beyond it, from
        # diverging estimates, would otherwise pass a lower above the upper bound).
        inf = self._inf
        lo = np.minimum(np.maximum(lower, -inf), inf)
        hi = np.minimum(np.maximum(upper, -inf), inf)
        Px = None if P is None else np.ascontiguousarray(P[self._P_idx])
        if not math.isfinite(float(q.sum() + lo.sum() + hi.sum() + Ax.sum())):  # OSQP would reject it, noisily
            elapsed = (time.perf_counter() - start) * 1e6
            return QpResult(False, np.array(fallback, dtype=float), NON_FINITE, 0, elapsed, np.zeros(self.m))
        solver = self._solver
        solver.update_data_vec(q=q, l=lo, u=hi)
        solver.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        if warm is not None:
            y0 = warm[1]
            if y0 is not None and scale is not None:
                y0 = y0 / scale  # the duals of the unit rows OSQP is given
            solver.warm_start(np.ascontiguousarray(warm[0], dtype=float), y0)
        solver.solve()
        info = solver.info
        status_val, status, iters = int(info.status_val), str(info.status), int(info.iter)
        solution = solver.solution
        x, y = solution.x, solution.y  # fresh arrays: the extension copies its buffers out
        found = status_val in self._solved and x is not None and math.isfinite(float(x.sum()))
        elapsed = (time.perf_counter() - start) * 1e6
        if not found:
            return QpResult(False, np.array(fallback, dtype=float), status, iters, elapsed, np.zeros(self.m))
        return QpResult(True, x, status, iters, elapsed, y * scale if scale is not None else y)
