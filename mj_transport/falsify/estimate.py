r"""Rare-event estimation: a cross-entropy proposal toward failure, then importance sampling.

The failure probability under the campaign's own distribution is
:math:`p = P_p[S(u) < 0]`, with ``p`` the density 1 on the unit cube. Multilevel cross-entropy
(Rubinstein and Kroese, 2004; O'Kelly et al., 2018) fits a proposal ``q`` toward it:

1. draw ``n_level`` points from :math:`q_t` (:math:`q_0 = p`) and score them;
2. the level :math:`\gamma_t = \max(S_{(\lceil \rho n \rceil)}, 0)` (the rho-quantile, never below
   failure); fit :math:`q_{t+1}` to the points with :math:`S \le \gamma_t`, weighted by their
   likelihood ratios :math:`W = p/q_t`;
3. stop once :math:`\gamma_t = 0` or after ``max_levels``; when failure was reached, the
   final :math:`q_T` is the fit to every failure seen, each weighted by its own stage's
   likelihood ratio, widened by ``widen`` (standard deviations times ``widen``): a fit to few
   elites is too narrow, and a too narrow proposal misses part of the failure set, which
   shows as an estimate low with an interval too short.

The final stage draws ``n_final`` points from the defensive mixture
:math:`q = (1 - \epsilon)\,q_T + \epsilon\,p` (Hesterberg, 1995), so :math:`W = 1/q \le 1/\epsilon`,
and estimates, with :math:`f = 1[S < 0]` and :math:`v = 1[\text{valid}]` (invalid points are
part of ``q``'s draws but not of the campaign's distribution, which redraws them),

.. math::

    \hat p = \frac{\sum_i W_i f_i}{\sum_i W_i v_i}, \qquad
    \widehat{\mathrm{Var}}\,\hat p = \frac{1}{n}\,
        \frac{\overline{(W f - \hat p\,W v)^2}}{\overline{W v}^2}

(the ratio estimator and its delta-method variance; with every point valid the denominator
estimates 1). The 95 % interval is :math:`\hat p \pm 1.96\,\mathrm{sd}`, cut at 0. The effective
sample size is Kish's :math:`(\sum W)^2/\sum W^2`; the effective failures
:math:`(\sum W f)^2/\sum (W f)^2` say how many independent hits the estimate rests on.

Plain Monte Carlo at the same cost (every level's and the final stage's evaluations) gives
``k`` failures in ``n`` runs, Wilson's interval, and, when ``k = 0``, only the bound
:math:`1 - 0.05^{1/n}`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from mj_transport.campaign.stats import Z95, wilson, zero_failure_bound
from mj_transport.errors import ScenarioError
from mj_transport.falsify.proposal import ProductProposal
from mj_transport.falsify.search import INVALID_SPACE, Objective
from mj_transport.falsify.space import Space

__all__ = ["Z95", "ISEstimate", "MCEstimate", "estimate_failure", "monte_carlo", "wilson", "zero_failure_bound"]


@dataclass
class ISEstimate:
    """The importance-sampling estimate.

    Attributes:
        p: the failure probability estimate.
        lo, hi: its 95 % interval.
        std: its standard error.
        n: final-stage draws (valid or not).
        failures: final-stage failures.
        ess: Kish's effective sample size of the final stage.
        ess_failures: the effective number of failures.
        levels: the levels gamma_t of the cross-entropy stages.
        cost: evaluations spent, every stage included.
        invalid: invalid draws, every stage included (they cost nothing).
        reached: whether the last level reached failure (gamma = 0).
    """

    p: float
    lo: float
    hi: float
    std: float
    n: int
    failures: int
    ess: float
    ess_failures: float
    levels: list[float] = field(default_factory=list)
    cost: int = 0
    invalid: int = 0
    reached: bool = False

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return asdict(self)


@dataclass
class MCEstimate:
    """Plain Monte Carlo: ``failures`` of ``n``, Wilson's interval, the zero-failure bound when none."""

    p: float
    lo: float
    hi: float
    n: int
    failures: int
    zero_failure_bound: float | None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return asdict(self)


