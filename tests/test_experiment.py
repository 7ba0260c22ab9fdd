"""The experiment API: simulate -> Run, save/load, resolved scenarios, custom controllers, render RUN_DIR."""

from __future__ import annotations

import ast
import dataclasses
import json
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controllers import ControllerConfig
from mj_transport.experiment import Run, simulate, write_scenario
from mj_transport.scenario import bundled_scenarios, load_scenario, parse_scenario, scenario_to_dict

ROOT = Path(__file__).resolve().parents[1]

DISTURBED = {
    "plant.gust.intensity": 0.3,
    "plant.gust.time_constant": 0.4,
    "plant.drag_schedule": [[0.5, [0.5] * 6]],
    "plant.sensor_noise.position": 0.01,
    "plant.actuator_tau": 0.02,
    "plant.input_delay": 0.02,
    "plant.seed": 11,
    "controller.model.drone_mass": [1.1, 0.9],
    "controller.model.rod_mass": 0.8,
}


@pytest.mark.parametrize("name", bundled_scenarios())
def test_resolved_scenario_round_trips(name: str, tmp_path: Path) -> None:
    s = load_scenario(name)
    assert parse_scenario(scenario_to_dict(s)) == s
    write_scenario(s, tmp_path / "s.toml")
    assert load_scenario(str(tmp_path / "s.toml")) == s


def test_resolved_scenario_with_every_disturbance_round_trips(tmp_path: Path) -> None:
    s = load_scenario("paper", DISTURBED)
    write_scenario(s, tmp_path / "s.toml")
    again = load_scenario(str(tmp_path / "s.toml"))
    assert again == s
    assert again.believed.drone_mass == (1.1, 0.9)
    raw = tomllib.loads((tmp_path / "s.toml").read_text())
    assert raw["controller"]["estimation"]["models"] == 101  # defaults written out


def test_run_save_load_round_trips(tmp_path: Path) -> None:
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 1.0, **DISTURBED}))
    run.save(tmp_path / "r")
    back = Run.load(tmp_path / "r")
    assert back.scenario == run.scenario
    assert back.metrics == json.loads(json.dumps(run.metrics))
    assert set(back.log.arrays) == set(run.log.arrays)
    for k, v in run.log.arrays.items():
        assert np.array_equal(back.log.arrays[k], v), k
    assert back.log.collision_radius == run.log.collision_radius


def test_saved_scenario_reruns_the_same_run_bit_for_bit(tmp_path: Path) -> None:
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 1.0, **DISTURBED}))
    run.save(tmp_path / "r", log=False)
    again = simulate(load_scenario(str(tmp_path / "r" / "scenario.toml")))
    assert np.array_equal(again["x"], run["x"])
    assert np.array_equal(again["u"], run["u"])


def test_load_names_the_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"metrics\.json"):
        Run.load(tmp_path)


class _Hold:
    """A controller that only holds position against gravity-compensated model: u = -k v."""

    def __init__(self, config: ControllerConfig, x0: np.ndarray, dt: float) -> None:
        self.config = config

    def step(self, x: np.ndarray) -> np.ndarray:
        return -2.0 * np.concatenate((x[3:6], x[9:12]))


def test_a_custom_controller_meets_the_same_plant_and_metrics() -> None:
    run = simulate(load_scenario("paper", {"plant.kind": "mujoco", "duration": 0.5}), controller=_Hold)
    assert np.allclose(run["u"], 0.0)  # at rest it holds still
    assert run.metrics["contacts"] == 0
    assert "switch_count" not in run.metrics  # nothing the controller did not report
    assert run.metrics["geometric_clearance"]  # the referee still measures


def test_nothing_imports_the_cli() -> None:
    for path in (ROOT / "mj_transport").rglob("*.py"):
        if path.name == "cli.py" or path.relative_to(ROOT).as_posix() == "mj_transport/__main__.py":
            continue  # python -m mj_transport: the command itself
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert node.module != "mj_transport.cli", path
                assert not (node.module == "mj_transport" and any(a.name == "cli" for a in node.names)), path


