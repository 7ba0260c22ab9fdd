"""One experiment: :func:`simulate` a scenario into a :class:`Run`, save it, load it back.

Every caller goes through here: the command line (``run``, ``check``, ``compare``, ``bench``,
``render``), the campaigns and the scripts. A :class:`Run` is the contract between simulating and
everything after it: renders, plots, metrics and reports read a saved run (``metrics.json``,
``log.npz`` and the fully resolved ``scenario.toml``), never the controller's internals.

Bring your own controller: ``simulate(scenario, controller=factory)`` with
``factory(config, x0, dt)`` returning an object whose ``step(x)`` returns the input (see
:class:`mj_transport.loop.Controller`); it then meets the same plants, disturbances, metrics,
contact checks and campaigns as the paper's stack (``examples/`` has one).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mj_transport.errors import MjTransportError, ScenarioError
from mj_transport.io import PLOT_FILES, QUADROTOR_PLOT, VIDEO_FILE, json_safe
from mj_transport.loop import ControllerFactory, RunLog
from mj_transport.scenario import Scenario, parse_scenario, read_toml, scenario_to_dict

__all__ = [
    "FAILED_FILE",
    "Run",
    "clear_run",
    "controller_factory",
    "controller_note",
    "json_safe",
    "record_failure",
    "simulate",
    "violations",
    "write_scenario",
]

METRICS_FILE, LOG_FILE, SCENARIO_FILE = "metrics.json", "log.npz", "scenario.toml"
FAILED_FILE = "failed.txt"
"""Written by :func:`record_failure` in place of a run that stopped: what stopped it."""


@dataclass
class Run:
    """A finished experiment.

    Attributes:
        scenario: the scenario that was run (fully resolved).
        log: the recording (time series and run totals).
        metrics: the metrics of :func:`mj_transport.metrics.compute_metrics` (``metrics.json``).
    """

    scenario: Scenario
    log: RunLog
    metrics: dict[str, Any]

    def __getitem__(self, key: str) -> np.ndarray:
        """A recorded series, ``run["u"]`` for ``run.log.arrays["u"]``."""
        return self.log.arrays[key]

    def save(self, out: Path | str, log: bool = True, controller: str | None = None) -> Path:
        """Writes ``metrics.json``, ``scenario.toml`` and (unless ``log`` is False) ``log.npz``.

        A folder that held an earlier run loses that run's video, plots and (with ``log`` False)
        log first, so that what it holds is this run's alone (they are written again from this
        run when asked for). ``controller``: the ``MODULE:ATTR`` of the custom controller that
        flew the run, which heads ``scenario.toml`` (:func:`controller_note`); None: the paper's
        stack.

        Returns:
            The folder.

        Raises:
            MjTransportError: the scenario holds a value TOML cannot write (a scenario built
                around the parser; parsed ones are checked); ``metrics.json`` and the log are
                written all the same, and no ``scenario.toml`` of an earlier run is left.
        """
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / FAILED_FILE).unlink(missing_ok=True)  # an earlier attempt's note
        if (out / METRICS_FILE).is_file():
            for name in (VIDEO_FILE, QUADROTOR_PLOT, *PLOT_FILES, *(() if log else (LOG_FILE,))):
                (out / name).unlink(missing_ok=True)
        unwritten: Exception | None = None
        try:
            write_scenario(self.scenario, out / SCENARIO_FILE, controller)
        except (TypeError, ValueError) as exc:  # the run is finished: keep what it measured
            (out / SCENARIO_FILE).unlink(missing_ok=True)
            unwritten = exc
        if log:
            self.log.save(out / LOG_FILE)
        self.write_metrics(out)
        if unwritten is not None:
            kept = f"{METRICS_FILE} and {LOG_FILE} are" if log else f"{METRICS_FILE} is"
            raise MjTransportError(
                f"{out / SCENARIO_FILE}: not written, the resolved scenario holds a value TOML cannot write "
                f"({unwritten}); the run's {kept} written"
            ) from unwritten
        return out

    def write_metrics(self, out: Path | str) -> None:
        """(Re)writes ``metrics.json``."""
        (Path(out) / METRICS_FILE).write_text(json.dumps(json_safe(self.metrics), indent=2, allow_nan=False))

    @classmethod
    def load(cls, out: Path | str) -> Run:
        """Reads a folder written by :meth:`save`.

        Raises:
            FileNotFoundError: a file is missing (the message names it), or the folder holds a
                run that stopped (:func:`record_failure`; the message gives why).
        """
        out = Path(out)
        if (out / FAILED_FILE).is_file() and not (out / METRICS_FILE).is_file():
            reason = (out / FAILED_FILE).read_text().strip()
            raise FileNotFoundError(f"{out}: no saved run, the last one there stopped ({FAILED_FILE}): {reason}")
        for name in (METRICS_FILE, LOG_FILE, SCENARIO_FILE):
            if not (out / name).is_file():
                raise FileNotFoundError(f"{out / name}: not a saved run (expected {name})")
        scenario = parse_scenario(read_toml(out / SCENARIO_FILE), str(out / SCENARIO_FILE))
        log = RunLog.load(out / LOG_FILE, scenario)
        metrics = json.loads((out / METRICS_FILE).read_text())
        return cls(scenario, log, metrics)


def controller_factory(path: str | None) -> ControllerFactory | None:
    """The controller factory ``(config, x0, dt)`` that ``MODULE:ATTR`` names (``--controller`` of
    run, check, compare, campaign and falsify); None for None (the paper's stack).

    Raises:
        ScenarioError: naming ``--controller``, when it is not an importable callable.
    """
    from mj_transport.plants.registry import resolve

    if path is None:
        return None
    allowed = "expected MODULE:ATTR naming an importable controller factory (config, x0, dt)"
    if ":" not in path:
        raise ScenarioError("--controller", path, allowed)
    try:
        factory = resolve(path)
    except (ImportError, AttributeError) as exc:
        raise ScenarioError("--controller", path, f"{allowed} ({exc})") from None
    if not callable(factory):
        raise ScenarioError("--controller", path, allowed)
    return factory


def controller_note(controller: str) -> str:
    """The comment lines that head the ``scenario.toml`` of a run the custom controller
    ``controller`` (``MODULE:ATTR``) flew: the file alone would replay the paper's stack."""
    return (
        f"# This run flew the controller {controller} (--controller), not the paper's stack:\n"
        f"# repeat it with  mj-transport run scenario.toml --controller {controller}\n"
    )


def clear_run(out: Path | str) -> Path:
    """Removes a saved run's files from ``out`` (metrics, log, scenario, video, plots, a failure
    note), leaving anything else; returns the folder."""
    out = Path(out)
    for name in (METRICS_FILE, LOG_FILE, SCENARIO_FILE, FAILED_FILE, VIDEO_FILE, QUADROTOR_PLOT, *PLOT_FILES):
        (out / name).unlink(missing_ok=True)
    return out


def record_failure(scenario: Scenario, out: Path | str, reason: str, controller: str | None = None) -> Path:
    """Marks ``out`` as the folder of a run that stopped before it finished.

    An earlier run's files there (metrics, log, video, plots) are removed, so the folder does not
    present them as this run's; the scenario is written (``mj-transport run DIR/scenario.toml``
    repeats the attempt, with ``--controller`` where ``controller`` names a custom one: the file
    says so) and :data:`FAILED_FILE` holds ``reason``.

    Returns:
        The folder.
    """
    out = clear_run(out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        write_scenario(scenario, out / SCENARIO_FILE, controller)
    except (TypeError, ValueError):
        (out / SCENARIO_FILE).unlink(missing_ok=True)
    (out / FAILED_FILE).write_text(f"{scenario.name}: the run stopped before it finished: {reason}\n")
    return out


def write_scenario(scenario: Scenario, path: Path, controller: str | None = None) -> None:
    """Writes the fully resolved scenario as TOML (runnable with ``mj-transport run``), headed by
    :func:`controller_note` when ``controller`` names the custom controller that flew it."""
    import tomli_w

    header = "" if controller is None else controller_note(controller)
    header += "# Resolved scenario written by mj_transport: every default is written out.\n"
    bound = scenario.input_bound
    if bound is not None:
        header += (
            f"# controller.u_max = {bound.requested:g} is lowered to {bound.bound:g} m/s^2 on plant kind "
            f"{scenario.plant.kind!r}:\n# {bound.reason}.\n"
        )
    path.write_text(header + tomli_w.dumps(scenario_to_dict(scenario)))


def simulate(
    scenario: Scenario,
    controller: ControllerFactory | None = None,
    progress: Callable[[int, int], None] | None = None,
    warn: Callable[[str], None] | None = None,
    *,
    memory_checked: bool = False,
) -> Run:
    """Runs one scenario and measures it.

    Args:
        scenario: what to run.
        controller: builds the controller, ``controller(config, x0, dt)`` (default: the paper's).
        progress: called as ``progress(step, total)`` now and then.
        warn: called with each warning about the scenario, one line each (None: logged, see
            :func:`mj_transport.loop.simulate`).
        memory_checked: the caller has just run :func:`mj_transport.loop.check_memory` (see
            :func:`mj_transport.loop.simulate`).

    Returns:
        The run: scenario, recording and metrics.

    Raises:
        RunDivergedError: the plant or the identification diverged (the message says when).
        ScenarioError: the start or goal lies in an obstacle inflated by the plant's size.
    """
    from mj_transport.loop import simulate as record
    from mj_transport.metrics import compute_metrics

    log = record(scenario, progress, controller, warn, memory_checked=memory_checked)
    return Run(scenario, log, compute_metrics(log))


def violations(metrics: dict[str, Any], scenario: Scenario) -> list[str]:
    """What a run violated (contacts with obstacles or the floor, non-positive clearances), with
    where and when: the verdict of ``check``. Obstacles are named O1, O2, ... as in the plots and
    the video (``obstacles[i]`` of the scenario is O(i + 1))."""
    found = []
    for i, c in enumerate(metrics["min_clearance"]):
        if not _positive(c):
            found.append(
                f"obstacle O{i + 1}: segment clearance {_metres(c)} at t = {metrics['min_clearance_time'][i]:.2f} s"
            )
    if "geometric_clearance" not in metrics:  # no physics referee between the states: their straight-line sweep
        for i, c in enumerate(metrics.get("min_swept_clearance", [])):
            if not _positive(c) and _positive(metrics["min_clearance"][i]):
                found.append(
                    f"obstacle O{i + 1}: segment clearance {_metres(c)} between the recorded states, in the step from "
                    f"t = {metrics['min_swept_clearance_time'][i]:.2f} s (the transport passed through it)"
                )
    radius = float(metrics.get("collision_radius") or 0.0)
    if "geometric_clearance" not in metrics and radius > 0.0:  # the segment's clearance, less the plant's reach
        swept = metrics.get("min_swept_clearance", [])
        for i, c in enumerate(metrics["min_clearance"]):
            least = min(c, swept[i]) if i < len(swept) and _positive(swept[i]) and _positive(c) else c
            if _positive(least) and least <= radius:
                found.append(
                    f"obstacle O{i + 1}: segment clearance {_metres(least)}, within the plant's collision radius "
                    f"{radius:.4f} m: its collision geometry reached {radius - least:.4f} m into the obstacle (the "
                    "plant measures no geometric clearance)"
                )
    for i, c in enumerate(metrics.get("geometric_clearance", [])):
        if not _positive(c):
            found.append(f"obstacle O{i + 1}: geometric clearance (MuJoCo) {_metres(c)}")
    for i, n in enumerate(metrics.get("contact_steps_per_obstacle", [])):
        if n > 0:
            first = metrics.get("first_contact_time", [None] * (i + 1))[i]
            pen = metrics.get("max_penetration", [0.0] * (i + 1))[i]
            where = scenario.obstacles[i].center
            found.append(
                f"obstacle O{i + 1} (obstacles[{i}], at {list(where)}): {n} {scenario.plant_step_name} steps in "
                "contact, "
                f"first at t = {_seconds(first)}, max penetration {'not measured' if pen is None else f'{pen:.4f} m'}"
            )
    other = metrics.get("other_contact_steps", 0) or 0
    if other > 0:
        found.append(f"the transport touched the floor (or another non-obstacle geom) in {other} physics steps")
    return found


def _positive(c: float | None) -> bool:
    """A clearance that is a number above 0 (NaN, or None read from ``metrics.json``, is not)."""
    return c is not None and c > 0.0


def _seconds(t: float | None) -> str:
    return "unknown" if t is None else f"{t:.3f} s"


def _metres(c: float | None) -> str:
    return "not a number" if c is None or math.isnan(c) else f"{c:.4f} m"


def write_products(run: Run, out: Path | str, plots: bool = True, video: Any = None) -> dict[str, Any]:
    """Writes the plots and the video of a run from its recording (nothing is simulated).

    Args:
        run: a finished or loaded run.
        out: output folder.
        plots: write the PNG plots.
        video: a :class:`mj_transport.render.VideoOptions` for ``video.mp4`` (True: the defaults),
            or None (or False) for none.

    Returns:
        What was written: ``plots`` (file names) and ``video`` (render and encode times).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done: dict[str, Any] = {}
    if plots:
        from mj_transport.plots import write_plots

        done["plots"] = [p.name for p in write_plots(run.log, run.metrics, out)]
    if video is not None and video is not False:
        from mj_transport.render import VideoOptions, render_video

        if video is True:
            video = VideoOptions()
        done["video"] = render_video(run.log, out / VIDEO_FILE, video)
    return done
