"""Start and goal: points within 1 mm of one rod length, placed exactly; the pose form."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from mj_transport.errors import ScenarioError
from mj_transport.scenario import load_scenario

L = 1.0  # the paper scenario's rod length [m]


def gap(pts: tuple) -> float:
    return float(np.linalg.norm(np.subtract(pts[1], pts[0])))


def test_points_within_1_mm_are_placed_one_rod_length_apart_about_their_midpoint(
    caplog: pytest.LogCaptureFixture,
) -> None:
    given = [[-4.0, -5.0, -5.0], [-3.0004, -5.0003, -5.0]]  # 0.99960 m apart: hand-written, 4 decimals
    with caplog.at_level(logging.INFO, logger="mj_transport.scenario"):
        s = load_scenario("paper", {"transport.start": given})
    start = np.asarray(s.transport.start)
    assert gap(s.transport.start) == pytest.approx(L, abs=1e-12)
    assert np.allclose(start.mean(axis=0), np.mean(given, axis=0), atol=1e-12)  # same midpoint
    d = np.subtract(given[1], given[0])
    assert np.allclose(start[1] - start[0], L * d / np.linalg.norm(d), atol=1e-12)  # same direction
    lines = [r for r in caplog.records if "transport.start" in r.getMessage()]
    assert len(lines) == 1 and lines[0].levelno == logging.WARNING
    assert "placed 1 m apart" in lines[0].getMessage()


def test_exact_points_are_kept_and_not_logged(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="mj_transport.scenario"):
        s = load_scenario("paper")
    assert s.transport.start == ((-4.0, -5.0, -5.0), (-3.0, -5.0, -5.0))
    assert not [r for r in caplog.records if "apart" in r.getMessage()]


@pytest.mark.parametrize("second", [[-2.9989, -5.0, -5.0], [-3.0011, -5.0, -5.0]])
def test_points_more_than_1_mm_off_are_rejected(second: list[float]) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper", {"transport.start": [[-4.0, -5.0, -5.0], second]})
    assert err.value.field == "transport.start" and "1 mm" in err.value.allowed


def test_pose_form_places_the_drones_along_the_normalised_direction() -> None:
    pose = {"center": [-3.5, -5.0, -5.0], "direction": [2.0, 0.0, 0.0]}
    s = load_scenario(
        "paper", {"transport.start": pose, "transport.goal": {"center": [3.5, 4, 4], "direction": [3, 4, 0]}}
    )
    assert s.transport.start == ((-4.0, -5.0, -5.0), (-3.0, -5.0, -5.0))
    goal = np.asarray(s.transport.goal)
    assert np.allclose(goal[0], [3.5 - 0.3, 4.0 - 0.4, 4.0]) and np.allclose(goal[1], [3.5 + 0.3, 4.0 + 0.4, 4.0])


@pytest.mark.parametrize(
    ("pose", "field"),
    [
        ({"center": [0.0, 0.0, 5.0], "direction": [0.0, 0.0, 0.0]}, "transport.start.direction"),
        ({"center": [0.0, 0.0, 5.0]}, "transport.start.direction"),
        ({"center": [0.0, 0.0], "direction": [1.0, 0.0, 0.0]}, "transport.start.center"),
        ({"center": [0.0, 0.0, 5.0], "direction": [1.0, 0.0, 0.0], "axis": 1}, "transport.start.axis"),
    ],
)
def test_bad_poses_name_the_field(pose: dict, field: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper", {"transport.start": pose})
    assert err.value.field == field
