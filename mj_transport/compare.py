"""``mj-transport compare``: one scenario with the logic switching on and off (Figs. 5 and 6), or
the paper's stack against a custom controller.

Two arms, run on the same scenario (same plant, disturbances and seed):

* by default, the paper's stack with the logic switching on and off: ``DIR/on/`` and ``DIR/off/``;
* with ``controller`` (``--controller MODULE:ATTR``), the paper's stack as the scenario sets it
  (switching included) and the custom controller in its place: ``DIR/paper/`` and ``DIR/custom/``.
  Switching on against off is an internal of the paper's stack that a custom controller does not
  have (both of its runs would be the same), so the custom controller is compared with the
  stack instead; compare then leaves :data:`SWITCHING_KEY` to the scenario and ``--set``.

Each arm's folder holds ``metrics.json``, ``log.npz`` and ``scenario.toml`` (the custom arm's
headed with the ``--controller`` that repeats it). ``DIR`` gets the overlay plots of
:func:`mj_transport.plots.write_overlay_plots` (the estimates of the arms that log them),
``DIR/side_by_side.mp4`` and ``DIR/comparison.json`` with both arms' key metrics.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mj_transport.errors import ScenarioError
from mj_transport.experiment import clear_run, controller_factory, simulate
from mj_transport.io import COMPARISON_FILE, OVERLAY_FILES, SIDE_BY_SIDE_FILE, json_safe
from mj_transport.loop import ControllerFactory, RunLog
from mj_transport.scenario import Scenario, load_scenario

__all__ = [
    "CONTROLLER_ARMS",
    "KEY_METRICS",
    "LABELS",
    "PAPER_LABEL",
    "SWITCHING_KEY",
    "arm_labels",
    "arm_scenarios",
    "check_overrides",
    "run_compare",
]

log = logging.getLogger(__name__)

KEY_METRICS = ("arrival_time", "min_clearance", "switch_count", "theta_error", "selected_model", "contacts")
LABELS = {"on": "switching on", "off": "switching off"}
CONTROLLER_ARMS = ("paper", "custom")
"""The arms (and folders) of a comparison with a custom controller: the paper's stack, and it."""
PAPER_LABEL = "paper's stack"
SWITCHING_KEY = "controller.switching.enabled"
"""The key that compare sets itself: true in one run, false in the other (not with a custom controller)."""


def _sets(key: str, value: Any, target: str) -> bool:
    """Whether the override ``key = value`` sets the dotted key ``target`` (itself, or a table
    above it that holds it)."""
    if key == target:
        return True
    if not target.startswith(key + ".") or not isinstance(value, Mapping):
        return False
    head, _, rest = target[len(key) + 1 :].partition(".")
    return head in value and (not rest or _sets(head, value[head], f"{head}.{rest}"))


def check_overrides(overrides: Mapping[str, Any], controller: str | None = None) -> None:
    """Raises a ScenarioError naming ``--set`` when an override sets :data:`SWITCHING_KEY`,
    which compare sets itself (the user's value would be dropped without a word); with a custom
    ``controller`` compare leaves that key alone, and any override is taken."""
    if controller is not None:
        return
    for key, value in overrides.items():
        if _sets(key, value, SWITCHING_KEY):
            raise ScenarioError(
                "--set",
                key,
                f"compare sets {SWITCHING_KEY} itself (true in one run, false in the other); leave it out",
            )


def arm_labels(controller: str | None = None) -> dict[str, str]:
    """The arms of a comparison, folder name -> label: :data:`LABELS` without a custom
    controller; with one, :data:`PAPER_LABEL` and the controller's ``MODULE:ATTR``."""
    if controller is None:
        return dict(LABELS)
    return {CONTROLLER_ARMS[0]: PAPER_LABEL, CONTROLLER_ARMS[1]: controller}


def _key(m: dict[str, Any]) -> dict[str, Any]:
    """The key metrics the run has (a custom controller's has no switches nor selected model)."""
    return {k: m[k] for k in KEY_METRICS if k in m}


