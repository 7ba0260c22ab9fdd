"""The search loop: ask a batch, evaluate it (in parallel, by the caller's objective), tell.

An *objective* maps a batch of points of the cube, shape ``(n, d)``, to one score per point:
a float (lower is less robust; negative is a failure), ``inf`` for a run that gave no score
(it raised or timed out), or None for a point that is not a valid scenario (it costs nothing
and the method is asked again). Batches are told in the order they were asked, whatever order
the runs finished in, so the same seed gives the same search.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from mj_transport.errors import ScenarioError
from mj_transport.falsify.methods import SearchMethod

INVALID_SPACE = (
    "the space is mostly invalid: narrow the distributions to values the scenario accepts "
    "(a drag inside S, a start and goal clear of the obstacles, a delay of whole control steps)"
)

__all__ = ["Objective", "SearchTrace", "run_search"]

Objective = Callable[[np.ndarray], Sequence[float | None]]
MAX_INVALID_FACTOR = 20  # invalid points allowed per evaluation before the search gives up


@dataclass
class SearchTrace:
    """What a search evaluated, in evaluation order (invalid points left out).

    Attributes:
        points: shape ``(n, d)``.
        scores: shape ``(n,)``.
        invalid: points that gave no valid scenario.
    """

    points: np.ndarray
    scores: np.ndarray
    invalid: int = 0
    batches: list[int] = field(default_factory=list)

    @property
    def best_so_far(self) -> np.ndarray:
        """The least score after each evaluation."""
        return np.minimum.accumulate(self.scores) if len(self.scores) else self.scores

    @property
    def first_failure(self) -> int | None:
        """Evaluations up to and including the first failure (score < 0), or None."""
        hits = np.flatnonzero(self.scores < 0.0)
        return int(hits[0]) + 1 if hits.size else None

    @property
    def failures(self) -> int:
        """Evaluations with a negative score."""
        return int(np.sum(self.scores < 0.0))

    def worst(self, k: int) -> list[int]:
        """Indices of the ``k`` least scores (ties: earliest first)."""
        return [int(i) for i in np.argsort(self.scores, kind="stable")[:k]]


def run_search(
    method: SearchMethod, objective: Objective, budget: int, batch: int, d: int, until_failure: bool = False
) -> SearchTrace:
    """Spends ``budget`` evaluations, ``batch`` at a time (or stops after the batch with the first
    failure when ``until_failure``).

    Raises:
        ScenarioError: the method keeps proposing invalid points (more than
            :data:`MAX_INVALID_FACTOR` per evaluation of the budget): the spec's space is mostly
            invalid, a problem of the spec.
    """
    if budget < 1 or batch < 1:
        raise ValueError("budget and batch must be positive")
    points: list[np.ndarray] = []
    scores: list[float] = []
    invalid = 0
    batches: list[int] = []
    while len(scores) < budget:
        U = method.ask(min(batch, budget - len(scores)))
        got = list(objective(U))
        method.tell(got)
        valid = [(u, s) for u, s in zip(U, got, strict=True) if s is not None]
        invalid += len(got) - len(valid)
        if invalid > MAX_INVALID_FACTOR * budget:
            raise ScenarioError("[sample]", f"{invalid} invalid points for {len(scores)} evaluations", INVALID_SPACE)
        points += [u for u, _ in valid]
        scores += [float(s) for _, s in valid]
        batches.append(len(valid))
        if until_failure and any(s < 0.0 for _, s in valid):
            break
    P = np.asarray(points).reshape(len(points), d)
    return SearchTrace(P, np.asarray(scores, dtype=float), invalid, batches)
