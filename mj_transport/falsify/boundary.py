"""The failure boundary over two coordinates: a grid over them, the rest drawn.

Cell (i, j) sets coordinate ``a`` to the i-th of the points ``ua`` of [0, 1) and ``b`` to the
j-th of ``ub`` (by default the centres of equal slices; a caller mapping a normal key passes
points even in z instead); the other coordinates take ``reps`` draws shared by every cell
(common random numbers, so neighbouring cells differ only in the two keys). Per cell: the
least score and the failure rate over its draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mj_transport.falsify.search import Objective

__all__ = ["FailureMap", "failure_map"]


@dataclass
class FailureMap:
    """Attributes: cell centres ``ua`` (n_a,), ``ub`` (n_b,) on the cube; ``min_score`` and
    ``fail_rate`` of shape ``(n_b, n_a)`` (NaN where no draw was valid); ``scores`` of shape
    ``(n_b, n_a, reps)``."""

    ua: np.ndarray
    ub: np.ndarray
    min_score: np.ndarray
    fail_rate: np.ndarray
    scores: np.ndarray


def centres(n: int) -> np.ndarray:
    """The centres of ``n`` equal slices of [0, 1)."""
    return (np.arange(n) + 0.5) / n


def map_points(d: int, a: int, b: int, ua: np.ndarray, ub: np.ndarray, reps: int, seed: int = 0) -> np.ndarray:
    """The points of the map, shape ``(n_b * n_a * reps, d)``, row ``(j * n_a + i) * reps + r``."""
    rng = np.random.default_rng(seed)
    rest = rng.random((reps, d))
    n_a, n_b = len(ua), len(ub)
    P = np.tile(rest, (n_b * n_a, 1))
    P[:, a] = np.repeat(np.tile(ua, n_b), reps)
    P[:, b] = np.repeat(np.repeat(ub, n_a), reps)
    return P


def failure_map(
    objective: Objective,
    d: int,
    a: int,
    b: int,
    n_a: int = 8,
    n_b: int = 8,
    reps: int = 4,
    seed: int = 0,
    ua: np.ndarray | None = None,
    ub: np.ndarray | None = None,
) -> FailureMap:
    """Evaluates the grid (one batch) and reduces it per cell (``ua``, ``ub``: the cells' points)."""
    if a == b or not (0 <= a < d and 0 <= b < d):
        raise ValueError("two different coordinates expected")
    ua = centres(n_a) if ua is None else np.asarray(ua, dtype=float)
    ub = centres(n_b) if ub is None else np.asarray(ub, dtype=float)
    n_a, n_b = len(ua), len(ub)
    P = map_points(d, a, b, ua, ub, reps, seed)
    got = list(objective(P))
    S = np.array([math.nan if s is None else float(s) for s in got]).reshape(n_b, n_a, reps)
    finite = np.where(np.isnan(S), np.inf, S)
    valid = ~np.isnan(S)
    n_valid = valid.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n_valid > 0, ((S < 0.0) & valid).sum(axis=2) / np.maximum(n_valid, 1), np.nan)
    least = np.where(n_valid > 0, finite.min(axis=2), np.nan)
    return FailureMap(ua, ub, least, rate, S)
