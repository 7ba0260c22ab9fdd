"""Throughput of a campaign against one `mj-transport run` process per run, two at a time.

Usage: ``python scripts/campaign_throughput.py [SPEC] [--runs N] [--workers 2] [--out DIR]``.

1. Runs the campaign (the bundled ``robustness`` by default, ``N`` runs per cell) on the local pool.
2. Writes every run's scenario (the same draws: ``jobs_for`` of the same source) as a TOML file
   and runs each with ``mj-transport run SCENARIO --no-video --no-plots``, ``workers`` processes at
   a time (``xargs -P``).
3. Prints both wall times and throughputs (simulated seconds per wall second) and their ratio.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

import tomli_w

from mj_transport.campaign import CampaignOptions, IndependentSource, load_spec, run_campaign
from mj_transport.campaign.runner import jobs_for


def main() -> None:
    """Measures and prints."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("spec", nargs="?", default="robustness")
    p.add_argument("--runs", type=int, default=10, help="runs per cell (10)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("renders/campaigns/throughput"))
    p.add_argument("--repeat", type=int, default=1, help="alternate campaign and baseline this many times (1)")
    args = p.parse_args()
    for i in range(args.repeat):
        measure(args, args.out / str(i))


def measure(args: argparse.Namespace, out: Path) -> None:
    """One campaign, then the same runs one process each."""
    shutil.rmtree(out, ignore_errors=True)
    spec = load_spec(args.spec)
    res = run_campaign(spec, CampaignOptions(runs=args.runs, workers=args.workers, out=out / "campaign"))
    t_campaign = res.elapsed_s

    scen_dir = out / "scenarios"
    scen_dir.mkdir(parents=True)
    paths = []
    for draw in IndependentSource(spec).ask(args.runs):
        for job in jobs_for(spec, draw):
            path = scen_dir / f"{job.index}.toml"
            path.write_text(tomli_w.dumps(job.raw))
            paths.append(path)
    exe = Path(sys.executable).parent / "mj-transport"
    t0 = time.perf_counter()
    subprocess.run(
        [
            "xargs",
            "-P",
            str(args.workers),
            "-I{}",
            str(exe),
            "run",
            f"{scen_dir}/{{}}.toml",
            "--no-video",
            "--no-plots",
            "--out",
            f"{out}/single/{{}}",
        ],
        input="\n".join(p.stem for p in paths),
        text=True,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    t_single = time.perf_counter() - t0
    sim = res.sim_time_s
    print(f"{len(paths)} runs, {sim:.0f} simulated s")
    print(
        f"campaign, {args.workers} workers:           {t_campaign:7.1f} s wall, {sim / t_campaign:6.1f} sim s / wall s"
    )
    print(f"mj-transport run, {args.workers} at a time: {t_single:7.1f} s wall, {sim / t_single:6.1f} sim s / wall s")
    print(f"ratio: {t_single / t_campaign:.2f}x", flush=True)


if __name__ == "__main__":
    main()
