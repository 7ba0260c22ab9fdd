"""The ``falsify`` subcommand: parse, call :func:`~mj_transport.falsify.runner.run_falsify`, print."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from mj_transport.campaign.choices import BACKENDS, FAILURES, bundled_campaigns
from mj_transport.falsify.choices import METHODS, SCORES

__all__ = ["add_falsify_parser", "cmd_falsify"]


def _keys(text: str) -> tuple[str, str]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise argparse.ArgumentTypeError(f"--map: got {text!r}; expected two sampled keys like KEY1,KEY2")
    return parts[0], parts[1]


def add_falsify_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``falsify`` on the command line's subparsers."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "falsify", help="search a campaign's space toward failure; estimate how rare failure is; map the boundary"
    )
    p.add_argument("spec", help=f"bundled campaign ({', '.join(bundled_campaigns())}) or path to a .toml file")
    p.add_argument("--method", choices=METHODS, default="cem", help="search method (cem)")
    p.add_argument("--budget", type=int, default=100, help="evaluations (100)")
    p.add_argument("--score", choices=tuple(SCORES), default="h", help="robustness: least h, or least clearance (h)")
    p.add_argument("--workers", type=int, help="worker processes (the cores)")
    p.add_argument("--batch", type=int, help="evaluations per search step, run in parallel (the workers)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool or Ray tasks (local)")
    p.add_argument("--address", help="Ray cluster address (a local cluster when not given)")
    p.add_argument("--out", type=Path, help="output folder (renders/falsify/<name>)")
    p.add_argument("--seed", type=int, default=0, help="search seed (0)")
    p.add_argument("--no-baseline", action="store_true", help="skip random sampling at the same budget")
    p.add_argument("--worst", type=int, default=3, help="least robust runs replayed with recordings (3)")
    p.add_argument("--no-video", action="store_true", help="do not render the worst run")
    p.add_argument("--no-shrink", action="store_true", help="do not shrink the worst failure")
    p.add_argument("--estimate", action="store_true", help="cross-entropy importance-sampling failure probability")
    p.add_argument("--estimate-level", type=int, default=100, help="draws per cross-entropy level (100)")
    p.add_argument("--estimate-final", type=int, default=300, help="importance-sampling draws (300)")
    p.add_argument("--map", type=_keys, help="map the failure boundary over two sampled keys KEY1,KEY2")
    p.add_argument("--map-size", type=int, default=8, help="cells per map axis (8)")
    p.add_argument("--map-reps", type=int, default=2, help="draws per map cell (2)")
    p.add_argument("--run-timeout", type=float, help="classify a run longer than this as timeout [s]")
    p.add_argument(
        "--until-failure", action="store_true", help="stop the search after the batch with its first failure"
    )
    p.add_argument(
        "--controller",
        metavar="MODULE:ATTR",
        help="a controller factory (config, x0, dt) to fly every evaluation instead of the paper's stack "
        "(importable by the workers; the records and failures name it, and a replay with campaign --only "
        "must give it too)",
    )
    p.set_defaults(func=cmd_falsify)
    return p


class _Lines:
    """Progress as plain lines on stderr, one per batch at most every 5 s."""

    def __init__(self) -> None:
        import time

        self._time = time.monotonic
        self._last = 0.0

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = self._time()
        if now - self._last >= 5.0 or (total and done >= total):
            self._last = now
            of = f"/{total}" if total else ""
            print(f"falsify {stage}: {done}{of} evaluations", file=sys.stderr, flush=True)


FEW_EFFECTIVE_FAILURES = 10  # below this many, a CLT interval of an importance-sampling estimate is not trusted


def _campaign_count(c: dict[str, Any], where: str = "summary.json") -> str:
    """``f of n runs fail by the campaign's outcomes (...)``: what the folder's summary.json counts."""
    which = "every outcome but ok" if set(c["outcomes"]) == set(FAILURES) else ", ".join(c["outcomes"])
    return f"{c['failing']} of {c['runs']} runs fail by the campaign's outcomes ({which}; {where})"


def _first(f: int | None, budget: int) -> str:
    return f"evaluation {f}" if f is not None else f"none in {budget}"


def cmd_falsify(args: argparse.Namespace) -> int:
    """``mj-transport falsify``."""
    from mj_transport.campaign.spec import load_spec
    from mj_transport.falsify.runner import FalsifyOptions, run_falsify

    spec = load_spec(args.spec)
    o = FalsifyOptions(
        method=args.method,
        budget=args.budget,
        score=args.score,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        out=args.out,
        seed=args.seed,
        batch=args.batch,
        baseline=not args.no_baseline,
        worst=args.worst,
        video=not args.no_video,
        shrink=not args.no_shrink,
        estimate=args.estimate,
        estimate_level=args.estimate_level,
        estimate_final=args.estimate_final,
        map=args.map,
        map_size=args.map_size,
        map_reps=args.map_reps,
        run_timeout=args.run_timeout,
        until_failure=args.until_failure,
        controller=args.controller,
        progress=_Lines(),
    )
    r = run_falsify(spec, o)
    s = r.summary
    if s.get("interrupted"):
        print(f"interrupted; the runs so far are in {r.out}/ (runs.jsonl of each stage)", file=sys.stderr)
        return 130
    if args.controller is not None:
        print(
            f"controller {args.controller} flew every evaluation; replay record I with: mj-transport campaign "
            f"{args.spec} --out {r.out} --only I --controller {args.controller}"
        )
    print(
        f"{args.method}: least {args.score} {s['least_score']:.4g}, {s['failures']} failures ({args.score} < 0) in "
        f"{len(r.trace.scores)} evaluations, first failure: {_first(s['first_failure'], args.budget)}; "
        f"{_campaign_count(s['campaign_failures'])}"
    )
    if r.random is not None:
        rs = s["random"]
        print(
            f"random: least {args.score} {rs['least_score']:.4g}, {rs['failures']} failures ({args.score} < 0) in "
            f"{len(r.random.scores)} evaluations, first failure: {_first(rs['first_failure'], args.budget)}; "
            f"{_campaign_count(rs['campaign_failures'], 'random/summary.json')}"
        )
    for w in s.get("worst", []):
        which = f"record {w['index']}" + (f" (run {w['run']}, cell {w['cell']})" if "cell" in w and spec.grid else "")
        print(f"  {which}: {args.score} {w['score']:.4g} ({w['outcome']}), replayed in {r.out}/{w['replay']}")
    if "shrink" in s:
        sh = s["shrink"]
        where = sh["shrunk"]["folder"] if sh["shrunk"] else "(nothing could be dropped)"
        print(f"shrunk {sh['original']['folder']} -> {where} in {sh['evaluations']} evaluations")
    if r.estimate is not None and r.monte_carlo is not None:
        e, m = r.estimate, r.monte_carlo
        print(
            f"importance sampling: p = {e.p:.3g} (95 % {e.lo:.3g} .. {e.hi:.3g}), {e.failures} failures in {e.n}, "
            f"ESS {e.ess:.0f}, effective failures {e.ess_failures:.1f}, cost {e.cost}"
        )
        if e.failures == 0:
            print("  no failure drawn: the interval is the zero-failure bound under the proposal, not an estimate")
        elif e.ess_failures < FEW_EFFECTIVE_FAILURES:
            print(
                f"  caution: the estimate rests on fewer than {FEW_EFFECTIVE_FAILURES} effective failures; its "
                "interval is likely too short (more --estimate-final draws narrow it honestly)"
            )
        mc = f"{m.failures}/{m.n} = {m.p:.3g} (95 % {m.lo:.3g} .. {m.hi:.3g})"
        print(f"Monte Carlo, same cost: {mc}" + ("  [zero failures: only the bound]" if m.failures == 0 else ""))
    if r.map is not None:
        print(f"map: {r.out}/map.png")
    print(f"wrote {r.out}/ in {s['elapsed_s']:.0f} s")
    return 0
