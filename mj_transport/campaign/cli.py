"""``mj-transport campaign SPEC ...``: parses the options, calls :func:`run_campaign`, prints the table.

Exit codes: 0 when the campaign finished (whatever its runs' outcomes, unless every run ended in
``error``: 1, with one line on stderr naming the first run's message), 2 for a bad spec or
option (one line naming it), 130 when Ctrl-C stopped it (the message says how to resume).
A run none of whose draws is valid stops the campaign with exit 2: with one line naming the
drawn table and the last draw's problem, and, when runs had finished (in this call or an
earlier one), after their table and outputs, with how many that summary holds. When Ctrl-C
also stopped that call (the runs given before the invalid one were still running), both lines
are printed, the invalid draw's and then the resume command, and the exit code is 130; with no
run finished at all, the invalid draw's line alone, exit 2 (the folder is left as it was).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from mj_transport.campaign.choices import BACKENDS, KEEP_LOGS, bundled_campaigns

__all__ = ["add_campaign_parser", "cmd_campaign", "list_campaigns"]

EXIT_INTERRUPTED = 130


def _indices(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--only: got {text!r}; expected record indices like 17,42") from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"--only: got {text!r}; expected non-negative record indices like 17,42")
    return out


def add_campaign_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``campaign`` on the command line's subparsers."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "campaign", help="many randomized, disturbed runs in parallel: outcome rates, plots, worst cases"
    )
    p.add_argument("spec", help=f"bundled campaign ({', '.join(bundled_campaigns())}) or path to a .toml file")
    p.add_argument("--runs", type=int, help="runs per grid cell (the spec's runs)")
    p.add_argument("--workers", type=int, help="worker processes (the cores)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool or Ray tasks (local)")
    p.add_argument("--address", help="Ray cluster address (a local cluster when not given)")
    p.add_argument("--out", type=Path, help="output folder (renders/campaigns/<name>)")
    p.add_argument("--resume", action="store_true", help="run only the runs missing from OUT/runs.jsonl")
    p.add_argument("--only", type=_indices, help="re-run these record indices bit for bit, logs kept, into OUT/only/")
    p.add_argument("--run-timeout", type=float, help="classify a run longer than this as timeout [s]")
    p.add_argument("--until-halfwidth", type=float, help="add runs until every 95 %% interval is within +-W")
    p.add_argument("--max-runs", type=int, help="runs per cell at most, with --until-halfwidth")
    p.add_argument("--video-worst", type=int, default=0, help="render the K runs of least clearance (0)")
    p.add_argument("--keep-logs", choices=KEEP_LOGS, default="failures", help="recordings to keep (failures)")
    p.add_argument(
        "--controller",
        metavar="MODULE:ATTR",
        help="a controller factory (config, x0, dt) to run instead of the paper's stack (importable by the workers)",
    )
    p.set_defaults(func=cmd_campaign)
    return p


class _Lines:
    """Progress as plain lines on stderr, at most every 10 s and at the end."""

    def __init__(self, label: str) -> None:
        self.label, self.t0, self.last = label, time.perf_counter(), 0.0

    def __call__(self, done: int, total: int, failing: int) -> None:
        now = time.perf_counter()
        if now - self.last < 10.0 and done < total:
            return
        self.last = now
        rate = done / (now - self.t0) if now > self.t0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("nan")
        print(f"{self.label}: {done}/{total} runs, {failing} failing, ETA {eta:.0f} s", file=sys.stderr, flush=True)

    def close(self) -> None:
        """Nothing to close."""


class _Bar:
    """Progress as a tqdm bar (runs done, failing so far, ETA)."""

    def __init__(self, label: str) -> None:
        from tqdm import tqdm

        self.bar = tqdm(desc=label, unit="run", dynamic_ncols=True)

    def __call__(self, done: int, total: int, failing: int) -> None:
        self.bar.total = total
        self.bar.n = done
        self.bar.set_postfix(failing=failing, refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        """Closes the bar."""
        self.bar.close()


def cmd_campaign(args: argparse.Namespace) -> int:
    """``mj-transport campaign``."""
    from mj_transport.campaign.runner import CampaignOptions, run_campaign
    from mj_transport.campaign.spec import load_spec

    spec = load_spec(args.spec)  # the options, --controller included, are checked by run_campaign
    progress = _Bar(spec.name) if sys.stderr.isatty() else _Lines(spec.name)
    options = CampaignOptions(
        runs=args.runs,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        out=args.out,
        resume=args.resume,
        only=args.only,
        run_timeout=args.run_timeout,
        until_halfwidth=args.until_halfwidth,
        max_runs=args.max_runs,
        video_worst=args.video_worst,
        controller=args.controller,
        keep_logs=args.keep_logs,
        progress=progress,
    )
    try:
        result = run_campaign(spec, options)
    finally:
        progress.close()
    from mj_transport.campaign.outputs import format_table

    if args.only is not None:
        for r in result.records:
            same = r.get("same_as_campaign")
            check = (
                "" if same is None else (", same as the campaign's record" if same else ", DIFFERS from the campaign's")
            )
            where = f"record {r['index']} (run {r['run']}, cell {r['cell']})"
            print(f"{where}: {r['outcome']}, least clearance {r.get('min_clearance')}{check}")
        print(f"wrote {result.out}/")
        return _every_run_raised(result.records)
    if result.records:
        print(format_table(result.summary))
    errors = Counter(r.get("message", "") for r in result.records if r["outcome"] == "error")
    if errors:  # the table counts them; the message says what to fix
        message, count = errors.most_common(1)[0]
        print(f"{sum(errors.values())} runs ended in error; the most common message ({count}): {message}")
    print(
        f"{result.new_runs} runs in {result.elapsed_s:.1f} s: {result.throughput:.1f} simulated s per wall s; "
        f"wrote {result.out}/"
    )
    if result.invalid is not None:  # the outputs summarise the runs made before it
        n_cells = len(result.spec.cells)
        print(
            f"mj-transport campaign: {result.invalid}; stopped there, the outputs summarise the "
            f"{len(result.records)} finished runs ({len(result.records) / n_cells:g} per cell)",
            file=sys.stderr,
        )
    if result.interrupted:  # after the invalid draw's line, if any: Ctrl-C's exit code wins
        again = " ".join(shlex.quote(a) for a in _resume_command(args, result.out))
        print(f"interrupted after {len(result.records)} runs; resume with: {again}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if result.invalid is not None:
        return 2
    return _every_run_raised(result.records)


def _every_run_raised(records: list[dict[str, Any]]) -> int:
    """1, with one line on stderr naming the first record's message, when every run ended in
    ``error`` (nothing was measured: a controller or plant that raises, a scenario the runs
    refuse); 0 otherwise. The outputs are written either way."""
    if not records or any(r["outcome"] != "error" for r in records):
        return 0
    first = min(records, key=lambda r: r["index"])
    print(
        f"mj-transport campaign: every run ({len(records)}) raised; the first, run {first['index']}: "
        f"{first.get('message', '')}",
        file=sys.stderr,
    )
    return 1


def _resume_command(args: argparse.Namespace, out: Path) -> list[str]:
    """The command that finishes an interrupted campaign: its spec, folder and every option that
    decides what is run, and how (runs, backend, workers, time limit, controller, logs, ...)."""
    cmd = ["mj-transport", "campaign", str(args.spec), "--out", str(out), "--resume"]
    for flag, value in (
        ("--runs", args.runs),
        ("--workers", args.workers),
        ("--backend", None if args.backend == "local" else args.backend),
        ("--address", args.address),
        ("--run-timeout", args.run_timeout),
        ("--until-halfwidth", args.until_halfwidth),
        ("--max-runs", args.max_runs),
        ("--video-worst", args.video_worst or None),
        ("--keep-logs", None if args.keep_logs == "failures" else args.keep_logs),
        ("--controller", args.controller),
    ):
        if value is not None:
            cmd += [flag, str(value)]
    return cmd


def list_campaigns() -> list[str]:
    """One line per bundled campaign, for ``mj-transport list``."""
    from mj_transport.campaign.spec import load_spec
    from mj_transport.errors import ScenarioError

    lines = []
    for name in bundled_campaigns():
        try:
            s = load_spec(name)
        except ScenarioError as exc:  # a bundled spec using keys this checkout does not have
            lines.append(f"{name:16s} campaign  unavailable here: {exc}")
            continue
        n = len(s.cells)
        lines.append(f"{name:16s} campaign  {s.runs} runs x {n} cell{'s' if n > 1 else ''}  {s.description}")
    return lines
