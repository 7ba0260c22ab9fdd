"""The campaign runner: draws -> jobs -> backend -> records -> outputs.

:func:`run_campaign` is the Python API the command line calls. A :class:`ScenarioSource` gives
draws, each draw becomes one job per grid cell (record index ``run * n_cells + cell``), the
backend runs them and yields records as they finish, and each record is appended to
``runs.jsonl`` at once and told to the source. The derived outputs (results.csv, summary.json,
report.md, videos) are written at the end, also after Ctrl-C, and after a run none of whose
draws was valid stopped the campaign (of the runs finished before it: no later run is asked,
the runs already given to the workers finish; :attr:`CampaignResult.invalid` says why).
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from mj_transport.campaign.backends import check_address, make_backend
from mj_transport.campaign.choices import BACKENDS, KEEP_LOGS
from mj_transport.campaign.outputs import (
    COLUMNS,
    RunsFile,
    format_table,
    provenance,
    read_runs,
    write_files,
    write_report,
    write_results_csv,
)
from mj_transport.campaign.source import Draw, IndependentSource, ScenarioSource
from mj_transport.campaign.spec import CampaignSpec, load_spec
from mj_transport.campaign.stats import max_halfwidth, summarize
from mj_transport.campaign.worker import Job, RunWarnings
from mj_transport.errors import ScenarioError
from mj_transport.io import json_safe, output_folder
from mj_transport.plants import registry

__all__ = ["CampaignOptions", "CampaignResult", "jobs_for", "replay_raw", "run_campaign"]

log = logging.getLogger(__name__)

Progress = Callable[[int, int, int], None]  # (done, total, failing so far)


@dataclass
class CampaignOptions:
    """How to run a campaign (the command line's options).

    Attributes:
        runs: runs per cell (None: the spec's ``runs``).
        workers: worker processes (None: the machine's cores).
        backend: ``"local"`` or ``"ray"``.
        address: Ray cluster address (None: a local cluster).
        out: output folder (None: ``renders/campaigns/<name>``).
        resume: run only the indices missing from ``runs.jsonl``.
        only: run just these record indices again, logs kept, into ``OUT/only/``.
        run_timeout: per-run time limit [s] (None: no limit).
        until_halfwidth: add ``runs`` more per cell until every rate's 95 % interval is within
            plus or minus this, or ``max_runs`` per cell is reached.
        max_runs: cap of runs per cell with ``until_halfwidth``.
        video_worst: render videos of this many runs of least clearance.
        keep_logs: recordings kept: ``"failures"``, ``"all"`` or ``"none"``.
        progress: called as ``progress(done, total, failing)`` after each run; ``total`` is the
            runs asked until drawing stops early (a run that cannot be drawn), then the runs that
            will be made, once more if the last call had shown the runs asked.
        source: where the draws come from (None: independent draws).
        batch: draws asked of the source at a time, each batch finished (and told) before the
            next is asked (None: all at once; a search sets its population size).
        controller: ``"module:attribute"`` of a controller factory to put through the campaign
            instead of the paper's stack (importable by the workers), or None.
    """

    runs: int | None = None
    workers: int | None = None
    backend: str = "local"
    address: str | None = None
    out: Path | None = None
    resume: bool = False
    only: tuple[int, ...] | None = None
    run_timeout: float | None = None
    until_halfwidth: float | None = None
    max_runs: int | None = None
    video_worst: int = 0
    keep_logs: str = "failures"
    progress: Progress | None = field(default=None, repr=False)
    source: ScenarioSource | None = field(default=None, repr=False)
    batch: int | None = None
    controller: str | None = None


@dataclass
class CampaignResult:
    """What a campaign gave.

    Attributes:
        out: the output folder.
        spec: the campaign.
        records: every finished record in the folder (this call's and earlier ones), by index.
        summary: the statistics (see :func:`~mj_transport.campaign.stats.summarize`).
        interrupted: Ctrl-C stopped it before the end.
        elapsed_s: wall time of this call [s].
        new_runs: runs finished by this call.
        sim_time_s: simulated time of those runs [s].
        invalid: why a run could not be drawn (every draw invalid), when one stopped the
            campaign after some runs had finished (then the records and outputs are those
            runs'); None when every asked run was drawn.
    """

    out: Path
    spec: CampaignSpec
    records: list[dict[str, Any]]
    summary: dict[str, Any]
    interrupted: bool = False
    elapsed_s: float = 0.0
    new_runs: int = 0
    sim_time_s: float = 0.0
    invalid: str | None = None

    @property
    def throughput(self) -> float:
        """Simulated seconds per wall second of this call."""
        return self.sim_time_s / self.elapsed_s if self.elapsed_s > 0 else 0.0


def check_run_limits(run_timeout: float | None, backend: str, address: str | None) -> None:
    """``--run-timeout`` finite and positive, ``--address`` only with ``--backend ray`` and
    answering there (the options campaigns and falsification share).

    Raises:
        ScenarioError: naming the option.
    """
    if run_timeout is not None and not (math.isfinite(run_timeout) and run_timeout > 0):
        raise ScenarioError("--run-timeout", run_timeout, "expected a finite positive number of seconds")
    if address is not None and backend != "ray":
        raise ScenarioError("--address", address, "expected only with --backend ray")
    if address is not None:
        check_address(address)  # before the output folder: ray.init would wait for it without end


def check_controller(path: str) -> None:
    """Raises ScenarioError unless ``path`` names an importable callable ``module:attribute``."""
    from mj_transport.experiment import controller_factory

    controller_factory(path)


def _check_options(o: CampaignOptions, spec: CampaignSpec) -> None:
    if o.backend not in BACKENDS:
        raise ScenarioError("--backend", o.backend, f"expected one of {', '.join(BACKENDS)}")
    if o.keep_logs not in KEEP_LOGS:
        raise ScenarioError("--keep-logs", o.keep_logs, f"expected one of {', '.join(KEEP_LOGS)}")
    if o.runs is not None and o.runs < 1:
        raise ScenarioError("--runs", o.runs, "expected a positive integer")
    if o.workers is not None and o.workers < 1:
        raise ScenarioError("--workers", o.workers, "expected a positive integer")
    if o.video_worst < 0:
        raise ScenarioError("--video-worst", o.video_worst, "expected a number of runs, 0 or more")
    check_run_limits(o.run_timeout, o.backend, o.address)
    if o.controller is not None:
        check_controller(o.controller)
    if o.until_halfwidth is not None:
        if not 0 < o.until_halfwidth < 0.5:
            raise ScenarioError("--until-halfwidth", o.until_halfwidth, "expected a number in (0, 0.5)")
        if o.max_runs is None or o.max_runs < 1:
            raise ScenarioError("--max-runs", o.max_runs, "expected a positive integer with --until-halfwidth")
        start = o.runs or spec.runs  # where sampling starts
        if o.max_runs < start:
            where = f"--runs ({o.runs})" if o.runs is not None else f"the spec's runs ({spec.runs})"
            raise ScenarioError("--max-runs", o.max_runs, f"expected at least {where}, where sampling starts")
    elif o.max_runs is not None:
        raise ScenarioError("--max-runs", o.max_runs, "expected only with --until-halfwidth (it caps the added runs)")
    if o.only is not None and (o.resume or o.until_halfwidth is not None):
        raise ScenarioError("--only", list(o.only), "expected without --resume and --until-halfwidth")


def jobs_for(
    spec: CampaignSpec,
    draw: Draw,
    cells: Sequence[int] | None = None,
    timeout: float | None = None,
    keep: str = "failures",
    controller: str | None = None,
) -> list[Job]:
    """The jobs of a draw: one per grid cell (or the given cells)."""
    all_cells = spec.cells
    kinds = registry.added_kinds()
    out = []
    for c in range(len(all_cells)) if cells is None else cells:
        cell = all_cells[c]
        values = {**cell, **draw.values}
        raw = spec.scenario_raw(cell, draw.values, draw.obstacles)
        n_obs = len(raw.get("obstacles", []))
        # The seed the run's disturbances use: the draw's, unless [set] or [grid] fixes plant.seed.
        fixed_seed = raw.get("plant", {}).get("seed") if isinstance(raw.get("plant"), dict) else None
        seed = fixed_seed if isinstance(fixed_seed, int) and not isinstance(fixed_seed, bool) else draw.seed
        out.append(
            Job(
                index=draw.run * len(all_cells) + c,
                run=draw.run,
                cell=c,
                seed=seed,
                redraws=draw.redraws,
                raw=raw,
                source=spec.base_source,
                values=values,
                n_obstacles=n_obs,
                timeout=timeout,
                keep=keep,
                u=draw.u,
                # The cell's own field: spheres on the line are centred on this run's start-goal line.
                obstacles=None if draw.obstacles is None else raw["obstacles"],
                controller=controller,
                failures=spec.failures,
                plant_kinds=kinds,
            )
        )
    return out


def replay_raw(spec: CampaignSpec, record: Mapping[str, Any]) -> dict[str, Any]:
    """The scenario table of a record, rebuilt from its values and obstacles (any source)."""
    return spec.scenario_raw({}, record.get("values", {}), record.get("obstacles"))


def _store(out: Path, rec: dict[str, Any], fails: Sequence[str]) -> None:
    files = rec.pop("files", None)
    if files:
        folder = "failures" if rec["outcome"] in fails else "logs"
        write_files(out / folder / str(rec["index"]), files)


def _meta(spec: CampaignSpec, o: CampaignOptions) -> dict[str, Any]:
    # Not asdict(o): it deep-copies every field, the progress callback too (the command line's
    # tqdm bar on a terminal holds its stream, which cannot be copied: the campaign stopped there).
    opts = {f.name: getattr(o, f.name) for f in fields(o) if f.name not in ("progress", "source")}
    opts["out"] = str(o.out)
    return {"provenance": provenance(spec), "options": opts}


def _comparable(rec: Mapping[str, Any]) -> dict[str, Any]:
    """The fields two runs of one draw share, as ``runs.jsonl`` holds them (a NaN is null there)."""
    return json_safe({k: rec.get(k) for k in COLUMNS if k != "wall_time_s"} | {"values": rec.get("values")})


def _same_campaign(spec: CampaignSpec, o: CampaignOptions, meta_path: Path, option: str, has_runs: bool) -> None:
    """Refuses to add to (or replay) a campaign made from another spec or with another controller
    (and, to resume it, another run time limit): its records would mix two experiments. Records
    without a ``campaign.json`` (a falsification's folder, whose draws a search biased) can be
    replayed (``--only`` rebuilds each run from its record) but not resumed."""
    if not meta_path.is_file():
        if has_runs and option == "--resume":
            raise ScenarioError(
                option,
                str(meta_path.parent),
                "holds runs but no campaign.json (not a campaign's folder: a falsification's, or "
                "another tool's), so they cannot be told apart from this campaign's; choose another --out",
            )
        return
    meta = json.loads(meta_path.read_text())
    if meta["provenance"]["spec_hash"] != spec.hash:
        raise ScenarioError(
            option, str(meta_path.parent), "the campaign there was made from another spec (hash differs)"
        )
    before = meta.get("options", {})
    checked = (("controller", "--controller"),) + ((("run_timeout", "--run-timeout"),) if option == "--resume" else ())
    for key, flag in checked:
        if key in before and before[key] != getattr(o, key):
            raise ScenarioError(
                option,
                str(meta_path.parent),
                f"the campaign there ran with {flag} {before[key]!r}, not {getattr(o, key)!r}; give the same",
            )


def _not_more_than_asked(
    spec: CampaignSpec, o: CampaignOptions, done: Mapping[int, Mapping[str, Any]], runs_path: Path
) -> None:
    """Refuses to resume a folder that holds more runs per cell than this call asks for.

    Record ``i`` is run ``i // n_cells``, so the folder holds ``held = max_i(i // n_cells) + 1``
    runs per cell (some cells of its last run may be missing). The call asks for ``--runs`` (or
    the spec's ``runs``), or ``--max-runs`` with ``--until-halfwidth``. Summarising all the runs
    there would report more runs than asked for; summarising the first ones would make the
    tables disagree with ``runs.jsonl``; so the folder is left as it is and the message says
    what to give.

    Raises:
        ScenarioError: naming ``--runs`` (or ``--max-runs``) and the runs per cell to give.
    """
    if not done:
        return
    held = max(done) // len(spec.cells) + 1
    given: int | str
    if o.until_halfwidth is not None:
        assert o.max_runs is not None
        flag, asked, given = "--max-runs", o.max_runs, o.max_runs
    else:
        flag, asked = "--runs", o.runs or spec.runs
        given = o.runs if o.runs is not None else f"not given: the spec's {spec.runs}"
    if held > asked:
        raise ScenarioError(
            flag,
            given,
            f"expected at least {held}: {runs_path} holds runs up to {held} per cell, more than asked "
            f"(nothing was changed); give {flag} {held} to resume and summarise them all, or choose another --out",
        )


def _same_controller(o: CampaignOptions, records: Sequence[Mapping[str, Any]], out: Path) -> None:
    """Refuses to replay a record with another controller than the one that flew it: a record
    names its custom controller (``controller``), a record without one the paper's stack flew."""
    for r in records:
        flew = r.get("controller")
        if flew != o.controller:
            give = f"--controller {flew}" if flew is not None else "no --controller"
            who = f"the controller {flew}" if flew is not None else "the paper's stack"
            raise ScenarioError(
                "--controller",
                o.controller,
                f"record {r['index']} of {out}/runs.jsonl was flown by {who}; give {give} to replay it",
            )


def _run_only(spec: CampaignSpec, o: CampaignOptions, out: Path, t0: float) -> CampaignResult:
    assert o.only is not None
    n_cells = len(spec.cells)
    earlier = {r["index"]: r for r in read_runs(out / "runs.jsonl")}
    _same_campaign(spec, o, out / "campaign.json", "--only", bool(earlier))
    source = IndependentSource(spec)
    jobs = []
    missing = [i for i in o.only if earlier and i not in earlier]
    if missing:
        raise ScenarioError(
            "--only", missing, f"no such records in {out}/runs.jsonl (indices 0..{max(earlier)} are there)"
        )
    if not (out / "campaign.json").is_file():  # a falsification's folder: its records say who flew them
        _same_controller(o, [earlier[i] for i in o.only if i in earlier], out)
    for index in dict.fromkeys(o.only):  # each index once, in the order given
        if index < 0:
            raise ScenarioError("--only", index, "expected non-negative record indices")
        run, cell = divmod(index, n_cells)
        if index in earlier:  # rebuild from the record: works whatever source drew it
            r = earlier[index]
            draw = Draw(
                run,
                r["seed"],
                r.get("u", {}),
                {k: v for k, v in r["values"].items() if k not in spec.cells[cell]},
                r.get("obstacles"),
                r.get("redraws", 0),
            )
        else:
            draw = source.draw(run)
        jobs += jobs_for(spec, draw, [cell], o.run_timeout, "all", o.controller)
    only = out / "only"
    only.mkdir(parents=True, exist_ok=True)
    (only / "runs.jsonl").unlink(missing_ok=True)
    runs_file = RunsFile(only / "runs.jsonl")
    backend = make_backend(o.backend, min(len(jobs), o.workers or os.cpu_count() or 1), o.address)
    records = []
    warned = RunWarnings()
    try:
        for rec in backend.run(jobs):
            warned.take(rec)
            files = rec.pop("files", None)
            if files:
                write_files(only / str(rec["index"]), files)
            if rec["index"] in earlier:
                rec["same_as_campaign"] = _comparable(rec) == _comparable(earlier[rec["index"]])
            runs_file.append(rec)
            records.append(rec)
    finally:
        backend.close()
        runs_file.close()
    records.sort(key=lambda r: r["index"])
    write_results_csv(records, only / "results.csv")
    summary = summarize(records, spec.cells, spec.failures)
    elapsed = time.perf_counter() - t0
    return CampaignResult(
        only, spec, records, summary, False, elapsed, len(records), sum(r["sim_time_s"] for r in records)
    )


def run_campaign(spec: CampaignSpec | str | Path, options: CampaignOptions | None = None) -> CampaignResult:
    """Runs a campaign (or resumes it, or re-runs chosen runs) and writes its outputs.

    Args:
        spec: a parsed campaign, or a bundled name or path for :func:`load_spec`.
        options: how to run it (defaults: the spec's runs, every core, the local pool).

    Returns:
        The records and statistics.

    Raises:
        ScenarioError: bad spec or options (naming the key), an output folder that holds
            another campaign, or a spec that cannot be drawn.
    """
    t0 = time.perf_counter()
    o = options or CampaignOptions()
    if not isinstance(spec, CampaignSpec):
        spec = load_spec(spec)
    _check_options(o, spec)
    wanted = Path(o.out) if o.out is not None else Path("renders") / "campaigns" / spec.name
    made = [p for p in (wanted, *wanted.parents) if not p.exists()]  # the folders this call makes
    out = output_folder(wanted)
    o.out = out
    if o.only is not None:
        return _run_only(spec, o, out, t0)
    runs_path, meta_path = out / "runs.jsonl", out / "campaign.json"
    done = {r["index"]: r for r in read_runs(runs_path)}
    if done and not o.resume:
        raise ScenarioError("--out", str(out), "holds a campaign already; add --resume, or choose another --out")
    if o.resume:
        _same_campaign(spec, o, meta_path, "--resume", bool(done))
        _not_more_than_asked(spec, o, done, runs_path)
    out.mkdir(parents=True, exist_ok=True)
    before = _Before(meta_path, runs_path, made)
    meta_path.write_text(json.dumps(_meta(spec, o), indent=2, default=str))

    cells = spec.cells
    n_cells = len(cells)
    per_cell = o.runs or spec.runs
    source = o.source or IndependentSource(spec)
    workers = o.workers or os.cpu_count() or 1
    runs_file = RunsFile(runs_path)
    new: list[dict[str, Any]] = []
    failing = sum(1 for r in done.values() if r["outcome"] in spec.failures)
    interrupted = False
    backend = None
    asked = 0
    # Runs per cell to reach first: those asked, or, on a resume with --until-halfwidth, the runs
    # the folder holds where more (up to --max-runs, _not_more_than_asked): its first check then
    # covers them all once, instead of again at each target up to them, asking nothing new.
    target = max(per_cell, max(done) // n_cells + 1) if done else per_cell
    warned = RunWarnings()  # a warning every run gives (a short rod) is logged once
    invalid: ScenarioError | None = None  # a run none of whose draws was valid
    held, given = len(done), 0  # runs there before this call; jobs handed to the backend
    shown: int | None = None  # the total the progress last showed
    try:
        backend = make_backend(o.backend, workers, o.address)
        exhausted = False

        def total() -> int:
            """Runs the campaign will hold: ``target * n_cells`` while drawing goes on, and once it
            stopped (a run that cannot be drawn, a source with no more), the runs there before
            plus the jobs handed out, each of which finishes."""
            return held + given if exhausted else target * n_cells

        def stream(target: int) -> Iterator[Job]:
            """Independent draws stream (a few asked at a time, as workers free up); a search gets
            one whole batch, finished and told before the next is asked."""
            nonlocal asked, exhausted, invalid, given
            chunk = o.batch or 4 * workers
            while asked < target and not exhausted:
                try:
                    draws = source.ask(min(chunk, target - asked))
                except ScenarioError as exc:  # no later run is asked; the jobs given finish
                    invalid, exhausted = exc, True
                    return
                exhausted = not draws
                asked += len(draws)
                for d in draws:
                    for j in jobs_for(spec, d, None, o.run_timeout, o.keep_logs, o.controller):
                        if j.index not in done:
                            given += 1
                            yield j
                if o.batch is not None:
                    return

        while True:
            while asked < target and not exhausted:
                for rec in backend.run(stream(target)):
                    warned.take(rec)
                    _store(out, rec, spec.failures)
                    runs_file.append(rec)
                    source.tell([rec])
                    done[rec["index"]] = rec
                    new.append(rec)
                    failing += rec["outcome"] in spec.failures
                    if o.progress is not None:
                        shown = total()
                        o.progress(len(done), shown, failing)
            if o.progress is not None and shown is not None and shown != total():
                shown = total()  # drawing stopped after the last line: it showed every run asked
                o.progress(len(done), shown, failing)
            if o.until_halfwidth is None or exhausted:
                break
            assert o.max_runs is not None
            width = max_halfwidth(summarize(list(done.values()), cells, spec.failures))
            # every run there, which may be more than target on --resume (up to --max-runs)
            log.info("%g runs per cell: widest 95 %% halfwidth %.4f", len(done) / n_cells, width)
            if width <= o.until_halfwidth or target >= o.max_runs:
                break
            target = min(o.max_runs, target + per_cell)
    except KeyboardInterrupt:
        interrupted = True
    except ScenarioError:
        if not new:  # no run could be made: leave no campaign folder claiming to hold one
            runs_file.close()
            before.restore()
        raise
    finally:
        if backend is not None:
            backend.close()
        runs_file.close()
    if invalid is not None and not new:  # this call made no run: the folder as it was
        before.restore()
        if not done:  # nor did an earlier one: nothing to summarise
            raise invalid
    records = read_runs(runs_path)
    summary = summarize(records, cells, spec.failures)
    elapsed = time.perf_counter() - t0
    result = CampaignResult(
        out,
        spec,
        records,
        summary,
        interrupted,
        elapsed,
        len(new),
        float(sum(r["sim_time_s"] for r in new)),
        None if invalid is None else str(invalid),
    )
    if records:  # stopped before any run finished: campaign.json (for --resume), no tables of nothing
        _write_outputs(result, o)
    return result


class _Before:
    """What the output folder held before a campaign started writing to it: ``campaign.json``
    (its bytes, or None), whether ``runs.jsonl`` was there, and the folders the call made.

    :meth:`restore` undoes what the call wrote when no run could be made (every draw of a run
    invalid): it puts back the earlier ``campaign.json`` or removes the new one, removes a new
    (empty) ``runs.jsonl`` and the folders the call made, if they are empty. Nothing that was
    there before is touched, so a folder of finished work loses nothing.
    """

    def __init__(self, meta: Path, runs: Path, made: Sequence[Path]) -> None:
        self.meta, self.runs, self.made = meta, runs, list(made)
        self.meta_bytes = meta.read_bytes() if meta.is_file() else None
        self.had_runs = runs.exists()

    def restore(self) -> None:
        """Undoes the call's writes (see the class)."""
        if self.meta_bytes is not None:
            self.meta.write_bytes(self.meta_bytes)
        else:
            self.meta.unlink(missing_ok=True)
        if not self.had_runs and self.runs.is_file() and self.runs.stat().st_size == 0:
            self.runs.unlink()
        for folder in self.made:  # deepest first
            try:
                folder.rmdir()
            except OSError:  # not empty (or gone): it holds something else
                break


def _write_outputs(result: CampaignResult, o: CampaignOptions) -> None:
    out, spec, records = result.out, result.spec, result.records
    write_results_csv(records, out / "results.csv")
    doc = {
        **_meta(spec, o),
        "summary": result.summary,
        "interrupted": result.interrupted,
        "elapsed_s": result.elapsed_s,
        "new_runs": result.new_runs,
        "throughput_sim_s_per_wall_s": result.throughput,
        "invalid": result.invalid,
    }
    (out / "summary.json").write_text(json.dumps(doc, indent=2, default=str))
    (out / "table.txt").write_text(format_table(result.summary) + "\n")
    write_report(out, spec, records, result.summary, result.elapsed_s, result.new_runs, result.sim_time_s)
    if o.video_worst and not result.interrupted:
        render_worst(result, o.video_worst, o.controller)


def render_worst(result: CampaignResult, k: int, controller: str | None = None) -> list[Path]:
    """Re-runs the ``k`` runs of least clearance in this process, with the campaign's controller
    (``--controller``, a factory's ``"module:attribute"``), and renders each to ``videos/<index>.mp4``."""
    from mj_transport.render import render_video
    from mj_transport.scenario import parse_scenario

    ranked = sorted((r for r in result.records if r.get("min_clearance") is not None), key=lambda r: r["min_clearance"])
    paths = []
    for rec in ranked[:k]:
        scenario = parse_scenario(replay_raw(result.spec, rec), result.spec.base_source)
        from mj_transport.campaign.worker import _simulate_one

        run = _simulate_one(scenario, controller)
        path = result.out / "videos" / f"{rec['index']}.mp4"
        render_video(run.log, path)
        paths.append(path)
    return paths
