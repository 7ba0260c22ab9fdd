"""What a campaign writes: runs.jsonl, results.csv, summary.json, report.md with plots, failures/.

``runs.jsonl`` is the campaign's memory: one record per finished run, appended and flushed as
it finishes (a killed campaign loses nothing finished; a torn last line is ignored on resume).
Everything else is derived from it and rewritten at the end.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import IO, Any

import numpy as np

from mj_transport.campaign.choices import FAILURES, OUTCOMES, UNSAFE
from mj_transport.campaign.distributions import Distribution
from mj_transport.campaign.spec import CampaignSpec
from mj_transport.io import json_safe

__all__ = [
    "COLUMNS",
    "RunsFile",
    "attribution_line",
    "format_table",
    "provenance",
    "rate_by_value",
    "read_runs",
    "value_columns",
    "write_files",
    "write_report",
    "write_results_csv",
]

COLUMNS = (
    "index",
    "run",
    "cell",
    "seed",
    "redraws",
    "outcome",
    "arrival_time",
    "final_goal_error",
    "min_clearance",
    "min_h",
    "contacts",
    "max_penetration",
    "slack_steps",
    "failed_qp_steps",
    "deadlock_perturbations",
    "theta_error",
    "rod_length_max_rel_error",
    "first_unsafe_time",
    "attribution",
    "n_obstacles",
    "sim_time_s",
    "wall_time_s",
    "message",
)


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git_commit() -> str | None:
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        )
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def provenance(spec: CampaignSpec) -> dict[str, Any]:
    """The spec, its hash, the versions of the package and of mujoco, osqp and numpy, the git commit."""
    return {
        "spec": spec.raw,
        "spec_source": spec.source,
        "base_source": spec.base_source,
        "spec_hash": spec.hash,
        "package_version": _version("mj-transport"),
        "git_commit": _git_commit(),
        "versions": {name: _version(name) for name in ("mujoco", "osqp", "numpy", "scipy", "numba", "ray")},
    }


def read_runs(path: Path) -> list[dict[str, Any]]:
    """The records of ``runs.jsonl``, first record per index kept, a torn last line ignored."""
    if not path.is_file():
        return []
    seen: dict[int, dict[str, Any]] = {}
    with path.open() as fh:
        for line in fh:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:  # a line cut short by a kill
                continue
            if isinstance(rec, dict) and "index" in rec:
                seen.setdefault(int(rec["index"]), rec)
    return [seen[i] for i in sorted(seen)]


class RunsFile:
    """``runs.jsonl`` opened for appending; each record is written and flushed at once."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        # A torn last line from a kill (its run is not in the records, so it runs again): cut it
        # off, so the file stays one complete record per line.
        if path.is_file() and path.stat().st_size:
            data = path.read_bytes()
            if not data.endswith(b"\n"):
                with path.open("r+b") as fh:
                    fh.truncate(data.rfind(b"\n") + 1)
        self._fh: IO[str] = path.open("a")

    def append(self, record: Mapping[str, Any]) -> None:
        """Writes one record as one line."""
        self._fh.write(json.dumps(json_safe(record), sort_keys=True, allow_nan=False) + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Closes the file."""
        self._fh.close()


def _flat(key: str, value: Any) -> list[tuple[str, Any]]:
    if isinstance(value, list) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        return [(f"{key}[{i}]", v) for i, v in enumerate(value)]
    if isinstance(value, list | dict):
        return [(key, json.dumps(value))]
    return [(key, value)]


def value_columns(records: Iterable[Mapping[str, Any]]) -> list[str]:
    """The flattened value columns of the records, in first-seen order."""
    cols: dict[str, None] = {}
    for r in records:
        for key, value in r.get("values", {}).items():
            for name, _ in _flat(key, value):
                cols.setdefault(name, None)
    return list(cols)


def write_results_csv(records: Sequence[Mapping[str, Any]], path: Path) -> None:
    """One flat row per run, sorted by index: :data:`COLUMNS`, then every value (vectors as ``key[i]``)."""
    extra = value_columns(records)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow([*COLUMNS, *extra])
        for r in sorted(records, key=lambda r: r["index"]):
            flat = dict(kv for key, value in r.get("values", {}).items() for kv in _flat(key, value))
            row = [r.get(c) for c in COLUMNS] + [flat.get(c) for c in extra]
            w.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in row])


def write_files(folder: Path, files: Mapping[str, bytes]) -> None:
    """Writes a run's kept files (scenario.toml, metrics.json, log.npz) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (folder / name).write_bytes(data)


def _pct(r: Mapping[str, Any]) -> str:
    if r["count"] == 0:
        return f"0 (<{100 * r['hi']:.1f} %)"
    return f"{100 * r['rate']:.1f} % [{100 * r['lo']:.1f}, {100 * r['hi']:.1f}]"


def _cell_label(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in values.items()) or "all runs"


def _tick_label(cell: Mapping[str, Any], width: int = 40) -> str:
    """A cell's label for a plot axis: wrapped, and cut to three lines (a long value, such as an
    obstacle field, would push the plot off its figure; the table and report keep it whole)."""
    import textwrap

    lines = textwrap.wrap(_cell_label(cell["values"]), width) or [""]
    return "\n".join(lines[:3] if len(lines) <= 3 else [*lines[:2], f"... (cell {cell['cell']})"])


def format_table(summary: Mapping[str, Any]) -> str:
    """The outcome table: rows of cells (and overall), columns of outcomes that occurred."""
    groups = [("overall", summary["overall"])]
    if len(summary["cells"]) > 1:
        groups += [(f"cell {c['cell']}: {_cell_label(c['values'])}", c) for c in summary["cells"]]
    shown = [o for o in OUTCOMES if summary["overall"]["outcomes"][o]["count"] > 0 or o in ("ok", "contact")]
    head = ["", "n", *shown, "failure"]
    rows = [[label, str(g["n"]), *(_pct(g["outcomes"][o]) for o in shown), _pct(g["failure"])] for label, g in groups]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip() for r in [head, *rows]]
    fails = summary.get("failures", list(FAILURES))
    if list(fails) != list(FAILURES):
        lines.append(f"failure: {' + '.join(fails)} (the campaign's `failures`)")
    clear = summary["overall"]["min_clearance"]
    arr = summary["overall"]["arrival_time"]
    if clear:
        lines.append(f"least clearance [m]: min {clear['p0']:.3f}, p5 {clear['p5']:.3f}, median {clear['p50']:.3f}")
    if arr:
        lines.append(f"arrival time [s]: median {arr['p50']:.2f}, p95 {arr['p95']:.2f} ({arr['n']} arrived)")
    goal = summary["overall"].get("final_goal_error")
    if goal:
        lines.append(f"final goal error [m]: median {goal['p50']:.3f}, p95 {goal['p95']:.3f}, max {goal['p100']:.3f}")
    inv = summary["overall"]["invalid_draws"]
    if inv:
        lines.append(f"invalid draws redrawn: {inv}")
    for p in summary["pairs"]:
        lines.append(
            f"pair cell {p['a']} vs {p['b']} ({p['n']} paired runs): both ok {p['both_ok']}, only {p['a']} fails "
            f"{p['only_a_fails']}, only {p['b']} fails {p['only_b_fails']}, both fail {p['both_fail']}, "
            f"McNemar p = {p['mcnemar_p']:.3g}"
        )
        u = p["unsafe"]
        if u["n"] > u["both_ok"]:
            lines.append(
                f"  unsafe only: only {p['a']} {u['only_a_fails']}, only {p['b']} {u['only_b_fails']}, "
                f"both {u['both_fail']}, McNemar p = {u['mcnemar_p']:.3g}"
            )
    return "\n".join(lines)


