r"""The distributions of a campaign's ``[sample]`` table and its random obstacle field.

Every distribution is a map from the unit cube: ``value = ppf(u)`` with ``u`` uniform in
:math:`[0, 1)^d` (the inverse of its cumulative distribution, per component). Sampling draws
``u`` from a generator; a search (cross-entropy, CMA-ES, TPE) can propose ``u`` itself, and the
nominal density of every draw is then 1 on the cube, which is what importance weights need.

* ``uniform = [lo, hi]``: :math:`x = lo + u\,(hi - lo)`;
* ``loguniform = [lo, hi]`` (``0 < lo < hi``): :math:`x = lo\,(hi/lo)^u`;
* ``normal = [mean, std]``: :math:`x = mean + std\,\Phi^{-1}(u)`;
* ``choice = [a, b, ...]``: the value at index :math:`\lfloor u\,n \rfloor` (one dimension).

Scalar bounds apply per component of a vector key (its size is the base scenario's, or
``size = n``); vector bounds (two lists) give each component its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

import numpy as np

from mj_transport.errors import ScenarioError

__all__ = [
    "KINDS",
    "LINE_KEY",
    "Distribution",
    "ObstacleField",
    "on_line",
    "parse_distribution",
    "parse_obstacle_field",
    "place_on_line",
]

KINDS = ("uniform", "loguniform", "normal", "choice")
LINE_KEY = "line_fraction"  # a sphere given by its fraction of the run's start-goal line
_U_EPS = 1e-12  # keeps the normal's inverse CDF finite at u = 0


def _num(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        raise ScenarioError(name, value, "expected a finite number")
    return float(value)


@dataclass(frozen=True)
class Distribution:
    """One sampled key.

    Attributes:
        key: the dotted scenario key it sets.
        kind: one of :data:`KINDS`.
        a: first parameters (lo or mean), one per component; for ``choice``, unused.
        b: second parameters (hi or std), one per component; for ``choice``, unused.
        choices: the values of a ``choice``.
        size: number of components, or None for a scalar.
    """

    key: str
    kind: str
    a: tuple[float, ...] = ()
    b: tuple[float, ...] = ()
    choices: tuple[Any, ...] = ()
    size: int | None = None

    @property
    def dim(self) -> int:
        """Dimensions of its unit cube."""
        return 1 if self.kind == "choice" or self.size is None else self.size

    def ppf(self, u: Sequence[float]) -> Any:
        """The value at the point ``u`` of the unit cube (shape ``(dim,)``): a float, a list, or a choice."""
        if len(u) != self.dim:
            raise ValueError(f"{self.key}: expected {self.dim} coordinates, got {len(u)}")
        if self.kind == "choice":
            n = len(self.choices)
            return self.choices[min(int(float(u[0]) * n), n - 1)]
        out = []
        for i, ui in enumerate(u):
            a, b = self.a[i], self.b[i]
            ui = float(ui)
            if self.kind == "uniform":
                out.append(a + ui * (b - a))
            elif self.kind == "loguniform":
                out.append(a * (b / a) ** ui)
            else:  # normal
                out.append(a + b * NormalDist().inv_cdf(min(max(ui, _U_EPS), 1.0 - _U_EPS)))
        return out[0] if self.size is None else out

    def sample(self, rng: np.random.Generator) -> tuple[list[float], Any]:
        """Draws ``(u, value)``."""
        u = [float(v) for v in rng.random(self.dim)]
        return u, self.ppf(u)


def _bounds(value: Any, name: str, size: int | None) -> tuple[tuple[float, ...], tuple[float, ...], int | None]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(name, value, "expected two parameters [a, b] (numbers, or two lists of numbers)")
    lo, hi = value
    if isinstance(lo, list) or isinstance(hi, list):
        if not (isinstance(lo, list) and isinstance(hi, list) and len(lo) == len(hi) and lo):
            raise ScenarioError(name, value, "expected two lists of the same length")
        if size is not None and len(lo) != size:
            raise ScenarioError(name, value, f"expected lists of {size} numbers (the key's size)")
        a = tuple(_num(v, f"{name}[0][{i}]") for i, v in enumerate(lo))
        b = tuple(_num(v, f"{name}[1][{i}]") for i, v in enumerate(hi))
        return a, b, len(a)
    n = 1 if size is None else size
    return (_num(lo, f"{name}[0]"),) * n, (_num(hi, f"{name}[1]"),) * n, size


def parse_distribution(key: str, raw: Any, base_value: Any, path: str = "sample") -> Distribution:
    """Reads one ``[sample]`` entry.

    Args:
        key: the dotted scenario key.
        raw: the entry, e.g. ``{uniform = [0.2, 1.8]}``.
        base_value: the base scenario's value at the key (its length sizes a vector), or None.
        path: where the entry sits, for messages.

    Raises:
        ScenarioError: naming ``path."key"`` and what is allowed.
    """
    name = f'{path}."{key}"'
    if not isinstance(raw, Mapping):
        raise ScenarioError(name, raw, f"expected a table with one of {', '.join(KINDS)} (and optionally size)")
    kinds = [k for k in raw if k in KINDS]
    extra = [k for k in raw if k not in (*KINDS, "size")]
    if len(kinds) != 1 or extra:
        raise ScenarioError(name, dict(raw), f"expected exactly one of {', '.join(KINDS)}, and optionally size")
    kind = kinds[0]
    size: int | None = None
    if "size" in raw:
        s = raw["size"]
        if isinstance(s, bool) or not isinstance(s, int) or s < 1:
            raise ScenarioError(f"{name}.size", s, "expected a positive integer")
        size = s
    elif isinstance(base_value, list) and base_value and all(isinstance(v, int | float) for v in base_value):
        size = len(base_value)
    value = raw[kind]
    if kind == "choice":
        if not isinstance(value, list) or not value:
            raise ScenarioError(f"{name}.choice", value, "expected a non-empty list of values")
        return Distribution(key, kind, choices=tuple(value))
    a, b, size = _bounds(value, f"{name}.{kind}", size)
    for i, (ai, bi) in enumerate(zip(a, b, strict=True)):
        if kind == "uniform" and not ai <= bi:
            raise ScenarioError(f"{name}.uniform", value, f"expected lo <= hi (component {i})")
        if kind == "loguniform" and not 0 < ai <= bi:
            raise ScenarioError(f"{name}.loguniform", value, f"expected 0 < lo <= hi (component {i})")
        if kind == "normal" and not bi >= 0:
            raise ScenarioError(f"{name}.normal", value, f"expected a non-negative std (component {i})")
    return Distribution(key, kind, a, b, size=size)


MAX_FIELD_SPHERES = 1000  # an [obstacles] field's largest count: 4,001 coordinates per draw


@dataclass(frozen=True)
class ObstacleField:
    r"""A random field of spheres that replaces the base scenario's obstacles.

    Each draw takes ``count`` uniform in ``[count_min, count_max]`` (integers), then centres
    uniform in the region and radii uniform in ``[radius_min, radius_max]``. A sphere whose
    inflated surface comes within ``keep_clear`` of the rod at its start or goal makes the whole
    draw invalid (it is redrawn and counted): the unit cube keeps ``1 + 4 count_max`` dimensions.
    The first ``on_line`` spheres are centred on the straight line between the start and goal
    midpoints :math:`a, b` of the rod, at :math:`a + f\,(b - a)`, :math:`f = 0.25 + 0.5 u` of the
    way, ``u`` the first of their three centre coordinates. The line is each run's own (a grid
    or a draw may move the start or goal), so :meth:`ppf` gives such a sphere as its fraction
    ``{"line_fraction": f, "radius": r}`` and :func:`place_on_line` centres it on a scenario's line.

    Attributes:
        count_min, count_max: number of spheres (inclusive).
        radius_min, radius_max: radius [m].
        region_lo, region_hi: corners of the box of centres [m].
        keep_clear: free distance from the rod at start and goal, beyond the inflated radius [m].
        on_line: spheres centred on the straight start-goal line (at most count_min).
    """

    count_min: int
    count_max: int
    radius_min: float
    radius_max: float
    region_lo: tuple[float, float, float]
    region_hi: tuple[float, float, float]
    keep_clear: float = 0.0
    on_line: int = 0

    @property
    def dim(self) -> int:
        """Dimensions of its unit cube."""
        return 1 + 4 * self.count_max

    def ppf(self, u: Sequence[float]) -> list[dict[str, Any]]:
        """The spheres at the point ``u`` of the unit cube, as ``[[obstacles]]`` tables (the first
        ``on_line`` by their fraction of the way, ``{"line_fraction": f, "radius": r}``, for
        :func:`place_on_line` to centre on the run's line)."""
        if len(u) != self.dim:
            raise ValueError(f"obstacles: expected {self.dim} coordinates, got {len(u)}")
        span = self.count_max - self.count_min + 1
        count = self.count_min + min(int(float(u[0]) * span), span - 1)
        out: list[dict[str, Any]] = []
        for j in range(count):
            c = u[1 + 4 * j : 4 + 4 * j]
            radius = self.radius_min + float(u[4 + 4 * j]) * (self.radius_max - self.radius_min)
            if j < self.on_line:
                out.append({LINE_KEY: 0.25 + 0.5 * float(c[0]), "radius": radius})
                continue
            center = [lo + float(ci) * (hi - lo) for ci, lo, hi in zip(c, self.region_lo, self.region_hi, strict=True)]
            out.append({"center": center, "radius": radius})
        return out

    def sample(self, rng: np.random.Generator) -> tuple[list[float], list[dict[str, Any]]]:
        """Draws ``(u, obstacles)``."""
        u = [float(v) for v in rng.random(self.dim)]
        return u, self.ppf(u)


def on_line(obstacles: Sequence[Mapping[str, Any]]) -> bool:
    """Whether a sphere of ``obstacles`` is given by its fraction of the start-goal line."""
    return any(LINE_KEY in o for o in obstacles)


def place_on_line(
    obstacles: Sequence[Mapping[str, Any]], a: Sequence[float], b: Sequence[float]
) -> list[dict[str, Any]]:
    r"""The spheres with each one given by its fraction :math:`f` of the line centred at
    :math:`a + f\,(b - a)`, ``a`` and ``b`` the rod's start and goal midpoints [m]; the others as
    they are (copies)."""
    out = []
    for o in obstacles:
        if LINE_KEY in o:
            f = float(o[LINE_KEY])
            rest = {k: v for k, v in o.items() if k not in (LINE_KEY, "center", "radius")}
            center = [float(ai) + f * (float(bi) - float(ai)) for ai, bi in zip(a, b, strict=True)]
            out.append({"center": center, "radius": o["radius"], **rest})
        else:
            out.append(dict(o))
    return out


def _pair(raw: Mapping[str, Any], key: str, integer: bool = False) -> tuple[float, float]:
    name = f"obstacles.{key}"
    v = raw.get(key)
    if not isinstance(v, list) or len(v) != 2:
        raise ScenarioError(name, v, "expected [min, max]")
    if integer and not all(isinstance(c, int) and not isinstance(c, bool) for c in v):
        raise ScenarioError(name, v, "expected two integers [min, max]")
    lo, hi = _num(v[0], f"{name}[0]"), _num(v[1], f"{name}[1]")
    if not lo <= hi:
        raise ScenarioError(name, v, "expected min <= max")
    return lo, hi


def parse_obstacle_field(raw: Any) -> ObstacleField:
    """Reads the ``[obstacles]`` table of a campaign.

    Raises:
        ScenarioError: naming ``obstacles.<key>``.
    """
    if not isinstance(raw, Mapping):
        raise ScenarioError("obstacles", raw, "expected a table with count, radius, region and optionally keep_clear")
    allowed = {"count", "radius", "region", "keep_clear", "on_line"}
    for k in raw:
        if k not in allowed:
            raise ScenarioError(f"obstacles.{k}", raw[k], f"unknown key; allowed here: {', '.join(sorted(allowed))}")
    n_lo, n_hi = _pair(raw, "count", integer=True)
    if n_lo < 0:
        raise ScenarioError("obstacles.count", raw["count"], "expected non-negative counts")
    if n_hi > MAX_FIELD_SPHERES:
        raise ScenarioError(
            "obstacles.count",
            raw["count"],
            f"expected at most {MAX_FIELD_SPHERES:,} spheres (each is 4 coordinates of every draw, "
            "kept in runs.jsonl, and a row of every ACBF-QP)",
        )
    r_lo, r_hi = _pair(raw, "radius")
    if r_lo <= 0:
        raise ScenarioError("obstacles.radius", raw["radius"], "expected positive radii [m]")
    region = raw.get("region")
    if not isinstance(region, list) or len(region) != 2 or not all(isinstance(p, list) and len(p) == 3 for p in region):
        raise ScenarioError("obstacles.region", region, "expected two corners [[x, y, z], [x, y, z]] [m]")
    lo = tuple(_num(c, f"obstacles.region[0][{i}]") for i, c in enumerate(region[0]))
    hi = tuple(_num(c, f"obstacles.region[1][{i}]") for i, c in enumerate(region[1]))
    if not all(a <= b for a, b in zip(lo, hi, strict=True)):
        raise ScenarioError("obstacles.region", region, "expected the first corner below the second in x, y and z")
    keep = raw.get("keep_clear", 0.0)
    keep = _num(keep, "obstacles.keep_clear")
    if keep < 0:
        raise ScenarioError("obstacles.keep_clear", keep, "expected a non-negative distance [m]")
    on_line = raw.get("on_line", 0)
    if isinstance(on_line, bool) or not isinstance(on_line, int) or not 0 <= on_line <= n_lo:
        raise ScenarioError(
            "obstacles.on_line", on_line, f"expected an integer from 0 to the least count ({int(n_lo)})"
        )
    return ObstacleField(int(n_lo), int(n_hi), r_lo, r_hi, (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2]), keep, on_line)
