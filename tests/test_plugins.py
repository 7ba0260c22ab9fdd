"""MJ_TRANSPORT_PLUGINS: a plant kind of the user's own module, from the command line and in campaign workers."""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

KIND_MODULE = """
from mj_transport.plants import PlantKind, register
from mj_transport.plants.pointmass import PointMassPlant


class HeavierPlant(PointMassPlant):
    kind = "heavier"


register(PlantKind(name="heavier", factory="heavier_kind:HeavierPlant", description="the point mass, renamed"))
"""


def _cli(tmp_path: Path, *argv: str, plugins: str | None = "heavier_kind") -> subprocess.CompletedProcess[str]:
    (tmp_path / "heavier_kind.py").write_text(KIND_MODULE)
    env = {k: v for k, v in os.environ.items() if k != "MJ_TRANSPORT_PLUGINS"}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(ROOT), env.get("PYTHONPATH", "")])
    if plugins is not None:
        env["MJ_TRANSPORT_PLUGINS"] = plugins
    cmd = [sys.executable, "-m", "mj_transport.cli", *argv]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)


@contextlib.contextmanager
def _plugin_module(tmp_path: Path, module: str, source: str, kind: str) -> Iterator[None]:
    """Imports ``source`` as module ``module`` from ``tmp_path`` (which registers plant kind
    ``kind``), and undoes all of it afterwards: the path, the module and the kind."""
    from mj_transport.plants import registry

    (tmp_path / f"{module}.py").write_text(source)
    sys.path.insert(0, str(tmp_path))
    try:
        importlib.import_module(module)
        yield
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop(module, None)
        registry._KINDS.pop(kind, None)


def test_a_plugin_module_registers_a_kind_for_run_and_render(tmp_path: Path) -> None:
    out = tmp_path / "r"
    got = _cli(tmp_path, "run", "paper", "--set", 'plant.kind="heavier"', "--duration", "1", "--no-video", "--no-plots",
               "--out", str(out))  # fmt: skip
    assert got.returncode == 0, got.stderr  # was 2: plant.kind 'heavier' unknown
    assert json.loads((out / "metrics.json").read_text())["plant"] == "heavier"
    bare = _cli(tmp_path, "render", str(out), "--no-video", plugins=None)
    assert bare.returncode == 2
    (line,) = bare.stderr.strip().splitlines()
    assert "plant kind 'heavier' is not registered" in line and "MJ_TRANSPORT_PLUGINS" in line
    assert "run it again" not in line
    again = _cli(tmp_path, "render", str(out), "--no-video")
    assert again.returncode == 0, again.stderr
    assert (out / "trajectory_3d.png").is_file()


def test_an_unknown_kind_in_run_names_the_plugin_variable(tmp_path: Path) -> None:
    """Without the variable, the kind is unknown, and the line says how to make it known."""
    got = _cli(tmp_path, "run", "paper", "--set", 'plant.kind="heavier"', "--no-video", "--no-plots",
               "--out", str(tmp_path / "r"), plugins=None)  # fmt: skip
    assert got.returncode == 2
    (line,) = got.stderr.strip().splitlines()
    assert "plant.kind: got 'heavier'; expected one of pointmass, mujoco, quadrotor" in line
    assert "registry.register" in line and "MJ_TRANSPORT_PLUGINS" in line
    assert not (tmp_path / "r").exists()


def test_a_plugin_that_cannot_be_imported_is_one_line_naming_the_variable_and_exit_2(tmp_path: Path) -> None:
    got = _cli(tmp_path, "list", plugins="heavier_kind, no_such_plugin_module")
    assert got.returncode == 2
    (line,) = got.stderr.strip().splitlines()
    assert line.startswith("mj-transport: MJ_TRANSPORT_PLUGINS: ")
    assert "module 'no_such_plugin_module' cannot be imported (ModuleNotFoundError" in line


