"""The plain CBF-QP of ``plain_cbf.py`` through a campaign: the same draws, disturbances and referee.

From Python, ``CampaignOptions(controller="plain_cbf:PlainCbf")`` names the factory by its import
path, so that every worker (a spawned process or a Ray task) can import it; from the command
line the same is ``mj-transport campaign SPEC --controller plain_cbf:PlainCbf`` with this folder
on ``PYTHONPATH`` (spawned workers start with the parent's ``sys.path``; Ray workers need the
module in the cluster's runtime environment). Run: ``python examples/plain_cbf_campaign.py [--runs N] [--spec NAME]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mj_transport.campaign import CampaignOptions, load_spec, run_campaign


def main() -> None:
    """Runs a campaign with the paper's stack and with the plain CBF-QP; prints both summaries."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="robustness")
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--out", type=Path, default=Path("renders/campaigns/plain_cbf"))
    args = ap.parse_args()
    spec = load_spec(args.spec)
    for label, controller in (("paper", None), ("plain CBF-QP", "plain_cbf:PlainCbf")):
        result = run_campaign(
            spec,
            CampaignOptions(runs=args.runs, workers=2, out=args.out / label.replace(" ", "_"), controller=controller),
        )
        overall = result.summary["overall"]
        counts = {k: v["count"] for k, v in overall["outcomes"].items() if v["count"]}
        least = overall["min_clearance"]
        print(f"{label:14s} {overall['n']} runs: {counts}, least clearance {least['p0']:.3f} m")


if __name__ == "__main__":
    main()