def test_same_seed_same_run_on_mujoco() -> None:
    s = load_scenario("paper", {"plant.kind": "mujoco", "duration": 0.5, **DISTURBED})
    a, b = simulate(s), simulate(s)
    assert np.array_equal(a["x"], b["x"])
    assert dataclasses.asdict(a.scenario) == dataclasses.asdict(b.scenario)


def test_render_run_dir_matches_the_video_of_the_original_run(tmp_path: Path) -> None:
    import imageio.v3 as iio

    from mj_transport.cli import main

    args = ["--duration", "0.3", "--no-plots", "--resolution", "96x64", "--fps", "10"]
    assert main(["run", "paper", "--plant", "pointmass", "--out", str(tmp_path / "a"), *args]) == 0
    assert main(["render", str(tmp_path / "a"), "--out", str(tmp_path / "b"), *args[2:]]) == 0
    first = iio.imread(tmp_path / "a" / "video.mp4")
    again = iio.imread(tmp_path / "b" / "video.mp4")
    assert first.shape == again.shape and first.shape[0] == 3
    assert np.array_equal(first, again)


def test_render_of_a_folder_that_is_no_run_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mj_transport.cli import main

    assert main(["render", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "RUN_DIR" in err[0]


def test_the_example_controller_runs_through_simulate() -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("plain_cbf", ROOT / "examples" / "plain_cbf.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 3.0}), controller=mod.PlainCbf)
    assert min(run.metrics["min_clearance"]) > 0.0
    assert str(run["controller"]) == run.metrics["controller"] == "plain_cbf:PlainCbf"  # the log names it
    paper = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.1}))
    assert paper.metrics["controller"] == "paper"
    goal = np.asarray(run.scenario.transport.goal)
    start_err = np.linalg.norm(run["x"][0, 0:3] - goal[0])
    assert np.linalg.norm(run["x"][-1, 0:3] - goal[0]) < start_err - 1.0  # it made progress toward the goal


def test_a_custom_controller_that_stalls_at_a_barrier_is_deadlocked_too() -> None:
    """The deadlock metric reads the true states' barrier values, which every run has: the
    example controller stalled in front of `deadlock`'s sphere is deadlocked like the paper's
    stack (before: no deadlock keys without the paper's log of h, and a campaign outcome of
    no_arrival for the baseline)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("plain_cbf", ROOT / "examples" / "plain_cbf.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sc = load_scenario("deadlock", {"plant.kind": "pointmass", "controller.deadlock.enabled": False, "duration": 12.0})
    paper, plain = simulate(sc), simulate(sc, controller=mod.PlainCbf)
    assert "h" not in plain.log.arrays  # the example logs no barrier values of its own
    for run in (paper, plain):
        assert run.metrics["arrival_time"] is None
        assert run.metrics["deadlocked"] and run.metrics["deadlock_time"] > 2.0


class _Odd:
    """A custom controller returning ``make(step)`` at each step."""

    make: Any = None

    def __init__(self, config: ControllerConfig, x0: np.ndarray, dt: float) -> None:
        self.k = 0

    def step(self, x: np.ndarray) -> Any:
        self.k += 1
        return type(self).make(self.k)


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda k: np.zeros(5), "shape (5,)"),
        (lambda k: np.array([np.nan, 0, 0, 0, 0, 0]) if k > 3 else np.zeros(6), "t = 0.030 s"),
        (lambda k: np.zeros((2, 3)), "shape (2, 3)"),
        (lambda k: None, "returned a NoneType"),
        (lambda k: {"u": np.zeros(6)}, "returned a dict"),
    ],
)
def test_a_custom_controllers_bad_input_is_its_error_not_a_plant_divergence(make: Any, words: str) -> None:
    """Before, a wrong shape or a NaN from a custom controller reached the plant and was a
    PlantDivergedError (a campaign's 'diverged'); now it is a ControllerError naming the time
    and what came back, which a campaign counts as 'error'."""
    from mj_transport.errors import ControllerError, RunDivergedError

    ctl = type("Odd", (_Odd,), {"make": staticmethod(make)})
    with pytest.raises(ControllerError, match=re.escape(words)) as exc:
        simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.2}), controller=ctl)
    assert not isinstance(exc.value, RunDivergedError)


def test_a_custom_controller_may_mix_bare_inputs_and_step_objects() -> None:
    """An array at some steps and an object with u at others: logged as one input series (was
    numpy's 'inhomogeneous shape' after the run)."""
    from types import SimpleNamespace

    ctl = type(
        "Mixed",
        (_Odd,),
        {"make": staticmethod(lambda k: np.full(6, 0.1) if k % 2 else SimpleNamespace(u=np.full(6, 0.1)))},
    )
    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.2}), controller=ctl)
    assert run["u"].shape == (20, 6) and np.all(run["u"] == 0.1)


