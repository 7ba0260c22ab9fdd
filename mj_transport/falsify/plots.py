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


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around the centres ``c`` (midpoints, the ends mirrored)."""
    if len(c) == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


def plot_map(
    xs: Sequence[float],
    ys: Sequence[float],
    least: np.ndarray,
    rate: np.ndarray,
    labels: tuple[str, str],
    path: Path,
    score: str,
) -> Path:
    """Two panels over the keys: the least score (its 0 contour is the boundary) and the failure rate.

    Cells with at least one failure are outlined in black; rows and columns without a valid
    draw (a negative noise, say) are left out.
    """
    from matplotlib.patches import Rectangle

    fig, axes = subplots(1, 2, figsize=(11, 4.5))
    x, y = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    cols = ~np.all(np.isnan(least), axis=0)
    rows = ~np.all(np.isnan(least), axis=1)
    if cols.any() and rows.any():
        x, y = x[cols], y[rows]
        least, rate = least[np.ix_(rows, cols)], rate[np.ix_(rows, cols)]
    xe, ye = _edges(x), _edges(y)
    lim = float(np.nanmax(np.abs(least[np.isfinite(least)]))) if np.isfinite(least).any() else 1.0
    im0 = axes[0].pcolormesh(x, y, least, cmap="RdBu", vmin=-lim, vmax=lim, shading="nearest")
    fig.colorbar(im0, ax=axes[0], label=f"least {score}")
    im1 = axes[1].pcolormesh(x, y, rate, cmap="Reds", vmin=0.0, vmax=1.0, shading="nearest")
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
