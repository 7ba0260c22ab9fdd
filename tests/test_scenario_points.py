"""Start and goal: points within 1 mm of one rod length, placed exactly; the pose form."""

from __future__ import annotations

import logging
from pathlib import Path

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


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def test_a_scenario_on_a_base_takes_the_rest_from_it(tmp_path: Path) -> None:
    """Tables merge key by key, arrays replace, bases chain, names are the file's own."""
    _write(tmp_path, "mid.toml", 'base = "paper"\nduration = 5.0\n[plant]\nkind = "pointmass"\n')
    top = _write(
        tmp_path,
        "top.toml",
        'base = "mid.toml"\n[controller]\nu_max = 8.0\n[[obstacles]]\ncenter = [0.0, 0.0, 0.0]\nradius = 0.5\n',
    )
    s, paper = load_scenario(str(top)), load_scenario("paper")
    assert (s.name, s.duration, s.plant.kind, s.controller.u_max) == ("top", 5.0, "pointmass", 8.0)
    assert len(s.obstacles) == 1 and s.obstacles[0].radius == 0.5
    assert s.transport == paper.transport and s.plant.drag == paper.plant.drag  # from the base
    assert s.controller.estimation == paper.controller.estimation  # a table merged, not replaced
    assert "based on mid.toml" in s.description


@pytest.mark.parametrize(
    ("files", "message"),
    [
        ({"a.toml": 'base = "b.toml"\n', "b.toml": 'base = "a.toml"\n'}, "cycle"),
        ({"a.toml": "base = 3\n"}, "bundled scenario name"),
        ({"a.toml": 'base = "nosuch.toml"\n'}, "no such file"),
        ({"a.toml": 'base = "nosuch"\n'}, "bundled name"),
    ],
)
def test_a_bad_base_names_the_field(tmp_path: Path, files: dict[str, str], message: str) -> None:
    for name, text in files.items():
        _write(tmp_path, name, text)
    with pytest.raises(ScenarioError, match=message) as exc:
        load_scenario(str(tmp_path / "a.toml"))
    assert exc.value.field == "base"


def test_segment_clearance_known_distances_and_the_batch_equals_each_state() -> None:
    """Segment (0,0,0)-(2,0,0): a sphere beside its middle, one past an end, one it passes
    through, and a segment of zero length; then K random segments at once equal one by one and
    the least distance over 20001 points of each segment (to 1e-6)."""
    from mj_transport.scenario import segment_clearance, segment_clearances

    p1, p2 = np.array([0.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])
    centers = np.array([[1.0, 1.0, 0.0], [3.0, 0.0, 0.0], [0.5, 0.1, 0.0]])
    radii = np.array([0.5, 0.25, 0.3])
    np.testing.assert_allclose(segment_clearance(p1, p2, centers, radii), [0.5, 0.75, -0.2], atol=1e-15)
    assert segment_clearance(p1, p2, centers[0], 0.5) == pytest.approx(0.5)
    assert segment_clearance(p1, p1, [0.0, 3.0, 4.0], 1.0) == pytest.approx(4.0)  # zero length: a point
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    c, r = rng.normal(size=(7, 3)), rng.random(7)
    batch = segment_clearances(a, b, c, r)
    assert batch.shape == (50, 7)
    for k in range(50):
        np.testing.assert_array_equal(batch[k], segment_clearance(a[k], b[k], c, r))
        pts = b[k] + np.linspace(0.0, 1.0, 20001)[:, None] * (a[k] - b[k])
        brute = np.linalg.norm(pts[:, None, :] - c[None], axis=2).min(axis=0) - r
        np.testing.assert_allclose(batch[k], brute, atol=1e-6)


