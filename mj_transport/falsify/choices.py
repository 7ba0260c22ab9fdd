"""The falsify command's fixed choices, apart from the machinery, so the parser loads without it."""

from __future__ import annotations

__all__ = ["METHODS", "SCORES"]

METHODS = ("cem", "cmaes", "tpe", "random")
SCORES = {"h": "min_h", "clearance": "min_clearance"}
"""Score name -> the run record's field it reads."""
