"""Shrinking a failure toward a minimal reproducer.

A *move* takes the failing point part of the way toward something simpler: ``apply(point, t)``
with ``t = 0`` the point itself and ``t = 1`` the full simplification (a sampled value pulled to
its nominal value, an obstacle dropped). Moves are tried in order; each is taken in full when
the run still fails, otherwise (unless it is all or nothing) by bisection on ``t``: the largest
``t`` found, to ``2^-steps``, for which the run still fails. Every kept point fails: the result
is never a run that passes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

__all__ = ["Move", "ShrinkResult", "shrink"]

P = TypeVar("P")


@dataclass(frozen=True)
class Move(Generic[P]):
    """One simplification.

    Attributes:
        name: what it does (for the report), e.g. ``pull plant.gust.intensity``.
        apply: ``(point, t) -> point``, t in [0, 1].
        binary: only ``t = 1`` makes sense (dropping an obstacle).
    """

    name: str
    apply: Callable[[P, float], P]
    binary: bool = False


@dataclass
class ShrinkResult(Generic[P]):
    """The shrunk point, what was taken (``(name, t)``), and the evaluations spent."""

    point: P
    taken: list[tuple[str, float]] = field(default_factory=list)
    evaluations: int = 0


def shrink(point: P, moves: Sequence[Move[P]], fails: Callable[[P], bool], steps: int = 4) -> ShrinkResult[P]:
    """Takes each move as far as the run keeps failing.

    Args:
        point: a failing point.
        moves: the simplifications, in the order to try them.
        fails: runs a point; True when it fails.
        steps: bisection steps per move.
    """
    result: ShrinkResult[P] = ShrinkResult(point)

    def check(p: P) -> bool:
        result.evaluations += 1
        return fails(p)

    for move in moves:
        full = move.apply(result.point, 1.0)
        if check(full):
            result.point = full
            result.taken.append((move.name, 1.0))
            continue
        if move.binary:
            continue
        lo, hi = 0.0, 1.0
        best = None
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            p = move.apply(result.point, mid)
            if check(p):
                lo, best = mid, p
            else:
                hi = mid
        if best is not None:
            result.point = best
            result.taken.append((move.name, lo))
    return result
