"""The referee of a saved run (``check RUN_DIR``): the logged inputs replayed through a fresh plant,
without the controller, reproduce the recording, and an edited log or input is found."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mj_transport.cli import main
from mj_transport.errors import MjTransportError
from mj_transport.experiment import Run, simulate
from mj_transport.referee import audit
from mj_transport.scenario import load_scenario

DISTURBED = {
    "duration": 1.0,
    "plant.gust.intensity": 0.5,
    "plant.sensor_noise.position": 0.01,
    "plant.actuator_tau": 0.05,
    "plant.input_delay": 0.02,
    "plant.seed": 4,
}


def _saved(tmp_path: Path, name: str, overrides: dict) -> Path:
    run = simulate(load_scenario(name, overrides))
    return run.save(tmp_path / name)


@pytest.mark.parametrize("kind", ["mujoco", "pointmass", "quadrotor"])
def test_the_replay_of_a_disturbed_run_is_the_recording_bit_for_bit(tmp_path: Path, kind: str) -> None:
    out = _saved(tmp_path, "paper", {**DISTURBED, "plant.kind": kind})
    saved = Run.load(out)
    result = audit(saved)
    assert result.reproduced, result.differences
    assert {"x", "t", "clearance"} <= set(result.compared)
    if kind != "pointmass":  # the plants with MuJoCo's contacts and its geometric clearance
        assert {"qpos", "qvel", "contact_steps", "penetration", "geometric_clearance"} <= set(result.compared)
    # Nothing of the controller was run: the replay logged no QP, estimate or barrier.
    assert not {"theta_hat", "h", "acbf_active", "J"} & set(result.replay.log.arrays)
    assert np.array_equal(result.replay["x"], saved["x"])  # the noise acts on what the controller saw only
    assert not result.violations and not result.saved_violations


def test_an_edited_state_or_input_is_found_where_it_was_made(tmp_path: Path) -> None:
    out = _saved(tmp_path, "paper", {"duration": 0.5, "plant.kind": "pointmass"})
    run = Run.load(out)
    k = 17
    run.log.arrays["x"] = run["x"].copy()
    run.log.arrays["x"][k, 2] += 1e-12  # one coordinate of one recorded state, by a hair
    [d] = audit(run).differences
    assert (d.name, d.first_row) == ("x", k) and d.max_abs == pytest.approx(1e-12, rel=1e-3)

    run = Run.load(out)
    run.log.arrays["u"] = run["u"].copy()
    run.log.arrays["u"][k] += 5.0  # another input than the plant was handed
    found = {d.name: d for d in audit(run).differences}
    # State k + 1 is the first that the changed input reaches (positions lag velocities by a step
    # on the point mass: its clearance and rod length move a step later still, from k + 2).
    assert found["x"].first_row == k + 1 and found["x"].max_abs > 1e-3
    assert {"x", "clearance", "rod_length"} <= set(found)


def test_a_collision_replayed_is_the_same_collision(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _saved(tmp_path, "collision", {"duration": 5.0})
    run = Run.load(out)
    result = audit(run)
    assert result.reproduced
    assert result.violations and result.violations == result.saved_violations
    assert run.metrics["contacts"] > 0 and result.replay.metrics["contacts"] == run.metrics["contacts"]
    capsys.readouterr()
    assert main(["check", str(out)]) == 1
    text = capsys.readouterr().out
    assert "VIOLATED" in text and "NOT REPRODUCED" not in text and "differs" not in text


def test_check_of_a_saved_run_reports_an_edit_and_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    assert main(["run", "paper", "--plant", "pointmass", "--duration", "0.3", "--no-video", "--no-plots",
                 "--out", str(out)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["check", str(out)]) == 0
    text = capsys.readouterr().out
    assert "series compared are equal to the log's" in text and text.rstrip().endswith("every clearance positive")
    # metrics.json edited to claim an obstacle was entered: the replay's verdict stands, and the disagreement is said
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["min_clearance"][1] = -0.25
    (out / "metrics.json").write_text(json.dumps(metrics))
    assert main(["check", str(out)]) == 0
    text = capsys.readouterr().out
    assert "the saved metrics.json's verdict differs: 1 violation(s) there, 0 in the replay" in text
    assert "VIOLATED" not in text
    # the log's states edited: not reproduced
    with np.load(out / "log.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["x"][5:, 0] += 0.5
    np.savez(out / "log.npz", **arrays)
    assert main(["check", str(out)]) == 1
    text = capsys.readouterr().out
    assert "NOT REPRODUCED" in text and "x: differs by up to 0.5 from row 5 (t = 0.05 s)" in text


def test_check_of_a_saved_run_refuses_what_would_change_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    assert main(["run", "paper", "--plant", "pointmass", "--duration", "0.05", "--no-video", "--no-plots",
                 "--out", str(out)]) == 0  # fmt: skip
    for extra in (["--plant", "mujoco"], ["--set", "controller.u_max=3"], ["--out", str(tmp_path / "o")]):
        capsys.readouterr()
        assert main(["check", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "RUN_DIR" in err and "replayed as it was recorded" in err
    (out / "log.npz").unlink()
    assert main(["check", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "log.npz" in err


def test_a_log_without_its_inputs_cannot_be_replayed(tmp_path: Path) -> None:
    run = Run.load(_saved(tmp_path, "paper", {"duration": 0.05, "plant.kind": "pointmass"}))
    run.log.arrays["u"] = run["u"][:-1]
    with pytest.raises(MjTransportError, match=r"expected u of shape \(5, 6\).*got shape \(4, 6\)"):
        audit(run)


@pytest.mark.parametrize(
    ("value", "said"),
    [(float("nan"), r"input u is not finite at row 10 \(t = 0\.100 s\)"), (1e12, "plant diverged in the replay")],
)
def test_an_input_no_plant_could_have_flown_is_not_reproduced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], value: float, said: str
) -> None:
    """A logged input that is not finite, or one that makes the plant diverge, cannot come from a
    finished run: NOT REPRODUCED, exit 1, one line (it blamed a controller, which no replay has,
    or advised lowering plant.physics_dt)."""
    out = _saved(tmp_path, "paper", {"duration": 0.3, "plant.kind": "pointmass" if value != value else "mujoco"})
    run = Run.load(out)
    run.log.arrays["u"] = run["u"].copy()
    run.log.arrays["u"][10, 0] = value
    with pytest.raises(MjTransportError, match=f"^NOT REPRODUCED: .*{said}") as caught:
        audit(run)
    assert "controller" not in str(caught.value)
    with np.load(out / "log.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["u"][10, 0] = value
    np.savez(out / "log.npz", **arrays)
    capsys.readouterr()
    assert main(["check", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mj-transport: NOT REPRODUCED")


def test_a_log_without_its_states_is_not_passed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A log stripped to its inputs compares no series: the replay cannot vouch for it (it said
    'the 0 series compared are equal to the log's' and OK, exit 0)."""
    out = _saved(tmp_path, "paper", {"duration": 0.05, "plant.kind": "pointmass"})
    with np.load(out / "log.npz") as z:
        u, t = z["u"], z["t"]
    np.savez(out / "log.npz", u=u, t=t)
    with pytest.raises(MjTransportError, match="the log holds no states x to compare the replay with"):
        audit(Run.load(out))
    capsys.readouterr()
    assert main(["check", str(out)]) == 1
    captured = capsys.readouterr()
    assert "OK" not in captured.out and len(captured.err.strip().splitlines()) == 1


def test_a_bare_bundled_name_runs_the_scenario_even_beside_a_folder_of_that_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", "paper", "--plant", "pointmass", "--duration", "0.05", "--no-video", "--no-plots",
                 "--out", "paper"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["check", "paper", "--plant", "pointmass", "--duration", "0.05", "--out", "fresh"]) == 0
    assert "replayed" not in capsys.readouterr().out and (tmp_path / "fresh" / "metrics.json").is_file()
    assert main(["check", "./paper"]) == 0
    assert "replayed the 5 logged inputs" in capsys.readouterr().out


def test_a_series_of_another_shape_is_named_with_both_shapes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _saved(tmp_path, "paper", {"duration": 0.05, "plant.kind": "pointmass"})
    with np.load(out / "log.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["clearance"] = arrays["clearance"][:, :3]  # one obstacle's column gone
    np.savez(out / "log.npz", **arrays)
    [d] = audit(Run.load(out)).differences
    assert d.name == "clearance" and d.shapes == ((6, 3), (6, 4)) and d.first_row is None
    capsys.readouterr()
    assert main(["check", str(out)]) == 1
    assert "clearance: shape (6, 3) in the log, (6, 4) in the replay" in capsys.readouterr().out
