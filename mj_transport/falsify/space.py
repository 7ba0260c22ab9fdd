r"""The space a falsifier searches: the unit cube of a campaign's draws, one kind per coordinate.

A campaign draws every sampled value as ``value = ppf(u)`` with ``u`` uniform on
:math:`[0, 1)^d`, so the nominal density of every point of the cube is 1 and a likelihood
ratio is :math:`p(u)/q(u) = 1/q(u)`. What a coordinate *means* still matters for a search that
fits the spec's own distributions: each coordinate has a kind,

* ``uniform``: the coordinate of a ``uniform`` or ``loguniform`` key, or of a random obstacle's
  centre or radius (a value monotone in ``u``);
* ``normal``: the coordinate of a ``normal`` key, read as :math:`z = \Phi^{-1}(u)`, nominally
  standard normal;
* ``choice``: one of ``n`` categories, the index :math:`\lfloor u\,n \rfloor` (a ``choice`` key,
  or a random field's sphere count).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["DIM_KINDS", "Dim", "Space"]

DIM_KINDS = ("uniform", "normal", "choice")


@dataclass(frozen=True)
class Dim:
    """One coordinate of the cube.

    Attributes:
        group: the sampled key it belongs to (``"plant.drag"``, ``"obstacles"``), shared by the
            coordinates of a vector key.
        kind: one of :data:`DIM_KINDS`.
        n: the number of categories of a ``choice`` (unused otherwise).
    """

    group: str
    kind: str
    n: int = 0

    def __post_init__(self) -> None:
        if self.kind not in DIM_KINDS:
            raise ValueError(f"{self.group}: kind {self.kind!r}, expected one of {DIM_KINDS}")
        if self.kind == "choice" and self.n < 1:
            raise ValueError(f"{self.group}: a choice needs n >= 1 categories")


@dataclass(frozen=True)
class Space:
    """The cube :math:`[0, 1)^d` with a kind per coordinate.

    Attributes:
        dims: the coordinates, grouped by key in the campaign's order.
    """

    dims: tuple[Dim, ...]

    @property
    def d(self) -> int:
        """Number of coordinates."""
        return len(self.dims)

    @property
    def groups(self) -> list[str]:
        """The keys, in order, each once."""
        return list(dict.fromkeys(dim.group for dim in self.dims))

    def columns(self, group: str) -> list[int]:
        """The coordinates of one key."""
        cols = [i for i, dim in enumerate(self.dims) if dim.group == group]
        if not cols:
            raise KeyError(group)
        return cols

    def split(self, u: Sequence[float] | np.ndarray) -> dict[str, list[float]]:
        """A point as ``{key: its coordinates}`` (the campaign's ``Draw.u``)."""
        return {g: [float(u[i]) for i in self.columns(g)] for g in self.groups}

    def join(self, parts: Mapping[str, Sequence[float]]) -> np.ndarray:
        """The inverse of :meth:`split`."""
        u = np.empty(self.d)
        for g in self.groups:
            u[self.columns(g)] = parts[g]
        return u