def _scores(objective: Objective, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scores (inf where invalid or unscored) and the validity mask."""
    got = list(objective(U))
    valid = np.array([s is not None for s in got], dtype=bool)
    S = np.array([math.inf if s is None or math.isnan(s) else float(s) for s in got])
    return S, valid


def estimate_failure(
    space: Space,
    objective: Objective,
    *,
    seed: int = 0,
    n_level: int = 100,
    rho: float = 0.1,
    max_levels: int = 10,
    n_final: int = 300,
    defensive: float = 0.1,
    smoothing: float = 0.5,
    widen: float = 1.5,
    refit: bool = True,
) -> ISEstimate:
    """Cross-entropy toward failure, then importance sampling (see the module docstring)."""
    if not 0 < rho < 1 or not 0 < defensive <= 1 or n_level < 2 or n_final < 2:
        raise ValueError("0 < rho < 1, 0 < defensive <= 1, n_level >= 2 and n_final >= 2 expected")
    rng = np.random.default_rng(seed)
    nominal = ProductProposal.nominal(space)
    q = nominal
    levels: list[float] = []
    cost = invalid = 0
    reached = False
    fails_u: list[np.ndarray] = []
    fails_w: list[np.ndarray] = []
    for _ in range(max_levels):
        U = q.sample(rng, n_level)
        S, valid = _scores(objective, U)
        cost += int(valid.sum())
        invalid += int((~valid).sum())
        ok = valid & np.isfinite(S)
        if not ok.any():
            continue
        gamma = max(float(np.quantile(S[ok], rho, method="inverted_cdf")), 0.0)
        levels.append(gamma)
        elite = ok & (gamma >= S)
        W = np.exp(-q.log_density(U[elite]))
        hit = S[elite] < 0.0
        fails_u.append(U[elite][hit])
        fails_w.append(W[hit])
        q = q.fit(U[elite], W, smoothing)
        if gamma <= 0.0:
            reached = True
            break
    if reached and refit:
        # Every failure seen so far, each weighted by its own stage's likelihood ratio, widened.
        q = nominal.fit(np.concatenate(fails_u), np.concatenate(fails_w), 1.0).widen(widen)
    # Final stage: the defensive mixture (1 - eps) q + eps p.
    from_q = rng.random(n_final) >= defensive
    U = np.where(from_q[:, None], q.sample(rng, n_final), nominal.sample(rng, n_final))
    S, valid = _scores(objective, U)
    cost += int(valid.sum())
    invalid += int((~valid).sum())
    W = 1.0 / ((1.0 - defensive) * np.exp(q.log_density(U)) + defensive)
    f = (valid & (S < 0.0)).astype(float)
    v = valid.astype(float)
    den = float(np.mean(W * v))
    p = float(np.sum(W * f) / np.sum(W * v)) if den > 0 else 0.0
    std = float(np.sqrt(np.mean((W * f - p * W * v) ** 2) / n_final) / den) if den > 0 else math.inf
    ess = float(np.sum(W) ** 2 / np.sum(W**2))
    wf = W * f
    ess_f = float(np.sum(wf) ** 2 / np.sum(wf**2)) if wf.any() else 0.0
    lo, hi = max(0.0, p - Z95 * std), p + Z95 * std
    if not f.any():
        # No failure seen: the weighted variance is 0 and says nothing. The defensive share bounds
        # every weight, W <= 1 / defensive, so p = E_mix[W f] <= P_mix(fail) / defensive, and the
        # zero-failure bound of P_mix over the valid draws gives a sound 95 % upper bound.
        lo, hi = 0.0, min(1.0, zero_failure_bound(int(v.sum())) / defensive)
    return ISEstimate(
        p=p,
        lo=lo,
        hi=hi,
        std=std,
        n=n_final,
        failures=int(f.sum()),
        ess=ess,
        ess_failures=ess_f,
        levels=levels,
        cost=cost,
        invalid=invalid,
        reached=reached,
    )


def monte_carlo(space: Space, objective: Objective, n: int, seed: int = 0, batch: int = 1000) -> MCEstimate:
    """Plain Monte Carlo with ``n`` valid evaluations (invalid draws redrawn, as a campaign does)."""
    rng = np.random.default_rng(seed)
    fails = done = 0
    tries = 0
    while done < n:
        U = rng.random((min(batch, n - done), space.d))
        S, valid = _scores(objective, U)
        done += int(valid.sum())
        fails += int(np.sum(valid & (S < 0.0)))
        tries += len(U)
        if tries > 20 * n + batch:
            raise ScenarioError("[sample]", f"{tries - done} invalid draws for {done} valid ones", INVALID_SPACE)
    return mc_from_counts(fails, n)


def mc_from_counts(k: int, n: int) -> MCEstimate:
    """The Monte Carlo estimate of ``k`` failures in ``n`` runs."""
    lo, hi = wilson(k, n)
    bound = zero_failure_bound(n) if k == 0 else None
    if k == 0:
        lo, hi = 0.0, zero_failure_bound(n)
    return MCEstimate(k / n if n else 0.0, lo, hi, n, k, bound)
