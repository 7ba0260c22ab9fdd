"""The campaign command's fixed choices, apart from the machinery, so the parser loads without it."""

from __future__ import annotations

__all__ = ["BACKENDS", "KEEP_LOGS"]

BACKENDS = ("local", "ray")
KEEP_LOGS = ("failures", "all", "none")
