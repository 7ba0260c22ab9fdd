"""One campaign run in a worker process: simulate, classify, attribute, package.

:func:`run_job` is what every backend calls, in a process whose environment
:data:`WORKER_ENV` set before numpy and MuJoCo loaded (one BLAS thread, headless GL). It never
raises for a run's own failure: a run that raises is the outcome ``error`` with its message, one
that overruns its time limit is ``timeout``, and a diverged plant is ``diverged``.

Outcomes, first match wins:

* ``error`` -- the run raised; ``timeout`` -- it passed the run time limit;
* ``diverged`` -- the plant or the controller's identification diverged
  (:class:`~mj_transport.errors.RunDivergedError`);
* ``contact`` -- MuJoCo reported a contact of the transport with an obstacle or the floor;
* ``clearance`` -- the least clearance (MuJoCo's geometric one where there is one, else the
  segment's) reached 0 or went negative, or the barrier h of the true state went negative,
  without contact; a plant that measures no geometric clearance but has a collision radius (a
  plant kind of one's own) reaches it when the segment's clearance is at most that radius, its
  collision geometry touching, as for ``check`` (:func:`mj_transport.experiment.violations`);
* ``qp_failure`` -- some ACLF-QP or ACBF-QP found no solution, the run otherwise safe;
* ``deadlock`` -- safe, not at the goal, and still at rest next to a barrier at the end (the
  metric ``deadlocked``: a stall of Sec. IV-C that the deadlock policy did not resolve);
* ``no_arrival`` -- safe, but not at the goal within its tolerance at the end;
* ``ok``.

Attribution of an unsafe run (contact or clearance) reads the log: the first unsafe state, and
whether any ACBF slack or any failed QP came before it (``authority``: the filter ran out of
authority) or not (``model``: the model or the estimate was wrong while the QP was feasible);
a run whose scenario turns the safety filter off (``controller.safety_filter = false``) is
``no_filter``: no ACBF-QP ran, so neither explanation applies.
"""

from __future__ import annotations

import math
import os
import signal
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mj_transport.experiment import Run

from mj_transport.campaign.choices import FAILURES, OUTCOMES, UNSAFE

__all__ = [
    "FAILURES",
    "OUTCOMES",
    "UNSAFE",
    "WORKER_ENV",
    "Job",
    "RunTimeoutError",
    "RunWarnings",
    "attribute",
    "classify",
    "failed_record",
    "reach",
    "run_job",
]

