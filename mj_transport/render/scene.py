"""The 3-D picture of one run, drawn by MuJoCo's offscreen renderer inside a render worker.

Each frame shows the drones and the rod with their real geometry, obstacles coloured by the
rod's clearance (green far, orange near, red below the safety bound or while their barrier row is
active, bright red at contact), goal markers and trails of both drones over the last
:data:`~mj_transport.render.frames.TRAIL_SECONDS`.

The ``fast`` look keeps what the picture needs and drops what costs more than it shows on a
software rasteriser (Mesa llvmpipe, 640x480, measured per frame): no multisampling, shadows or
reflections, a plain floor instead of the checker texture, drawn as a finite plane reaching the
far clipping distance in :data:`FAST_FLOOR_CELLS` cells a side (the infinite plane is drawn in
cells of its grid spacing, 0.05 m: about 5 ms of a 13 ms frame), opaque rotor discs (transparent: about
0.85 ms for a few pixels each), coarser sphere meshes, an offscreen
buffer of the frame's size instead of the model's 1920x1080 (about 1.4 ms), and no skybox when the
camera's view lies wholly below the horizon, where the floor hides it (about 0.8 ms). The
``high`` look is the model's own.

In both looks the drawn rod is never thinner than :data:`MIN_ROD_PIXELS` on screen: its capsule
is widened, frame by frame, where a camera far enough to frame a long rod whole would draw it
below a pixel (a 12 m rod seen from 40 m at 320 x 240: 0.2 px). Only the picture changes: the
drawn capsule is no part of the simulated model (:func:`~mj_transport.mjcf_model.drop_drawing`),
and the collision capsule, which is the one that touches, is not drawn.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mj_transport.render.frames import Job, Panel, frame_qpos

__all__ = ["MIN_ROD_PIXELS", "PanelRenderer", "min_drawn_radius", "obstacle_rgba"]

FloatArray = NDArray[np.float64]

TRAIL_WIDTH = 3.0  # [px]
TRAIL_RGB = ((0.95, 0.45, 0.1), (0.15, 0.55, 0.95))  # drone 1 orange, drone 2 blue (their marks)
NEAR_CLEARANCE = 0.3  # [m] clearance at which an obstacle is fully orange
FAR_CLEARANCE = 1.5  # [m] clearance at which an obstacle is fully green
FAST_SLICES, FAST_STACKS = 20, 12  # sphere/capsule tessellation of the fast look (MuJoCo: 28, 16)
FLOOR_RGBA = (0.22, 0.26, 0.3, 1.0)  # plain floor of the fast look
FAST_FLOOR_CELLS = 64  # cells a side of the fast look's floor (lit per vertex: coarse enough, fine enough)
OPAQUE_MATERIALS = ("rotor",)  # drawn opaque in the fast look (8 rotor discs: about 0.85 ms a frame)
SKY_MARGIN = math.radians(2.0)  # [rad] the top of the view must be this far below the horizon to drop the sky
MIN_ROD_PIXELS = 2.0  # [px] the least drawn width of the rod
ROD_GEOM = "rod_visual"  # the drawn rod (a capsule)


def min_drawn_radius(depth: float, frustum_height: float, near: float, pixels_high: int) -> float:
    """Radius [m] of a capsule drawn :data:`MIN_ROD_PIXELS` wide at ``depth`` [m] along the view.

    A perspective camera whose near plane, at distance ``near``, is ``frustum_height`` tall
    (top minus bottom, in the same unit) over ``pixels_high`` rows sees one pixel at depth d as
    d * frustum_height / (near * pixels_high) metres.
    """
    pixel = depth * frustum_height / (near * max(pixels_high, 1))
    return 0.5 * MIN_ROD_PIXELS * pixel


def obstacle_rgba(clear: float, margin: float, active: bool, contact: bool) -> tuple[float, float, float, float]:
    """Colour of an obstacle for the rod's clearance [m] to it."""
    if contact:
        return (1.0, 0.0, 0.0, 0.75)
    if active or clear < margin:
        return (0.9, 0.15, 0.1, 0.5)
    w = min(max((clear - NEAR_CLEARANCE) / (FAR_CLEARANCE - NEAR_CLEARANCE), 0.0), 1.0)
    return (0.2 * w + 1.0 * (1 - w), 0.75 * w + 0.55 * (1 - w), 0.3 * w + 0.05 * (1 - w), 0.4)


