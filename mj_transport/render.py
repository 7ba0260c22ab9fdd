"""Videos, stills and GIFs of a recorded run, rendered offscreen with MuJoCo.

Rendering replays the log: for each frame the nearest recorded state is written into
``qpos`` (MuJoCo plant: the logged ``qpos``; point-mass plant: the rod centred between the
drones and turned from drone 1 to drone 2, the drones kept level) and ``mj_forward`` places the
bodies; nothing runs inside the control loop. Each frame shows the drones and the rod with
their real geometry, obstacles coloured by the rod's clearance (green far, orange near, red
below the safety bound or while their barrier row is active, bright red at contact), goal
markers, trails of both drones over the last :data:`TRAIL_SECONDS`, and a text overlay with
time, selected model, its estimate, :math:`\\phi`, least clearance and contact status (on the
quadrotor plant also each drone's tilt and which drones' rotors saturated); a
contact adds a red border and "CONTACT".

Processes and GL: frames are rendered by worker processes started with ``spawn``; each builds
its own model and :class:`mujoco.Renderer` and renders every ``n``-th frame, while this
process encodes frames in order through imageio-ffmpeg (H.264, yuv420p). ``MUJOCO_GL`` is read
by MuJoCo when ``mujoco`` is first imported, so this module sets it (``egl`` when unset) in
``os.environ`` before it imports anything that imports MuJoCo, and the workers, being fresh
interpreters, inherit it: a ``mujoco`` imported earlier in this process does not matter. If
the workers cannot start EGL they are restarted with ``osmesa``; if no backend starts,
:class:`RenderBackendError` says what to install.
"""

from __future__ import annotations

import contextlib
import ctypes.util
import logging
import multiprocessing as mp
import os
import queue
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

# None of these imports MuJoCo (checked by tests/test_render.py), so MUJOCO_GL below is set in time.
from mj_transport.errors import MjTransportError
from mj_transport.loop import RunLog
from mj_transport.scenario import Scenario

_GL_LIBS = {"egl": "EGL", "osmesa": "OSMesa"}


def _installed_backends() -> list[str]:
    """The offscreen backends whose library the loader finds (EGL first)."""
    return [b for b, lib in _GL_LIBS.items() if ctypes.util.find_library(lib)]


# MuJoCo picks its GL backend when ``mujoco`` is first imported. Only a backend whose library is
# present is set: importing mujoco with MUJOCO_GL naming a missing library fails outright.
if not os.environ.get("MUJOCO_GL") and "mujoco" not in sys.modules and _installed_backends():
    os.environ["MUJOCO_GL"] = _installed_backends()[0]

