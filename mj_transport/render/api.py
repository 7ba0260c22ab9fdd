"""The public rendering calls: videos, side-by-side videos, stills and GIFs of recorded runs."""

from __future__ import annotations

import logging
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mj_transport.render.backend import RenderBackendError
from mj_transport.render.frames import Job, frame_times, panel
from mj_transport.render.pool import WorkerError, frames_worker, segment_worker, start

__all__ = ["QUALITIES", "VideoOptions", "render_gif", "render_side_by_side", "render_still", "render_video"]

log = logging.getLogger(__name__)

QUALITIES = ("fast", "high")


@dataclass(frozen=True)
class VideoOptions:
    """How to render.

    Attributes:
        width: frame width [px] (per panel for side-by-side videos).
        height: frame height [px].
        fps: frames per second of the video [1/s]; frames sample the run at this rate.
        camera: a camera of the model (``follow``, ``overview``) or ``free`` (MuJoCo's default view).
        quality: ``"fast"`` (no shadows, reflections, multisampling, floor texture or hidden
            skybox, coarser sphere meshes; x264 ``ultrafast``) or ``"high"`` (the model's full
            look; x264 ``medium``, lower CRF).
        workers: render processes; 0 picks ``min(2, cpu_count)``.
    """

    width: int = 640
    height: int = 480
    fps: int = 30
    camera: str = "follow"
    quality: str = "fast"
    workers: int = 0

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"VideoOptions: width x height {self.width}x{self.height}; each must be in 16..4096")
        if self.fps < 1:
            raise ValueError(f"VideoOptions.fps: got {self.fps}; expected a positive integer")
        if self.quality not in QUALITIES:
            raise ValueError(f"VideoOptions.quality: got {self.quality!r}; expected one of {QUALITIES}")
        if self.workers < 0:
            raise ValueError(f"VideoOptions.workers: got {self.workers}; expected >= 0 (0: automatic)")

    @property
    def n_workers(self) -> int:
        """Worker processes to use."""
        return self.workers or max(1, min(2, os.cpu_count() or 1))


def _progress(total: int, desc: str) -> Any:
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, leave=False)


def _work_prefix(path: Path, pid: int) -> str:
    """The name prefix of the hidden folder process ``pid`` encodes ``path`` in."""
    return f".{path.stem}-{pid}-"