class PanelRenderer:
    """One run's model, data and renderer inside a worker; :meth:`render` gives frame ``f``."""

    def __init__(self, panel: Panel, job: Job) -> None:
        import mujoco

        from mj_transport.mjcf_model import build_scene_model

        self.mj = mujoco
        self.panel = panel
        self.model = build_scene_model(panel.scenario)  # the scene the run's plant simulated
        self.fast = job.quality == "fast"
        if self.fast:
            self._light_look()
            # the offscreen buffer is cleared and resolved whole: make it the frame's size
            self.model.vis.global_.offwidth = max(job.width, 1)
            self.model.vis.global_.offheight = max(job.height, 1)
        self.data = mujoco.MjData(self.model)
        self.qpos = frame_qpos(self.model, panel)
        self.renderer = mujoco.Renderer(self.model, job.height, job.width, max_geom=2000)
        self.option = mujoco.MjvOption()
        self.flags: dict[Any, int] = {}
        if self.fast:
            for f in ("mjRND_SHADOW", "mjRND_REFLECTION"):
                self.flags[getattr(mujoco.mjtRndFlag, f)] = 0
        self._sky = int(mujoco.mjtRndFlag.mjRND_SKYBOX)
        self._rod = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, ROD_GEOM)
        self._height = job.height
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
        n = panel.trails.shape[2] - 1
        fade = 0.25 + 0.75 * (np.arange(n) + 1) / max(n, 1)
        self._trail_rgba = [[np.array([*TRAIL_RGB[d], a], dtype=np.float32) for a in fade] for d in range(2)]
        self._zero3 = np.zeros(3)
        self._ident = np.eye(3).ravel()
        self._buffer = np.empty((job.height, job.width, 3), dtype=np.uint8)

    def _light_look(self) -> None:
        """The fast look's model settings (see the module docstring)."""
        mujoco, m = self.mj, self.model
        m.vis.quality.offsamples = 0
        m.vis.quality.numslices = FAST_SLICES
        m.vis.quality.numstacks = FAST_STACKS
        fid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if fid >= 0 and m.geom_matid[fid] >= 0:
            mid = m.geom_matid[fid]
            m.mat_texid[mid] = -1  # trilinear texture sampling is ~20 % of a frame on llvmpipe
            m.mat_rgba[mid] = FLOOR_RGBA
        if fid >= 0 and m.geom_type[fid] == mujoco.mjtGeom.mjGEOM_PLANE:
            half = float(m.vis.map.zfar * m.stat.extent)  # nothing beyond the far clipping plane is drawn
            m.geom_size[fid] = (half, half, 2.0 * half / FAST_FLOOR_CELLS)
        for i in range(m.nmat):
            if m.mat_rgba[i, 3] < 1.0 and m.material(i).name in OPAQUE_MATERIALS:
                m.mat_rgba[i, 3] = 1.0  # a few pixels each; transparency costs a sorted second pass

    def _sky_hidden(self, scene: Any) -> bool:
        """True when the top edge of the view points below the horizon by SKY_MARGIN (the floor fills the view)."""
        cam = scene.camera[0]
        forward, up = np.asarray(cam.forward, dtype=float), np.asarray(cam.up, dtype=float)
        half = math.atan2(float(cam.frustum_top), float(cam.frustum_near))
        top = forward * math.cos(half) + up * math.sin(half)
        return float(top[2]) < -math.sin(SKY_MARGIN) * float(np.linalg.norm(top))

    def render(self, f: int) -> NDArray[np.uint8]:
        """Frame ``f`` as a (height, width, 3) uint8 array (a buffer reused by the next call)."""
        mujoco = self.mj
        p = self.panel
        self.data.qpos[:] = self.qpos[f]
        mujoco.mj_forward(self.model, self.data)
        r = self.renderer
        r.update_scene(self.data, self.camera, self.option)
        scene = r.scene
        for flag, v in self.flags.items():
            scene.flags[flag] = v
        if self.fast and self._sky_hidden(scene):
            scene.flags[self._sky] = 0
        active = p.active[f] if p.active is not None else np.zeros(len(self.obstacle_ids), dtype=bool)
        colours = {
            gid: obstacle_rgba(float(p.clearance[f, i]), p.margin, bool(active[i]), bool(p.contact[f, i]))
            for i, gid in enumerate(self.obstacle_ids)
        }
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        for g in range(scene.ngeom):
            sg = scene.geoms[g]
            if sg.objtype == geom_type:
                if sg.objid in colours:
                    sg.rgba[:] = colours[sg.objid]
                    sg.transparent = 1
                elif sg.objid == self._rod:
                    self._widen(scene, sg)
        self._trails(scene, p.trails[f])
        return r.render(out=self._buffer)

    def _widen(self, scene: Any, rod: Any) -> None:
        """Widens the drawn rod (a scene capsule: size = radius, radius, half length) to
        :func:`min_drawn_radius` at its centre's depth, where it would be drawn thinner."""
        cam = scene.camera[0]
        depth = float(np.dot(np.asarray(rod.pos) - np.asarray(cam.pos), np.asarray(cam.forward)))
        if depth <= 0.0:  # behind the camera: not drawn
            return
        least = min_drawn_radius(
            depth, float(cam.frustum_top - cam.frustum_bottom), float(cam.frustum_near), self._height
        )
        if rod.size[0] < least:
            rod.size[0] = rod.size[1] = least

    def _trails(self, scene: Any, trails: FloatArray) -> None:
        """Adds both drones' trails to the scene as line segments fading towards the past."""
        mujoco = self.mj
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
