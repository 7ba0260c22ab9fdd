"""Figures of a falsification: least score against evaluations, and the two-key map."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from mj_transport.plots import subplots

__all__ = ["plot_map", "plot_progress"]


def plot_progress(curves: Mapping[str, np.ndarray], path: Path, score: str, first: Mapping[str, int | None]) -> Path:
    """The least score so far against evaluations, one line per method; 0 (failure) marked."""
    fig, ax = subplots(figsize=(7, 4))
    for name, best in curves.items():
        f = first.get(name)
        label = f"{name} (first failure: {'none' if f is None else f'evaluation {f}'})"
        ax.plot(np.arange(1, len(best) + 1), best, label=label, drawstyle="steps-post")
    ax.axhline(0.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("evaluations")
    ax.set_ylabel(f"least {score} so far")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def plot_map(
    xs: Sequence[float],
    ys: Sequence[float],
    least: np.ndarray,
    rate: np.ndarray,
    labels: tuple[str, str],
    path: Path,
    score: str,
    x_edges: Sequence[float],
    y_edges: Sequence[float],
) -> Path:
    """Two panels over the keys: the least score (its 0 contour is the boundary) and the failure rate.

    Cell (j, i), centred on ``(xs[i], ys[j])``, spans ``[x_edges[i], x_edges[i + 1]] x
    [y_edges[j], y_edges[j + 1]]``: the mesh covers exactly the sampled ranges (the caller's
    edges, at the distribution's bounds), not cells centred on the edge samples, which reached
    half a cell past them. Cells with at least one failure are outlined in black; leading and
    trailing rows and columns without a valid draw (a negative noise, say) are left out, an
    inner one is left blank.

    Args:
        xs: the cells' values of the first key, increasing, shape ``(n_x,)``.
        ys: the cells' values of the second key, increasing, shape ``(n_y,)``.
        least: the least score per cell, shape ``(n_y, n_x)`` (NaN: no valid draw).
        rate: the failure rate per cell, shape ``(n_y, n_x)``.
        labels: the two keys.
        path: where the PNG goes.
        score: the score's name, for the labels.
        x_edges: the cells' edges along the first key, shape ``(n_x + 1,)``.
        y_edges: the cells' edges along the second key, shape ``(n_y + 1,)``.
    """
    from matplotlib.patches import Rectangle

    fig, axes = subplots(1, 2, figsize=(11, 4.5))
    x, y = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    xe, ye = np.asarray(x_edges, dtype=float), np.asarray(y_edges, dtype=float)
    if xe.shape != (len(x) + 1,) or ye.shape != (len(y) + 1,):
        raise ValueError(f"expected {len(x) + 1} x edges and {len(y) + 1} y edges, got {len(xe)} and {len(ye)}")
    cols = np.flatnonzero(~np.all(np.isnan(least), axis=0))
    rows = np.flatnonzero(~np.all(np.isnan(least), axis=1))
    if len(cols) and len(rows):  # the span of valid rows and columns, with their edges
        c, r = slice(cols[0], cols[-1] + 1), slice(rows[0], rows[-1] + 1)
        x, y, least, rate = x[c], y[r], least[r, c], rate[r, c]
        xe, ye = xe[cols[0] : cols[-1] + 2], ye[rows[0] : rows[-1] + 2]
    lim = float(np.nanmax(np.abs(least[np.isfinite(least)]))) if np.isfinite(least).any() else 1.0
    im0 = axes[0].pcolormesh(xe, ye, least, cmap="RdBu", vmin=-lim, vmax=lim, shading="flat")
    fig.colorbar(im0, ax=axes[0], label=f"least {score}")
    im1 = axes[1].pcolormesh(xe, ye, rate, cmap="Reds", vmin=0.0, vmax=1.0, shading="flat")
    fig.colorbar(im1, ax=axes[1], label="failure rate")
    for ax, title in zip(
        axes,
        (f"least {score} (line: {score} = 0, boxes: failed)", "failure rate (boxes: cells that failed)"),
        strict=True,
    ):
        if np.nanmin(least) < 0.0 < np.nanmax(least) and len(x) > 1 and len(y) > 1:
            ax.contour(x, y, np.nan_to_num(least, nan=lim), levels=[0.0], colors="k", linewidths=2)
        for j, i in zip(*np.nonzero(np.nan_to_num(rate) > 0.0), strict=True):
            ax.add_patch(Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j], fill=False, ec="k", lw=2.0))
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