__all__ = [
    "QUALITIES",
    "RenderBackendError",
    "VideoOptions",
    "render_gif",
    "render_side_by_side",
    "render_still",
    "render_video",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

QUALITIES = ("fast", "high")
BACKENDS = ("egl", "osmesa")
TRAIL_SECONDS = 4.0  # [s] length of the drone trails
TRAIL_SAMPLES = 40  # segments per trail
TRAIL_WIDTH = 3.0  # [px]
NEAR_CLEARANCE = 0.3  # [m] clearance at which an obstacle is fully orange
FAR_CLEARANCE = 1.5  # [m] clearance at which an obstacle is fully green
FAST_SLICES, FAST_STACKS = 20, 12  # sphere/capsule tessellation of the fast look (MuJoCo: 28, 16)
FLOOR_RGBA = (0.22, 0.26, 0.3, 1.0)  # plain floor of the fast look
WORKER_START_TIMEOUT = 120.0  # [s] time a worker may take to build its model and GL context
FRAME_TIMEOUT = 120.0  # [s] time to wait for any one frame
INSTALL_HINT = (
    "install an offscreen OpenGL backend: EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) "
    "or OSMesa (apt-get install libosmesa6), or set MUJOCO_GL to a backend that works here"
)


class RenderBackendError(MjTransportError):
    """No offscreen OpenGL backend could be started; the message says what to install."""


@dataclass(frozen=True)
class VideoOptions:
    """How to render.

    Attributes:
        width: frame width [px] (per panel for side-by-side videos).
        height: frame height [px].
        fps: frames per second of the video [1/s]; frames sample the run at this rate.
        camera: a camera of the model (``follow``, ``overview``) or ``free`` (MuJoCo's default view).
        quality: ``"fast"`` (no shadows, reflections, multisampling or floor texture, coarser
            sphere meshes; x264 ``ultrafast``)
            or ``"high"`` (the model's full look; x264 ``medium``, lower CRF).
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


# --- what to draw: computed once from the log, sent to the workers --------------------------------


def _quat_conj(q: FloatArray) -> FloatArray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def qpos_from_positions(x: FloatArray) -> FloatArray:
    """MuJoCo ``qpos`` for logged drone positions (point-mass runs), shape (K+1, 15).

    The rod's free joint sits at the midpoint of the drones with its x axis turned from drone 1
    onto drone 2 (the convention of :mod:`mj_transport.mjcf_model`); each drone's ball joint
    undoes the rod's rotation so the drones stay level.

    Args:
        x: states, shape (K+1, 12) [m, m/s].
    """
    from mj_transport.mjcf_model import rod_quaternion

    qpos = np.empty((len(x), 15))
    for k, xk in enumerate(x):
        p1, p2 = xk[0:3], xk[6:9]
        q = rod_quaternion(p1, p2)
        qc = _quat_conj(q)
        qpos[k] = np.concatenate((0.5 * (p1 + p2), q, qc, qc))
    return qpos


@dataclass
class _Panel:
    """Everything a worker needs to draw one run (arrays sampled at the frame times)."""

    scenario: Scenario
    label: str
    qpos: FloatArray | None  # (F, nq), None for runs without a logged qpos
    positions: FloatArray  # (F, 12) states [m, m/s]
    time: FloatArray  # (F,) [s] run time of each frame
    trails: FloatArray  # (F, 2, TRAIL_SAMPLES + 1, 3) [m]
    clearance: FloatArray  # (F, n_obs) [m]
    active: NDArray[np.bool_]  # (F, n_obs)
    contact: NDArray[np.bool_]  # (F, n_obs)
    j_star: NDArray[np.int32]  # (F,)
    theta: FloatArray  # (F, 6)
    phi: FloatArray  # (F,)
    margin: float  # [m]
    tilt: FloatArray | None = None  # (F, 2) [deg] largest tilt of each drone in the step (quadrotors)
    saturated: NDArray[np.bool_] | None = None  # (F, 2) a rotor allocation desaturated in the step


def _panel(run: RunLog, times: FloatArray, label: str) -> _Panel:
    a = run.arrays
    t = np.asarray(a["t"])
    K = len(t) - 1
    # nearest state; per-step signals from the step that starts there (the last step at the end)
    dt = float(t[1] - t[0]) if K else 1.0
    k = np.clip(np.rint((np.asarray(times, dtype=float) - t[0]) / dt).astype(int), 0, K)
    s = np.clip(k, 0, max(K - 1, 0))
    if "qpos" in a and a["qpos"].shape[0] == K + 1:
        qpos: FloatArray | None = np.asarray(a["qpos"], dtype=float)[k]
    else:
        qpos = None  # made from the drone positions in the worker (MuJoCo is imported only there)
    x = np.asarray(a["x"], dtype=float)
    trails = np.empty((len(times), 2, TRAIL_SAMPLES + 1, 3))
    for f, tf in enumerate(t[k]):
        tt = np.linspace(max(tf - TRAIL_SECONDS, 0.0), tf, TRAIL_SAMPLES + 1)
        for d, off in enumerate((0, 6)):
            for c in range(3):
                trails[f, d, :, c] = np.interp(tt, t, x[:, off + c])
    clearance = np.asarray(a["clearance"], dtype=float)[k]
    n_obs = clearance.shape[1]
    if "contact_steps" in a:
        contact = np.asarray(a["contact_steps"])[s] > 0
    else:
        contact = clearance <= run.collision_radius
    sc = run.scenario
    return _Panel(
        scenario=sc,
        label=label,
        qpos=qpos,
        positions=np.asarray(a["x"], dtype=float)[k],
        time=t[k],
        trails=trails,
        clearance=clearance,
        active=np.asarray(a["acbf_active"], dtype=bool)[s].reshape(len(times), n_obs),
        contact=np.asarray(contact, dtype=bool).reshape(len(times), n_obs),
        j_star=np.asarray(a["j_star"])[s].astype(np.int32),
        theta=np.asarray(a["theta_hat"], dtype=float)[s],
        phi=np.asarray(a["phi"], dtype=float)[s],
        margin=float(run.collision_radius + sc.controller.acbf.margin),
        tilt=np.degrees(np.asarray(a["tilt_max"], dtype=float)[s]) if "tilt_max" in a else None,
        saturated=(np.asarray(a["rotor_saturation"])[s] > 0.0) if "rotor_saturation" in a else None,
    )


@dataclass
class _Job:
    panels: list[_Panel]
    width: int
    height: int
    camera: str
    quality: str
    frames: int
    show_labels: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


def _frame_times(duration: float, fps: float) -> FloatArray:
    n = max(1, round(duration * fps))
    return np.arange(n) / fps


# --- the worker side: MuJoCo and PIL ------------------------------------------------------------


def _obstacle_rgba(clear: float, margin: float, active: bool, contact: bool) -> tuple[float, ...]:
    """Colour of an obstacle for the rod's clearance [m] to it."""
    if contact:
        return (1.0, 0.0, 0.0, 0.75)
    if active or clear < margin:
        return (0.9, 0.15, 0.1, 0.5)
    w = float(np.clip((clear - NEAR_CLEARANCE) / (FAR_CLEARANCE - NEAR_CLEARANCE), 0.0, 1.0))
    orange, green = np.array([1.0, 0.55, 0.05]), np.array([0.2, 0.75, 0.3])
    rgb = w * green + (1 - w) * orange
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 0.4)


