"""The failure boundary over two coordinates: a grid over them, the rest drawn.

Cell (i, j) sets coordinate ``a`` to the centre of its i-th of ``n_a`` slices of [0, 1) and
``b`` to the j-th of ``n_b``; the other coordinates take ``reps`` draws shared by every cell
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


def map_points(d: int, a: int, b: int, n_a: int, n_b: int, reps: int, seed: int = 0) -> np.ndarray:
    """The points of the map, shape ``(n_b * n_a * reps, d)``, row ``(j * n_a + i) * reps + r``."""
    rng = np.random.default_rng(seed)
    rest = rng.random((reps, d))
    ua = (np.arange(n_a) + 0.5) / n_a
    ub = (np.arange(n_b) + 0.5) / n_b
    P = np.tile(rest, (n_b * n_a, 1))
    P[:, a] = np.repeat(np.tile(ua, n_b), reps)
    P[:, b] = np.repeat(np.repeat(ub, n_a), reps)
    return P


def failure_map(
    objective: Objective, d: int, a: int, b: int, n_a: int = 8, n_b: int = 8, reps: int = 4, seed: int = 0
) -> FailureMap:
    """Evaluates the grid (one batch) and reduces it per cell."""
    if a == b or not (0 <= a < d and 0 <= b < d):
        raise ValueError("two different coordinates expected")
    P = map_points(d, a, b, n_a, n_b, reps, seed)
    got = list(objective(P))
    S = np.array([math.nan if s is None else float(s) for s in got]).reshape(n_b, n_a, reps)
    finite = np.where(np.isnan(S), np.inf, S)
    valid = ~np.isnan(S)
    n_valid = valid.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(n_valid > 0, ((S < 0.0) & valid).sum(axis=2) / np.maximum(n_valid, 1), np.nan)
    least = np.where(n_valid > 0, finite.min(axis=2), np.nan)
    return FailureMap((np.arange(n_a) + 0.5) / n_a, (np.arange(n_b) + 0.5) / n_b, least, rate, S)
