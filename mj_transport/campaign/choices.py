"""The campaign command's fixed choices, apart from the machinery, so the parser loads without it."""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "ATTRIBUTIONS",
    "BACKENDS",
    "CAMPAIGN_DIR",
    "FAILURES",
    "KEEP_LOGS",
    "OUTCOMES",
    "UNSAFE",
    "bundled_campaigns",
]

CAMPAIGN_DIR = Path(__file__).resolve().parents[1] / "campaigns"
"""Where the bundled campaign files live."""

BACKENDS = ("local", "ray")
KEEP_LOGS = ("failures", "all", "none")
OUTCOMES = ("ok", "contact", "clearance", "deadlock", "no_arrival", "diverged", "qp_failure", "timeout", "error")
"""A run's outcome classes, first match wins (see :mod:`mj_transport.campaign.worker`)."""
FAILURES = tuple(o for o in OUTCOMES if o != "ok")
"""The outcomes a campaign counts as failures unless its ``failures`` key says otherwise."""
UNSAFE = ("contact", "clearance")
ATTRIBUTIONS = ("authority", "model", "no_filter")
"""What an unsafe run is attributed to (see :func:`mj_transport.campaign.worker.attribute`)."""


def bundled_campaigns() -> list[str]:
    """Names of the campaigns shipped with the package."""
    return sorted(p.stem for p in CAMPAIGN_DIR.glob("*.toml"))
