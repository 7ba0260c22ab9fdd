"""Search methods over the unit cube: ask for points, tell their scores (lower = less robust).

* :class:`RandomSearch`: independent uniform points (plain Monte Carlo, the baseline);
* :class:`CrossEntropySearch`: the cross-entropy method over the spec's own families
  (:class:`~mj_transport.falsify.proposal.ProductProposal`): each generation of ``population``
  points is drawn from the proposal, the ``elite`` fraction of least score is fitted, smoothed;
* :class:`OptunaSearch`: Optuna's CMA-ES (``cmaes``) or TPE (``tpe``) sampler through its
  ask-and-tell interface, one trial per point.

Every method takes a seed and, told the same scores in the same order, asks the same points.
A score of None marks a point that gave no valid scenario (it costs no evaluation; the method
may ask again).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from scipy import special

from mj_transport.falsify.choices import METHODS
from mj_transport.falsify.proposal import ProductProposal
from mj_transport.falsify.space import Space

__all__ = ["CrossEntropySearch", "OptunaSearch", "RandomSearch", "SearchMethod", "make_method"]

CHOICE_FLOOR = 0.05  # no category of a choice falls below this in a cross-entropy search
Z_RANGE = 6.0  # a normal key is searched within this many standard deviations


class SearchMethod(Protocol):
    """Proposes points of the cube from the scores so far."""

    def ask(self, n: int) -> np.ndarray:
        """``n`` points, shape ``(n, d)``."""
        ...

    def tell(self, scores: Sequence[float | None]) -> None:
        """The scores of the points of the last :meth:`ask`, in its order (None: invalid)."""
        ...


class RandomSearch:
    """Independent uniform points.

    Args:
        space: the cube.
        seed: the generator's seed.
    """

    def __init__(self, space: Space, seed: int = 0) -> None:
        self.space = space
        self.rng = np.random.default_rng(seed)

    def ask(self, n: int) -> np.ndarray:
        """``n`` uniform points."""
        return self.rng.random((n, self.space.d))

    def tell(self, scores: Sequence[float | None]) -> None:
        """Random search learns nothing."""


class CrossEntropySearch:
    """The cross-entropy method for minimising the score.

    Args:
        space: the cube.
        seed: the generator's seed.
        population: points per generation (the fit waits for this many valid scores).
        elite: the fraction of a generation, by least score, that the proposal is fitted to.
        smoothing: alpha of :meth:`ProductProposal.fit`.
        widen: the first generation's spread over the spec's own (see
            :meth:`ProductProposal.widen`): a search, unlike an estimate, need not start at the
            nominal, and a normal key's tail is where failures hide.
    """

    def __init__(
        self,
        space: Space,
        seed: int = 0,
        population: int = 12,
        elite: float = 0.25,
        smoothing: float = 0.9,
        widen: float = 2.0,
    ) -> None:
        if population < 2 or not 0 < elite <= 1 or not 0 < smoothing <= 1:
            raise ValueError("population >= 2, 0 < elite <= 1 and 0 < smoothing <= 1 expected")
        self.space = space
        self.rng = np.random.default_rng(seed)
        self.population = population
        self.elite = elite
        self.smoothing = smoothing
        self.proposal = ProductProposal.nominal(space).widen(widen)
        self.generations = 0
        self._asked: np.ndarray = np.empty((0, space.d))
        self._points: list[np.ndarray] = []
        self._scores: list[float] = []

    def ask(self, n: int) -> np.ndarray:
        """``n`` points from the current proposal."""
        self._asked = self.proposal.sample(self.rng, n)
        return self._asked

    def tell(self, scores: Sequence[float | None]) -> None:
        """Collects the generation; fits the proposal to its elite once it is full."""
        for u, s in zip(self._asked, scores, strict=True):
            if s is not None and not math.isnan(s):
                self._points.append(u)
                self._scores.append(s)
        if len(self._scores) >= self.population:
            order = np.argsort(np.asarray(self._scores), kind="stable")
            n_elite = max(2, math.ceil(self.elite * len(order)))
            elite_u = np.asarray(self._points)[order[:n_elite]]
            self.proposal = self.proposal.fit(elite_u, None, self.smoothing, p_min=CHOICE_FLOOR)
            self.generations += 1
            self._points, self._scores = [], []


class OptunaSearch:
    r"""Optuna's CMA-ES or TPE sampler, ask and tell.

    Coordinates are floats on [0, 1), but a ``normal`` coordinate is searched as
    :math:`z = \Phi^{-1}(u)` in [-Z_RANGE, Z_RANGE] (its key's own scale, where its tail is
    room to move rather than the last thousandth of the cube); with TPE a ``choice`` coordinate
    is a categorical (the centre of its cell is the point). The study minimises the score; an invalid point is a
    failed trial.

    Args:
        space: the cube.
        sampler: ``"cmaes"`` or ``"tpe"``.
        seed: the sampler's seed.
        batch: points asked at once (TPE's constant liar keeps a batch apart; CMA-ES's
            population is at least this).
    """

    def __init__(self, space: Space, sampler: str = "cmaes", seed: int = 0, batch: int = 1) -> None:
        try:
            import optuna
        except ImportError as exc:  # optional extra
            from mj_transport.errors import ScenarioError

            raise ScenarioError(
                "--method", sampler, "Optuna is not installed: pip install 'mj-transport[falsify]'"
            ) from exc
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.space = space
        self.kind = sampler
        self._optuna = optuna
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            s: Any
            if sampler == "cmaes":
                popsize = max(batch, 4 + int(3 * math.log(max(space.d, 1))))
                s = optuna.samplers.CmaEsSampler(
                    seed=seed, popsize=popsize, n_startup_trials=0, warn_independent_sampling=False
                )
            elif sampler == "tpe":
                s = optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True, n_startup_trials=10)
            else:
                raise ValueError(f"sampler {sampler!r}, expected cmaes or tpe")
            self.study = optuna.create_study(direction="minimize", sampler=s)
        self._trials: list[Any] = []

    def ask(self, n: int) -> np.ndarray:
        """``n`` trials' points."""
        out = np.empty((n, self.space.d))
        self._trials = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", self._optuna.exceptions.ExperimentalWarning)
            for r in range(n):
                trial = self.study.ask()
                for i, dim in enumerate(self.space.dims):
                    if dim.kind == "normal":
                        out[r, i] = special.ndtr(trial.suggest_float(f"x{i}", -Z_RANGE, Z_RANGE))
                    elif dim.kind == "choice" and self.kind == "tpe":
                        k = trial.suggest_categorical(f"x{i}", list(range(dim.n)))
                        out[r, i] = (int(k) + 0.5) / dim.n
                    else:
                        out[r, i] = trial.suggest_float(f"x{i}", 0.0, 1.0)
                self._trials.append(trial)
        return np.clip(out, 0.0, np.nextafter(1.0, 0.0))

    def tell(self, scores: Sequence[float | None]) -> None:
        """Completes the last batch's trials (failed where the point was invalid)."""
        state = self._optuna.trial.TrialState
        for trial, s in zip(self._trials, scores, strict=True):
            if s is None or math.isnan(s):
                self.study.tell(trial, state=state.FAIL)
            else:
                # CMA-ES needs finite values: a run without a score ranks behind every scored one.
                self.study.tell(trial, float(s) if math.isfinite(s) else math.copysign(1e6, s))
        self._trials = []


def make_method(name: str, space: Space, seed: int = 0, batch: int = 1) -> SearchMethod:
    """The method called ``name`` (one of :data:`METHODS`)."""
    if name == "random":
        return RandomSearch(space, seed)
    if name == "cem":
        return CrossEntropySearch(space, seed, population=max(12, batch))
    if name in ("cmaes", "tpe"):
        return OptunaSearch(space, name, seed, batch)
    from mj_transport.errors import ScenarioError

    raise ScenarioError("--method", name, f"expected one of {', '.join(METHODS)}")
