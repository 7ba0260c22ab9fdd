"""The wheel works outside the checkout: it carries the MJCF and the bundled scenarios.

Builds the wheel from a copy of the source tree, installs it (no dependencies) into a fresh venv
that reuses this environment's installed packages through a ``.pth`` line (fast and offline),
and runs the paper scenario on MuJoCo, which reads ``models/scene.xml``, from another directory.
About 20 s.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IGNORED = shutil.ignore_patterns(
    ".git", ".venv", "build", "dist", "mutants", "renders", "*.egg-info", "__pycache__", ".*_cache"
)


def run(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300, check=False)


def test_wheel_installs_and_runs_from_another_directory(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MUJOCO_GL"] = "egl"
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=IGNORED)
    dist = tmp_path / "dist"
    built = run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation", "-q", "-w", str(dist)],
        tmp_path,
        env,
    )
    assert built.returncode == 0, built.stderr
    (wheel,) = dist.glob("mj_transport-*.whl")

    venv = tmp_path / "venv"
    made = run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, env)
    assert made.returncode == 0, made.stderr
    py = venv / "bin" / "python"
    purelib = Path(
        run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path, env).stdout.strip()
    )
    installed = run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)], tmp_path, env
    )
    assert installed.returncode == 0, installed.stderr
    # The dependencies: this environment's site-packages, after the venv's own (a .pth path line
    # does not run the .pth files in that folder, so an editable install there stays out).
    (purelib / "zz_reuse_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    away = tmp_path / "elsewhere"
    away.mkdir()
    where = run([str(py), "-c", "import mj_transport.mjcf_model as m; print(m.SCENE_XML)"], away, env)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(purelib)  # the wheel's copy, not the checkout's
    # Every package of the checkout is in the wheel (pyproject lists them by hand).
    source = Path(__file__).resolve().parents[1]
    packages = sorted(
        ".".join(init.parent.relative_to(source).parts)
        for top in ("controllers", "mj_transport")
        for init in (source / top).glob("**/__init__.py")
    )
    code = "import importlib, sys; [importlib.import_module(p) for p in sys.argv[1:]]"
    imported = run([str(py), "-c", code, *packages], away, env)
    assert imported.returncode == 0, imported.stderr
    done = run(
        [str(venv / "bin" / "mj-transport"), "run", "paper", "--no-video", "--no-plots", "--duration", "2", "--out=o"],
        away,
        env,
    )
    assert done.returncode == 0, done.stderr
    assert (away / "o" / "metrics.json").is_file()
