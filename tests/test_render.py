"""Offscreen rendering: mp4s that decode, with the right frames, size and content."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import imageio.v2 as iio
import numpy as np
import pytest

from mj_transport.loop import RunLog, simulate
from mj_transport.render import (
    RenderBackendError,
    VideoOptions,
    qpos_from_positions,
    render_gif,
    render_side_by_side,
    render_still,
    render_video,
)
from mj_transport.scenario import load_scenario

SMALL = VideoOptions(width=160, height=120, fps=10)


@pytest.fixture(scope="module")
def short_pointmass() -> RunLog:
    return simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 1.0}))


@pytest.fixture(scope="module")
def gl(short_pointmass: RunLog, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A still of the short run; skips the rendering tests when no GL backend starts here."""
    path = tmp_path_factory.mktemp("gl") / "still.png"
    try:
        render_still(short_pointmass, 0.5, path, SMALL)
    except RenderBackendError as exc:
        pytest.skip(f"no offscreen OpenGL backend (EGL or OSMesa) starts on this machine: {exc}")
    return path


def _frames(path: Path) -> np.ndarray:
    reader = iio.get_reader(str(path))
    try:
        return np.stack([np.asarray(f) for f in reader.iter_data()])
    finally:
        reader.close()


def _check_video(path: Path, duration: float, opts: VideoOptions, width: int | None = None) -> np.ndarray:
    frames = _frames(path)
    assert abs(len(frames) - duration * opts.fps) <= 1
    assert frames.shape[1:] == (opts.height, width or opts.width, 3)
    # not blank: every frame has structure; and the picture changes over time
    assert min(float(f.std()) for f in frames) > 10.0
    assert float(np.abs(frames[0].astype(float) - frames[-1].astype(float)).mean()) > 1.0
    return frames


def test_qpos_from_positions_puts_the_drones_at_the_logged_positions(short_pointmass: RunLog) -> None:
    import mujoco

    from mj_transport.mjcf_model import build_model

    run = short_pointmass
    model = build_model(run.scenario)
    data = mujoco.MjData(model)
    qpos = qpos_from_positions(model, run["x"])
    assert qpos.shape == (len(run["x"]), model.nq)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("drone1", "drone2")]
    L = run.scenario.transport.rod_length
    for k in range(0, len(qpos), 10):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        x = run["x"][k]
        # the model's rod has length L; the logged drones are |length - L| / 2 off along the rod
        tol = 0.5 * abs(run["rod_length"][k] - L) + 1e-9
        assert np.linalg.norm(data.xpos[ids[0]] - x[0:3]) <= tol
        assert np.linalg.norm(data.xpos[ids[1]] - x[6:9]) <= tol
        # drones stay level: their world orientation is the identity
        for i in ids:
            np.testing.assert_allclose(data.xmat[i].reshape(3, 3), np.eye(3), atol=1e-9)


def test_still_is_a_picture(gl: Path) -> None:
    from PIL import Image

    img = np.asarray(Image.open(gl))
    assert img.shape == (SMALL.height, SMALL.width, 3)
    assert img.std() > 10.0


def test_pointmass_video(gl: Path, short_pointmass: RunLog, tmp_path: Path) -> None:
    path = tmp_path / "video.mp4"
    timing = render_video(short_pointmass, path, SMALL)
    _check_video(path, 1.0, SMALL)
    json.dumps(timing)
    for key in ("render_s", "encode_s", "total_s", "frames", "backend"):
        assert key in timing
    assert timing["frames"] == 10
    assert timing["backend"] in ("egl", "osmesa", "glfw", "glx")


def test_mujoco_video(gl: Path, tmp_path: Path) -> None:
    pytest.importorskip("mj_transport.plants.mujoco_plant")
    run = simulate(load_scenario("paper", {"plant.kind": "mujoco", "duration": 1.0}))
    assert "qpos" in run.arrays
    opts = VideoOptions(width=200, height=150, fps=12, camera="overview")
    path = tmp_path / "video.mp4"
    render_video(run, path, opts)
    _check_video(path, 1.0, opts)