WORKER_ENV = {
    "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


@dataclass(frozen=True)
class Job:
    """One run of one grid cell, everything a worker needs.

    Attributes:
        index: record index, ``run * n_cells + cell``.
        run: run number (shared by the cells: the same draw).
        cell: grid cell number.
        seed: disturbance seed of the run.
        redraws: invalid draws rejected before this one.
        raw: the scenario table (base, fixed keys, cell values, draw), unvalidated.
        source: the base scenario's file, for messages.
        values: the cell's and the draw's values by dotted key (copied into the record).
        n_obstacles: number of obstacles of the run.
        timeout: run time limit [s], or None.
        keep: which runs return their recording (metrics.json, log.npz): ``"all"``,
            ``"failures"`` (those whose outcome is in ``failures``) or ``"none"``; a failing run
            always returns its scenario.toml.
        u: the draw's unit-cube point per key (copied into the record, for a search).
        obstacles: the drawn obstacle field (copied into the record), or None.
        controller: ``"module:attribute"`` of a controller factory ``(config, x0, dt)`` to run
            instead of the paper's stack (see :func:`mj_transport.experiment.simulate`), or None.
        failures: the outcomes that count as failures (the campaign's ``failures`` key).
        plant_kinds: the plant kinds registered in the campaign's process beyond the built-in
            ones (:func:`mj_transport.plants.registry.added_kinds`), registered again in the
            worker before the scenario is read: a spawned or remote worker has only the built-in.
    """

    index: int
    run: int
    cell: int
    seed: int
    redraws: int
    raw: dict[str, Any]
    source: str
    values: dict[str, Any] = field(default_factory=dict)
    n_obstacles: int = 0
    timeout: float | None = None
    keep: str = "failures"
    u: dict[str, list[float]] = field(default_factory=dict)
    obstacles: list[dict[str, Any]] | None = None
    controller: str | None = None
    failures: tuple[str, ...] = FAILURES
    plant_kinds: tuple[Any, ...] = ()


class RunTimeoutError(Exception):
    """The run passed its time limit."""


@contextmanager
def _time_limit(seconds: float | None) -> Iterator[Callable[[int, int], None]]:
    """Raises RunTimeoutError after ``seconds``; yields the check to hand the loop as its ``progress``.

    Two ways, because either alone can miss: a SIGALRM raises in this thread (POSIX, main thread
    only), but an exception raised while C code calls back into Python (numba's code cache
    loading its kernels through ctypes, for one) is printed and dropped, and the run then goes on
    unbounded; the yielded check raises from the loop itself, every 1 % of the run's steps, in
    any thread (Ray's included). The local backend also kills a worker that does not come back (a
    hang inside C code).
    """
    deadline = None if seconds is None else time.perf_counter() + seconds

    def check(step: int, total: int) -> None:
        if deadline is not None and time.perf_counter() > deadline:
            raise RunTimeoutError(f"the run took longer than {seconds} s (at step {step} of {total})")

    usable = (
        seconds is not None and hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    )
    if not usable:
        yield check
        return

    def _raise(signum: int, frame: Any) -> None:
        raise RunTimeoutError(f"the run took longer than {seconds} s")

    previous = signal.signal(signal.SIGALRM, _raise)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))  # type: ignore[arg-type]
    try:
        yield check
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _simulate_one(
    scenario: Any,
    controller: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    warn: Callable[[str], None] | None = None,
) -> Run:
    """The one call into the experiment code (``controller``: a factory's ``"module:attribute"``;
    ``warn``: where the run's warnings go, None: logged)."""
    from mj_transport.experiment import simulate
    from mj_transport.plants.registry import resolve

    factory = None if controller is None else resolve(controller)
    return simulate(scenario, controller=factory, progress=progress, warn=warn)


class RunWarnings:
    """The warnings of one campaign's runs, each distinct one logged once.

    A worker does not log a run's warnings (a rod shorter than the drones' geometry, the same
    for every run of a campaign): the record carries them (``warnings``, taken off before it is
    stored), and the campaign's own :class:`RunWarnings` logs each message the first time a
    record brings it. One per campaign (and one per falsification, shared by its stages).
    """

    def __init__(self) -> None:
        self.seen: dict[str, int] = {}  # message -> runs that gave it

    def take(self, rec: dict[str, Any]) -> None:
        """Takes the warnings off ``rec`` and logs those not logged yet."""
        import logging

        for message in rec.pop("warnings", None) or ():
            if message not in self.seen:
                logging.getLogger("mj_transport.loop").warning("%s", message)
            self.seen[message] = self.seen.get(message, 0) + 1


def _min(values: Any, default: float | None = None) -> float | None:
    """The least value; NaN when any is NaN or None (missing evidence is not a large clearance)."""
    raw = values if isinstance(values, list | tuple) else [values]
    vals = [math.nan if v is None else float(v) for v in raw]
    if any(math.isnan(v) for v in vals):
        return math.nan
    return min(vals) if vals else default


def least_clearance(metrics: Mapping[str, Any]) -> float | None:
    """The run's least clearance [m]: MuJoCo's geometric one where measured, else the segment's,
    between the recorded states included (``min_swept_clearance``, where the metrics have it)."""
    geo = metrics.get("geometric_clearance")
    if geo is not None:
        return _min(geo)
    return _min([*metrics.get("min_clearance", []), *metrics.get("min_swept_clearance", [])])


