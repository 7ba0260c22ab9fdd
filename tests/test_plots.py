"""Plots: every figure is written, is a PNG of a sensible size, and plotting stays quick."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mj_transport.loop import RunLog, simulate
from mj_transport.metrics import compute_metrics
from mj_transport.plots import OVERLAY_FILES, PLOT_FILES, write_overlay_plots, write_plots
from mj_transport.scenario import load_scenario


def _check_pngs(paths: list[Path], names: tuple[str, ...]) -> None:
    assert [p.name for p in paths] == list(names)
    for p in paths:
        assert p.stat().st_size > 10_000, p
        img = np.asarray(Image.open(p).convert("RGB"))
        assert img.shape[0] >= 400 and img.shape[1] >= 600, (p, img.shape)
        assert img.std() > 5.0, p  # something is drawn


def test_write_plots_pointmass(paper_pointmass: tuple[RunLog, dict], tmp_path: Path) -> None:
    run, metrics = paper_pointmass
    t0 = time.perf_counter()
    paths = write_plots(run, metrics, tmp_path)
    assert time.perf_counter() - t0 < 15.0  # ~2.5 s here; generous for a loaded machine
    _check_pngs(paths, PLOT_FILES)


def test_write_plots_mujoco_has_the_rod_load(tmp_path: Path) -> None:
    pytest.importorskip("mj_transport.plants.mujoco_plant")
    run = simulate(load_scenario("paper", {"plant.kind": "mujoco", "duration": 1.0}))
    assert "rod_axial_load" in run.arrays
    paths = write_plots(run, compute_metrics(run), tmp_path)
    _check_pngs(paths, PLOT_FILES)
    # with the load panel the rod figure is taller than the point-mass one (8 x 6 in vs 8 x 5 in)
    assert Image.open(tmp_path / "rod.png").size[1] > 1.1 * 5 * 120 * 0.9


def test_overlay_plots(
    paper_pointmass: tuple[RunLog, dict], paper_pointmass_no_switching: tuple[RunLog, dict], tmp_path: Path
) -> None:
    runs = {"switching on": paper_pointmass[0], "switching off": paper_pointmass_no_switching[0]}
    paths = write_overlay_plots(runs, tmp_path)
    _check_pngs(paths, OVERLAY_FILES)
    with pytest.raises(ValueError, match="empty"):
        write_overlay_plots({}, tmp_path)


def test_a_custom_controller_gets_the_plots_and_video_its_log_supports(tmp_path: Path) -> None:
    """A controller that returns bare inputs logs no switching, estimates or QP activity: those
    plots are skipped, the others and the video (with a HUD of what is logged) are written."""
    import imageio.v3 as iio

    from mj_transport.experiment import simulate as run_experiment
    from mj_transport.experiment import write_products
    from mj_transport.render import VideoOptions

    class Hover:
        def step(self, x: np.ndarray) -> np.ndarray:
            return np.zeros(6)

    sc = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.5})
    run = run_experiment(sc, controller=lambda config, x0, dt: Hover())
    done = write_products(run, tmp_path, plots=True, video=VideoOptions(width=96, height=64, fps=10))
    assert done["plots"] == ["trajectory_3d.png", "goal_distance.png", "clearance.png", "rod.png"]
    assert len(iio.imread(tmp_path / "video.mp4")) == 5