class _PanelRenderer:
    """One run's model, data and renderer inside a worker."""

    TRAIL_RGB = ((0.95, 0.45, 0.1), (0.15, 0.55, 0.95))  # drone 1 orange, drone 2 blue (their marks)

    def __init__(self, panel: _Panel, job: _Job) -> None:
        import mujoco

        from mj_transport.mjcf_model import build_scene_model

        self.mj = mujoco
        self.panel = panel
        self.model = build_scene_model(panel.scenario)
        fast = job.quality == "fast"
        if fast:
            self.model.vis.quality.offsamples = 0
            self._plain_floor()
            # coarser built-in meshes: per-vertex work is a good part of a frame on llvmpipe
            self.model.vis.quality.numslices = FAST_SLICES
            self.model.vis.quality.numstacks = FAST_STACKS
        self.data = mujoco.MjData(self.model)
        self.qpos = panel.qpos if panel.qpos is not None else qpos_from_positions(panel.positions)
        self.renderer = mujoco.Renderer(self.model, job.height, job.width, max_geom=2000)
        self.option = mujoco.MjvOption()
        self.flags: dict[Any, int] = {}
        if fast:
            for f in ("mjRND_SHADOW", "mjRND_REFLECTION"):
                self.flags[getattr(mujoco.mjtRndFlag, f)] = 0
        self.obstacle_ids = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_{i}")
            for i in range(len(panel.scenario.obstacles))
        ]
        if job.camera == "free":
            self.camera: Any = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(self.model, self.camera)
        else:
            if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, job.camera) < 0:
                names = [self.model.camera(i).name for i in range(self.model.ncam)]
                raise ValueError(f"camera: got {job.camera!r}; the model has {', '.join(names)} (or 'free')")
            self.camera = job.camera
        self.fast = fast
        self._trail_rgba: list[list[NDArray[np.float32]]] | None = None
        self._zero3 = np.zeros(3)
        self._ident = np.eye(3).ravel()

    def _plain_floor(self) -> None:
        """Drops the floor's checker texture: trilinear texture sampling is ~20 % of a frame on llvmpipe."""
        mujoco = self.mj
        fid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if fid < 0 or self.model.geom_matid[fid] < 0:
            return
        mid = self.model.geom_matid[fid]
        self.model.mat_texid[mid] = -1
        self.model.mat_rgba[mid] = FLOOR_RGBA

    def render(self, f: int) -> NDArray[np.uint8]:
        mujoco = self.mj
        p = self.panel
        self.data.qpos[:] = self.qpos[f]
        mujoco.mj_forward(self.model, self.data)
        r = self.renderer
        r.update_scene(self.data, self.camera, self.option)
        scene = r.scene
        for flag, v in self.flags.items():
            scene.flags[flag] = v
        colours = {
            gid: _obstacle_rgba(p.clearance[f, i], p.margin, bool(p.active[f, i]), bool(p.contact[f, i]))
            for i, gid in enumerate(self.obstacle_ids)
        }
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        for g in range(scene.ngeom):
            sg = scene.geoms[g]
            if sg.objtype == geom_type and sg.objid in colours:
                sg.rgba[:] = colours[sg.objid]
                sg.transparent = 1
        self._trails(scene, p.trails[f])
        return r.render()

    def _trails(self, scene: Any, trails: FloatArray) -> None:
        """Adds both drones' trails to the scene as line segments fading towards the past."""
        mujoco = self.mj
        n = trails.shape[1] - 1
        if self._trail_rgba is None:
            fade = 0.25 + 0.75 * (np.arange(n) + 1) / n
            self._trail_rgba = [[np.array([*self.TRAIL_RGB[d], a], dtype=np.float32) for a in fade] for d in range(2)]
        zero, ident = self._zero3, self._ident
        line = mujoco.mjtGeom.mjGEOM_LINE
        moved = np.any(trails[:, 1:] != trails[:, :-1], axis=2)  # skip zero-length segments (at rest)
        for d in range(2):
            rgba = self._trail_rgba[d]
            pts = trails[d]
            for i in np.nonzero(moved[d])[0]:
                if scene.ngeom >= scene.maxgeom:
                    return
                g = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(g, line, zero, zero, ident, rgba[i])
                mujoco.mjv_connector(g, line, TRAIL_WIDTH, pts[i], pts[i + 1])
                scene.ngeom += 1

    def close(self) -> None:
        self.renderer.close()


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSansMono-Bold.ttf"
        return ImageFont.truetype(str(path), size)
    except (ImportError, OSError):
        return ImageFont.load_default()


