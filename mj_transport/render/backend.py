"""Which offscreen OpenGL backend MuJoCo uses: EGL first, then OSMesa.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported. :func:`default_backend`
runs when :mod:`mj_transport.render` is imported (before any module of the package imports
MuJoCo) and, only if ``MUJOCO_GL`` is unset and ``mujoco`` has not been imported yet, sets it in
``os.environ`` to the first backend whose library the loader finds (a backend whose library is
missing would make ``import mujoco`` fail). That is the one process-wide change this package
makes; the render workers are fresh interpreters that inherit the variable, so a ``mujoco``
imported earlier in this process does not matter. :func:`backends` lists what to try when a
backend does not start, each worker pool setting ``MUJOCO_GL`` for its own workers only.
"""

from __future__ import annotations

import ctypes.util
import os
import sys

from mj_transport.errors import MjTransportError

__all__ = ["BACKENDS", "INSTALL_HINT", "RenderBackendError", "backends", "default_backend", "installed_backends"]

BACKENDS = ("egl", "osmesa")
_GL_LIBS = {"egl": "EGL", "osmesa": "OSMesa"}
INSTALL_HINT = (
    "install an offscreen OpenGL backend: EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) "
    "or OSMesa (apt-get install libosmesa6), or set MUJOCO_GL to a backend that works here"
)


class RenderBackendError(MjTransportError):
    """No offscreen OpenGL backend could be started; the message says what to install."""


def installed_backends() -> list[str]:
    """The offscreen backends whose library the loader finds (EGL first)."""
    return [b for b, lib in _GL_LIBS.items() if ctypes.util.find_library(lib)]


def default_backend() -> None:
    """Sets ``MUJOCO_GL`` to the first installed backend, if unset and ``mujoco`` is not imported yet."""
    if os.environ.get("MUJOCO_GL") or "mujoco" in sys.modules:
        return
    found = installed_backends()
    if found:
        os.environ["MUJOCO_GL"] = found[0]


def backends() -> list[str]:
    """Backends to try in order: the one the user chose, else EGL then OSMesa (installed ones first)."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen and chosen not in BACKENDS:
        return [chosen]
    installed = installed_backends()
    order = installed + [b for b in BACKENDS if b not in installed]  # find_library can miss one that loads
    if chosen in order:
        order.remove(chosen)
        order.insert(0, chosen)
    return order
