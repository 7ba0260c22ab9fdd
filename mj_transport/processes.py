"""Process helpers shared by the render workers and the campaign backends."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["environment", "shield", "start_shielded"]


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
    with a KeyboardInterrupt traceback. Here a Ctrl-C meanwhile is delivered on unblocking.
    """
    if not hasattr(signal, "pthread_sigmask"):  # Windows: no signal masks, no process groups
        process.start()
        return
    from multiprocessing import resource_tracker

    # A first spawn starts multiprocessing's resource tracker, whose start unblocks SIGINT after
    # itself: start it first (the spawn would anyway), so that the block holds for the child.
    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        process.start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def shield() -> None:
    """In a worker started by :func:`start_shielded`: ignore SIGINT, leave the terminal's process
    group (OSQP installs its own SIGINT handler for each solve: ignoring is not enough), then
    unblock SIGINT (one pending is discarded). The parent stops its workers on a Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(os, "setpgrp"):  # POSIX
        os.setpgrp()
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