class _Overlay:
    """Text and contact border drawn onto a frame with PIL."""

    def __init__(self, width: int, height: int) -> None:
        self.size = max(10, round(height / 34))
        self.font = _font(self.size)
        self.big = _font(max(14, round(height / 12)))
        self.label_font = _font(max(11, round(height / 26)))
        self.border = max(3, round(height / 80))

    def draw(self, frame: NDArray[np.uint8], p: _Panel, f: int, label: str | None) -> NDArray[np.uint8]:
        """Draws the overlay onto ``frame`` (modified in place and returned).

        Only the text box goes through PIL; the darkened background is done in numpy, and the
        full frame is handed to PIL only at a contact (border and "CONTACT").
        """
        from PIL import Image, ImageDraw

        clear = p.clearance[f]
        contact = bool(p.contact[f].any())
        if clear.size:
            i = int(np.argmin(clear))
            least = f"least clearance {clear[i]:6.3f} m (O{i + 1})"
        else:
            least = "no obstacles"
        th = " ".join(f"{v:4.2f}" for v in p.theta[f])
        if contact:
            status = "contact: " + ", ".join(f"O{i + 1}" for i in np.nonzero(p.contact[f])[0])
        else:
            status = "contact: none"
        active = [f"O{i + 1}" for i in np.nonzero(p.active[f])[0]]
        lines = [
            f"t = {p.time[f]:6.2f} s    j* = {int(p.j_star[f]):3d}    phi = {p.phi[f]:6.3f}",
            f"theta_j* = [{th}]",
            least,
            f"{status}    ACBF active: {', '.join(active) if active else '-'}",
        ]
        if p.tilt is not None and p.saturated is not None:
            sat = ", ".join(f"{d + 1}" for d in np.nonzero(p.saturated[f])[0]) or "-"
            lines.append(f"tilt {p.tilt[f, 0]:4.1f} / {p.tilt[f, 1]:4.1f} deg    rotors saturated: {sat}")
        pad = self.size // 2
        line_h = int(self.size * 1.25)
        box_w = min(frame.shape[1], max(int(self.font.getlength(s)) for s in lines) + 2 * pad)
        box_h = min(frame.shape[0], line_h * len(lines) + 2 * pad)
        self._text_box(
            frame,
            0,
            0,
            box_w,
            box_h,
            lines,
            pad,
            line_h,
            self.font,
            [(255, 90, 80) if (n == 3 and contact) else (235, 235, 235) for n in range(len(lines))],
        )
        if label:
            w = int(self.label_font.getlength(label)) + 2 * pad
            h = int(self.label_font.size * 1.5)
            x0 = max(0, (frame.shape[1] - w) // 2)
            y0 = max(0, frame.shape[0] - h - pad)
            self._text_box(
                frame,
                x0,
                y0,
                min(w, frame.shape[1]),
                h,
                [label],
                pad,
                h,
                self.label_font,
                [(255, 255, 255)],
                top=h // 8,
            )
        if contact:
            img = Image.fromarray(frame)
            draw = ImageDraw.Draw(img)
            draw.rectangle((0, 0, img.width - 1, img.height - 1), outline=(255, 0, 0), width=self.border)
            text = "CONTACT"
            w = int(draw.textlength(text, font=self.big))
            draw.text(
                ((img.width - w) // 2, int(0.78 * img.height) - self.big.size),
                text,
                font=self.big,
                fill=(255, 30, 30),
                stroke_width=2,
                stroke_fill=(0, 0, 0),
            )
            frame[:] = np.asarray(img)
        return frame

    @staticmethod
    def _text_box(
        frame: NDArray[np.uint8],
        x0: int,
        y0: int,
        w: int,
        h: int,
        lines: list[str],
        pad: int,
        line_h: int,
        font: Any,
        colours: list[tuple[int, int, int]],
        top: int | None = None,
    ) -> None:
        from PIL import Image, ImageDraw

        region = frame[y0 : y0 + h, x0 : x0 + w]
        region[:] = (region.astype(np.uint16) * 105 >> 8).astype(np.uint8)  # darken to ~40 %
        img = Image.fromarray(region)
        draw = ImageDraw.Draw(img)
        for n, (s, c) in enumerate(zip(lines, colours, strict=True)):
            draw.text((pad, (pad if top is None else top) + n * line_h), s, font=font, fill=c)
        region[:] = np.asarray(img)


def _worker(job: _Job, index: int, count: int, out: Any) -> None:
    """Renders frames ``index, index + count, ...`` of the job and puts them on ``out``."""
    try:
        renderers = [_PanelRenderer(p, job) for p in job.panels]
    except Exception as exc:
        out.put(("error", f"{type(exc).__name__}: {exc}"))
        return
    try:
        overlay = _Overlay(job.width, job.height)
        out.put(("ready", None))
        for f in range(index, job.frames, count):
            t0 = time.perf_counter()
            parts = []
            for r in renderers:
                g = min(f, len(r.panel.time) - 1)
                parts.append(r.render(g))
            t1 = time.perf_counter()
            drawn = [
                overlay.draw(img, r.panel, min(f, len(r.panel.time) - 1), r.panel.label if job.show_labels else None)
                for img, r in zip(parts, renderers, strict=True)
            ]
            frame = drawn[0] if len(drawn) == 1 else np.concatenate(drawn, axis=1)
            t2 = time.perf_counter()
            out.put(("frame", (f, np.ascontiguousarray(frame).tobytes(), t1 - t0, t2 - t1)))
    except Exception as exc:
        out.put(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        for r in renderers:
            r.close()


# --- the parent side: processes, backends, encoding ------------------------------------------------


class _WorkerError(Exception):
    """A worker reported an error (GL start-up or rendering)."""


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


class _Pool:
    """Worker processes rendering one job, frames collected in order."""

    def __init__(self, job: _Job, n_workers: int, backend: str) -> None:
        self.job = job
        self.n = max(1, min(n_workers, job.frames))
        self.backend = backend
        ctx = mp.get_context("spawn")
        os.environ["MUJOCO_GL"] = backend  # the spawned interpreters read it when importing mujoco
        self.queues = [ctx.Queue(maxsize=6) for _ in range(self.n)]
        self.procs = [
            ctx.Process(target=_worker, args=(job, i, self.n, self.queues[i]), daemon=True) for i in range(self.n)
        ]
        user_threads = os.environ.get("LP_NUM_THREADS")
        if user_threads is None:
            # llvmpipe starts one raster thread per core in every worker: share the cores instead
            os.environ["LP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // self.n))
        try:
            with _main_module_hidden():
                for p in self.procs:
                    p.start()
        finally:
            if user_threads is None:
                del os.environ["LP_NUM_THREADS"]
        self.render_s = 0.0
        self.overlay_s = 0.0

    def _get(self, i: int, timeout: float) -> tuple[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            try:
                msg: tuple[str, Any] = self.queues[i].get(timeout=1.0)
                return msg
            except queue.Empty:
                if not self.procs[i].is_alive():
                    code = self.procs[i].exitcode
                    raise _WorkerError(f"render worker {i} exited with code {code}") from None
                if time.monotonic() > deadline:
                    raise _WorkerError(f"render worker {i} sent nothing for {timeout:.0f} s") from None

    def wait_ready(self) -> None:
        for i in range(self.n):
            kind, payload = self._get(i, WORKER_START_TIMEOUT)
            if kind == "error":
                raise _WorkerError(str(payload))

    def frames(self) -> Any:
        """Yields the frames in order as (height, width_total, 3) uint8 arrays."""
        h = self.job.height
        w = self.job.width * len(self.job.panels)
        for f in range(self.job.frames):
            kind, payload = self._get(f % self.n, FRAME_TIMEOUT)
            if kind == "error":
                raise _WorkerError(str(payload))
            idx, data, rs, os_ = payload
            if idx != f:
                raise _WorkerError(f"frame {idx} arrived where frame {f} was expected")
            self.render_s += rs
            self.overlay_s += os_
            yield np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)

    def close(self) -> None:
        for p in self.procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.terminate()
                p.join(timeout=5.0)
        for q in self.queues:
            q.close()


def _backends() -> list[str]:
    """Backends to try in order: the one the user chose, else EGL then OSMesa (installed ones first)."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen and chosen not in BACKENDS:
        return [chosen]
    installed = _installed_backends()
    rest = [b for b in BACKENDS if b not in installed]
    order = installed + rest  # find_library can miss a library that loads; try those last
    if chosen in order:
        order.remove(chosen)
        order.insert(0, chosen)
    return order


def _start_pool(job: _Job, n_workers: int) -> _Pool:
    """Starts workers with the first GL backend that works; raises RenderBackendError if none."""
    if "mujoco" in sys.modules:
        log.debug("mujoco already imported here; rendering runs in spawned workers, unaffected")
    errors = []
    for backend in _backends():
        pool = _Pool(job, n_workers, backend)
        try:
            pool.wait_ready()
        except _WorkerError as exc:
            pool.close()
            message = str(exc)
            if message.startswith("ValueError: camera"):
                raise ValueError(message.removeprefix("ValueError: ")) from None
            log.warning("offscreen rendering with MUJOCO_GL=%s failed: %s", backend, message)
            errors.append(f"{backend}: {message}")
            continue
        log.info("rendering with MUJOCO_GL=%s, %d workers", backend, pool.n)
        return pool
    raise RenderBackendError(f"no offscreen OpenGL backend started ({'; '.join(errors)}); {INSTALL_HINT}")


def _progress(total: int, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, leave=False, disable=not sys.stderr.isatty())


def _encode(job: _Job, path: Path, fps: int, quality: str, n_workers: int, desc: str) -> dict[str, Any]:
    import imageio_ffmpeg

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    pool = _start_pool(job, n_workers)
    t_ready = time.perf_counter()
    size = (job.width * len(job.panels), job.height)
    preset, crf = ("ultrafast", "23") if quality == "fast" else ("medium", "18")
    writer = imageio_ffmpeg.write_frames(
        str(path),
        size,
        fps=fps,
        codec="libx264",
        pix_fmt_in="rgb24",
        pix_fmt_out="yuv420p",
        quality=None,
        macro_block_size=2,
        ffmpeg_log_level="error",
        output_params=["-preset", preset, "-crf", crf, "-movflags", "+faststart"],
    )
    writer.send(None)
    encode_s = 0.0
    bar = _progress(job.frames, desc)
    try:
        for frame in pool.frames():
            t0 = time.perf_counter()
            writer.send(frame)
            encode_s += time.perf_counter() - t0
            bar.update(1)
        t0 = time.perf_counter()
        writer.close()
        encode_s += time.perf_counter() - t0
    except _WorkerError as exc:
        writer.close()
        raise RenderBackendError(f"rendering failed: {exc}") from None
    finally:
        bar.close()
        pool.close()
    total = time.perf_counter() - t_start
    n = job.frames
    return {
        "frames": n,
        "width": size[0],
        "height": size[1],
        "fps": fps,
        "quality": quality,
        "backend": pool.backend,
        "workers": pool.n,
        "startup_s": t_ready - t_start,
        "render_s": pool.render_s,
        "overlay_s": pool.overlay_s,
        "encode_s": encode_s,
        "total_s": total,
        "render_ms_per_frame": 1e3 * pool.render_s / n,
        "overlay_ms_per_frame": 1e3 * pool.overlay_s / n,
        "encode_wait_ms_per_frame": 1e3 * encode_s / n,
        "frames_per_s": n / total if total > 0 else None,
        "path": str(path),
    }


def _collect(job: _Job, n_workers: int) -> tuple[list[NDArray[np.uint8]], str]:
    pool = _start_pool(job, n_workers)
    try:
        frames = [np.array(f) for f in pool.frames()]
    except _WorkerError as exc:
        raise RenderBackendError(f"rendering failed: {exc}") from None
    finally:
        pool.close()
    return frames, pool.backend


# --- public API -------------------------------------------------------------------------------------


def render_video(run: RunLog, path: Path, opts: VideoOptions | None = None) -> dict[str, Any]:
    """Renders the run to an H.264 mp4 (yuv420p).

    Frames sample the run at ``opts.fps`` from t = 0, ``round(duration * fps)`` of them, each
    showing the nearest recorded state.

    Args:
        run: the recorded run.
        path: the ``.mp4`` to write (parent folders are created).
        opts: size, rate, camera, look.

    Returns:
        Timings and facts, JSON-serialisable: ``frames``, ``backend``, ``workers``,
        ``startup_s`` (worker start, model and GL context), ``render_s`` and ``overlay_s``
        (summed over the workers) [s], ``encode_s`` (time this process spent handing frames
        to the encoder and closing it) [s], ``total_s`` (wall clock) [s] and per-frame figures [ms].

    Raises:
        RenderBackendError: neither EGL nor OSMesa started (the message says what to install).
        ValueError: unknown camera.
    """
    opts = opts or VideoOptions()
    times = _frame_times(run.scenario.duration, opts.fps)
    job = _Job([_panel(run, times, run.scenario.name)], opts.width, opts.height, opts.camera, opts.quality, len(times))
    timing = _encode(job, Path(path), opts.fps, opts.quality, opts.n_workers, f"video {Path(path).name}")
    log.info("rendered %d frames to %s in %.1f s", timing["frames"], path, timing["total_s"])
    return timing


def render_side_by_side(runs: dict[str, RunLog], path: Path, opts: VideoOptions | None = None) -> dict[str, Any]:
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
    times = _frame_times(duration, opts.fps)
    panels = [_panel(r, times, label) for label, r in runs.items()]
    job = _Job(panels, opts.width, opts.height, opts.camera, opts.quality, len(times), show_labels=True)
    return _encode(job, Path(path), opts.fps, opts.quality, opts.n_workers, f"video {Path(path).name}")


def render_still(run: RunLog, t: float, path: Path, opts: VideoOptions | None = None) -> Path:
    """Renders the state nearest to time ``t`` [s] as a PNG (same look as the video)."""
    from PIL import Image

    opts = opts or VideoOptions()
    job = _Job(
        [_panel(run, np.array([float(t)]), run.scenario.name)], opts.width, opts.height, opts.camera, opts.quality, 1
    )
    frames, _ = _collect(job, 1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(frames[0]).save(path)
    return path


def render_gif(
    run: RunLog,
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
    job = _Job([_panel(run, times, run.scenario.name)], opts.width, opts.height, opts.camera, opts.quality, len(times))
    frames, _ = _collect(job, opts.n_workers)
    images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT) for f in frames]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000 / opts.fps), loop=0, optimize=True
    )
    return {"frames": len(images), "path": str(path), "bytes": path.stat().st_size, "total_s": time.perf_counter() - t0}