def test_a_written_scenario_reads_back_to_the_same_points() -> None:
    """Poses and points off by up to 1 mm, read, written and read again: the same bits (so that
    `run DIR/scenario.toml` repeats a run); re-centring points already one rod length apart to
    rounding would move them by ulps on every read."""
    from mj_transport.scenario import parse_scenario, read_scenario_toml, scenario_to_dict

    base, source = read_scenario_toml("paper")
    rng = np.random.default_rng(5)
    read = 0
    for trial in range(200):
        rod = float(rng.uniform(0.3, 3.0))
        center = rng.uniform(-5.0, 5.0, 3).round(3).tolist()
        direction = rng.normal(size=3).round(3).tolist()
        if trial % 2:
            start: object = {"center": center, "direction": direction}
        else:
            d = np.asarray(direction) / np.linalg.norm(direction) * (rod + rng.uniform(-9e-4, 9e-4))
            start = [np.round(center, 4).tolist(), np.round(np.asarray(center) + d, 4).tolist()]
        goal = {"center": [3.5, 4.0, 4.0], "direction": rng.normal(size=3).round(3).tolist()}
        transport = {**base["transport"], "rod_length": rod, "start": start, "goal": goal}
        raw = {**base, "transport": transport, "obstacles": []}
        try:
            first = parse_scenario(raw, source)
        except ScenarioError:  # rounding to 0.1 mm put the points past the 1 mm tolerance
            continue
        read += 1
        again = parse_scenario(scenario_to_dict(first), source)
        assert again.transport.start == first.transport.start and again.transport.goal == first.transport.goal
    assert read > 150


@pytest.mark.parametrize("rod", [0.0, -1.0, 1e-300, 5e-4, 1e-3])
def test_a_rod_of_1_mm_or_less_is_rejected_naming_the_rod_length(rod: float) -> None:
    """Start and goal are checked to 1 mm, so a rod this short would admit both drones at one
    point (the drone-drone vector zero, which the ACBF rows divide by)."""
    same = [[-4.0, -5.0, -5.0], [-4.0, -5.0, -5.0]]
    with pytest.raises(ScenarioError) as err:
        load_scenario("paper", {"transport.rod_length": rod, "transport.start": same})
    assert err.value.field == "transport.rod_length" and "more than 0.001 m" in err.value.allowed


def test_a_rod_just_over_1_mm_is_accepted_and_its_drones_never_coincide() -> None:
    s = load_scenario(
        "paper",
        {
            "transport.rod_length": 0.0011,
            "transport.start": {"center": [-3.5, -5.0, -5.0], "direction": [1.0, 0.0, 0.0]},
            "transport.goal": [[3.5, 4.0, 4.0], [3.5011, 4.0, 4.0]],
        },
    )
    assert gap(s.transport.start) == pytest.approx(0.0011) and gap(s.transport.goal) == pytest.approx(0.0011)
    with pytest.raises(ScenarioError) as err:  # one point for both: more than 1 mm off 1.1 mm
        load_scenario("paper", {"transport.rod_length": 0.0011, "transport.start": [[0.0, 0.0, 0.0]] * 2})
    assert err.value.field == "transport.start"


def test_numpy_and_tuple_overrides_are_read_as_plain_values_and_a_table_replaces_the_files() -> None:
    plain = load_scenario(
        "wind",
        {
            "plant.drag": [1.0] * 6,
            "plant.wind": [0.1, 0, 0],
            "plant.seed": 3,
            "controller.switching.enabled": False,
            "controller.model.drone_mass": [1.2, 0.9],
        },
    )
    given = load_scenario(
        "wind",
        {
            "plant.drag": np.full(6, 1.0),  # were refused: "got [1.0, ...]; expected a list of 6 numbers"
            "plant.wind": (0.1, 0, 0),
            "plant.seed": np.int64(3),  # "got 3; expected a non-negative integer"
            "controller.switching": {"enabled": np.bool_(False)},
            "controller.model": {"drone_mass": (np.float64(1.2), np.array(0.9))},
        },
    )
    assert given == plain
    assert type(given.plant.seed) is int
    # a table replaces the file's table whole: wind.toml's plant.wind is dropped, drag is required
    with pytest.raises(ScenarioError, match=r"^plant\.drag: got None; missing"):
        load_scenario("wind", {"plant": {"kind": np.str_("mujoco")}})
    assert load_scenario("wind", {"plant": {"kind": "mujoco", "drag": np.ones(6)}}).plant.wind == (0.0, 0.0, 0.0)