def test_a_kind_registered_by_a_plugin_reaches_the_spawned_campaign_workers(tmp_path: Path) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'name = "plug"\nbase = "paper"\nruns = 2\nseed = 1\n[set]\n"plant.kind" = "heavier"\nduration = 1.0\n'
        '"controller.estimation.models" = 11\n[sample]\n"plant.drag" = { uniform = [0.2, 1.8] }\n'
    )
    got = _cli(tmp_path, "campaign", str(spec), "--workers", "1", "--out", str(tmp_path / "o"))
    assert got.returncode == 0, got.stderr
    records = [json.loads(line) for line in (tmp_path / "o" / "runs.jsonl").read_text().splitlines()]
    assert len(records) == 2
    assert all(r["outcome"] != "error" for r in records), [r.get("message") for r in records]


WRAPPER_MODULE = """
from mj_transport.plants import PlantKind, register
from mj_transport.plants.mujoco_plant import MujocoPlant


class PushedPlant(MujocoPlant):
    kind = "pushed"


register(PlantKind(name="pushed", factory="pushed_kind:PushedPlant", physics_step=True, carries_rod=True))
"""


def test_a_kind_registered_in_process_reaches_the_spawned_render_workers(tmp_path: Path) -> None:
    """A kind without options: nothing in the pickled job imports its module in the worker."""
    from mj_transport.loop import simulate
    from mj_transport.render import RenderBackendError, VideoOptions, render_still
    from mj_transport.scenario import load_scenario

    small = VideoOptions(width=96, height=72, fps=10)
    try:
        render_still(simulate(load_scenario("paper", {"duration": 0.1})), 0.05, tmp_path / "gl.png", small)
    except RenderBackendError as exc:
        pytest.skip(f"no offscreen OpenGL backend starts on this machine: {exc}")
    with _plugin_module(tmp_path, "pushed_kind", WRAPPER_MODULE, "pushed"):
        run = simulate(load_scenario("paper", {"plant.kind": "pushed", "duration": 0.1}))
        # was RenderBackendError: "no offscreen OpenGL backend started (egl: KeyError: 'pushed'; ...)"
        assert render_still(run, 0.05, tmp_path / "still.png", small).is_file()


def test_bench_sweep_keeps_the_plant_kind_of_the_scenario_file(tmp_path: Path) -> None:
    """Without --plant, --sweep benches the file's kind, as bench without --sweep does."""
    (tmp_path / "mine.toml").write_text('base = "paper"\nduration = 0.05\n[plant]\nkind = "heavier"\n')
    got = _cli(tmp_path, "bench", "mine.toml", "--sweep", "--json", "sweep.json")
    assert got.returncode == 0, got.stderr
    rows = json.loads((tmp_path / "sweep.json").read_text())
    assert len(rows) == 8
    assert {r["plant"] for r in rows} == {"heavier"}  # was {"pointmass"}: --sweep set plant.kind to it


TOUCH_MODULE = """
import numpy as np

from mj_transport.plants import PlantKind, register
from mj_transport.plants.pointmass import PointMassPlant
from mj_transport.scenario import segment_clearances


class TouchPlant(PointMassPlant):
    kind = "touch"

    def __init__(self, scenario):
        super().__init__(scenario)
        self.centers = np.array([o.center for o in scenario.obstacles], dtype=float).reshape(-1, 3)
        self.radii = np.array([o.radius for o in scenario.obstacles], dtype=float)

    def signals(self):
        c = segment_clearances(self.x[None, 0:3], self.x[None, 6:9], self.centers, self.radii)[0]
        return {"contact_steps": (c < 0).astype(float)}


register(PlantKind(name="touch", factory="touch_kind:TouchPlant"))
"""


