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


def _field(n: int) -> list[dict]:
    """``n`` (at most 45) small spheres on a grid in [-2, 2]^3, clear of paper's start and goal."""
    grid = [(x, y, z) for x in (-2.0, -1.0, 0.0, 1.0, 2.0) for y in (-1.5, 0.0, 1.5) for z in (-1.5, 0.0, 1.5)]
    return [{"center": list(c), "radius": 0.2} for c in grid[:n]]


def test_plots_of_many_obstacles_stay_readable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With 40 spheres the clearance legend names only the nearest ones (it listed 40 entries over
    half the plot), the QP-activity legend and ticks are bounded, and the per-obstacle overlay's
    title sits above its panels (it was drawn over the first row past about 10 obstacles)."""
    import mj_transport.plots as plots

    figures: dict[str, object] = {}
    save = plots._save

    def keep(fig: object, path: Path, **kwargs: float) -> Path:
        figures[path.name] = fig
        return save(fig, path, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(plots, "_save", keep)
    s = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.3, "obstacles": _field(40)})
    run = simulate(s)
    write_plots(run, compute_metrics(run), tmp_path)
    write_overlay_plots({"a": run, "b": run}, tmp_path)

    clear = figures["clearance.png"].axes[0].get_legend()  # type: ignore[attr-defined]
    names = [t.get_text() for t in clear.get_texts()]
    assert len(names) <= plots.LEGEND_OBSTACLES + 3, names
    nearest = np.argsort(run["clearance"].min(axis=0), kind="stable")[: plots.LEGEND_OBSTACLES]
    assert all(any(n.startswith(f"$d_{{o{i + 1}}}$") for n in names) for i in nearest), names
    assert any("more" in n for n in names), names

    qp = figures["qp_activity.png"].axes  # type: ignore[attr-defined]
    assert len(qp[0].get_legend().get_texts()) <= plots.LEGEND_OBSTACLES + 4
    assert len([t for t in qp[1].get_yticklabels() if t.get_text()]) <= plots.MAX_OBSTACLE_TICKS

    fig = figures["overlay_clearance.png"]
    fig.canvas.draw()  # type: ignore[attr-defined]
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    title = fig._suptitle.get_window_extent(renderer)  # type: ignore[attr-defined]
    top = max(a.get_tightbbox(renderer).y1 for a in fig.axes if a.get_visible())  # type: ignore[attr-defined]
    assert top <= title.y0, (top, title.y0)