def test_a_point_s_gives_a_finite_bound_ratio_and_valid_json(tmp_path: Path) -> None:
    """theta_min = theta_max = the truth: phi = 0 and every estimate exact, so Lemma 1's ratio is 0
    (0/0 defined as the bound holding), and metrics.json is strict JSON."""
    point = {"plant.kind": "pointmass", "duration": 0.3}
    point |= {"controller.estimation.theta_min": [1.0] * 6, "controller.estimation.theta_max": [1.0] * 6}
    run = simulate(load_scenario("paper", point))
    assert run.metrics["bound_ratio_max"] == 0.0 and run.metrics["phi_final"] == 0.0
    run.save(tmp_path)
    json.loads((tmp_path / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(f"JSON has {c}"))


def test_metrics_json_has_null_for_non_finite_numbers_and_check_flags_a_nan_clearance() -> None:
    from mj_transport.experiment import json_safe, violations

    assert json_safe({"a": float("nan"), "b": [1.0, float("inf")], "c": (2, "x")}) == {
        "a": None,
        "b": [1.0, None],
        "c": [2, "x"],
    }
    s = load_scenario("paper", {"plant.kind": "pointmass"})
    metrics = {"min_clearance": [0.4, float("nan"), None, 0.2], "min_clearance_time": [1.0, 2.0, 3.0, 4.0]}
    found = violations(metrics, s)
    assert len(found) == 2 and all("not a number" in f for f in found)


def test_a_run_into_a_used_folder_leaves_none_of_the_earlier_runs_products(tmp_path: Path) -> None:
    from mj_transport.cli import main

    args = ["run", "paper", "--plant", "pointmass", "--duration", "0.05", "--out", str(tmp_path)]
    assert main([*args, "--no-video", "--no-plots"]) == 0
    (tmp_path / "video.mp4").write_bytes(b"an earlier run's video")
    (tmp_path / "rod.png").write_bytes(b"an earlier run's plot")
    (tmp_path / "notes.txt").write_text("the user's own file")
    assert main([*args, "--no-video", "--no-plots"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.npz", "metrics.json", "notes.txt", "scenario.toml"]


def test_check_names_obstacles_as_the_plots_and_the_video_do() -> None:
    """check's lines name an obstacle O1, O2, ... as every plot, the video's HUD and the README do
    (they said "obstacle 0" for the plots' O1, so a researcher looked at the wrong sphere)."""
    from mj_transport.experiment import violations

    s = load_scenario("paper", {"plant.kind": "mujoco"})
    metrics = {
        "min_clearance": [0.4, 0.4, -0.1, 0.4],
        "min_clearance_time": [1.0, 2.0, 3.0, 4.0],
        "geometric_clearance": [0.3, 0.3, -0.2, 0.3],
        "contact_steps_per_obstacle": [0, 0, 5, 0],
        "first_contact_time": [None, None, 3.0, None],
        "max_penetration": [0.0, 0.0, 0.01, 0.0],
    }
    found = violations(metrics, s)
    assert len(found) == 3 and all(re.match(r"obstacle O3\b", line) for line in found), found
    assert "obstacles[2]" in found[-1] and str(list(s.obstacles[2].center)) in found[-1]


def test_check_counts_a_floor_contact_as_a_violation() -> None:
    from mj_transport.experiment import violations

    s = load_scenario("paper", {"plant.kind": "mujoco"})
    safe = {"min_clearance": [0.4] * 4, "min_clearance_time": [1.0] * 4, "contact_steps_per_obstacle": [0] * 4}
    assert violations({**safe, "other_contact_steps": 0}, s) == []
    (found,) = violations({**safe, "other_contact_steps": 354}, s)
    assert "floor" in found and "354" in found


def test_a_controller_step_that_is_no_input_and_plant_signals_that_shadow_a_series_are_refused() -> None:
    import dataclasses

    from mj_transport.loop import simulate as record
    from mj_transport.plants import registry
    from mj_transport.plants.pointmass import PointMassPlant
    from mj_transport.scenario import load_scenario

    scenario = load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.05})

    class Dict:
        def __init__(self, config: object, x0: object, dt: float) -> None: ...

        def step(self, x: object) -> dict[str, list[float]]:
            return {"u": [0.0] * 6}

    with pytest.raises(TypeError, match="returned a dict: expected an input"):
        record(scenario, controller=Dict)

    class Shadowing(PointMassPlant):
        def signals(self) -> dict[str, np.ndarray]:
            return {"u": np.zeros(6)}

    kind = registry.PlantKind(name="shadowing", factory=Shadowing)
    registry.register(kind)
    try:
        with pytest.raises(ValueError, match=r"signals\(\) name series the run already logs: u"):
            record(dataclasses.replace(scenario, plant=dataclasses.replace(scenario.plant, kind="shadowing")))
        with pytest.raises(ValueError, match="options_table and parse_options go together"):
            registry.register(registry.PlantKind(name="half", factory=Shadowing, options_table="half"))
    finally:
        del registry._KINDS["shadowing"]


# --- a plant kind's options that hold None (TOML has no null) -----------------------------------


@dataclasses.dataclass(frozen=True)
class _LimitOptions:
    """A third-party kind's options: ``limit`` None means no limit."""

    gain: float = 1.0
    limit: float | None = None
    stages: tuple[float | None, ...] = (1.0,)


def _read_limit(raw: object, path: str) -> _LimitOptions:
    """Reads a missing ``limit`` as None: that None round-trips."""
    from mj_transport.errors import ScenarioError

    assert isinstance(raw, dict)
    for key in raw:
        if key not in ("gain", "limit", "stages"):
            raise ScenarioError(f"{path}.{key}", raw[key], "unknown key; allowed here: gain, limit, stages")
    return _LimitOptions(float(raw.get("gain", 1.0)), raw.get("limit"), tuple(raw.get("stages", (1.0,))))


def _read_limit_off(raw: object, path: str) -> _LimitOptions:
    """Reads ``limit = "off"`` as None but a missing ``limit`` as 5.0: that None cannot round-trip."""
    assert isinstance(raw, dict)
    limit = raw.get("limit", 5.0)
    return _LimitOptions(float(raw.get("gain", 1.0)), None if limit == "off" else float(limit))


@pytest.fixture()
def limit_kinds():
    """Registers the two kinds (point-mass plants with an options table) for one test."""
    from mj_transport.plants import registry

    factory = "mj_transport.plants.pointmass:PointMassPlant"
    for name, parse in (("limited", _read_limit), ("limited_off", _read_limit_off)):
        registry.register(
            registry.PlantKind(
                name=name, factory=factory, options_table=name, parse_options=parse, keys=("gain", "limit")
            )
        )
    try:
        yield
    finally:
        for name in ("limited", "limited_off"):
            del registry._KINDS[name]


def test_options_holding_none_are_saved_and_read_back_the_same(tmp_path: Path, limit_kinds: None) -> None:
    """Saving the resolved scenario.toml of such a run raised TypeError (NoneType is not TOML
    serializable) after the run, and the folder kept nothing: the None is now left out of the
    table, which reads back as None, and the saved run reruns the same scenario."""
    from mj_transport.cli import main

    out = tmp_path / "run"
    args = ["run", "paper", "--plant", "limited", "--duration", "0.05", "--no-video", "--no-plots"]
    assert main([*args, "--set", "plant.limited.gain=2.0", "--out", str(out)]) == 0
    saved = tomllib.loads((out / "scenario.toml").read_text())
    assert saved["plant"]["limited"] == {"gain": 2.0, "stages": [1.0]}
    s = load_scenario("paper", {"plant.kind": "limited", "duration": 0.05, "plant.limited.gain": 2.0})
    assert s.plant.options == _LimitOptions(2.0, None)
    assert Run.load(out).scenario == s and parse_scenario(scenario_to_dict(s)) == s


def test_options_whose_none_reads_back_otherwise_are_refused_before_the_run(
    tmp_path: Path, limit_kinds: None, capsys: pytest.CaptureFixture[str]
) -> None:
    """A None a saved scenario.toml cannot give back (the missing key reads as 5.0) is one line
    at load naming the key, exit 2, nothing run: not a failure after the run."""
    from mj_transport.cli import main
    from mj_transport.errors import ScenarioError

    with pytest.raises(ScenarioError, match="reads this key as None, which TOML cannot write") as exc:
        load_scenario("paper", {"plant.kind": "limited_off", "plant.limited_off.limit": "off"})
    assert exc.value.field == "plant.limited_off.limit" and "reads as 5.0" in exc.value.allowed
    assert load_scenario("paper", {"plant.kind": "limited_off"}).plant.options == _LimitOptions(1.0, 5.0)
    out = tmp_path / "run"
    args = ["run", "paper", "--plant", "limited_off", "--set", "plant.limited_off.limit='off'", "--no-video"]
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mj-transport: plant.limited_off.limit: got None;")
    assert not out.exists()


def test_a_finished_run_whose_scenario_toml_cannot_be_written_keeps_its_metrics_and_log(
    tmp_path: Path, limit_kinds: None
) -> None:
    """A scenario built around the parser (a None inside a list, which no table can leave out):
    Run.save still writes metrics.json and log.npz, removes an earlier run's scenario.toml, and
    then says what it could not write."""
    from mj_transport.errors import MjTransportError

    s = load_scenario("paper", {"plant.kind": "limited", "duration": 0.05})
    s = dataclasses.replace(s, plant=dataclasses.replace(s.plant, options=_LimitOptions(stages=(1.0, None))))
    run = simulate(s)
    (tmp_path / "scenario.toml").write_text("# an earlier run's\n")
    (tmp_path / "metrics.json").write_text("{}")
    with pytest.raises(
        MjTransportError, match=r"scenario\.toml: not written, .*metrics\.json and log\.npz are written"
    ):
        run.save(tmp_path)
    assert not (tmp_path / "scenario.toml").exists()
    assert json.loads((tmp_path / "metrics.json").read_text())["arrival_time"] == run.metrics["arrival_time"]
    with np.load(tmp_path / "log.npz") as z:
        assert z["x"].shape == run["x"].shape


def test_a_run_that_stops_leaves_no_earlier_run_in_its_folder(tmp_path: Path) -> None:
    """Found by review: a diverged run left the folder's earlier run (metrics, log, scenario of
    another duration and step) for render and Run.load to present as this one. Now the folder
    holds this attempt's scenario and failed.txt with the reason, and a finished run there
    removes the note again."""
    from mj_transport.cli import main
    from mj_transport.experiment import FAILED_FILE, Run

    out = tmp_path / "run"
    base = ["run", "paper", "--plant", "pointmass", "--no-video", "--no-plots", "--out", str(out)]
    assert main([*base, "--duration", "1"]) == 0
    assert main([*base, "--dt", "0.5", "--duration", "10"]) == 1
    assert sorted(p.name for p in out.iterdir()) == [FAILED_FILE, "scenario.toml"]
    assert "control_dt = 0.5" in (out / "scenario.toml").read_text()
    assert "identification diverged" in (out / FAILED_FILE).read_text()
    with pytest.raises(FileNotFoundError, match="stopped"):
        Run.load(out)
    assert main([*base, "--duration", "1"]) == 0
    assert not (out / FAILED_FILE).exists() and Run.load(out).scenario.duration == 1.0


def test_compute_metrics_takes_a_run_or_its_log_and_refuses_anything_else(tmp_path: Path) -> None:
    from mj_transport import compute_metrics

    run = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 1.0}))
    run.save(tmp_path / "r")
    timing = {"wall_time", "realtime_factor"}
    for given in (run, Run.load(tmp_path / "r")):
        m = compute_metrics(given)  # was AttributeError: 'Run' object has no attribute 'arrays'
        assert set(m) == set(run.metrics)
        same = {k: v for k, v in m.items() if k not in timing and "_us_" not in k}
        assert json.dumps(same, default=str) == json.dumps({k: run.metrics[k] for k in same}, default=str), (
            "metrics of a Run differ from simulate's"
        )
        assert compute_metrics(given.log)["arrival_time"] == m["arrival_time"]
    with pytest.raises(TypeError, match="compute_metrics: got dict; expected a Run"):
        compute_metrics({"arrays": {}})  # type: ignore[arg-type]


