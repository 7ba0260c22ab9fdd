"""Robustness campaigns: many seeded, disturbed runs in parallel, with statistics and replay.

Public face: :func:`load_spec` and :func:`bundled_campaigns` (campaign files), :func:`run_campaign`
with :class:`CampaignOptions` (the runner the ``mj-transport campaign`` command calls), its
:class:`CampaignResult`, and the replaceable :class:`ScenarioSource` with
:class:`IndependentSource` (plain Monte Carlo) and :class:`Draw`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mj_transport._lazy import lazy_exports

if TYPE_CHECKING:
    from mj_transport.campaign.runner import CampaignOptions, CampaignResult, run_campaign
    from mj_transport.campaign.source import Draw, IndependentSource, ScenarioSource
    from mj_transport.campaign.spec import CampaignSpec, bundled_campaigns, load_spec, parse_spec

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "CampaignOptions": "runner",
        "CampaignResult": "runner",
        "run_campaign": "runner",
        "Draw": "source",
        "IndependentSource": "source",
        "ScenarioSource": "source",
        "CampaignSpec": "spec",
        "bundled_campaigns": "spec",
        "load_spec": "spec",
        "parse_spec": "spec",
    },
    globals(),
)

__all__ = [
    "CampaignOptions",
    "CampaignResult",
    "CampaignSpec",
    "Draw",
    "IndependentSource",
    "ScenarioSource",
    "bundled_campaigns",
    "load_spec",
    "parse_spec",
    "run_campaign",
]
