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


def test_compare_with_a_controller_flies_it_against_the_papers_stack(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--controller``: the arms are the paper's stack (paper/) and the custom controller
    (custom/) on one scenario; the switching key is then the user's to set (compare sets none)."""
    import numpy as np

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "examples"))
    out, mine = tmp_path / "cmp", "plain_cbf:PlainCbf"
    argv = ["compare", "paper", "--plant", "pointmass", "--duration", "0.5", "--no-video", "--out", str(out)]
    assert main([*argv, "--controller", mine, "--set", "controller.switching.enabled=false"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("paper's stack") and printed[1].startswith(mine)
    assert "theta_error" in printed[0] and "nan" not in printed[1]  # the custom arm logs no estimate
    summary = json.loads((out / "comparison.json").read_text())
    assert summary["controller"] == mine and set(summary["runs"]) == {"paper", "custom"}
    assert summary["runs"]["paper"]["switch_count"] == 0  # the --set reached the paper's stack
    assert "switch_count" not in summary["runs"]["custom"]  # the plain CBF-QP has no switching to count
    with np.load(out / "paper" / "log.npz") as paper, np.load(out / "custom" / "log.npz") as custom:
        assert "j_star" in paper.files and "j_star" not in custom.files  # another controller flew custom/
        assert np.array_equal(paper["x"][0], custom["x"][0]) and not np.allclose(paper["u"], custom["u"])
    assert (out / "custom" / "scenario.toml").read_text().splitlines()[1].endswith(f"--controller {mine}")
    assert not (out / "paper" / "scenario.toml").read_text().startswith("# This run flew")
    for name in OVERLAY_FILES:  # the estimates drawn for the arm that logs them
        assert (out / name).is_file()
    # the same folder again, the switching comparison without plots: none of the earlier
    # comparison's products stay beside this one's (paper/ and custom/ and the overlays stayed)
    (out / "custom" / "mine.txt").write_text("not compare's")
    assert main([*argv, "--no-plots"]) == 0
    assert {p.name for p in out.iterdir()} == {"on", "off", "comparison.json", "custom"}
    assert [p.name for p in (out / "custom").iterdir()] == ["mine.txt"]  # the user's file is kept
    assert set(json.loads((out / "comparison.json").read_text())["runs"]) == {"on", "off"}


@pytest.mark.parametrize("path", ["no_such_module:Factory", "mj_transport:no_such_factory", "plain_cbf"])
def test_compare_refuses_a_controller_it_cannot_import(
    path: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", "paper", "--no-video", "--out", str(out), "--controller", path]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"mj-transport: --controller: got {path!r}; expected MODULE:ATTR")
    assert not out.exists()  # nothing run or written


def test_compare_checks_the_scenario_before_it_makes_a_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A bad scenario or override exits 2 and leaves no empty ``renders/<name>-compare/`` behind
    (the folder was made before the scenario was read)."""
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "paper"\nduration = 1.0\n[plant]\nkindd = "pointmass"\n')
    assert main(["compare", str(bad), "--no-video", "--no-plots"]) == 2
    assert main(["compare", "paper", "--plant", "nope", "--no-video", "--no-plots"]) == 2
    assert not (tmp_path / "renders").exists()


def test_compare_default_folder_is_the_scenario_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``renders/<name>-compare/`` with the scenario's ``name``, as run's ``renders/<name>/`` (it
    took the file's stem)."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "file_stem.toml"
    path.write_text('base = "paper"\nname = "given_name"\nduration = 0.05\n[plant]\nkind = "pointmass"\n')
    assert main(["compare", str(path), "--no-video", "--no-plots"]) == 0
    assert sorted(p.name for p in (tmp_path / "renders").iterdir()) == ["given_name-compare"]
    assert (tmp_path / "renders" / "given_name-compare" / "comparison.json").is_file()


@pytest.mark.parametrize("controller", [None, "plain_cbf:PlainCbf"])
def test_compare_reads_the_scenario_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, controller: str | None
) -> None:
    """The command line read (and checked) the file, then run_compare read it again for each
    arm: three reads, two with a controller. Now once: the arms are made from that scenario."""
    import mj_transport.scenario as scenario_module

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "examples"))
    reads: list[str] = []
    read = scenario_module.read_scenario_toml

    def counted(name: str) -> tuple[dict[str, object], str]:
        reads.append(name)
        return read(name)

    monkeypatch.setattr(scenario_module, "read_scenario_toml", counted)
    argv = ["compare", "paper", "--plant", "pointmass", "--duration", "0.05", "--no-video", "--no-plots"]
    assert main([*argv, "--out", str(tmp_path), *(["--controller", controller] if controller else [])]) == 0
    assert reads == ["paper"]


def test_the_arms_made_from_one_scenario_are_those_read_with_the_switching_set() -> None:
    from mj_transport.compare import SWITCHING_KEY, arm_scenarios, run_compare

    for name, o in (("paper", {}), ("deadlock", {"controller.switching.xi": 0.02, "plant.kind": "mujoco"})):
        arms = arm_scenarios(load_scenario(name, o))
        assert set(arms) == {"on", "off"}
        for key, arm in arms.items():
            assert arm == load_scenario(name, {**o, SWITCHING_KEY: key == "on"})
    with pytest.raises(ValueError, match="overrides"):
        run_compare(load_scenario("paper"), Path("unused"), {"duration": 1.0})
