"""``mj-transport compare``: both runs, overlay plots, side-by-side video and the summary."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as iio
import pytest

from mj_transport.cli import main
from mj_transport.plots import OVERLAY_FILES
from mj_transport.render import RenderBackendError, VideoOptions, render_still
from mj_transport.scenario import load_scenario


def _gl_works(tmp: Path) -> bool:
    from mj_transport.loop import simulate

    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.1}))
    try:
        render_still(run, 0.0, tmp / "probe.png", VideoOptions(width=64, height=48))
    except RenderBackendError:
        return False
    return True


def test_compare_writes_everything(tmp_path: Path) -> None:
    video = _gl_works(tmp_path)
    out = tmp_path / "cmp"
    args = [
        "compare",
        "paper",
        "--plant",
        "pointmass",
        "--duration",
        "1.0",
        "--fps",
        "10",
        "--resolution",
        "128x96",
        "--out",
        str(out),
    ]
    assert main(args if video else [*args, "--no-video"]) == 0
    for key in ("on", "off"):
        m = json.loads((out / key / "metrics.json").read_text())
        assert m["switching"] is (key == "on")
        assert m["duration"] == 1.0
        assert (out / key / "log.npz").stat().st_size > 0
    for name in OVERLAY_FILES:
        assert (out / name).stat().st_size > 10_000
    summary = json.loads((out / "comparison.json").read_text())
    for key in ("on", "off"):
        assert set(summary["runs"][key]) >= {"arrival_time", "min_clearance", "switch_count", "theta_error"}
    assert summary["runs"]["off"]["switch_count"] == 0
    assert summary["runs"]["on"]["switch_count"] >= 1  # model 1 (theta = 0) is left at once
    if not video:
        pytest.skip("no offscreen OpenGL backend here; side_by_side.mp4 not checked")
    reader = iio.get_reader(str(out / "side_by_side.mp4"))
    frames = list(reader.iter_data())  # not list(reader): its len() is inf
    reader.close()
    assert abs(len(frames) - 10) <= 1
    assert frames[0].shape == (96, 256, 3)


def test_compare_bad_override_exits_2(tmp_path: Path) -> None:
    assert main(["compare", "paper", "--plant", "nope", "--no-video", "--out", str(tmp_path)]) == 2


@pytest.mark.parametrize(
    "setting", ["controller.switching.enabled=false", "controller.switching={enabled = true, xi = 0.01}"]
)
def test_compare_refuses_a_set_of_the_switching_it_sets_itself(
    setting: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp"
    argv = ["compare", "paper", "--plant", "pointmass", "--no-video", "--no-plots", "--out", str(out)]
    assert main([*argv, "--set", setting]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mj-transport: --set: got 'controller.switching"), err
    assert "compare sets controller.switching.enabled itself" in err[0]
    assert not out.exists()  # nothing run or written


def test_compare_keeps_the_other_switching_keys_of_a_set() -> None:
    from mj_transport.compare import check_overrides

    check_overrides({"controller.switching.xi": 0.01, "controller.switching": {"xi": 0.01}, "controller.u_max": 5})
