"""Falsification: search the campaign's space toward failure and estimate how rare failure is.

The pieces are pure (numpy, scipy, optionally Optuna) and work on the unit cube a campaign
draws from (:mod:`.space`): search methods (:mod:`.methods`) driven by :func:`run_search`, the
cross-entropy importance-sampling estimate (:mod:`.estimate`), shrinking (:mod:`.shrink`) and
the two-key map (:mod:`.boundary`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mj_transport._lazy import lazy_exports

# Bound now: the function ``shrink`` has its module's name, which importing the module would rebind
# (stdlib only, so it costs nothing).
from mj_transport.falsify.shrink import Move, ShrinkResult, shrink

if TYPE_CHECKING:
    from mj_transport.falsify.boundary import FailureMap, failure_map
    from mj_transport.falsify.choices import METHODS
    from mj_transport.falsify.estimate import ISEstimate, MCEstimate, estimate_failure, monte_carlo
    from mj_transport.falsify.methods import CrossEntropySearch, OptunaSearch, RandomSearch, make_method
    from mj_transport.falsify.proposal import ProductProposal
    from mj_transport.falsify.search import SearchTrace, run_search
    from mj_transport.falsify.space import Dim, Space

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "FailureMap": "boundary",
        "failure_map": "boundary",
        "ISEstimate": "estimate",
        "MCEstimate": "estimate",
        "estimate_failure": "estimate",
        "monte_carlo": "estimate",
        "METHODS": "choices",
        "CrossEntropySearch": "methods",
        "OptunaSearch": "methods",
        "RandomSearch": "methods",
        "make_method": "methods",
        "ProductProposal": "proposal",
        "SearchTrace": "search",
        "run_search": "search",
        "Dim": "space",
        "Space": "space",
    },
    globals(),
)

__all__ = [
    "METHODS",
    "CrossEntropySearch",
    "Dim",
    "FailureMap",
    "ISEstimate",
    "MCEstimate",
    "Move",
    "OptunaSearch",
    "ProductProposal",
    "RandomSearch",
    "SearchTrace",
    "ShrinkResult",
    "Space",
    "estimate_failure",
    "failure_map",
    "make_method",
    "monte_carlo",
    "run_search",
    "shrink",
]
