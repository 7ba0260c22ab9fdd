"""Process helpers shared by the render workers and the campaign backends."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["environment"]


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
