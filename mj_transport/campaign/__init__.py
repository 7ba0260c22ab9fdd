"""Robustness campaigns: many seeded, disturbed runs in parallel, with statistics and replay.

Public face: :func:`load_spec` and :func:`bundled_campaigns` (campaign files), :func:`run_campaign`
with :class:`CampaignOptions` (the runner the ``mj-transport campaign`` command calls), its
:class:`CampaignResult`, and the replaceable :class:`ScenarioSource` with
:class:`IndependentSource` (plain Monte Carlo) and :class:`Draw`.
"""

from __future__ import annotations

from mj_transport.campaign.runner import CampaignOptions, CampaignResult, run_campaign
from mj_transport.campaign.source import Draw, IndependentSource, ScenarioSource
from mj_transport.campaign.spec import CampaignSpec, bundled_campaigns, load_spec, parse_spec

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