def test_side_by_side_and_gif(gl: Path, short_pointmass: RunLog, tmp_path: Path) -> None:
    off = simulate(
        load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.5, "controller.switching.enabled": False})
    )
    path = tmp_path / "sbs.mp4"
    render_side_by_side({"on": short_pointmass, "off": off}, path, SMALL)
    frames = _check_video(path, 1.0, SMALL, width=2 * SMALL.width)
    # the shorter run holds its last frame: its half stops changing
    left, right = frames[:, :, : SMALL.width].astype(float), frames[:, :, SMALL.width :].astype(float)
    held = np.abs(right[-1] - right[-2]).mean()  # only coding noise
    assert held < 2.0
    assert np.abs(left[-1] - left[-2]).mean() > 2 * held
    gif = tmp_path / "a.gif"
    info = render_gif(short_pointmass, gif, SMALL, every=0.25)
    assert info["frames"] == 5
    assert 0 < gif.stat().st_size < 2_000_000
    assert len(_frames(gif)) == 5


def test_unknown_camera_is_a_value_error(gl: Path, short_pointmass: RunLog, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="camera"):
        render_still(short_pointmass, 0.0, tmp_path / "x.png", VideoOptions(width=64, height=48, camera="nope"))


def test_video_does_not_change_the_metrics(gl: Path, tmp_path: Path) -> None:
    from mj_transport.cli import main

    args = ["run", "paper", "--plant", "pointmass", "--duration", "0.5", "--fps", "10", "--resolution", "96x64"]
    assert main([*args, "--out", str(tmp_path / "a"), "--no-plots"]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--no-plots", "--no-video"]) == 0
    assert (tmp_path / "a" / "video.mp4").stat().st_size > 0
    assert not (tmp_path / "b" / "video.mp4").exists()

    def strip(p: Path) -> dict:
        m = json.loads(p.read_text())
        return {k: v for k, v in m.items() if k not in ("wall_time", "realtime_factor", "video") and "_us_" not in k}

    a, b = strip(tmp_path / "a" / "metrics.json"), strip(tmp_path / "b" / "metrics.json")
    assert a == b
    assert "video" in json.loads((tmp_path / "a" / "metrics.json").read_text())


def test_no_backend_raises_with_what_to_install(
    short_pointmass: RunLog, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # glx needs an X display; with none, no backend starts and the error says what to install
    monkeypatch.setenv("MUJOCO_GL", "glx")
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RenderBackendError, match=r"libegl1 libgl1-mesa-dri.*libosmesa6"):
        render_still(short_pointmass, 0.0, tmp_path / "x.png", VideoOptions(width=64, height=48))


def test_importing_render_sets_mujoco_gl_before_mujoco_is_imported() -> None:
    import subprocess
    import sys

    code = (
        "import os, sys; os.environ.pop('MUJOCO_GL', None); import mj_transport.render; "
        "assert 'mujoco' not in sys.modules, 'render imported mujoco at import time'; "
        "print(os.environ.get('MUJOCO_GL', ''))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() in ("egl", "osmesa", "")


def test_contact_frames_get_a_red_border(gl: Path, short_pointmass: RunLog, tmp_path: Path) -> None:
    from PIL import Image

    run = short_pointmass
    arrays = dict(run.arrays)
    contact = np.zeros((len(arrays["t"]) - 1, arrays["clearance"].shape[1]))
    contact[40:60, 0] = 2  # physics steps in contact with obstacle 0
    arrays["contact_steps"] = contact
    touched = RunLog(run.scenario, arrays, run.collision_radius, run.wall_time)
    opts = VideoOptions(width=160, height=120)
    render_still(touched, 0.5, tmp_path / "contact.png", opts)
    render_still(touched, 0.9, tmp_path / "free.png", opts)
    hit = np.asarray(Image.open(tmp_path / "contact.png")).astype(int)
    free = np.asarray(Image.open(tmp_path / "free.png")).astype(int)
    edge = (slice(1, -1), 1)  # left border column, inside the frame
    assert np.all(hit[edge][:, 0] > 200) and np.all(hit[edge][:, 1:] < 60)
    assert not np.all(free[edge][:, 0] > 200)


def test_render_from_a_script_without_main_guard(gl: Path, tmp_path: Path) -> None:
    """Spawned workers must not re-run the caller's script (which would render again and fail)."""
    import subprocess
    import sys

    out = tmp_path / "still.png"
    script = tmp_path / "user_script.py"
    script.write_text(
        "from pathlib import Path\n"
        "from mj_transport.loop import simulate\n"
        "from mj_transport.render import render_still\n"
        "from mj_transport.scenario import load_scenario\n"
        "run = simulate(load_scenario('paper', {'plant.kind': 'pointmass', 'duration': 0.2}))\n"
        f"render_still(run, 0.1, Path({str(out)!r}))\n"
    )
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.stat().st_size > 1000


def test_frames_place_bodies_from_the_log_and_the_rebuilt_model(short_pointmass: RunLog) -> None:
    """MuJoCo runs replay their logged qpos; runs without one (or of another width) are placed from x."""
    from mj_transport.mjcf_model import build_model
    from mj_transport.render.frames import frame_qpos, frame_times, panel

    run = short_pointmass
    model = build_model(run.scenario)
    times = frame_times(run.scenario.duration, 10)
    p = panel(run, times, "pm")
    assert p.qpos is None
    np.testing.assert_array_equal(frame_qpos(model, p), qpos_from_positions(model, p.positions))
    logged = RunLog(run.scenario, {**run.arrays, "qpos": np.random.default_rng(0).random((len(run["t"]), model.nq))})
    q = panel(logged, times, "log")
    assert q.qpos is not None
    assert frame_qpos(model, q) is q.qpos  # the log's own qpos, drawn as recorded
    other = RunLog(run.scenario, {**run.arrays, "qpos": np.zeros((len(run["t"]), model.nq + 4))})
    np.testing.assert_array_equal(frame_qpos(model, panel(other, times, "x")), frame_qpos(model, p))


def test_segments_join_into_every_frame_in_order(gl: Path, short_pointmass: RunLog, tmp_path: Path) -> None:
    """Three workers, 13 frames: the joined video equals the one a single worker encodes, frame by frame."""
    one, three = (
        VideoOptions(width=160, height=120, fps=13, workers=1),
        VideoOptions(width=160, height=120, fps=13, workers=3),
    )
    timing = render_video(short_pointmass, tmp_path / "seg.mp4", three)
    render_video(short_pointmass, tmp_path / "one.mp4", one)
    joined, single = _frames(tmp_path / "seg.mp4"), _frames(tmp_path / "one.mp4")
    assert len(joined) == len(single) == 13 == timing["frames"]
    assert timing["workers"] == 3
    assert not list(tmp_path.glob(".seg-*"))  # the segments are removed

    # The HUD's first line (run time, model, phi) tells the frames apart; the 3-D picture is too flat to.
    def hud(f: np.ndarray) -> np.ndarray:
        return f[:12].astype(float)

    M = np.array([[np.abs(hud(a) - hud(b)).mean() for b in single] for a in joined])
    assert np.all(np.diag(M) <= M.min(axis=1) + 1e-12)  # joined frame k is single frame k
    # encoding noise (segments start their own groups of pictures) well below the frame-to-frame change
    assert np.diag(M).max() < 0.4 * np.median(M)


def test_render_workers_outlive_an_interrupt_that_reaches_them_while_they_start(
    gl: Path, short_pointmass: RunLog, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Ctrl-C to the process group (`timeout -s INT`, a terminal's) as the render workers start
    killed them with KeyboardInterrupt tracebacks (two of five interrupts of `run paper` printed
    20-40 lines): they start with SIGINT blocked and ignore it, the parent alone stops them."""
    import os
    import signal

    from mj_transport.render import pool

    started = pool.Pool.__init__

    def interrupted(self: pool.Pool, *args: object, **kwargs: object) -> None:
        started(self, *args, **kwargs)  # type: ignore[arg-type]
        for p in self.procs:  # microseconds after the spawn: the children are still loading Python
            os.kill(p.pid, signal.SIGINT)

    monkeypatch.setattr(pool.Pool, "__init__", interrupted)
    path = tmp_path / "video.mp4"
    timing = render_video(short_pointmass, path, VideoOptions(width=160, height=120, fps=10, workers=2))
    assert timing["frames"] == 10 and timing["workers"] == 2
    _check_video(path, 1.0, SMALL)


@pytest.mark.parametrize("workers", [1, 2])
def test_an_interrupted_render_leaves_no_partial_video(
    gl: Path, short_pointmass: RunLog, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, workers: int
) -> None:
    """A Ctrl-C while the workers encode (one worker wrote the video under its final name itself):
    the workers are stopped, and neither a partial video.mp4 nor the hidden folder is left."""
    from mj_transport.render import pool as pool_module

    get = pool_module.Pool.get
    pools: list[pool_module.Pool] = []

    def interrupted(self: pool_module.Pool, i: int, timeout: float = pool_module.FRAME_TIMEOUT) -> tuple[str, Any]:
        kind, payload = get(self, i, timeout)
        if kind == "progress":  # frames are in the encoder: a file has begun
            pools.append(self)
            raise KeyboardInterrupt
        return kind, payload

    monkeypatch.setattr(pool_module.Pool, "get", interrupted)
    path = tmp_path / "video.mp4"
    with pytest.raises(KeyboardInterrupt):
        render_video(short_pointmass, path, VideoOptions(width=160, height=120, fps=30, workers=workers))
    assert pools and not any(p.is_alive() for p in pools[0].procs)
    assert sorted(f.name for f in tmp_path.iterdir()) == []  # no video.mp4, no .video-* folder


def _drawn_rod(run: RunLog, width: int, height: int, camera: str) -> tuple[float, float]:
    """The drawn rod's radius in the scene of frame 0 and the least radius drawn 2 px wide there."""
    from mj_transport.render.frames import Job, panel
    from mj_transport.render.scene import PanelRenderer, min_drawn_radius

    job = Job([panel(run, np.array([0.0]), "rod")], width, height, camera, "fast", 1)
    renderer = PanelRenderer(job.panels[0], job)
    try:
        renderer.render(0)
        scene = renderer.renderer.scene
        rod = next(g for g in scene.geoms[: scene.ngeom] if g.objtype == 5 and g.objid == renderer._rod)  # mjOBJ_GEOM
        cam = scene.camera[0]
        depth = float(np.dot(np.asarray(rod.pos) - np.asarray(cam.pos), np.asarray(cam.forward)))
        least = min_drawn_radius(depth, float(cam.frustum_top - cam.frustum_bottom), float(cam.frustum_near), height)
        return float(rod.size[0]), least
    finally:
        renderer.close()


def test_a_long_rod_is_drawn_at_least_two_pixels_wide(gl: Path, short_pointmass: RunLog) -> None:
    """A 12 m rod framed whole at 160 x 120 is drawn 2 px wide, not its 0.015 m (a fraction of a
    pixel); paper's 1 m rod close up keeps its own radius."""
    long = {
        "plant.kind": "pointmass",
        "duration": 0.1,
        "transport.rod_length": 12.0,
        "transport.start": {"center": [-10.0, -10.0, 2.0], "direction": [1.0, 0.0, 0.0]},
        "transport.goal": {"center": [12.0, 12.0, 4.0], "direction": [1.0, 0.0, 0.0]},
    }
    radius, least = _drawn_rod(simulate(load_scenario("paper", long)), 160, 120, "overview")
    assert least > 0.05 and radius == pytest.approx(least)  # widened: 0.015 m would be under a pixel
    radius, least = _drawn_rod(short_pointmass, 640, 480, "follow")
    assert least < 0.015 and radius == pytest.approx(0.015)  # already wider than 2 px: as modelled


def test_a_video_clears_the_work_folders_of_encodes_whose_process_is_gone(
    gl: Path, short_pointmass: RunLog, tmp_path: Path
) -> None:
    """A parent killed with SIGKILL leaves its hidden encode folder beside the video (its workers
    end with it and nothing cleans up): the next encode there removes it, not one of a process
    that still runs, nor anything else hidden."""
    import subprocess
    import sys

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # its pid now names no process (reuse within the test is not a concern)
    orphan = tmp_path / f".video-{gone.pid}-abc123"
    live = tmp_path / f".video-{os.getppid()}-def456"
    other = tmp_path / ".videos-of-mine"
    for folder in (orphan, live, other):
        folder.mkdir()
        (folder / "part00.mp4").write_bytes(b"partial")
    render_video(short_pointmass, tmp_path / "video.mp4", VideoOptions(width=160, height=120, fps=10))
    assert (tmp_path / "video.mp4").stat().st_size > 0
    assert not orphan.exists() and live.exists() and other.exists()
