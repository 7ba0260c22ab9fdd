"""Process helpers shared by the render workers and the campaign backends."""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["environment", "follow_parent", "shield", "start_shielded"]

PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal this process gets when its parent thread ends
PARENT_POLL_S = 1.0  # [s] how often the fallback watcher looks for a new parent


@contextmanager
def environment(values: dict[str, str]) -> Iterator[None]:
    """Sets environment variables for the duration of the block, then restores them.

    Used while spawned children start (``spawn`` copies the parent's environment), so that
    ``MUJOCO_GL`` and the BLAS thread counts reach them without changing this process for good.
    """
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def start_shielded(process: Any) -> None:
    """Starts a spawned ``process`` with SIGINT blocked in this thread, so that the new interpreter
    inherits the block: a Ctrl-C to the process group (a terminal's, ``timeout -s INT``) while it
    loads Python stays pending there until :func:`shield` ignores it, where it killed the child
    with a KeyboardInterrupt traceback. Here a Ctrl-C meanwhile is delivered on unblocking, and one
    already caught is handed to this process's SIGINT handler only once ``start()`` has returned
    (SIGINT's handler is swapped for the length of the call, in the main thread).
    """
    if not hasattr(signal, "pthread_sigmask"):  # Windows: no signal masks, no process groups
        process.start()
        return
    from multiprocessing import resource_tracker

    # A first spawn starts multiprocessing's resource tracker, whose start unblocks SIGINT after
    # itself: start it first (the spawn would anyway), so that the block holds for the child.
    resource_tracker.ensure_running()
    # A SIGINT that arrived just before the block has already been caught: Python would raise its
    # KeyboardInterrupt inside start(), after the child is spawned and before multiprocessing
    # knows it, leaving a worker nobody stops (it rendered on, its ffmpeg complaining on the
    # terminal). It is held until start() returns, then raised.
    held: list[int] = []
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum)) if main else None
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        process.start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        if main:
            signal.signal(signal.SIGINT, previous)
    if held and callable(previous):
        previous(signal.SIGINT, None)
    elif held and previous == signal.SIG_DFL:
        raise KeyboardInterrupt


def shield() -> None:
    """In a worker started by :func:`start_shielded`: ignore SIGINT, leave the terminal's process
    group (OSQP installs its own SIGINT handler for each solve: ignoring is not enough), then
    unblock SIGINT (one pending is discarded). The parent stops its workers on a Ctrl-C.

    Out of the terminal's group, the worker no longer gets the SIGHUP of a closed terminal either,
    nor anything else sent to the group: :func:`follow_parent` ends it with its parent instead.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(os, "setpgrp"):  # POSIX
        os.setpgrp()
    follow_parent()
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def follow_parent() -> None:
    """Ends this worker (and its own process group: a render worker's ffmpeg) when the process
    that started it ends, however it ends (SIGHUP of a closed terminal, SIGTERM, SIGKILL).

    On Linux through ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (the kernel sends it when the parent's
    thread that started this process ends), elsewhere through a daemon thread that checks every
    :data:`PARENT_POLL_S` whether the parent is still ``os.getppid()``. A parent gone before the
    call (the worker was reparented meanwhile) ends the worker at once. No-op on Windows and where
    there is no multiprocessing parent.
    """
    parent = mp.parent_process()
    if parent is None or not hasattr(os, "getppid") or sys.platform == "win32":
        return
    ppid = parent.pid
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != ppid:  # the parent ended before the signal was armed
        _end_group()
    if not armed:
        threading.Thread(target=_watch_parent, args=(ppid,), name="follow-parent", daemon=True).start()


def _watch_parent(ppid: int) -> None:
    """Ends this process's group once its parent ``ppid`` is gone (it is reparented)."""
    while os.getppid() == ppid:
        time.sleep(PARENT_POLL_S)
    _end_group()


def _end_group() -> None:
    """Kills this process's group when it leads one (its encoder with it), else itself."""
    if hasattr(os, "killpg") and os.getpgrp() == os.getpid():
        os.killpg(os.getpid(), signal.SIGKILL)
    os._exit(1)
