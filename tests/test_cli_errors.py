"""Bad input: one line naming the field, exit code 2, no traceback; nothing is run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mj_transport.cli import main
from mj_transport.errors import ScenarioError
from mj_transport.scenario import SCENARIO_DIR

PAPER = (SCENARIO_DIR / "paper.toml").read_text()


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return str(path)


def replace(old: str, new: str) -> str:
    assert old in PAPER, old
    return PAPER.replace(old, new, 1)


CASES = {
    "unknown key": (replace("duration = 30.0", "duration = 30.0\nspeed = 3"), "speed"),
    "unknown nested key": (replace("c3 = 1.0", "c3 = 1.0\nc4 = 2.0"), "controller.aclf.c4"),
    "wrong shape": (replace("drone_mass = [1.0, 1.0]", "drone_mass = [1.0, 1.0, 1.0]"), "transport.drone_mass"),
    "wrong type": (replace("rod_length = 1.0", 'rod_length = "long"'), "transport.rod_length"),
    "wrong type bool": (replace("safety_filter = true", "safety_filter = 1"), "controller.safety_filter"),
    "nan": (replace("radius = 1.0", "radius = nan"), "obstacles[0].radius"),
    "negative radius": (replace("radius = 1.0", "radius = -1.0"), "obstacles[0].radius"),
    "negative mass": (replace("drone_mass = [1.0, 1.0]", "drone_mass = [1.0, -1.0]"), "transport.drone_mass"),
    "negative rod mass": (replace("rod_mass = 1.0", "rod_mass = -1.0"), "transport.rod_mass"),
    "start inside obstacle": (
        replace("center = [-0.5, -2.5, -3.0]", "center = [-3.5, -5.0, -5.0]"),
        "transport.start",
    ),
    "goal inside inflated obstacle": (
        replace("center = [2.5, 2.0, 3.0]", "center = [3.5, 4.0, 5.03]"),
        "transport.goal",
    ),
    "start not one rod length": (
        replace("[-3.0, -5.0, -5.0]]", "[-2.0, -5.0, -5.0]]"),
        "transport.start",
    ),
    "drag outside S": (
        replace("drag = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]", "drag = [1.0, 1.0, 3.0, 1.0, 1.0, 1.0]"),
        "plant.drag",
    ),
    "zero dt": (replace("control_dt = 0.01 ", "control_dt = 0.0 "), "control_dt"),
    "negative duration": (replace("duration = 30.0", "duration = -1.0"), "duration"),
    "unknown plant": (replace('kind = "mujoco"', 'kind = "gazebo"'), "plant.kind"),
    "unknown rod constraint": (
        replace('rod_constraint = "exact"', 'rod_constraint = "stiff"'),
        "controller.rod_constraint",
    ),
    "zero models": (replace("models = 101", "models = 0"), "controller.estimation.models"),
    "theta_min above theta_max": (
        replace("theta_min = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "theta_min = [0.0, 0.0, 3.0, 0.0, 0.0, 0.0]"),
        "controller.estimation.theta_min",
    ),
    "physics_dt not dividing": (replace("physics_dt = 0.001", "physics_dt = 0.003"), "plant.physics_dt"),
    "malformed toml": (replace("duration = 30.0", "duration = = 30.0"), "malformed TOML"),
    "negative estimation seed": (replace("seed = 0", "seed = -5"), "controller.estimation.seed"),
    # "mu must be positive and rho non-negative": the field set away from its default is named
    "negative rho": (replace("rho = 0.0", "rho = -1.0"), "controller.estimation.rho: got -1.0"),
    "negative xi": (replace("xi = 0.005", "xi = -1.0"), "controller.switching.xi: got -1.0"),
    "zero qp iterations": (PAPER + "\n[controller.qp]\nmax_iter = 0\n", "controller.qp.max_iter: got 0"),
    "negative qp tolerance": (PAPER + "\n[controller.qp]\neps_abs = -1.0\n", "controller.qp.eps_abs: got -1.0"),
    "a P_c that is no CLF": (
        replace("c3 = 1.0", "c3 = 2.5"),
        "controller.aclf.c3: got 2.5; expected 2 p12 / p22 >= c3",
    ),
    "physics_dt too fine": (replace("physics_dt = 0.001", "physics_dt = 1e-300"), "plant.physics_dt: got 1e-300"),
    "a name that is a path": (replace('name = "paper"', 'name = "../../x"'), "name: got '../../x'"),
    "a jump before its predecessor": (
        PAPER.replace(
            "[plant]",
            "[plant]\ndrag_schedule = [[5.0, [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]], [4.0, [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]]]",
            1,
        ),
        "plant.drag_schedule[1][0]",
    ),
    "quadrotor without gravity": (
        replace('kind = "mujoco"', 'kind = "quadrotor"').replace("physics_dt = 0.001", "gravity = 0.0"),
        "plant.gravity",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_is_one_line_exit_2(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text, field = CASES[case]
    out = tmp_path / "out"
    code = main(["run", write(tmp_path, text), "--out", str(out), "--no-video", "--no-plots"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert field in err
    assert "Traceback" not in err
    assert not out.exists()  # nothing was run or written


def test_missing_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "/no/such/file.toml", "--no-video"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_unknown_bundled_name_lists_the_valid_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "papr"]) == 2
    assert "paper" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, field",
    [
        (["run", "paper", "--dt", "0"], "--dt"),
        (["run", "paper", "--duration", "-3"], "--duration"),
        (["run", "paper", "--plant", "gazebo", "--no-video"], "plant.kind"),
        (["run", "paper", "--rod-constraint", "stiff", "--no-video"], "controller.rod_constraint"),
        (["run", "paper", "--resolution", "640by480"], "--resolution"),
        (["run", "paper", "--resolution", "161x121"], "even width"),
        (["run", "paper", "--fps", "0"], "--fps"),
        (["bench", "--repeat", "0"], "--repeat"),
    ],
)
def test_bad_command_line_values(argv: list[str], field: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert field in err and err.count(argv[-2] if argv[-2].startswith("--") else field) == 1, err


def test_python_dash_m_mj_transport_runs_the_command(tmp_path: Path) -> None:
    """``python -m mj_transport`` is the ``mj-transport`` command (the package had no ``__main__``)."""
    proc = subprocess.run([sys.executable, "-m", "mj_transport", "list"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "paper" in proc.stdout
    bad = write(tmp_path, replace("radius = 1.0", "radius = -1.0"))
    proc = subprocess.run([sys.executable, "-m", "mj_transport", "run", bad], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.startswith("mj-transport: ") and "obstacles[0].radius" in proc.stderr


def test_console_script_reports_without_traceback(tmp_path: Path) -> None:
    bad = write(tmp_path, replace("radius = 1.0", "radius = -1.0"))
    proc = subprocess.run([sys.executable, "-m", "mj_transport.cli", "run", bad], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "obstacles[0].radius" in proc.stderr


def test_controllers_do_not_import_mujoco() -> None:
    code = "import sys, controllers; import controllers.transport_controller; print('mujoco' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "False"


def test_pointmass_run_does_not_import_mujoco() -> None:
    code = (
        "import sys; from mj_transport.scenario import load_scenario; from mj_transport.loop import simulate;"
        "simulate(load_scenario('paper', {'plant.kind': 'pointmass', 'duration': 0.05}));"
        "print('mujoco' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "False"


def test_a_run_renders_its_video_without_opengl_in_its_own_process(tmp_path: Path) -> None:
    """The render workers load MuJoCo's GL backend themselves (MUJOCO_GL as the user set it), so
    the command's own MuJoCo is imported without it (30-60 ms of start-up) and the video is
    still written; the variable is as it was afterwards."""
    code = (
        "import os, sys; from mj_transport.cli import main;"
        f"code = main(['run', 'paper', '--duration', '0.1', '--out', {str(tmp_path)!r}]);"
        "print(code, 'mujoco' in sys.modules, [m for m in ('OpenGL', 'mujoco.egl') if m in sys.modules],"
        " os.environ['MUJOCO_GL'])"
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert proc.stdout.splitlines()[-1] == "0 True [] egl", proc.stdout + proc.stderr
    assert (tmp_path / "video.mp4").stat().st_size > 1000


def test_a_run_without_video_or_plots_imports_only_what_it_uses(tmp_path: Path) -> None:
    """Start-up (issue 9): plots, rendering, dm_control, campaigns, falsification and the escape
    planner's graph search are imported only by the commands that use them, and OSQP's Python
    wrapper (with the jinja2 of its code generation) not at all: the QPs use its extension. OSQP
    itself and scipy (which its matrix constructor imports) wait for a step that needs them: on
    ``paper`` the closed forms and the active set answer every step."""
    heavy = (
        "matplotlib",
        "imageio",
        "dm_control",
        "tqdm",
        "optuna",
        "ray",
        "scipy.sparse.csgraph",
        "mj_transport.render",
        "mj_transport.plots",
        "mj_transport.campaign.runner",
        "mj_transport.falsify.runner",
        "mj_transport.campaign.spec",
        "osqp.interface",
        "jinja2",
        "osqp",
        "osqp.ext_builtin",
        "scipy",
        "numpy.ma",
        "numpy.random",  # drawn from only with gusts, noise, random initial estimates, perturbations
        "OpenGL",  # MuJoCo's GL backend: this process draws nothing (cli.import_plant)
        "mujoco.egl",
    )
    code = (
        "import sys; from mj_transport.cli import main;"
        f"code = main(['run', 'paper', '--no-video', '--no-plots', '--duration', '0.02', '--out', {str(tmp_path)!r}]);"
        f"print(code, [m for m in {heavy!r} if m in sys.modules])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.splitlines()[-1] == "0 []", proc.stdout


def test_set_overrides_any_key_and_lands_in_the_resolved_scenario(tmp_path: Path) -> None:
    args = ["run", "paper", "--plant", "pointmass", "--duration", "0.05", "--no-video", "--no-plots"]
    args += ["--set", "controller.u_max=5", "--set", "plant.wind=[0.5, 0, 0]", "--set", "controller.structure=combined"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    resolved = tomllib.loads((tmp_path / "scenario.toml").read_text())
    assert resolved["controller"]["u_max"] == 5.0 and resolved["controller"]["structure"] == "combined"
    assert resolved["plant"]["wind"] == [0.5, 0.0, 0.0]


@pytest.mark.parametrize(
    ("value", "named"),
    [("controller.umax=5", "controller.umax"), ("u_max", "--set"), ("controller.u_max=fast", "controller.u_max")],
)
def test_a_bad_set_is_one_line_naming_it_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str, named: str
) -> None:
    with pytest.raises(SystemExit) as exc:  # argparse rejects a malformed pair itself
        code = main(["run", "paper", "--set", value, "--out", str(tmp_path)])
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0], err


def test_numba_kernels_without_numba_are_one_line_naming_the_key(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    args = ["run", "paper", "--plant", "pointmass", "--no-video", "--no-plots", "--out", str(tmp_path)]
    assert main([*args, "--set", "controller.kernels=numba"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mj-transport: controller.kernels: got 'numba'") and "numba is not installed" in err
    assert len(err.splitlines()) == 1
    assert main([*args, "--set", "controller.kernels=fortran"]) == 2
    assert "expected one of python, numba" in capsys.readouterr().err


def test_drag_outside_s_prints_plain_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = replace("drag = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]", "drag = [3.0, 1.0, 1.0, 1.0, 1.0, 1.0]")
    assert main(["run", write(tmp_path, text), "--no-video", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "np.float64" not in err and "[[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [2.0, 2.0" in err


def test_a_file_that_is_not_utf8_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "binary.toml"
    bad.write_bytes(b"\xff\xfe garbage")
    assert main(["run", str(bad), "--no-video"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "UTF-8" in err


@pytest.mark.parametrize("command", ["run", "check"])
def test_out_through_a_file_is_one_line_before_running(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "afile").write_text("")
    args = [command, "paper", "--plant", "pointmass", "--out", str(tmp_path / "afile" / "sub")]
    assert main(args if command == "check" else [*args, "--no-video"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "is a file" in err


def test_an_unknown_camera_is_refused_before_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["run", "paper", "--plant", "pointmass", "--camera", "nosuch", "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "--camera" in err and "follow" in err and "overview" in err
    assert not (tmp_path / "o").exists()  # refused before anything was simulated


def _saved_short_run(tmp_path: Path) -> Path:
    """A 0.05 s point-mass ``paper`` run saved without video or plots in ``tmp_path / "r"``."""
    out = tmp_path / "r"
    assert main(["run", "paper", "--plant", "pointmass", "--duration", "0.05", "--no-video", "--no-plots",
                 "--out", str(out)]) == 0  # fmt: skip
    return out


def test_a_comparison_folder_given_as_run_dir_names_its_arms(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """check or render of compare's folder (on/, off/, comparison.json) said 'metrics.json: not a
    saved run ...; give a folder written by run', which never says the runs are its arms."""
    cmp = tmp_path / "cmp"
    cmp.mkdir()
    for arm in ("on", "off"):
        _saved_short_run(tmp_path).rename(cmp / arm)
    (cmp / "comparison.json").write_text("{}")
    for command in (["check", str(cmp)], ["render", str(cmp), "--no-video"]):
        capsys.readouterr()
        assert main(command) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert "a comparison's folder, not a run" in line
        assert f"{cmp / 'off'} or {cmp / 'on'}" in line
    assert main(["check", str(cmp / "on")]) == 0  # an arm is a run