def reach(measures: Mapping[str, Any]) -> float:
    """How far the transport's collision geometry reaches beyond the segment where no geometric
    clearance is measured [m]: the plant's ``collision_radius`` (0 for the point mass); 0 where
    the geometric clearance is measured (it is the geometry's own). A segment clearance ``c`` is
    unsafe when ``c <= reach`` (``check``'s rule, :func:`mj_transport.experiment.violations`).

    Args:
        measures: a run's metrics or its log arrays (both hold ``collision_radius`` and, from the
            MuJoCo plants, ``geometric_clearance``).
    """
    if "geometric_clearance" in measures:
        return 0.0
    radius = measures.get("collision_radius")
    radius = 0.0 if radius is None else float(radius)
    return radius if radius > 0.0 else 0.0  # NaN or none: the segment itself


def classify(metrics: Mapping[str, Any]) -> str:
    """The outcome of a run that finished (see the module docstring)."""
    if metrics.get("contacts", 0) > 0 or (metrics.get("other_contact_steps") or 0) > 0:  # obstacles or the floor
        return "contact"
    clear = least_clearance(metrics)
    h = metrics.get("min_h")
    # a NaN clearance or barrier (a controller's NaN that reached the log) is no evidence of safety
    # a clearance of 0 (or of the collision radius, on a plant without geometric clearance) is a
    # touch, as for `check` (experiment.violations); h = 0 is on the safe set's boundary
    if (clear is not None and not clear > reach(metrics)) or (h is not None and not h >= 0.0):
        return "clearance"
    if metrics.get("aclf_failed_steps", 0) + metrics.get("acbf_failed_steps", 0) > 0:
        return "qp_failure"
    if metrics.get("arrival_time") is None:
        return "deadlock" if metrics.get("deadlocked") else "no_arrival"
    return "ok"


def attribute(arrays: Mapping[str, Any], safety_filter: bool = True) -> dict[str, Any]:
    """When the run was first unsafe and what the QPs did before, from the log.

    State k is unsafe when a clearance of state k is negative (a segment clearance below the
    plant's collision radius, :func:`reach`, where no geometric clearance is measured), when h of the true state k is
    negative (:func:`mj_transport.metrics.true_barrier_h`), or when step k - 1 (from state k - 1
    to k) had a contact. Steps before the first unsafe state k* are those with index < k*.

    Args:
        arrays: the run's log arrays.
        safety_filter: whether the run's scenario had the safety filter on
            (``controller.safety_filter``); off, no ACBF-QP ran and the log's ACBF columns are
            placeholders (found, zero slack).

    Returns:
        ``first_unsafe_time`` [s] (None when never unsafe), ``slack_before`` (an ACBF obstacle
        slack above the solver's tolerance at some step before), ``failed_before`` (an ACLF-QP or
        ACBF-QP without solution before), ``attribution`` (``"no_filter"`` without the safety
        filter, whatever came before; else ``"authority"`` when either, else ``"model"``; None
        when never unsafe, and the three None for a log without the QPs' outcomes, a custom
        controller's).
    """
    import numpy as np

    from controllers.safety_filter import SLACK_TOL
    from mj_transport.metrics import swept_clearances, true_barrier_h

    t = np.asarray(arrays["t"])
    n = len(t)
    unsafe = np.zeros(n, dtype=bool)
    radius = reach(arrays)  # 0 with a geometric clearance, and for the point mass
    for name in ("clearance", "geometric_clearance"):
        if name in arrays and np.asarray(arrays[name]).size:
            unsafe |= np.any(np.asarray(arrays[name]) < radius, axis=1)[:n]
    if "obstacle_radii_controller" in arrays and np.asarray(arrays["obstacle_radii_controller"]).size:
        h_bad = np.any(true_barrier_h(arrays) < 0.0, axis=1)  # of the true states, whatever the controller logs
        unsafe[: len(h_bad)] |= h_bad
    if "contact_steps" in arrays and np.asarray(arrays["contact_steps"]).size:
        c_bad = np.any(np.asarray(arrays["contact_steps"]) > 0, axis=1)
        unsafe[1 : len(c_bad) + 1] |= c_bad
    elif "geometric_clearance" not in arrays and _has_obstacles(arrays):
        # No physics referee between the states: a segment that passed through a sphere during
        # step k - 1 (its straight-line sweep below 0, or below the collision radius) makes state k unsafe.
        x = np.asarray(arrays["x"])
        centers = np.asarray(arrays["obstacle_centers"], dtype=float).reshape(-1, 3)
        swept = swept_clearances(x[:, 0:3], x[:, 6:9], centers, np.asarray(arrays["obstacle_radii"]), radius)
        s_bad = np.any(swept < radius, axis=1)
        unsafe[1 : len(s_bad) + 1] |= s_bad
    hits = np.flatnonzero(unsafe)
    if hits.size == 0:
        return {"first_unsafe_time": None, "slack_before": False, "failed_before": False, "attribution": None}
    k = int(hits[0])
    if not all(name in arrays for name in ("acbf_slack", "aclf_found", "acbf_found")):
        # a controller that logs no QP outcome (a custom one): when, but not why
        return {"first_unsafe_time": float(t[k]), "slack_before": None, "failed_before": None, "attribution": None}
    slack = np.asarray(arrays["acbf_slack"])[:k, 1:]
    slack_before = bool(slack.size and np.any(slack > SLACK_TOL))
    failed_before = bool(np.any(~np.asarray(arrays["aclf_found"])[:k]) or np.any(~np.asarray(arrays["acbf_found"])[:k]))
    if not safety_filter:
        attribution = "no_filter"
    else:
        attribution = "authority" if slack_before or failed_before else "model"
    return {
        "first_unsafe_time": float(t[k]),
        "slack_before": slack_before,
        "failed_before": failed_before,
        "attribution": attribution,
    }