def arm_scenarios(scenario: Scenario, controller: str | None = None) -> dict[str, Scenario]:
    """The scenario of each arm (folder name -> scenario), from the one scenario read once.

    Without ``controller``, ``on`` and ``off`` are ``scenario`` with ``controller.switching.enabled``
    true and false: what reading the file with :data:`SWITCHING_KEY` set gives (that key enters
    no check of the scenario, tested); with one, both arms are ``scenario`` itself.
    """
    if controller is not None:
        return dict.fromkeys(arm_labels(controller), scenario)
    c = scenario.controller
    return {
        key: dataclasses.replace(
            scenario, controller=dataclasses.replace(c, switching=dataclasses.replace(c.switching, enabled=key == "on"))
        )
        for key in LABELS
    }


def run_compare(
    name: str | Scenario,
    out: Path,
    overrides: dict[str, Any] | None = None,
    plots: bool = True,
    video: Any = None,
    controller: str | None = None,
) -> dict[str, Any]:
    """Runs the scenario's two arms and writes the comparison.

    Args:
        name: bundled scenario name or path to a ``.toml`` file, read once; or the scenario,
            already read (the command line's, checked before its output folder was made).
        out: output folder.
        overrides: scenario overrides applied to both runs, with a name (a scenario given is taken
            as it is: none then); without ``controller`` none may set :data:`SWITCHING_KEY`, which
            this function sets.
        plots: write the overlay plots.
        video: a :class:`mj_transport.render.VideoOptions` for ``side_by_side.mp4``, or None.
        controller: ``"module:attribute"`` of a controller factory ``(config, x0, dt)``: the
            arms are then the paper's stack (``paper/``, switching as the scenario sets it) and
            this controller (``custom/``) on the same scenario; None: switching on and off.

    Returns:
        The content of ``comparison.json``: ``scenario``, ``plant``, ``labels`` (arm -> label),
        ``runs`` (arm -> key metrics), ``controller`` with a custom one, ``plots`` and ``video``.

    Raises:
        ScenarioError: bad scenario or override, an override of :data:`SWITCHING_KEY` without
            ``controller``, or a ``controller`` that is not an importable callable.
        ValueError: a scenario given with overrides.
    """
    out = Path(out)
    base = dict(overrides or {})
    check_overrides(base, controller)
    factory = controller_factory(controller)
    labels = arm_labels(controller)
    factories: dict[str, ControllerFactory | None] = {
        key: factory if key == CONTROLLER_ARMS[1] else None for key in labels
    }
    if isinstance(name, Scenario):
        if base:
            raise ValueError("run_compare: overrides go with a scenario's name; a Scenario is taken as it is")
        scenarios = arm_scenarios(name, controller)
    else:
        scenarios = arm_scenarios(load_scenario(name, base), controller)
    first = next(iter(scenarios.values()))
    _clear_comparison(out)
    runs: dict[str, RunLog] = {}
    result: dict[str, Any] = {"scenario": first.name, "plant": first.plant.kind}
    if controller is not None:
        result["controller"] = controller
    result["labels"] = labels
    result["runs"] = {}
    for key, scenario in scenarios.items():
        run = simulate(scenario, controller=factories[key])
        run.save(out / key, controller=controller if factories[key] is not None else None)
        runs[labels[key]] = run.log
        result["runs"][key] = _key(run.metrics)
        log.info("compare %s: %s done", scenario.name, labels[key])
    if plots:
        from mj_transport.plots import write_overlay_plots

        result["plots"] = [p.name for p in write_overlay_plots(runs, out)]
    if video is not None:
        from mj_transport.render import render_side_by_side

        result["video"] = render_side_by_side(runs, out / SIDE_BY_SIDE_FILE, video)
    # a custom controller logs no estimate: its theta_error is NaN, which JSON writes as null
    (out / COMPARISON_FILE).write_text(json.dumps(json_safe(result), indent=2, allow_nan=False))
    return result


def _clear_comparison(out: Path) -> None:
    """Removes an earlier comparison's products from ``out`` (its ``comparison.json``, overlay
    plots, side-by-side video, and the runs of both kinds of arms, ``on/``/``off/`` and
    ``paper/``/``custom/``), so that what the folder holds is this comparison's alone: a
    ``--no-video`` run, or one of the other kind, left the earlier files beside the new ones."""
    for name in (COMPARISON_FILE, SIDE_BY_SIDE_FILE, *OVERLAY_FILES):
        (out / name).unlink(missing_ok=True)
    for arm in (*LABELS, *CONTROLLER_ARMS):
        folder = out / arm
        if folder.is_dir():
            clear_run(folder)
            with contextlib.suppress(OSError):  # anything else there is not ours: kept
                folder.rmdir()