def test_render_of_a_torn_run_folder_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _saved_short_run(tmp_path)
    (out / "metrics.json").write_text("{\n")
    capsys.readouterr()
    assert main(["render", str(out), "--no-video"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "RUN_DIR" in err and "cannot be read" in err
    # a log without a series every render reads
    _saved_short_run(tmp_path)  # again, into the same folder
    with np.load(out / "log.npz") as z:
        kept = {k: z[k] for k in z.files if k != "x"}
    np.savez(out / "log.npz", **kept)
    capsys.readouterr()
    assert main(["render", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "lacks the series x" in err


def test_drones_at_one_point_are_one_line_naming_the_rod_length_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A rod shorter than the 1 mm to which start and goal are checked let both drones start at
    one point, and the run died in the ACBF rows (ZeroDivisionError, q = 0): now one line."""
    text = "\n".join(
        [
            'name = "one_point"',
            "duration = 0.1",
            "[transport]",
            "rod_length = 1e-300",
            "rod_mass = 1.0",
            "drone_mass = [1.0, 1.0]",
            "start = [[-4.0, -5.0, -5.0], [-4.0, -5.0, -5.0]]",
            "goal = [[3.0, 4.0, 4.0], [3.0, 4.0, 4.0]]",
            "[[obstacles]]",
            "center = [0.0, 0.0, 0.0]",
            "radius = 1.0",
            "[plant]",
            'kind = "pointmass"',
            "drag = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
        ]
    )
    out = tmp_path / "out"
    assert main(["run", write(tmp_path, text), "--no-video", "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mj-transport: transport.rod_length: got 1e-300; expected more than")
    assert not out.exists()


def test_a_scenario_mujoco_cannot_compile_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Within every key's range but below MuJoCo's own limits (mjMINVAL): one line, not a traceback."""
    args = ["run", "paper", "--no-video", "--no-plots", "--set", "transport.drone_mass=[1e-14, 1]"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MuJoCo cannot compile" in err[0] and "mjMINVAL" in err[0]


def test_out_of_memory_is_one_line_naming_the_keys_that_grow(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import mj_transport.experiment

    def exhausted(*args: object, **kwargs: object) -> None:
        raise MemoryError

    monkeypatch.setattr(mj_transport.experiment, "simulate", exhausted)
    assert main(["run", "paper", "--plant", "pointmass", "--no-video", "--no-plots", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mj-transport: out of memory")
    assert all(key in err[0] for key in ("duration", "controller.estimation.models", "controller.deadlock.escape_cell"))


@pytest.mark.parametrize("where", ["a folder", "under a file"])
def test_bench_json_that_cannot_be_a_file_is_one_line_before_the_benchmark(
    where: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "afile").write_text("")
    target = tmp_path if where == "a folder" else tmp_path / "afile" / "x.json"
    args = ["bench", "paper", "--plant", "pointmass", "--set", "duration=0.05", "--json", str(target)]
    assert main(args) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mj-transport: --json: got")
    assert ("is a folder" if where == "a folder" else "afile is a file") in err[0]
    assert captured.out == ""  # refused before the benchmark ran


def test_bench_json_makes_its_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "new" / "figures.json"
    assert main(["bench", "paper", "--plant", "pointmass", "--set", "duration=0.05", "--json", str(target)]) == 0
    assert json.loads(target.read_text())["plant"] == "pointmass"


def test_an_invalid_mujoco_gl_is_one_line_naming_the_allowed_values(tmp_path: Path) -> None:
    out = tmp_path / "o"
    argv = ["run", "paper", "--plant", "mujoco", "--duration", "1", "--no-video", "--no-plots", "--out", str(out)]
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    proc = subprocess.run([sys.executable, "-m", "mj_transport.cli", *argv], capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mj-transport: MUJOCO_GL: got 'bogus'"), proc.stderr
    assert all(v in err[0] for v in ("egl", "osmesa", "glx", "glfw", "disable/off"))
    assert not out.exists()


def test_the_mujoco_gl_values_are_those_mujoco_accepts(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each value the check lets through imports MuJoCo's GL context module; one it refuses does not."""
    import runpy

    import mujoco.rendering.classic.gl_context as gl_context

    from mj_transport.cli import check_mujoco_gl, mujoco_gl_values

    for value in (*mujoco_gl_values(), " EGL "):
        check_mujoco_gl({"MUJOCO_GL": value})
        monkeypatch.setenv("MUJOCO_GL", value)
        runpy.run_path(gl_context.__file__)
    monkeypatch.setenv("MUJOCO_GL", "wgl" if sys.platform.startswith("linux") else "glx")
    with pytest.raises(RuntimeError, match="invalid value for environment variable MUJOCO_GL"):
        runpy.run_path(gl_context.__file__)
    with pytest.raises(ScenarioError, match="MUJOCO_GL"):
        check_mujoco_gl()


@pytest.mark.parametrize("safety_filter", [True, False])
def test_the_run_summary_names_the_rod_row_only_with_the_safety_filter(
    safety_filter: bool, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["run", "paper", "--plant", "pointmass", "--duration", "0.05", "--no-video", "--no-plots"]
    args += ["--set", f"controller.safety_filter={str(safety_filter).lower()}", "--out", str(tmp_path)]
    assert main(args) == 0
    summary = capsys.readouterr().out.splitlines()[0]
    head = summary.split("]:")[0]
    if safety_filter:
        assert head.endswith("rod exact"), summary
    else:
        assert "rod exact" not in head and head.endswith("no safety filter (no ACBF, no rod row)"), summary


@pytest.mark.parametrize("command", ["run", "check"])
def test_ctrl_c_is_one_line_exit_130_and_leaves_no_empty_folder(tmp_path: Path, command: str) -> None:
    import signal
    import time

    out = tmp_path / "r"
    argv = [sys.executable, "-m", "mj_transport.cli", command, "paper", "--set", "plant.kind=pointmass"]
    argv += ["--duration", "600", "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60.0
        while not out.is_dir() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # the folder is made just before the loop starts
        assert out.is_dir(), "the run did not start"
        time.sleep(1.0)
        assert proc.poll() is None, "the run finished before Ctrl-C"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == "mj-transport: interrupted"
    assert not out.exists()


def test_a_run_too_large_for_the_memory_is_refused_before_anything_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A typo such as control_dt = 1e-9 asked for 10^8 steps of log (hundreds of GB): the process
    grew until the machine killed it, without a message. Now it is one line naming control_dt,
    exit 2, no folder; the estimate is checked against the memory available, here and by
    simulate itself."""
    from mj_transport import loop
    from mj_transport.errors import ScenarioError
    from mj_transport.scenario import load_scenario

    out = tmp_path / "r"
    argv = ["run", "paper", "--plant", "pointmass", "--set", "control_dt=1e-9", "--duration", "0.1"]
    assert main([*argv, "--no-video", "--no-plots", "--out", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("mj-transport: control_dt: got 1e-09; the run keeps each of its 100,000,000 steps")
    assert "lengthen control_dt or shorten duration" in line
    assert not out.exists()
    paper = load_scenario("paper", {"plant.kind": "pointmass"})
    fixed, per_model, per_obstacle = loop.LOG_BYTES_PER_STEP
    need = paper.steps * (fixed + per_model * 101 + per_obstacle * 4)
    monkeypatch.setattr(loop, "_available_memory", lambda: need)
    loop.check_memory(paper)  # fits exactly
    monkeypatch.setattr(loop, "_available_memory", lambda: need - 1)
    with pytest.raises(ScenarioError, match="control_dt"):
        loop.simulate(paper)
    monkeypatch.setattr(loop, "_available_memory", lambda: None)  # unknown: not checked
    loop.check_memory(load_scenario("paper", {"plant.kind": "pointmass", "control_dt": 1e-9, "duration": 0.1}))


def test_check_notes_a_point_mass_rod_that_stretched(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """check's verdict is contacts and clearances; a point-mass run whose rod stretched 4.6x (the
    literal row (38)) passed without a word about it. It still passes, with a note."""
    base = ["check", "paper", "--plant", "pointmass", "--duration", "5", "--out", str(tmp_path / "c")]
    assert main([*base, "--rod-constraint", "literal"]) == 0
    out = capsys.readouterr().out
    assert "OK: no contact" in out
    (note,) = [line for line in out.splitlines() if line.startswith("note: the rod's length ranged over [1.000, ")]
    assert "only through the controller's rod row" in note
    assert main(base) == 0  # the exact row: within 1 %, no note
    assert "rod's length" not in capsys.readouterr().out


def test_check_of_a_saved_run_gives_the_same_notes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """check RUN_DIR of a point-mass run whose rod stretched said 'OK: ...' without the note check
    SCENARIO gives for the same run (and likewise for min h < 0): the replay's verdict came alone."""
    out = tmp_path / "c"
    argv = ["check", "paper", "--plant", "pointmass", "--duration", "5", "--rod-constraint", "literal"]
    assert main([*argv, "--out", str(out)]) == 0
    notes = [line for line in capsys.readouterr().out.splitlines() if line.startswith("note: ")]
    assert notes
    assert main(["check", str(out)]) == 0
    replayed = capsys.readouterr().out
    assert "OK: the recording is the plant's own" in replayed
    assert [line for line in replayed.splitlines() if line.startswith("note: ")] == notes


def test_render_of_a_log_without_clearance_is_one_line_for_the_video(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The video's HUD and obstacle colours read ``clearance``; its absence was a KeyError traceback."""
    out = _saved_short_run(tmp_path)
    with np.load(out / "log.npz") as z:
        kept = {k: z[k] for k in z.files if k != "clearance"}
    np.savez(out / "log.npz", **kept)
    capsys.readouterr()
    assert main(["render", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "lacks the series clearance" in err
    assert not (out / "video.mp4").exists()


def test_render_of_a_scenario_with_more_obstacles_than_its_log_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An obstacle added to a saved scenario.toml was an IndexError in the render workers (exit 1)."""
    out = _saved_short_run(tmp_path)
    with (out / "scenario.toml").open("a") as f:
        f.write("\n[[obstacles]]\ncenter = [9.0, 9.0, 9.0]\nradius = 0.5\n")
    capsys.readouterr()
    assert main(["render", str(out), "--no-plots", "--resolution", "64x48"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "clearance of 4 obstacles" in err and "5" in err
    assert not (out / "video.mp4").exists()


def test_run_checks_the_memory_once_before_the_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """execute checked the memory before making the folder, then loop.simulate checked it again."""
    from mj_transport import loop

    calls: list[int] = []

    def available() -> int:
        calls.append(1)
        return 1 << 40

    monkeypatch.setattr(loop, "_available_memory", available)
    argv = ["run", "paper", "--plant", "pointmass", "--duration", "0.05", "--no-video", "--no-plots"]
    assert main([*argv, "--out", str(tmp_path / "r")]) == 0
    assert len(calls) == 1
    from mj_transport.scenario import load_scenario

    loop.simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.05}))  # the library checks
    assert len(calls) == 2


@pytest.mark.filterwarnings("error::RuntimeWarning")  # refused before the scene's set-up squares 1e160
@pytest.mark.parametrize(
    ("key", "value", "field"),
    [
        ("transport.goal", {"center": [1e160, 0.0, 5.0], "direction": [0.0, 1.0, 0.0]}, "transport.goal"),
        ("transport.goal", {"center": [0.0, 2e10, 5.0], "direction": [0.0, 1.0, 0.0]}, "transport.goal"),
        ("transport.start", {"center": [0.0, 0.0, -3e10], "direction": [1.0, 0.0, 0.0]}, "transport.start"),
        ("obstacles", [{"center": [9e9, 0.0, 0.0], "radius": 2e9}], "obstacles[0]"),
    ],
)
@pytest.mark.parametrize("kind", ["mujoco", "quadrotor"])
def test_a_mujoco_kind_refuses_points_beyond_mujocos_reach(kind: str, key: str, value: object, field: str) -> None:
    """MuJoCo simulates coordinates up to mjMAXVAL = 1e10 m: beyond it, one error naming the key."""
    from mj_transport.scenario import load_scenario

    base = "paper_quadrotor" if kind == "quadrotor" else "paper"
    with pytest.raises(ScenarioError, match=r"MuJoCo simulates positions within 1e\+10 m") as err:
        load_scenario(base, {"plant.kind": kind, key: value})
    assert err.value.field == field
    near = {"center": [0.0, 1e9, 5.0], "direction": [0.0, 1.0, 0.0]}
    load_scenario(base, {"plant.kind": kind, "transport.goal": near})  # within reach: accepted
    load_scenario("paper", {"plant.kind": "pointmass", key: value})  # the point mass has no such limit


def test_ctrl_c_while_the_command_loads_is_one_line_and_exit_130() -> None:
    """A Ctrl-C before the command's modules have loaded: ``mj-transport: interrupted``, exit 130
    (as later), not a traceback; importing the package loads no numpy, so this covers start-up."""
    code = (
        "import sys\n"
        "import mj_transport\n"
        "assert 'numpy' not in sys.modules, 'the package imported numpy'\n"
        "class Interrupt:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'mj_transport.cli':\n"
        "            raise KeyboardInterrupt\n"
        "sys.meta_path.insert(0, Interrupt())\n"
        "from mj_transport.__main__ import main\n"
        "sys.exit(main())\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (proc.returncode, proc.stderr) == (130, "mj-transport: interrupted\n"), proc.stderr


def test_an_interrupted_extension_import_is_an_interrupt_not_a_bad_plant_kind(monkeypatch: pytest.MonkeyPatch) -> None:
    """pybind11 turns a Ctrl-C inside an extension's initialisation into an ImportError caused by
    the KeyboardInterrupt: the registry hands on the interrupt, not a plant-kind error."""
    from mj_transport.plants import registry

    def interrupted(value: object) -> object:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(registry, "resolve", interrupted)
    with pytest.raises(KeyboardInterrupt):
        registry.attribute(registry.get("mujoco"), "factory")

    def missing(value: object) -> object:
        raise ImportError("No module named 'nowhere'")

    monkeypatch.setattr(registry, "resolve", missing)
    with pytest.raises(ScenarioError, match="cannot be resolved"):
        registry.attribute(registry.get("mujoco"), "factory")