def _has_obstacles(arrays: Mapping[str, Any]) -> bool:
    return all(k in arrays for k in ("x", "obstacle_centers", "obstacle_radii")) and bool(len(arrays["obstacle_radii"]))


def _row(metrics: Mapping[str, Any]) -> dict[str, Any]:
    given = metrics.get("max_penetration", [])
    pen = [p for p in given if p is not None]  # None: a plant that logs no penetration
    goal = metrics.get("final_goal_error")
    return {
        "arrival_time": metrics.get("arrival_time"),
        "final_goal_error": max(goal) if goal else None,
        "min_clearance": least_clearance(metrics),
        "min_h": metrics.get("min_h"),
        "contacts": int(metrics.get("contacts", 0)),
        "max_penetration": max(pen) if pen else (None if given else 0.0),
        "slack_steps": int(metrics.get("acbf_slack_steps", 0)),
        "failed_qp_steps": int(metrics.get("aclf_failed_steps", 0) + metrics.get("acbf_failed_steps", 0)),
        "deadlock_perturbations": int(metrics.get("deadlock_perturbations", 0)),
        "theta_error": metrics.get("theta_error"),
        "rod_length_max_rel_error": metrics.get("rod_length_max_rel_error"),
    }


def _files(job: Job, run: Run | None, outcome: str) -> dict[str, bytes] | None:
    """The files a run returns: its scenario when it failed, its recording per ``job.keep``.

    With a run, the files are those of ``Run.save`` (the fully resolved ``scenario.toml``,
    ``metrics.json``, and ``log.npz`` when the recording is kept); without one (the run raised),
    the scenario table as drawn.
    """
    failed = outcome in job.failures
    recording = job.keep == "all" or (job.keep == "failures" and failed)
    if not (failed or recording):
        return None
    if run is None:
        import tomli_w

        from mj_transport.experiment import controller_note

        # the scenario alone would replay the paper's stack
        note = "" if job.controller is None else controller_note(job.controller)
        files = {"scenario.toml": (note + tomli_w.dumps(job.raw)).encode()}
    else:
        with tempfile.TemporaryDirectory(prefix="mj-campaign-") as tmp:
            folder = run.save(tmp, log=recording, controller=job.controller)
            files = {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir()) if p.is_file()}
    return files


