"""The campaign command's fixed choices, apart from the machinery, so the parser loads without it."""

from __future__ import annotations

__all__ = ["BACKENDS", "FAILURES", "KEEP_LOGS", "OUTCOMES", "UNSAFE"]

BACKENDS = ("local", "ray")
KEEP_LOGS = ("failures", "all", "none")
OUTCOMES = ("ok", "contact", "clearance", "deadlock", "no_arrival", "diverged", "qp_failure", "timeout", "error")
"""A run's outcome classes, first match wins (see :mod:`mj_transport.campaign.worker`)."""
FAILURES = tuple(o for o in OUTCOMES if o != "ok")
"""The outcomes a campaign counts as failures unless its ``failures`` key says otherwise."""
UNSAFE = ("contact", "clearance")
