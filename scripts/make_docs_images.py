"""Regenerates the README's images in ``docs/`` with the tool itself, from a fresh paper run.

Usage: ``.venv/bin/python scripts/make_docs_images.py``. Runs ``paper`` on MuJoCo (no video),
writes its plots, copies four of them to ``docs/``, and renders ``docs/paper_frame.png`` and
``docs/paper.gif``; then ``paper`` on quadrotors: ``docs/quadrotor_frame.png`` (passing O1) and
its inner-loop plot ``docs/quadrotor.png``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from mj_transport.loop import simulate
from mj_transport.metrics import compute_metrics
from mj_transport.plots import write_plots
from mj_transport.render import VideoOptions, render_gif, render_still
from mj_transport.scenario import load_scenario

DOCS = Path(__file__).resolve().parents[1] / "docs"
PLOTS = ("trajectory_3d.png", "clearance.png", "estimates.png", "rod.png")


def main() -> None:
    """Runs, plots and renders into docs/."""
    DOCS.mkdir(exist_ok=True)
    run = simulate(load_scenario("paper"))
    metrics = compute_metrics(run)
    out = Path("renders/docs")
    out.mkdir(parents=True, exist_ok=True)
    for path in write_plots(run, metrics, out):
        if path.name in PLOTS:
            shutil.copy(path, DOCS / path.name)
    render_still(run, 6.0, DOCS / "paper_frame.png", VideoOptions(quality="high"))
    render_gif(run, DOCS / "paper.gif", VideoOptions(width=320, height=240, fps=10), every=0.5, t_end=16.0)

    quad = simulate(load_scenario("paper", {"plant.kind": "quadrotor"}))
    for path in write_plots(quad, compute_metrics(quad), out / "quadrotor"):
        if path.name == "quadrotor.png":
            shutil.copy(path, DOCS / "quadrotor.png")
    render_still(quad, 3.4, DOCS / "quadrotor_frame.png", VideoOptions(quality="high"))


if __name__ == "__main__":
    main()
