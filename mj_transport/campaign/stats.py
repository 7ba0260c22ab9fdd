r"""Campaign statistics: rates with intervals, the zero-failure bound, percentiles, paired tables.

* Wilson's score interval for k successes in n trials at :math:`z = 1.96` (95 %):

  .. math::

      \frac{\hat p + z^2/2n \pm z\sqrt{\hat p(1-\hat p)/n + z^2/4n^2}}{1 + z^2/n}

* With zero events in n runs the one-sided 95 % upper bound is :math:`1 - 0.05^{1/n}`
  (about :math:`3/n`): a rate is never reported as a bare 0 %.
* Paired cells (run i of every cell shares its draw and seeds): the 2x2 table of (fails in A,
  fails in B), and McNemar's exact two-sided p-value on the discordant pairs,
  :math:`\min(1, 2\,P[X \le \min(b, c)])` with :math:`X \sim \mathrm{Bin}(b + c, 1/2)`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mj_transport.campaign.choices import ATTRIBUTIONS, FAILURES, OUTCOMES, UNSAFE

__all__ = [
    "PERCENTILES",
    "max_halfwidth",
    "mcnemar_exact",
    "neighbour_pairs",
    "paired_table",
    "percentiles",
    "rate",
    "summarize",
    "wilson",
    "zero_failure_bound",
]

Z95 = 1.959963984540054
PERCENTILES = (0, 5, 25, 50, 75, 95, 100)


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval for ``k`` of ``n`` (``(0, 1)`` when n = 0)."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def zero_failure_bound(n: int, confidence: float = 0.95) -> float:
    """Upper bound on a rate never seen in ``n`` runs: ``1 - (1 - confidence)^(1/n)``."""
    return 1.0 if n <= 0 else 1.0 - (1.0 - confidence) ** (1.0 / n)


def rate(k: int, n: int) -> dict[str, Any]:
    """``count, n, rate, lo, hi`` (95 %); with k = 0, ``hi`` is the zero-failure bound."""
    lo, hi = wilson(k, n)
    if k == 0:
        lo, hi = 0.0, zero_failure_bound(n)
    return {"count": k, "n": n, "rate": k / n if n else 0.0, "lo": lo, "hi": hi}


def halfwidth(r: Mapping[str, Any]) -> float:
    """The larger distance from the rate to its interval's ends."""
    return float(max(r["rate"] - r["lo"], r["hi"] - r["rate"]))


def percentiles(values: Sequence[float | None]) -> dict[str, float] | None:
    """``p0 ... p100`` of the values that are not None, or None when there is none."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return None
    return {f"p{q}": float(np.percentile(v, q)) for q in PERCENTILES} | {"n": int(v.size)}


def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value of ``b`` and ``c`` discordant pairs."""
    m = b + c
    if m == 0:
        return 1.0
    tail = sum(math.comb(m, i) for i in range(min(b, c) + 1)) / 2.0**m
    return min(1.0, 2.0 * tail)


def paired_table(
    a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], fails: Sequence[str] = FAILURES
) -> dict[str, Any]:
    """The paired 2x2 table of two cells' records by run number; a run fails when its outcome is in ``fails``."""
    ra = {r["run"]: r["outcome"] in fails for r in a}
    rb = {r["run"]: r["outcome"] in fails for r in b}
    runs = sorted(set(ra) & set(rb))
    both_ok = sum(1 for i in runs if not ra[i] and not rb[i])
    only_a = sum(1 for i in runs if ra[i] and not rb[i])
    only_b = sum(1 for i in runs if not ra[i] and rb[i])
    both = sum(1 for i in runs if ra[i] and rb[i])
    return {
        "n": len(runs),
        "both_ok": both_ok,
        "only_a_fails": only_a,
        "only_b_fails": only_b,
        "both_fail": both,
        "mcnemar_p": mcnemar_exact(only_a, only_b),
    }


def _group(records: Sequence[Mapping[str, Any]], fails: Sequence[str]) -> dict[str, Any]:
    n = len(records)
    counts = {o: sum(1 for r in records if r["outcome"] == o) for o in OUTCOMES}
    failures = sum(counts[o] for o in fails)
    unsafe = [r for r in records if r["outcome"] in UNSAFE]
    return {
        "n": n,
        "outcomes": {o: rate(counts[o], n) for o in OUTCOMES},
        "failure": rate(failures, n),
        "unsafe": rate(len(unsafe), n),
        # a draw is shared by the cells of its run: its redraws count once
        "invalid_draws": int(sum({r.get("run", i): r.get("redraws", 0) for i, r in enumerate(records)}.values())),
        "min_clearance": percentiles([r.get("min_clearance") for r in records]),
        "min_h": percentiles([r.get("min_h") for r in records]),
        "arrival_time": percentiles([r.get("arrival_time") for r in records]),
        "final_goal_error": percentiles([r.get("final_goal_error") for r in records]),
        "attribution": {a: sum(1 for r in unsafe if r.get("attribution") == a) for a in ATTRIBUTIONS},
        "sim_time_s": float(sum(r.get("sim_time_s", 0.0) for r in records)),
        "wall_time_s": float(sum(r.get("wall_time_s", 0.0) for r in records)),
    }


def summarize(
    records: Sequence[Mapping[str, Any]], cells: Sequence[Mapping[str, Any]], fails: Sequence[str] = FAILURES
) -> dict[str, Any]:
    """Overall and per-cell statistics, and the paired table of every pair of cells.

    Args:
        records: finished records (any order).
        cells: the grid cells (values by key), in cell order.
        fails: the outcomes counted as failures (the campaign's ``failures`` key).
    """
    by_cell: list[list[Mapping[str, Any]]] = [[] for _ in cells]
    for r in records:
        by_cell[r["cell"]].append(r)
    out: dict[str, Any] = {"failures": list(fails), "overall": _group(records, fails), "cells": []}
    for c, (cell, recs) in enumerate(zip(cells, by_cell, strict=True)):
        out["cells"].append({"cell": c, "values": dict(cell), **_group(recs, fails)})
    out["pairs"] = [
        {
            "a": i,
            "b": j,
            "key": key,
            **paired_table(by_cell[i], by_cell[j], fails),
            "unsafe": paired_table(by_cell[i], by_cell[j], UNSAFE),
        }
        for i, j, key in neighbour_pairs(cells)
    ]
    return out


def neighbour_pairs(cells: Sequence[Mapping[str, Any]]) -> list[tuple[int, int, str]]:
    """Pairs of cells that differ in one grid key only, at neighbouring values of it: ``(a, b, key)``."""
    keys = list(cells[0]) if cells else []
    values: dict[str, list[Any]] = {k: [] for k in keys}
    for c in cells:
        for k in keys:
            if c[k] not in values[k]:
                values[k].append(c[k])
    out = []
    for i, a in enumerate(cells):
        for j in range(i + 1, len(cells)):
            b = cells[j]
            diff = [k for k in keys if a[k] != b[k]]
            if len(diff) == 1:
                k = diff[0]
                if abs(values[k].index(a[k]) - values[k].index(b[k])) == 1:
                    out.append((i, j, k))
    return out


def max_halfwidth(summary: Mapping[str, Any]) -> float:
    """The widest reported interval's halfwidth: every outcome rate and the failure rate, per cell."""
    groups = summary["cells"] if len(summary["cells"]) > 1 else [summary["overall"]]
    widths = [halfwidth(g["failure"]) for g in groups]
    widths += [halfwidth(r) for g in groups for r in g["outcomes"].values()]
    return max(widths, default=1.0)
