"""Render worker processes: started with ``spawn``, each with its own model and GL context.

Two kinds of worker: :func:`frames_worker` renders every ``n``-th frame and sends it back (stills,
GIFs: few frames); :func:`segment_worker` renders a contiguous run of frames and encodes it itself
into an mp4 segment (videos: frames never cross a process boundary and encoding overlaps
rendering), sending back only progress and timings. :func:`start` tries the GL backends in order
(:func:`mj_transport.render.backend.backends`) and raises
:class:`~mj_transport.render.backend.RenderBackendError` when none starts.

``MUJOCO_GL`` and ``LP_NUM_THREADS`` are set in ``os.environ`` only while the workers start (they
read them when they import MuJoCo and create their GL context) and restored afterwards.
``LP_NUM_THREADS`` shares the cores among the workers: llvmpipe would start one raster thread
per core in every worker.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import queue
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mj_transport.processes import environment, shield, start_shielded
from mj_transport.render.backend import INSTALL_HINT, RenderBackendError, backends
from mj_transport.render.frames import Job

__all__ = ["Pool", "WorkerError", "frames_worker", "segment_worker", "start"]

log = logging.getLogger(__name__)

WORKER_START_TIMEOUT = 120.0  # [s] time a worker may take to build its model and GL context
FRAME_TIMEOUT = 120.0  # [s] time to wait for any one message
PROGRESS_EVERY = 10  # frames between progress messages of a segment worker


class WorkerError(Exception):
    """A worker reported an error (GL start-up or rendering)."""


def _draw(renderers: list[Any], overlay: Any, job: Job, f: int) -> tuple[NDArray[np.uint8], float, float]:
    """Frame ``f`` of the job (panels side by side, overlay drawn), render and overlay time [s]."""
    t0 = time.perf_counter()
    parts = [r.render(min(f, len(r.panel.time) - 1)) for r in renderers]
    t1 = time.perf_counter()
    for img, r in zip(parts, renderers, strict=True):
        overlay.draw(img, r.panel, min(f, len(r.panel.time) - 1), r.panel.label if job.show_labels else None)
    frame = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
    return frame, t1 - t0, time.perf_counter() - t1


def _setup(job: Job, out: Any) -> tuple[list[Any], Any] | None:
    shield()  # a Ctrl-C reaches the parent alone, which stops the workers (Pool.close)
    from mj_transport.plants import registry
    from mj_transport.render.overlay import Overlay
    from mj_transport.render.scene import PanelRenderer

    renderers: list[Any] = []
    try:
        for kind in job.plant_kinds:  # a spawned worker has only the built-in kinds
            registry.register(kind)
        for p in job.panels:
            renderers.append(PanelRenderer(p, job))
        overlay = Overlay(job.width, job.height)
    except Exception as exc:  # reported to the parent, which decides (next backend or error)
        for r in renderers:
            r.close()
        out.put(("error", f"{type(exc).__name__}: {exc}"))
        return None
    out.put(("ready", None))
    return renderers, overlay


def frames_worker(job: Job, index: int, count: int, out: Any) -> None:
    """Renders frames ``index, index + count, ...`` of the job and puts them on ``out``."""
    ready = _setup(job, out)
    if ready is None:
        return
    renderers, overlay = ready
    try:
        for f in range(index, job.frames, count):
            frame, rs, os_ = _draw(renderers, overlay, job, f)
            out.put(("frame", (f, np.ascontiguousarray(frame).tobytes(), rs, os_)))
    except Exception as exc:  # reported to the parent
        out.put(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        for r in renderers:
            r.close()


def segment_worker(job: Job, lo: int, hi: int, path: str, fps: int, faststart: bool, out: Any) -> None:
    """Renders frames ``lo..hi-1`` and encodes them into the mp4 ``path``; puts progress and timings on ``out``."""
    from mj_transport.render.encode import encoder

    ready = _setup(job, out)
    if ready is None:
        return
    renderers, overlay = ready
    render_s = overlay_s = encode_s = 0.0
    try:
        size = (job.width * len(job.panels), job.height)
        threads = 0 if faststart else 1  # a single worker writes the video itself; several share the cores
        writer = encoder(Path(path), size, fps, job.quality, faststart=faststart, threads=threads)
        try:
            for n, f in enumerate(range(lo, hi), start=1):
                frame, rs, os_ = _draw(renderers, overlay, job, f)
                render_s += rs
                overlay_s += os_
                t0 = time.perf_counter()
                writer.send(np.ascontiguousarray(frame))
                encode_s += time.perf_counter() - t0
                if n % PROGRESS_EVERY == 0 or f == hi - 1:
                    out.put(("progress", n))
        finally:
            t0 = time.perf_counter()
            writer.close()
            encode_s += time.perf_counter() - t0
        out.put(("done", {"render_s": render_s, "overlay_s": overlay_s, "encode_s": encode_s}))
    except Exception as exc:  # reported to the parent
        out.put(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        for r in renderers:
            r.close()


@contextlib.contextmanager
def _main_module_hidden() -> Iterator[None]:
    """Starts spawned workers without re-running the caller's ``__main__``.

    ``spawn`` re-imports the parent's main script in every child (through ``__main__.__spec__``
    or ``__main__.__file__``), so a user script that renders at top level, without an
    ``if __name__ == "__main__":`` guard, would render again in each worker and fail. The
    workers need only this package, so the main module is hidden from ``spawn`` while they start.
    """
    main = sys.modules.get("__main__")
    if main is None:
        yield
        return
    saved: dict[str, Any] = {k: main.__dict__[k] for k in ("__file__", "__spec__") if k in main.__dict__}
    main.__dict__.pop("__file__", None)
    main.__dict__["__spec__"] = None
    try:
        yield
    finally:
        main.__dict__.pop("__spec__", None)
        main.__dict__.update(saved)


def _kill_group(p: Any) -> None:
    """Kills a worker and its encoder (ffmpeg, in the worker's own process group once it has left
    ours, see :func:`~mj_transport.processes.shield` and :class:`Pool`): a worker stopped alone
    left its ffmpeg a partial frame, which it reported on the terminal ('Invalid buffer size')."""
    if not p.is_alive():
        return
    try:
        if hasattr(os, "killpg") and os.getpgid(p.pid) == p.pid:
            os.killpg(p.pid, signal.SIGKILL)
        else:
            p.kill()
    except ProcessLookupError:  # it ended meanwhile
        pass
    p.join(timeout=5.0)


class Pool:
    """Worker processes, one queue each."""

    def __init__(self, target: Callable[..., None], worker_args: list[tuple[Any, ...]], backend: str) -> None:
        self.n = len(worker_args)
        self.backend = backend
        ctx = mp.get_context("spawn")
        self.queues = [ctx.Queue(maxsize=6) for _ in range(self.n)]
        self.procs = [
            ctx.Process(target=target, args=(*a, self.queues[i]), daemon=True) for i, a in enumerate(worker_args)
        ]
        # ffmpeg in its worker's process group (imageio-ffmpeg gives it its own, against Ctrl-C:
        # the worker has left the terminal's group already), so that _kill_group stops both.
        env = {"MUJOCO_GL": backend, "IMAGEIO_FFMPEG_NO_PREVENT_SIGINT": "1"}
        if "LP_NUM_THREADS" not in os.environ:
            env["LP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // self.n))
        try:
            with environment(env), _main_module_hidden():
                for p in self.procs:
                    start_shielded(p)
        except BaseException:  # a Ctrl-C while they start: none may be left rendering
            for p in self.procs:
                if p.pid is not None:
                    _kill_group(p)
            raise

    def get(self, i: int, timeout: float = FRAME_TIMEOUT) -> tuple[str, Any]:
        """The next message of worker ``i``; raises :class:`WorkerError` for an error or a dead worker."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                kind, payload = self.queues[i].get(timeout=1.0)
            except queue.Empty:
                if not self.procs[i].is_alive():
                    raise WorkerError(f"render worker {i} exited with code {self.procs[i].exitcode}") from None
                if time.monotonic() > deadline:
                    raise WorkerError(f"render worker {i} sent nothing for {timeout:.0f} s") from None
                continue
            if kind == "error":
                raise WorkerError(str(payload))
            return kind, payload

    def wait_ready(self) -> None:
        for i in range(self.n):
            self.get(i, WORKER_START_TIMEOUT)

    def frames(self, job: Job) -> Iterator[NDArray[np.uint8]]:
        """Frames of :func:`frames_worker` workers in order, as (height, width_total, 3) uint8 arrays."""
        h, w = job.height, job.width * len(job.panels)
        self.render_s = self.overlay_s = 0.0
        for f in range(job.frames):
            _, (idx, data, rs, os_) = self.get(f % self.n)
            if idx != f:
                raise WorkerError(f"frame {idx} arrived where frame {f} was expected")
            self.render_s += rs
            self.overlay_s += os_
            yield np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)

    def close(self, abort: bool = False) -> None:
        """Waits for the workers to finish (up to 5 s each), or with ``abort`` (an interrupt or an
        error: they ignore SIGINT) stops them at once."""
        for p in self.procs:
            if abort:
                _kill_group(p)
            else:
                p.join(timeout=5.0)
            if p.is_alive():
                p.terminate()
                p.join(timeout=5.0)
        for q in self.queues:
            q.close()


def start(target: Callable[..., None], worker_args: list[tuple[Any, ...]]) -> Pool:
    """Starts the workers with the first GL backend that works.

    Raises:
        ValueError: the job names a camera the model does not have.
        RenderBackendError: no backend started (the message says what to install).
    """
    if "mujoco" in sys.modules:
        log.debug("mujoco already imported here; rendering runs in spawned workers, unaffected")
    errors = []
    for backend in backends():
        pool = Pool(target, worker_args, backend)
        try:
            pool.wait_ready()
            log.info("rendering with MUJOCO_GL=%s, %d workers", backend, pool.n)
        except WorkerError as exc:
            pool.close()
            message = str(exc)
            if message.startswith("ValueError: camera"):
                raise ValueError(message.removeprefix("ValueError: ")) from None
            log.warning("offscreen rendering with MUJOCO_GL=%s failed: %s", backend, message)
            errors.append(f"{backend}: {message}")
            continue
        except BaseException:  # a Ctrl-C: the workers stopped at once, their encoders with them
            pool.close(abort=True)
            raise
        return pool
    raise RenderBackendError(f"no offscreen OpenGL backend started ({'; '.join(errors)}); {INSTALL_HINT}")