def test_a_kind_that_logs_contact_steps_alone_is_measured_and_refereed(tmp_path: Path) -> None:
    """No penetration, no MuJoCo geometric clearance: metrics and check work from what is logged."""
    from mj_transport.experiment import simulate, violations
    from mj_transport.scenario import load_scenario

    with _plugin_module(tmp_path, "touch_kind", TOUCH_MODULE, "touch"):
        scenario = load_scenario("collision", {"plant.kind": "touch", "duration": 1.5})
        run = simulate(scenario)  # was KeyError: 'geometric_clearance' (then 'penetration')
        m = run.metrics
        found = violations(m, scenario)
    assert m["contacts"] > 0 and m["max_penetration"] == [None]
    assert "geometric_clearance" not in m and m["min_swept_clearance"]
    # the kind counts control steps (it has no physics step): was contacts * physics_dt, 10x short
    assert m["contact_time"] == [pytest.approx(m["contacts"] * scenario.control_dt)]
    assert scenario.control_dt != scenario.plant.physics_dt
    assert any("control steps in contact" in v and "max penetration not measured" in v for v in found), found


def test_a_campaign_of_a_kind_that_logs_no_penetration_records_its_runs(tmp_path: Path) -> None:
    (tmp_path / "touch_kind.py").write_text(TOUCH_MODULE)
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'name = "touch"\nbase = "paper"\nruns = 1\nseed = 1\n[set]\n"plant.kind" = "touch"\nduration = 0.3\n'
        '"controller.estimation.models" = 11\n'
    )
    got = _cli(tmp_path, "campaign", str(spec), "--workers", "1", "--out", str(tmp_path / "o"), plugins="touch_kind")
    assert got.returncode == 0, got.stderr
    (record,) = [json.loads(line) for line in (tmp_path / "o" / "runs.jsonl").read_text().splitlines()]
    # was 'error': max() of the four obstacles' None penetrations (TypeError)
    assert record["outcome"] != "error", record.get("message")


def test_a_kind_that_shares_a_built_in_options_table_leaves_the_built_in_kind_its_options() -> None:
    """A wrapper of the quadrotor reading [plant.quadrotor] as its own: both kinds get the table."""
    from mj_transport.plants import PlantKind, register, registry
    from mj_transport.scenario import load_scenario, scenario_keys

    quad = registry.get("quadrotor")
    keys = scenario_keys()
    register(
        PlantKind(
            name="quad_wrapper",
            factory="no_module:Plant",  # not built: only parsed here
            options_table="quadrotor",
            parse_options=quad.parse_options,
            keys=quad.keys,
            physics_step=True,
            carries_rod=True,
        )
    )
    try:
        thrust = {"plant.quadrotor.max_thrust": 9.0}
        # was 8.0 (the default), with "checked but unused: it holds the options of plant kind 'quad_wrapper'"
        assert load_scenario("paper_quadrotor", thrust).plant.options.max_thrust == 9.0
        wrapped = load_scenario("paper_quadrotor", {**thrust, "plant.kind": "quad_wrapper"})
        assert wrapped.plant.options.max_thrust == 9.0
        assert scenario_keys() == keys  # the shared table's keys listed once
    finally:
        registry._KINDS.pop("quad_wrapper", None)


@pytest.mark.filterwarnings("ignore::mj_transport.errors.UnusedScenarioKeyWarning")  # mujoco reads no [plant.quadrotor]
def test_a_kind_wrapping_the_quadrotor_renders_in_the_scene_it_declares() -> None:
    """Renders replay qpos in the kind's own scene: the quadrotors, not the point drones."""
    from mj_transport.mjcf_model import build_scene_model
    from mj_transport.plants import PlantKind, register, registry
    from mj_transport.scenario import load_scenario

    quad = registry.get("quadrotor")
    for name, scene in (("quad_scene", quad.scene), ("point_scene", None)):
        register(
            PlantKind(
                name=name,
                factory="no_module:Plant",  # not built: only the scene is
                options_table="quadrotor",
                parse_options=quad.parse_options,
                physics_step=True,
                carries_rod=True,
                scene=scene,
            )
        )
    try:
        ngeom = {k: build_scene_model(load_scenario("paper_quadrotor", {"plant.kind": k})).ngeom for k in
                 ("quadrotor", "quad_scene", "point_scene", "mujoco")}  # fmt: skip
        # was: the point drones' scene for every kind but "quadrotor" (mjcf_model compared the name)
        assert ngeom["quad_scene"] == ngeom["quadrotor"] != ngeom["point_scene"] == ngeom["mujoco"]
    finally:
        registry._KINDS.pop("quad_scene", None)
        registry._KINDS.pop("point_scene", None)


