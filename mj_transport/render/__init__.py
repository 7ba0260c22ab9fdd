"""Videos, stills and GIFs of a recorded run, rendered offscreen with MuJoCo.

Rendering replays the log; nothing runs inside the control loop. One module per job:

* :mod:`~mj_transport.render.backend`: the GL backend (``MUJOCO_GL``, see below);
* :mod:`~mj_transport.render.frames`: what each frame shows, read from the recorded run and
  its scenario (logged ``qpos`` with the model rebuilt from the scenario, else bodies placed
  from the logged drone positions);
* :mod:`~mj_transport.render.scene`: the 3-D picture (model, look, obstacle colours, trails);
* :mod:`~mj_transport.render.overlay`: the heads-up text and the contact border;
* :mod:`~mj_transport.render.pool`: the worker processes (``spawn``, one GL context each);
* :mod:`~mj_transport.render.encode`: H.264 encoding and joining segments;
* :mod:`~mj_transport.render.api`: :func:`render_video`, :func:`render_side_by_side`,
  :func:`render_still`, :func:`render_gif`.

A video is cut into one contiguous segment per worker; each worker renders and encodes its
segment, and the segments are joined without re-encoding.

GL backend: MuJoCo reads ``MUJOCO_GL`` when ``mujoco`` is first imported. Importing this package
sets it in ``os.environ`` (to ``egl``, else ``osmesa``, whichever library is installed) only when
it is unset and ``mujoco`` has not been imported yet, before any of its modules imports MuJoCo; the
workers, fresh interpreters, inherit it. If the workers cannot start EGL they are restarted with
OSMesa; if no backend starts, :class:`RenderBackendError` says what to install.
"""

from __future__ import annotations

from mj_transport.render.backend import RenderBackendError, default_backend

default_backend()  # before anything here can import mujoco

from mj_transport.render.api import (  # noqa: E402
    QUALITIES,
    VideoOptions,
    render_gif,
    render_side_by_side,
    render_still,
    render_video,
)
from mj_transport.render.frames import qpos_from_positions  # noqa: E402

__all__ = [
    "QUALITIES",
    "RenderBackendError",
    "VideoOptions",
    "qpos_from_positions",
    "render_gif",
    "render_side_by_side",
    "render_still",
    "render_video",
]