def _numeric_keys(records: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> dict[str, np.ndarray]:
    """A number per record for each sampled key (vectors by their mean component), where numeric."""
    out = {}
    for key in keys:
        vals = []
        for r in records:
            v = r.get("values", {}).get(key)
            if isinstance(v, bool):
                v = float(v)
            elif isinstance(v, list) and v and all(isinstance(c, int | float) for c in v):
                v = float(np.mean(v))
            vals.append(float(v) if isinstance(v, int | float) else math.nan)
        arr = np.asarray(vals)
        if np.isfinite(arr).all() and arr.size and np.ptp(arr) > 0:
            out[key] = arr
    return out


BINS = 8  # bins of equal counts of a sampled key's failure-rate curve; fewer distinct values are plotted each


def rate_by_value(x: np.ndarray, flag: np.ndarray, bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:
    """The rate of ``flag`` (0 or 1 per run) against a sampled key's values ``x``: ``(positions, rates)``.

    A key with at most ``bins`` distinct values (a ``choice``, a boolean, a handful of runs) gets
    one point per value, at the value itself. Otherwise the runs are cut into ``bins`` bins of
    equal counts (quantile edges, the last bin closed), each at its middle.
    """
    x = np.asarray(x, dtype=float)
    flag = np.asarray(flag, dtype=float)
    values = np.unique(x)
    if values.size <= bins:
        return values, np.asarray([flag[x == v].mean() for v in values])
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    mids = np.asarray([(edges[i] + edges[i + 1]) / 2 for i in range(len(edges) - 1)])
    rates = np.asarray([flag[idx == i].mean() if np.any(idx == i) else math.nan for i in range(len(edges) - 1)])
    return mids, rates


def _value_ticks(ax: Any, dist: Distribution | None, x: np.ndarray) -> None:
    """Ticks at the values of a key plotted value by value: a boolean's false and true, a
    numeric choice's values (other keys keep matplotlib's ticks)."""
    values = np.unique(x)
    if dist is not None and dist.choices and all(isinstance(c, bool) for c in dist.choices):
        ax.set_xticks(values, ["true" if v else "false" for v in values])
    elif dist is not None and dist.choices and values.size <= BINS:
        ax.set_xticks(values, [f"{v:g}" for v in values])


def cells_figure(cells: Sequence[Mapping[str, Any]]) -> Any:
    """The outcomes of each cell as stacked horizontal bars, cell 0 on top, each labelled on its
    row (``cells.png``). A row is as tall as its label's lines, so no two labels share a place: the
    labels of vertical bars, two keys long, ran into each other at any width of a cell.

    Args:
        cells: ``summary["cells"]``.

    Returns:
        The matplotlib figure (not saved).
    """
    from mj_transport.plots import subplots

    labels = [_tick_label(c) for c in cells]
    lines = sum(len(label.splitlines()) for label in labels)
    fig, ax = subplots(figsize=(8.0, 1.4 + 0.2 * lines + 0.1 * len(cells)))
    rows = np.arange(len(cells))
    left = np.zeros(len(cells))
    drawn = False
    for o in OUTCOMES:
        v = np.asarray([c["outcomes"][o]["rate"] for c in cells])
        if v.any():
            ax.barh(rows, v, left=left, label=o)
            left += v
            drawn = True
    ax.set_yticks(rows, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set(xlabel="fraction of runs", xlim=(0.0, 1.0), title="outcomes per cell")
    if drawn:
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=min(5, len(OUTCOMES)))
    return fig


def write_report(
    out: Path,
    spec: CampaignSpec,
    records: Sequence[Mapping[str, Any]],
    summary: Mapping[str, Any],
    elapsed: float,
    new_runs: int,
    sim_time: float,
) -> list[Path]:
    """Writes ``report.md`` and its PNG plots; returns the plot paths.

    Args:
        out: the campaign folder.
        spec: the campaign.
        records: every record.
        summary: their statistics.
        elapsed: wall time of this call [s].
        new_runs: runs this call made (a resume makes fewer, an output refresh none).
        sim_time: simulated time of those runs [s].
    """
    from mj_transport.plots import subplots

    plots: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        plots.append(out / name)
        fig.savefig(plots[-1], dpi=110)

    clear = np.asarray([r["min_clearance"] for r in records if r.get("min_clearance") is not None], dtype=float)
    arrival = np.asarray([r["arrival_time"] for r in records if r.get("arrival_time") is not None], dtype=float)
    fig, axes = subplots(1, 2, figsize=(10, 3.6))
    if clear.size:
        axes[0].hist(clear, bins=30, color="tab:blue")
        axes[0].axvline(0.0, color="tab:red", lw=1)
    axes[0].set(xlabel="least clearance [m]", ylabel="runs", title="clearance")
    if arrival.size:
        axes[1].hist(arrival, bins=30, color="tab:green")
    axes[1].set(xlabel="arrival time [s]", ylabel="runs", title=f"arrival ({arrival.size} of {len(records)})")
    save(fig, "distributions.png")

    sampled = _numeric_keys(records, [d.key for d in spec.sample])
    if sampled:
        fail = np.asarray([r["outcome"] in spec.failures for r in records], dtype=float)
        unsafe = np.asarray([r["outcome"] in UNSAFE for r in records], dtype=float)
        fail_label = "failure (not ok)" if spec.failures == FAILURES else f"failure ({', '.join(spec.failures)})"
        n = len(sampled)
        fig, axes = subplots(1, n, figsize=(3.6 * n, 3.2), squeeze=False)
        dists = {d.key: d for d in spec.sample}
        for ax, (key, x) in zip(axes[0], sampled.items(), strict=True):
            for flag, label in ((fail, fail_label), (unsafe, f"unsafe ({', '.join(UNSAFE)})")):
                ax.plot(*rate_by_value(x, flag), "o-", label=label)
            vector = any(isinstance(r.get("values", {}).get(key), list) for r in records)
            if not vector:
                _value_ticks(ax, dists.get(key), x)
            ax.set(xlabel=f"{key} (mean of components)" if vector else key, ylabel="rate", ylim=(-0.02, 1.02))
            ax.legend(fontsize=7)
        save(fig, "failure_vs_keys.png")

    cells = summary["cells"]
    if len(cells) > 1:
        fig = cells_figure(cells)
        save(fig, "cells.png")

    ov = summary["overall"]
    lines = [
        f"# Campaign `{spec.name}`",
        "",
        spec.description,
        "",
        f"Base scenario `{spec.base}`, {len(cells)} cell(s), {ov['n']} runs, seed {spec.seed}, "
        f"spec hash `{spec.hash[:12]}`.",
        (
            f"This call ran {new_runs} runs: {sim_time:.0f} simulated s in {elapsed:.1f} s of wall time "
            f"({sim_time / elapsed if elapsed > 0 else math.nan:.1f} simulated s per wall s)."
            if new_runs
            else "This call ran no new runs (outputs written again from runs.jsonl)."
        ),
        "",
        "## Outcomes (95 % Wilson intervals; zero counts give the upper bound 1 - 0.05^(1/n))",
        "",
        "```",
        format_table(summary),
        "```",
        "",
        attribution_line(ov["attribution"]),
        "",
    ]
    for p in plots:
        lines += [f"![{p.stem}]({p.name})", ""]
    worst = sorted((r for r in records if r.get("min_clearance") is not None), key=lambda r: r["min_clearance"])[:5]
    if worst:
        lines += ["## Least clearance", "", "| index | outcome | least clearance [m] | min h |", "|---|---|---|---|"]
        lines += [
            f"| {r['index']} | {r['outcome']} | {r['min_clearance']:.4f} | "
            f"{'' if r.get('min_h') is None else format(r['min_h'], '.4f')} |"
            for r in worst
        ]
        lines.append("")
    (out / "report.md").write_text("\n".join(lines))
    return plots


def attribution_line(counts: Mapping[str, int]) -> str:
    """The report's sentence on the unsafe runs by attribution (``counts`` by
    :data:`~mj_transport.campaign.choices.ATTRIBUTIONS`; a summary written before ``no_filter``
    existed lacks it)."""
    line = (
        f"Unsafe runs by attribution: {counts['authority']} after the filter needed slack or a QP failed "
        f"(out of authority), {counts['model']} with the QPs feasible (model or estimate wrong)"
    )
    no_filter = counts.get("no_filter", 0)
    if no_filter:
        line += f", {no_filter} without the safety filter (controller.safety_filter = false: no ACBF-QP ran)"
    return line + "."