def test_a_kind_whose_factory_path_does_not_resolve_is_one_line_and_exit_2(tmp_path: Path) -> None:
    (tmp_path / "typo_kind.py").write_text(
        "from mj_transport.plants import PlantKind, register\n\n"
        'register(PlantKind(name="typo", factory="typo_kind:NoSuchPlant"))\n'
    )
    got = _cli(tmp_path, "run", "paper", "--set", 'plant.kind="typo"', "--duration", "0.1", "--no-video", "--no-plots",
               "--out", str(tmp_path / "r"), plugins="typo_kind")  # fmt: skip
    assert got.returncode == 2  # was 1, with the import machinery's traceback
    (line,) = got.stderr.strip().splitlines()
    assert line.startswith("mj-transport: plant.kind: got 'typo'; its PlantKind.factory 'typo_kind:NoSuchPlant'")
    assert "AttributeError" in line


FAT_MODULE = """
from mj_transport.plants import PlantKind, register
from mj_transport.plants.pointmass import PointMassPlant


class FatPlant(PointMassPlant):
    kind = "fat"
    collision_radius = 0.1


register(PlantKind(name="fat", factory="fat_kind:FatPlant"))
"""


def test_check_counts_a_clearance_within_a_new_kinds_collision_radius(tmp_path: Path) -> None:
    """No geometric clearance measured: the segment passing 0.05 m off, with 0.1 m of geometry, touched."""
    from mj_transport.experiment import simulate, violations
    from mj_transport.scenario import load_scenario

    with _plugin_module(tmp_path, "fat_kind", FAT_MODULE, "fat"):
        off = {"plant.kind": "fat", "duration": 2.0, "obstacles": [{"center": [0.0, 0.2425, -1.2425], "radius": 1.0}]}
        scenario = load_scenario("collision", off)
        run = simulate(scenario)
    (c,) = run.metrics["min_clearance"]
    assert 0.0 < c < 0.1 and run.metrics["contacts"] == 0
    (line,) = violations(run.metrics, scenario)  # was none: "OK: no contact, every clearance positive"
    assert "within the plant's collision radius 0.1000 m" in line


def test_a_kind_that_lists_no_keys_has_its_option_fields_as_scenario_keys(tmp_path: Path) -> None:
    """keys is optional (the README's key table): a campaign still takes the options' fields."""
    from dataclasses import dataclass

    from mj_transport.campaign.spec import load_spec
    from mj_transport.plants import PlantKind, register, registry
    from mj_transport.scenario import scenario_keys

    @dataclass(frozen=True)
    class Fine:
        substeps: int = 4
        max_speed: float | None = None

    def parse(table: dict[str, object], path: str) -> Fine:
        return Fine(**table)  # type: ignore[arg-type]

    register(PlantKind(name="fine", factory="no_module:Plant", options_table="fine", parse_options=parse))
    try:
        assert {"plant.fine.substeps", "plant.fine.max_speed"} <= set(scenario_keys())
        spec = tmp_path / "spec.toml"
        spec.write_text('name = "f"\nbase = "paper"\n[set]\n"plant.kind" = "fine"\n"plant.fine.substeps" = 2\n')
        load_spec(str(spec))  # was ScenarioError: set."plant.fine.substeps": not a scenario key
    finally:
        registry._KINDS.pop("fine", None)
