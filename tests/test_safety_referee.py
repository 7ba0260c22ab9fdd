"""MuJoCo as the referee: the paper run touches nothing; a run without the filter does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mj_transport.cli import main


def test_paper_on_mujoco_is_safe_and_arrives(paper_mujoco, paper_mujoco_no_switching) -> None:
    for run, m in (paper_mujoco, paper_mujoco_no_switching):
        assert m["plant"] == "mujoco"
        assert m["contacts"] == 0 and m["other_contact_steps"] == 0
        assert all(c > 0 for c in m["min_clearance"])
        assert all(c > 0 for c in m["geometric_clearance"])  # measured by mj_geomDistance
        assert m["arrival_time"] is not None and m["arrival_time"] < 30.0
        assert abs(m["rod_length_max"] - 1.0) < 1e-9  # the kinematic tree keeps the rod rigid
        assert m["rod_axial_load_max"] > 0.0
        assert np.all(np.isfinite(run["rod_axial_load"]))
    _, on = paper_mujoco
    _, off = paper_mujoco_no_switching
    assert on["theta_error"] < 0.2
    assert on["arrival_time"] <= off["arrival_time"] + 0.5  # switching no later, within 0.5 s


def test_geometric_clearance_is_below_segment_clearance(paper_mujoco) -> None:
    run, m = paper_mujoco
    geo = run["geometric_clearance"]
    seg = run["clearance"]
    # The drones' collision spheres reach collision_radius beyond the segment, never more.
    assert np.all(geo >= seg - m["collision_radius"] - 1e-9)
    assert np.all(geo <= seg + 1e-9)


def test_check_passes_on_paper(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "paper", "--duration", "10", "--out", str(tmp_path)]) == 0
    assert "OK" in capsys.readouterr().out


def test_check_fails_when_the_filter_is_off(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "collision", "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "VIOLATED" in out and "obstacle 0" in out and "physics steps in contact" in out
