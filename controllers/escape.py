r"""The ``escape`` deadlock policy: intermediate CLF goals along a path around the spheres.

Why a perturbation is not enough. A CBF-QP filter :math:`u = \arg\min\|u - u_{ref}\|_H^2` s.t.
:math:`G u \le b` has equilibria wherever the active rows cancel :math:`u_{ref}`, and on
concave arrangements (two spheres close together, the rod touching two spheres, the input box
turning :math:`u_{ref}` into a corner of the box) some of them are asymptotically *stable*
(Reis, Aguiar, Tabuada, IEEE L-CSS 2021): a small push decays and the transport returns to the
same rest point. What changes the equilibrium is a different :math:`u_{ref}`, so this policy
changes the goal the ACLF is pointed at, never a row of the filter.

The planner. The rod lies within :math:`L/2` of its midpoint :math:`p` whatever its attitude, so
a midpoint path whose clearance

.. math::

    c(p) = \min_l \big(\|p - o_l\| - r_l\big) \;\ge\; R = L/2 + c_{extra}

(:math:`r_l` the inflated radii the ACBF rows use) keeps the whole rod at least
:math:`c_{extra}` off every inflated sphere. The free cells of a grid of spacing :math:`\Delta`
(26 neighbours, edge length the weight) and one extra node for the goal midpoint form a graph;
one Dijkstra search from the goal gives every free cell its path length to the goal
:math:`D`. The goal node is joined to the free cells within :math:`r_{join}` that it sees, where
"sees" means the straight segment keeps a clearance of at least :math:`\min(R, c(\text{end}))`
(a goal closer than :math:`R` to a sphere is still reachable, the segment is no worse than its
end). At a deadlock at midpoint :math:`p_0` the route starts with the visible free cell
minimising :math:`\|p_0 - q\| + D(q)` and follows the predecessors to the goal; it is then
shortened (each vertex joined to the furthest later vertex it sees with clearance
:math:`R`). A deadlock declared again while a route is followed marks the cells within
:math:`r_{block}` of the stuck midpoint as blocked and plans again.

Following it. The ACLF goal becomes a carrot: the point at arc length
:math:`s + \ell` along the route, :math:`s` the arc length of the route point closest to
:math:`p` (never decreasing), the two drone goals placed about the carrot as about the final
goal midpoint. A carrot :math:`\ell` ahead keeps :math:`V` small, so the ACLF's input stays
inside the box and points along the route (a far goal with a small ``u_max`` makes
:math:`u_{ref}` a corner of the box, whatever the direction of the goal). The ACLF pulls
straight at the carrot, so the carrot is also held where :math:`p` sees it: it is the furthest
route point within :math:`\ell` such that the segment from :math:`p` to it, and to every route
point before it, keeps a clearance of :math:`\min(0, c(p), c(q))` (:math:`q` its end): the
midpoint's straight path enters no inflated sphere (which the rows keep the whole rod out of),
or no deeper than its ends are in one; route points one grid spacing :math:`\Delta` apart are
checked. Without that hold a lookahead longer than the way round an obstacle puts the carrot
beyond it (past the rim of the pocket the transport stalled in, or at the goal itself): the
straight pull is the blocked one again, and the transport stalls where it stalled before.
The route is dropped, and the final goal restored, once the goal is reachable again: the
straight segment from :math:`p` to the goal midpoint keeps a clearance of :math:`R` (no barrier
can become active or close along it for a rod of any attitude), or the carrot, so held, has
reached the goal.

Why it cannot make the filter unsafe. The policy changes :math:`u_{ref}` only, through the goal
of the ACLF; the safety filter then solves the same QP (37)-(40) with every ACBF row, the rod row
and the box, at the same state with the same :math:`\hat\theta` and :math:`\varphi`. Forward
invariance of the safe set (Theorem 3) holds for any :math:`u_{ref}`: it rests on the applied
input meeting the rows, not on where the reference came from, and a row is relaxed only by its
slack, exactly as without the policy. The route's clearance is a liveness aid, not a safety
claim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["MAX_GRID_CELLS", "EscapeGridError", "EscapeParams", "EscapePlanner", "Route", "segment_sphere_clearance"]

FloatArray = NDArray[np.float64]

MAX_GRID_CELLS = 2_000_000  # about 2 GB and 10-20 s of building on the 2-core machine (1 kB, 5-8 µs a cell)


class EscapeGridError(ValueError):
    """The planner's grid would exceed :data:`MAX_GRID_CELLS` for this spacing.

    Attributes:
        cells: cells the grid would have.
        smallest_cell: the least spacing whose grid fits [m].
    """

    def __init__(self, cells: int, cell: float, smallest_cell: float) -> None:
        self.cells, self.smallest_cell = cells, smallest_cell
        super().__init__(
            f"the escape planner's grid would have {cells:,} cells at a spacing of {cell:g} m (at most "
            f"{MAX_GRID_CELLS:,}, about 1 kB each): use a spacing of at least {smallest_cell:.3g} m"
        )


_OFFSETS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)], dtype=int
)  # 13 of the 26 neighbours; the graph is undirected


@dataclass(frozen=True)
class EscapeParams:
    """Settings of the escape planner.

    Attributes:
        cell: grid spacing Delta [m].
        clearance: c_extra, clearance of the rod beyond the inflated spheres the route keeps [m].
        lookahead: l, arc length from the closest route point to the carrot, at most (held where
            the midpoint sees it) [m].
        join_radius: r_join, how far the goal and the deadlock point look for free cells [m].
        block_radius: r_block, radius about a point stuck again that the next plan avoids [m].
        pad: free space kept around obstacles, start and goal in the grid's bounding box [m].
    """

    cell: float = 0.3
    clearance: float = 0.1
    lookahead: float = 2.0
    join_radius: float = 2.0
    block_radius: float = 0.6
    pad: float = 1.5

    def __post_init__(self) -> None:
        if min(self.cell, self.lookahead, self.join_radius, self.block_radius, self.pad) <= 0:
            raise ValueError("escape cell, lookahead, join_radius, block_radius and pad must be positive")
        if self.clearance < 0:
            raise ValueError("escape clearance must be non-negative")


def segment_sphere_clearance(a: FloatArray, b: FloatArray, centers: FloatArray, radii: FloatArray) -> float:
    """Least clearance ``min_l dist(segment ab, o_l) - r_l`` of the segment from a to b [m]."""
    if centers.shape[0] == 0:
        return math.inf
    ab = b - a
    q = float(ab @ ab)
    if q <= 0.0:
        d = np.linalg.norm(centers - a, axis=1)
    else:
        s = np.clip((centers - a) @ ab / q, 0.0, 1.0)
        d = np.linalg.norm(a + s[:, None] * ab - centers, axis=1)
    return float(np.min(d - radii))


def point_clearance(p: FloatArray, centers: FloatArray, radii: FloatArray) -> float:
    """``min_l ||p - o_l|| - r_l`` [m] (inf without obstacles)."""
    if centers.shape[0] == 0:
        return math.inf
    return float(np.min(np.linalg.norm(centers - p, axis=1) - radii))


class Route:
    """A midpoint route (polyline) followed by a carrot; see the module docstring."""

    def __init__(
        self,
        points: FloatArray,
        lookahead: float,
        centers: FloatArray | None = None,
        radii: FloatArray | None = None,
        step: float = EscapeParams.cell,
    ) -> None:
        """Sets it up.

        Args:
            points: the route's vertices, shape (m, 3) [m].
            lookahead: l, arc length from the closest route point to the carrot [m].
            centers: obstacle centres the carrot must be seen past, shape (n, 3) [m]; None: none
                (the carrot is then always ``lookahead`` ahead).
            radii: their inflated radii, shape (n,) [m].
            step: spacing of the route points checked for visibility [m].
        """
        self.points = np.asarray(points, dtype=float).reshape(-1, 3)
        seg = np.diff(self.points, axis=0)
        self.lengths = np.linalg.norm(seg, axis=1)
        self.arc = np.concatenate(([0.0], np.cumsum(self.lengths)))
        self.total = float(self.arc[-1])
        self.lookahead = lookahead
        self.s = 0.0
        self.reach = 0.0  # arc length of the last carrot
        self._centers = np.zeros((0, 3)) if centers is None else np.asarray(centers, dtype=float).reshape(-1, 3)
        self._radii = np.zeros(0) if radii is None else np.asarray(radii, dtype=float).reshape(-1)
        self._step = step

    def _closest_arc(self, p: FloatArray) -> float:
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        q = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / q, 0.0, 1.0)
        d = np.linalg.norm(a + t[:, None] * ab - p, axis=1)
        i = int(np.argmin(d))
        return float(self.arc[i] + t[i] * self.lengths[i])

    def at(self, s: float) -> FloatArray:
        """The route point at arc length s (clipped to the route)."""
        s = min(max(s, 0.0), self.total)
        i = int(np.searchsorted(self.arc, s, side="right")) - 1
        i = min(max(i, 0), len(self.lengths) - 1)
        t = 0.0 if self.lengths[i] <= 0 else (s - self.arc[i]) / self.lengths[i]
        return self.points[i] + t * (self.points[i + 1] - self.points[i])

    def _seen(self, p: FloatArray, arcs: FloatArray) -> NDArray[np.bool_]:
        """Whether p sees the route point at each arc length: the segment between them does not
        enter an inflated sphere, or no deeper than p or the point itself is in one."""
        i = np.clip(np.searchsorted(self.arc, arcs, side="right") - 1, 0, len(self.lengths) - 1)
        t = np.where(
            self.lengths[i] > 0, (arcs - self.arc[i]) / np.where(self.lengths[i] > 0, self.lengths[i], 1.0), 0.0
        )
        ends = self.points[i] + t[:, None] * (self.points[i + 1] - self.points[i])  # at(arcs), arcs in [0, total]
        d = ends - p  # (K, 3)
        w = self._centers - p  # (n, 3)
        q = np.einsum("ij,ij->i", d, d)
        e = np.clip((d @ w.T) / np.where(q > 0.0, q, 1.0)[:, None], 0.0, 1.0)  # (K, n)
        near = p + e[..., None] * d[:, None, :]  # closest point of each segment to each centre
        clear = np.min(np.linalg.norm(near - self._centers, axis=2) - self._radii, axis=1)
        ends_clear = np.min(np.linalg.norm(ends[:, None, :] - self._centers, axis=2) - self._radii, axis=1)
        need = np.minimum(min(0.0, point_clearance(p, self._centers, self._radii)), ends_clear)
        return np.asarray(clear >= need - 1e-9)

    def carrot(self, p: FloatArray) -> FloatArray:
        """The carrot for midpoint p: ``lookahead`` beyond the closest route point, never going
        back, held at the furthest point before it that p sees, as every point on the way (the
        module docstring)."""
        if self.total <= 0.0:
            self.reach = self.total
            return self.points[-1]
        self.s = max(self.s, self._closest_arc(p))
        end = min(self.s + self.lookahead, self.total)
        self.reach = end
        if self._centers.shape[0] == 0:
            return self.at(self.s + self.lookahead)
        count = max(1, math.ceil((end - self.s) / self._step - 1e-9))
        arcs = np.minimum(self.s + self._step * np.arange(1, count + 1), end)
        seen = self._seen(np.asarray(p, dtype=float), arcs)
        if seen.all():
            return self.at(self.s + self.lookahead)
        k = int(np.argmin(seen))  # the first point p does not see
        self.reach = float(arcs[k - 1]) if k > 0 else self.s
        return self.at(self.reach)

    @property
    def carrot_at_end(self) -> bool:
        """The last carrot was the end of the route (the goal)."""
        return self.reach >= self.total


class EscapePlanner:
    """Grid, distance-to-goal field and routes for the midpoint of the rod (module docstring)."""

    def __init__(
        self,
        params: EscapeParams,
        centers: FloatArray,
        radii: FloatArray,
        rod_length: float,
        goal_mid: FloatArray,
        start_mid: FloatArray,
    ) -> None:
        """Sets it up; the grid and the search are built at the first plan.

        Args:
            params: planner settings.
            centers: obstacle centres, shape (n, 3) [m].
            radii: inflated radii (as the ACBF rows use them), shape (n,) [m].
            rod_length: L [m].
            goal_mid: goal midpoint of the rod, shape (3,) [m].
            start_mid: start midpoint, shape (3,), to size the grid [m].
        """
        self.params = params
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 3)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        self.R = 0.5 * rod_length + params.clearance
        self.goal = np.asarray(goal_mid, dtype=float).reshape(3)
        self._points = [self.goal, np.asarray(start_mid, dtype=float).reshape(3)]
        self._blocked: list[tuple[FloatArray, float]] = []
        self._dist: FloatArray | None = None
        cells = int(np.prod(self._box()[1]))
        if cells > MAX_GRID_CELLS:
            smallest = math.ceil(params.cell * (cells / MAX_GRID_CELLS) ** (1.0 / 3.0) * 1000.0) / 1000.0
            while int(np.prod(self._box(cell=smallest)[1])) > MAX_GRID_CELLS:  # the +1 per axis: a few mm more
                smallest = round(smallest + 0.001, 3)
            raise EscapeGridError(cells, params.cell, smallest)

    # --- the grid ------------------------------------------------------------------------------

    def _box(self, extra: FloatArray | None = None, cell: float | None = None) -> tuple[FloatArray, NDArray[np.int_]]:
        """The grid's lowest corner [m] and its cells per axis (spacing ``cell``, default the
        params'): ``pad`` about the goal, the start and ``extra``, and about every sphere's reach
        (inflated radius, R and ``pad``)."""
        p = self.params
        step = p.cell if cell is None else cell
        pts = np.array(self._points + ([] if extra is None else [extra]))
        reach = self.radii + self.R + p.pad
        lo = np.min(np.vstack((pts - p.pad, self.centers - reach[:, None])), axis=0)
        hi = np.max(np.vstack((pts + p.pad, self.centers + reach[:, None])), axis=0)
        return lo, np.maximum(np.ceil((hi - lo) / step).astype(int) + 1, 2)

    def _build(self, extra: FloatArray | None = None) -> bool:
        """Builds the grid and the distance field; False (nothing built) when the grid would be
        larger than :data:`MAX_GRID_CELLS` (``extra`` far outside the box of the start)."""
        p = self.params
        lo, shape = self._box(extra)
        if int(np.prod(shape)) > MAX_GRID_CELLS:
            return False
        axes = [lo[i] + p.cell * np.arange(shape[i]) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        clear = np.full(grid.shape[0], np.inf)
        for c, r in zip(self.centers, self.radii, strict=True):
            np.minimum(clear, np.linalg.norm(grid - c, axis=1) - r, out=clear)
        free = clear >= self.R
        for q, rad in self._blocked:
            free &= np.linalg.norm(grid - q, axis=1) > rad
        n = grid.shape[0]
        idx = np.arange(n).reshape(shape)
        rows, cols, wts = [], [], []
        for off in _OFFSETS:
            sl_a = tuple(slice(max(0, -o), s - max(0, o)) for o, s in zip(off, shape, strict=True))
            sl_b = tuple(slice(max(0, o), s - max(0, -o)) for o, s in zip(off, shape, strict=True))
            a, b = idx[sl_a].ravel(), idx[sl_b].ravel()
            keep = free[a] & free[b]
            rows.append(a[keep])
            cols.append(b[keep])
            wts.append(np.full(int(keep.sum()), p.cell * float(np.linalg.norm(off))))
        goal_node = n
        join = self._visible(self.goal, grid, free)
        rows.append(np.full(join.size, goal_node))
        cols.append(join)
        wts.append(np.linalg.norm(grid[join] - self.goal, axis=1))
        r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(wts)
        from scipy.sparse import csr_matrix  # here: csgraph costs 0.09 s of start-up to runs that never plan
        from scipy.sparse.csgraph import dijkstra

        graph = csr_matrix((w, (r, c)), shape=(n + 1, n + 1))
        dist, pred = dijkstra(graph, directed=False, indices=goal_node, return_predecessors=True)
        self._grid, self._free, self._dist, self._pred, self._goal_node = grid, free, dist, pred, goal_node
        self._lo, self._hi = lo, lo + p.cell * (shape - 1)
        return True

    def _visible(self, p: FloatArray, grid: FloatArray, free: NDArray[np.bool_]) -> NDArray[np.intp]:
        """Free cells within join_radius of p whose segment to p keeps min(R, c(p)) clearance."""
        near = np.nonzero(free & (np.linalg.norm(grid - p, axis=1) <= self.params.join_radius))[0]
        need = min(self.R, point_clearance(p, self.centers, self.radii)) - 1e-9
        ok = [i for i in near if segment_sphere_clearance(p, grid[i], self.centers, self.radii) >= need]
        return np.asarray(ok, dtype=np.intp)

    def sees(self, a: FloatArray, b: FloatArray, need: float | None = None) -> bool:
        """The segment ab keeps a clearance of ``need`` (default R) from every inflated sphere."""
        return segment_sphere_clearance(a, b, self.centers, self.radii) >= (self.R if need is None else need)

    # --- plans ---------------------------------------------------------------------------------

    def block(self, p: FloatArray) -> None:
        """Avoids the cells within block_radius of p in the next plans (a point stuck again)."""
        self._blocked.append((np.asarray(p, dtype=float).copy(), self.params.block_radius))
        self._dist = None

    def plan(self, p: FloatArray) -> Route | None:
        """A route from midpoint p to the goal midpoint, or None when the grid has none (or a grid
        holding p would exceed :data:`MAX_GRID_CELLS`)."""
        p = np.asarray(p, dtype=float).reshape(3)
        if (self._dist is None or np.any(p < self._lo) or np.any(p > self._hi)) and not self._build(p):
            return None
        assert self._dist is not None
        cand = self._visible(p, self._grid, self._free)
        if cand.size == 0:
            return None
        cost = np.linalg.norm(self._grid[cand] - p, axis=1) + self._dist[cand]
        best = int(np.argmin(cost))
        if not np.isfinite(cost[best]):
            return None
        chain = [int(cand[best])]
        while chain[-1] != self._goal_node:
            chain.append(int(self._pred[chain[-1]]))
        pts = [p] + [self._grid[i] for i in chain[:-1]] + [self.goal]
        return Route(self._shorten(pts), self.params.lookahead, self.centers, self.radii, self.params.cell)

    def _shorten(self, pts: list[FloatArray]) -> FloatArray:
        """Joins each kept vertex to the furthest later one it sees (clearance R, or the ends')."""
        out = [pts[0]]
        i, last = 0, len(pts) - 1
        while i < last:
            j = last
            while j > i + 1:
                need = min(self.R, point_clearance(pts[i], self.centers, self.radii))
                need = min(need, point_clearance(pts[j], self.centers, self.radii))
                if self.sees(pts[i], pts[j], need - 1e-9):
                    break
                j -= 1
            out.append(pts[j])
            i = j
        return np.array(out)