def test_run_and_check_take_a_controller_and_a_campaign_failure_says_which(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--controller on run and check (it was only on campaign), and the scenario.toml of a custom
    controller's campaign failure heads itself with the --controller to give (it replayed the
    paper's stack silently, found by review)."""
    import sys

    from mj_transport.campaign.worker import Job, run_job
    from mj_transport.cli import main

    sys.path.insert(0, str(ROOT / "examples"))
    try:
        base = ["paper", "--plant", "pointmass", "--duration", "1", "--controller", "plain_cbf:PlainCbf"]
        assert main(["run", *base, "--no-video", "--no-plots", "--out", str(tmp_path / "run")]) == 0
        plain = json.loads((tmp_path / "run" / "metrics.json").read_text())
        # the summary names the controller, not the paper stack's switching and rod settings, and
        # has no theta error for a controller that logs no estimate (it printed 'switching on' and 'nan')
        summary = capsys.readouterr().out.splitlines()[0]
        assert "[pointmass, controller plain_cbf:PlainCbf]" in summary, summary
        assert "switching" not in summary and "nan" not in summary and "theta error" not in summary
        assert plain["controller"] == "plain_cbf:PlainCbf"
        assert Run.load(tmp_path / "run").metrics["controller"] == "plain_cbf:PlainCbf"
        paper = simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 1.0})).metrics
        assert plain["final_goal_error"] != paper["final_goal_error"]  # another controller flew it
        # its scenario.toml says so: alone, the file would replay the paper's stack
        assert (tmp_path / "run" / "scenario.toml").read_text().splitlines()[1].endswith(base[-1])
        assert main(["check", *base, "--out", str(tmp_path / "check")]) == 0
        assert main(["run", "paper", "--controller", "no_such_module:X", "--out", str(tmp_path / "x")]) == 2
        raw = tomllib.loads((ROOT / "mj_transport" / "scenarios" / "collision.toml").read_text()) | {"duration": 4.0}
        raw["plant"] = {**raw["plant"], "kind": "pointmass"}
        job = Job(0, 0, 0, 1, 0, raw, "collision", controller="plain_cbf:PlainCbf", keep="all")
        files = run_job(job)["files"]
        head = files["scenario.toml"].decode().splitlines()[:2]
        assert "plain_cbf:PlainCbf" in head[0] and head[1].endswith("--controller plain_cbf:PlainCbf")
    finally:
        sys.path.remove(str(ROOT / "examples"))