def _ids(job: Job) -> dict[str, Any]:
    """The record's first keys: which run of which cell, with its seed and rejected draws."""
    return {"index": job.index, "run": job.run, "cell": job.cell, "seed": job.seed, "redraws": job.redraws}


def _provenance(job: Job, wall: float) -> dict[str, Any]:
    """The record's last keys: wall time and what was drawn (for replay and a search), and the
    custom controller that flew the run (``controller``, only when one did)."""
    out: dict[str, Any] = {
        "wall_time_s": wall,
        "n_obstacles": job.n_obstacles,
        "values": job.values,
        "obstacles": job.obstacles,
        "u": job.u,
    }
    if job.controller is not None:
        out["controller"] = job.controller
    return out


def failed_record(job: Job, outcome: str, message: str, wall: float = 0.0) -> dict[str, Any]:
    """The record of a run that gave no results (it raised, hung or its worker died)."""
    rec: dict[str, Any] = {**_ids(job), "outcome": outcome, "message": message, "sim_time_s": 0.0}
    rec.update(_provenance(job, wall))
    files = _files(job, None, outcome)
    if files:
        rec["files"] = files
    return rec


def run_job(job: Job) -> dict[str, Any]:
    """Runs one job; returns its record (a ``runs.jsonl`` row) with ``files`` when kept.

    The record has ``index, run, cell, seed, redraws, outcome, message``, the row columns
    (``arrival_time, min_clearance, min_h, contacts, ...``), the attribution, ``sim_time_s``,
    ``wall_time_s``, ``n_obstacles`` and ``values`` (and ``controller``, the ``MODULE:ATTR`` of a
    custom controller, when one flew the run).
    """
    from mj_transport.errors import RunDivergedError, UnusedScenarioKeyWarning
    from mj_transport.plants import registry
    from mj_transport.scenario import parse_scenario

    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    for kind in job.plant_kinds:
        registry.register(kind)
    wall0 = time.perf_counter()
    run_warnings: list[str] = []  # the run's warnings, for the campaign to log once (RunWarnings)
    try:
        with _time_limit(job.timeout) as check:
            with warnings.catch_warnings():  # the campaign's own process warned, building the job
                warnings.simplefilter("ignore", UnusedScenarioKeyWarning)
                scenario = parse_scenario(job.raw, job.source)
            run = _simulate_one(scenario, job.controller, check, run_warnings.append)
    except RunTimeoutError as exc:
        return _warned(failed_record(job, "timeout", str(exc), time.perf_counter() - wall0), run_warnings)
    except RunDivergedError as exc:
        return _warned(failed_record(job, "diverged", str(exc), time.perf_counter() - wall0), run_warnings)
    except Exception as exc:  # a process boundary: one run's failure is its outcome, not the campaign's
        return _warned(
            failed_record(job, "error", f"{type(exc).__name__}: {exc}", time.perf_counter() - wall0), run_warnings
        )
    wall = time.perf_counter() - wall0
    arrays = run.log.arrays
    try:
        rec: dict[str, Any] = {
            **_ids(job),
            "outcome": classify(run.metrics),
            "message": "",
            **_row(run.metrics),
            **attribute(arrays, safety_filter=scenario.controller.safety_filter),
            "sim_time_s": float(arrays["t"][-1]),
            **_provenance(job, wall),
        }
    except Exception as exc:  # a log this code cannot score (a custom controller's): the run's error, not the worker's
        return _warned(failed_record(job, "error", f"scoring the run: {type(exc).__name__}: {exc}", wall), run_warnings)
    files = _files(job, run, rec["outcome"])
    if files:
        rec["files"] = files
    return _warned(rec, run_warnings)


def _warned(rec: dict[str, Any], messages: list[str]) -> dict[str, Any]:
    """``rec`` with the run's warnings (``messages``, as ``warnings``, only when there are any:
    RunWarnings takes them)."""
    if messages:
        rec["warnings"] = messages
    return rec
