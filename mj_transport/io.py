"""Small helpers for what the project writes: strict JSON values and output folders."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from mj_transport.errors import ScenarioError

__all__ = [
    "COMPARISON_FILE",
    "OVERLAY_FILES",
    "PLOT_FILES",
    "QUADROTOR_PLOT",
    "SIDE_BY_SIDE_FILE",
    "VIDEO_FILE",
    "folder_name",
    "json_safe",
    "output_file",
    "output_folder",
]

PLOT_FILES = (
    "trajectory_3d.png",
    "goal_distance.png",
    "clearance.png",
    "switching.png",
    "estimates.png",
    "rod.png",
    "qp_activity.png",
)
"""The plots of a run folder (:func:`mj_transport.plots.write_plots`)."""
QUADROTOR_PLOT = "quadrotor.png"
"""Written besides :data:`PLOT_FILES` for runs whose log holds the quadrotor plant's signals."""
VIDEO_FILE = "video.mp4"
OVERLAY_FILES = (
    "overlay_trajectory_3d.png",
    "overlay_goal_distance.png",
    "overlay_clearance.png",
    "overlay_estimates.png",
)
"""The overlay plots of a comparison (:func:`mj_transport.plots.write_overlay_plots`), in its order."""
SIDE_BY_SIDE_FILE = "side_by_side.mp4"
COMPARISON_FILE = "comparison.json"


def json_safe(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by None, tuples by lists: JSON has no
    such numbers, and a reader of ``metrics.json`` or ``runs.jsonl`` gets ``null`` rather than a
    file its parser rejects."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def folder_name(value: Any, field: str = "name") -> str:
    """``value``, checked as the name of a default output folder: a scenario's ``name``
    (``renders/<name>/``) or a campaign's (``renders/campaigns/<name>/``).

    A path in it (``/`` or ``\\``, or ``.`` or ``..``) would write elsewhere than that folder.

    Raises:
        ScenarioError: naming ``field``, when ``value`` is not a non-empty string or is a path.
    """
    if not isinstance(value, str) or not value or "/" in value or "\\" in value or value in (".", ".."):
        raise ScenarioError(field, value, "expected a non-empty string without '/' or '\\', not '.' or '..'")
    return value


def output_folder(path: Path, option: str = "--out") -> Path:
    """``path``, made a folder if it is not one yet.

    Raises:
        ScenarioError: naming ``option``, when ``path`` or a folder above it is a file, or the
            folder cannot be made (no permission, a read-only or virtual file system).
    """
    for p in (path, *path.parents):
        if p.exists() and not p.is_dir():
            raise ScenarioError(option, str(path), f"{p} is a file; give a folder (it is made if missing)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError(
            option, str(path), f"the folder cannot be made ({exc.strerror or exc}); give another"
        ) from exc
    return path


def output_file(path: Path, option: str) -> Path:
    """``path``, checked to be a file that can be written, its folder made if missing: called
    before the work whose result it will hold, so that a bad path costs nothing.

    Raises:
        ScenarioError: naming ``option``, when ``path`` is a folder, a folder above it is a file,
            the folder cannot be made, or the file or its folder cannot be written.
    """
    if path.is_dir():
        raise ScenarioError(option, str(path), "it is a folder; give a file name (its folder is made if missing)")
    for p in path.parents:
        if p.exists() and not p.is_dir():
            raise ScenarioError(option, str(path), f"{p} is a file, not a folder; give a file name in a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError(
            option, str(path), f"its folder cannot be made ({exc.strerror or exc}); give another"
        ) from exc
    target = path if path.exists() else path.parent
    if not os.access(target, os.W_OK):
        raise ScenarioError(option, str(path), f"{target} cannot be written (no permission); give another")
    return path