def _remove_orphaned_work(path: Path) -> None:
    """Removes the hidden folders beside ``path`` left by encodes whose process is gone (a parent
    killed with SIGKILL cleans nothing up; its workers end with it, see
    :func:`mj_transport.processes.follow_parent`). A folder of a process that runs is kept."""
    for folder in path.parent.glob(f".{path.stem}-*-*"):
        # .<stem>-<pid>-<mkdtemp's suffix, which has no "-">: not another video's, ".<stem>-2-<pid>-..."
        pid_text, _, suffix = folder.name[len(path.stem) + 2 :].partition("-")
        if not folder.is_dir() or not pid_text.isdigit() or "-" in suffix:
            continue
        try:
            os.kill(int(pid_text), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except (PermissionError, OverflowError):  # another user's process, or no such pid at all
            continue


def _encode(job: Job, path: Path, fps: int, n_workers: int, desc: str) -> dict[str, Any]:
    """Renders and encodes the job: each worker a contiguous segment, joined at the end."""
    from mj_transport.render.encode import concat

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    n = max(1, min(n_workers, job.frames))
    bounds = np.linspace(0, job.frames, n + 1).round().astype(int)
    # Everything is written in a hidden folder beside ``path`` (named by this process, so that a
    # later encode can tell an orphaned one) and moved onto it once whole: an interrupt or an
    # error leaves no partial video under the final name.
    _remove_orphaned_work(path)
    tmp = Path(tempfile.mkdtemp(prefix=_work_prefix(path, os.getpid()), dir=path.parent))
    whole = tmp / path.name
    segments = [whole] if n == 1 else [tmp / f"part{i:02d}.mp4" for i in range(n)]
    args = [(job, int(bounds[i]), int(bounds[i + 1]), str(segments[i]), fps, n == 1) for i in range(n)]
    bar = _progress(job.frames, desc)
    pool = None
    stats: list[dict[str, float]] = []
    finished = False  # else (an interrupt, an error) the workers are stopped at once
    try:
        try:
            pool = start(segment_worker, args)
            t_ready = time.perf_counter()
            seen = [0] * n
            done = [False] * n
            while not all(done):
                for i in range(n):
                    if done[i]:
                        continue
                    kind, payload = pool.get(i)
                    if kind == "progress":
                        if bar is not None:
                            bar.update(payload - seen[i])
                        seen[i] = payload
                    elif kind == "done":
                        done[i] = True
                        stats.append(payload)
            finished = True
        except WorkerError as exc:
            raise RenderBackendError(f"rendering failed: {exc}") from None
        finally:
            if pool is not None:
                pool.close(abort=not finished)
        t_join = time.perf_counter()
        if n > 1:
            concat(segments, whole)
        join_s = time.perf_counter() - t_join
        os.replace(whole, path)
    finally:
        if bar is not None:
            bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
    total = time.perf_counter() - t_start
    frames = job.frames
    render_s = sum(s["render_s"] for s in stats)
    overlay_s = sum(s["overlay_s"] for s in stats)
    encode_s = sum(s["encode_s"] for s in stats) + join_s
    return {
        "frames": frames,
        "width": job.width * len(job.panels),
        "height": job.height,
        "fps": fps,
        "quality": job.quality,
        "backend": pool.backend,
        "workers": pool.n,
        "startup_s": t_ready - t_start,
        "render_s": render_s,
        "overlay_s": overlay_s,
        "encode_s": encode_s,
        "join_s": join_s,
        "total_s": total,
        "render_ms_per_frame": 1e3 * render_s / frames,
        "overlay_ms_per_frame": 1e3 * overlay_s / frames,
        "encode_wait_ms_per_frame": 1e3 * encode_s / frames,
        "frames_per_s": frames / total if total > 0 else None,
        "path": str(path),
    }


def _collect(job: Job, n_workers: int) -> tuple[list[NDArray[np.uint8]], str]:
    n = max(1, min(n_workers, job.frames))
    pool = start(frames_worker, [(job, i, n) for i in range(n)])
    finished = False  # else (an interrupt, an error) the workers are stopped at once
    try:
        frames = [np.array(f) for f in pool.frames(job)]
        finished = True
    except WorkerError as exc:
        raise RenderBackendError(f"rendering failed: {exc}") from None
    finally:
        pool.close(abort=not finished)
    return frames, pool.backend


def render_video(run: Any, path: Path, opts: VideoOptions | None = None) -> dict[str, Any]:
    """Renders the run to an H.264 mp4 (yuv420p).

    Frames sample the run at ``opts.fps`` from t = 0, ``round(duration * fps)`` of them, each
    showing the nearest recorded state.

    Args:
        run: the recorded run (``.scenario``, ``.arrays``, ``.collision_radius``: a
            :class:`~mj_transport.loop.RunLog`).
        path: the ``.mp4`` to write (parent folders are created).
        opts: size, rate, camera, look.

    Returns:
        Timings and facts, JSON-serialisable: ``frames``, ``backend``, ``workers``,
        ``startup_s`` (worker start, model and GL context), ``render_s`` and ``overlay_s``
        (summed over the workers) [s], ``encode_s`` (time the workers spent handing frames to
        their encoders and closing them, plus ``join_s``, joining the segments) [s], ``total_s``
        (wall clock) [s] and per-frame figures [ms].

    Raises:
        RenderBackendError: neither EGL nor OSMesa started (the message says what to install).
        ValueError: unknown camera.
    """
    opts = opts or VideoOptions()
    times = frame_times(run.scenario.duration, opts.fps)
    job = Job([panel(run, times, run.scenario.name)], opts.width, opts.height, opts.camera, opts.quality, len(times))
    timing = _encode(job, Path(path), opts.fps, opts.n_workers, f"video {Path(path).name}")
    log.info("rendered %d frames to %s in %.1f s", timing["frames"], path, timing["total_s"])
    return timing


def render_side_by_side(runs: dict[str, Any], path: Path, opts: VideoOptions | None = None) -> dict[str, Any]:
    """Renders several runs (usually two) next to each other, each panel labelled.

    Each panel is ``opts.width`` x ``opts.height``; the video is as wide as all panels. A run
    shorter than the longest holds its last frame.

    Args:
        runs: label -> run, left to right.
        path: the ``.mp4`` to write.
        opts: panel size, rate, camera, look.

    Returns:
        Timings as :func:`render_video`.

    Raises:
        ValueError: ``runs`` is empty, or an unknown camera.
        RenderBackendError: no GL backend started.
    """
    if not runs:
        raise ValueError("render_side_by_side: runs is empty; give label -> run")
    opts = opts or VideoOptions()
    duration = max(r.scenario.duration for r in runs.values())
    times = frame_times(duration, opts.fps)
    panels = [panel(r, times, label) for label, r in runs.items()]
    job = Job(panels, opts.width, opts.height, opts.camera, opts.quality, len(times), show_labels=True)
    return _encode(job, Path(path), opts.fps, opts.n_workers, f"video {Path(path).name}")


def render_still(run: Any, t: float, path: Path, opts: VideoOptions | None = None) -> Path:
    """Renders the state nearest to time ``t`` [s] as a PNG (same look as the video)."""
    from PIL import Image

    opts = opts or VideoOptions()
    job = Job(
        [panel(run, np.array([float(t)]), run.scenario.name)], opts.width, opts.height, opts.camera, opts.quality, 1
    )
    frames, _ = _collect(job, 1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(frames[0]).save(path)
    return path


def render_gif(
    run: Any,
    path: Path,
    opts: VideoOptions | None = None,
    every: float = 0.5,
    t_end: float | None = None,
) -> dict[str, Any]:
    """Renders a small animated GIF: one frame every ``every`` [s] of the run, shown at ``opts.fps``.

    Args:
        run: the recorded run.
        path: the ``.gif`` to write.
        opts: size, playback rate and look (default 320x240 at 10 frames per second).
        every: run time between frames [s].
        t_end: last time to show [s] (default: the run's duration).

    Returns:
        ``frames``, ``path``, ``bytes`` and ``total_s``.
    """
    from PIL import Image

    opts = opts or VideoOptions(width=320, height=240, fps=10)
    t0 = time.perf_counter()
    end = run.scenario.duration if t_end is None else min(t_end, run.scenario.duration)
    times = np.arange(0.0, end + 1e-9, every)
    job = Job([panel(run, times, run.scenario.name)], opts.width, opts.height, opts.camera, opts.quality, len(times))
    frames, _ = _collect(job, opts.n_workers)
    images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT) for f in frames]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000 / opts.fps), loop=0, optimize=True
    )
    return {"frames": len(images), "path": str(path), "bytes": path.stat().st_size, "total_s": time.perf_counter() - t0}
