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
    assert "VIOLATED" in out and "obstacle O1 " in out and "physics steps in contact" in out


TUNNEL = """name = "tunnel"
duration = 3.0
[transport]
rod_length = 1.0
rod_mass = 1.0
drone_mass = [1.0, 1.0]
start = { center = [-5.0, 0.0, 0.0], direction = [0.0, 1.0, 0.0] }
goal = { center = [5.0, 0.0, 0.0], direction = [0.0, 1.0, 0.0] }
[plant]
kind = "pointmass"
drag = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
[controller]
safety_filter = false
[[obstacles]]
center = [0.02394, 0.2, 0.0]   # on the rod's swept sheet, between two recorded states about 4 cm apart
radius = 0.015
"""


def test_the_sweep_between_recorded_states_finds_a_sphere_passed_through() -> None:
    """A rod sweeping across a small sphere between two states: both states clear it, the sweep
    does not, and its value is the exact minimum (here the segment crosses the centre) to the
    resolution; away from it the sweep equals the brute force of 10000 samples a step."""
    from mj_transport.metrics import SWEEP_RESOLUTION, swept_clearances
    from mj_transport.scenario import segment_clearances

    # drone 1 at (x, 0.5, 0), drone 2 at (x, -0.5, 0), moving along x by 4 cm a step
    xs = np.array([-0.06, -0.02, 0.02, 0.06])
    p1 = np.stack([xs, np.full(4, 0.5), np.zeros(4)], axis=1)
    p2 = np.stack([xs, np.full(4, -0.5), np.zeros(4)], axis=1)
    centers, radii = np.array([[0.0, 0.2, 0.0], [0.0, 0.2, 0.5]]), np.array([0.015, 0.2])
    at = segment_clearances(p1, p2, centers, radii)
    assert np.all(at[:, 0] > 0.0)  # every recorded state clears the small sphere
    swept = swept_clearances(p1, p2, centers, radii, at.min(axis=0))
    assert swept[1, 0] == pytest.approx(-0.015, abs=SWEEP_RESOLUTION / 2)  # through its centre in step 1
    tau = np.linspace(0.0, 1.0, 10001)[:, None]
    for k in range(3):
        brute = segment_clearances(p1[k] + tau * (p1[k + 1] - p1[k]), p2[k] + tau * (p2[k + 1] - p2[k]), centers, radii)
        exact = brute.min(axis=0)
        resolved = swept_clearances(p1, p2, centers, radii, np.inf)[k]  # every step resolved
        assert np.all(resolved >= exact - 1e-12) and np.all(resolved <= exact + SWEEP_RESOLUTION / 2)


def test_check_fails_on_the_point_mass_when_the_rod_passes_through_a_sphere_between_states(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before, the point mass's referee read the recorded states only: check said OK (least
    clearance +0.005 m) for a 1.5 cm sphere the rod crossed between two states."""
    spec = tmp_path / "tunnel.toml"
    spec.write_text(TUNNEL)
    assert main(["check", str(spec), "--out", str(tmp_path / "out")]) == 1
    out = capsys.readouterr().out
    assert "VIOLATED" in out and "between the recorded states" in out


def test_the_sweep_is_resolved_for_any_step_length_and_the_same_for_any_floor_that_needs_it() -> None:
    """Found by review: the sampled sweep capped a step at 4096 samples (a 100 m step through a
    1 cm sphere read +0.002 m) and sampled a step on a grid set by the longest candidate, so the
    metrics (floor: the states' least clearance) and the attribution (floor 0) could disagree in
    sign. Branch and bound resolves each step on its own: -0.01 to half the resolution, the same
    value for both floors."""
    from mj_transport.metrics import SWEEP_RESOLUTION, swept_clearances

    p1 = np.array([[-50.0, 0.5, 0.0], [50.0, 0.5, 0.0]])
    p2 = np.array([[-50.0, -0.5, 0.0], [50.0, -0.5, 0.0]])
    centers, radii = np.array([[0.3, 0.1, 0.0]]), np.array([0.01])
    for floor in (0.0, 10.0, np.array([49.0])):
        swept = swept_clearances(p1, p2, centers, radii, floor)
        assert -0.01 <= swept[0, 0] <= -0.01 + SWEEP_RESOLUTION / 2
    values = {float(swept_clearances(p1, p2, centers, radii, f)[0, 0]) for f in (0.0, 10.0, 49.0)}
    assert len(values) == 1
