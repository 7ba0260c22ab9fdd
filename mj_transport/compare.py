"""``mj-transport compare``: one scenario with the logic switching on and off (Figs. 5 and 6).

Writes ``DIR/on/`` and ``DIR/off/`` (``metrics.json``, ``log.npz``), the overlay plots of
:func:`mj_transport.plots.write_overlay_plots` in ``DIR``, ``DIR/side_by_side.mp4`` and
``DIR/comparison.json`` with both runs' key metrics.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mj_transport.errors import ScenarioError
from mj_transport.experiment import simulate
from mj_transport.loop import RunLog
from mj_transport.scenario import Scenario, load_scenario

__all__ = ["KEY_METRICS", "LABELS", "SWITCHING_KEY", "check_overrides", "run_compare"]

log = logging.getLogger(__name__)

KEY_METRICS = ("arrival_time", "min_clearance", "switch_count", "theta_error", "selected_model", "contacts")
LABELS = {"on": "switching on", "off": "switching off"}
SWITCHING_KEY = "controller.switching.enabled"
"""The key that compare sets itself: true in one run, false in the other."""


def _sets(key: str, value: Any, target: str) -> bool:
    """Whether the override ``key = value`` sets the dotted key ``target`` (itself, or a table
    above it that holds it)."""
    if key == target:
        return True
    if not target.startswith(key + ".") or not isinstance(value, Mapping):
        return False
    head, _, rest = target[len(key) + 1 :].partition(".")
    return head in value and (not rest or _sets(head, value[head], f"{head}.{rest}"))


def check_overrides(overrides: Mapping[str, Any]) -> None:
    """Raises a ScenarioError naming ``--set`` when an override sets :data:`SWITCHING_KEY`,
    which compare sets itself (the user's value would be dropped without a word)."""
    for key, value in overrides.items():
        if _sets(key, value, SWITCHING_KEY):
            raise ScenarioError(
                "--set",
                key,
                f"compare sets {SWITCHING_KEY} itself (true in one run, false in the other); leave it out",
            )


def _key(m: dict[str, Any]) -> dict[str, Any]:
    return {k: m.get(k) for k in KEY_METRICS}


def run_compare(
    name: str,
    out: Path,
    overrides: dict[str, Any] | None = None,
    plots: bool = True,
    video: Any = None,
) -> dict[str, Any]:
    """Runs the scenario with switching on and off and writes the comparison.

    Args:
        name: bundled scenario name or path to a ``.toml`` file.
        out: output folder.
        overrides: scenario overrides applied to both runs; none may set
            :data:`SWITCHING_KEY`, which this function sets.
        plots: write the overlay plots.
        video: a :class:`mj_transport.render.VideoOptions` for ``side_by_side.mp4``, or None.

    Returns:
        The content of ``comparison.json``.

    Raises:
        ScenarioError: bad scenario or override, or an override of :data:`SWITCHING_KEY`.
    """
    out = Path(out)
    base = dict(overrides or {})
    check_overrides(base)
    scenarios: dict[str, Scenario] = {
        key: load_scenario(name, {**base, SWITCHING_KEY: key == "on"}) for key in ("on", "off")
    }
    runs: dict[str, RunLog] = {}
    result: dict[str, Any] = {"scenario": scenarios["on"].name, "plant": scenarios["on"].plant.kind, "runs": {}}
    for key, scenario in scenarios.items():
        run = simulate(scenario)
        run.save(out / key)
        runs[LABELS[key]] = run.log
        result["runs"][key] = _key(run.metrics)
        log.info("compare %s: switching %s done", scenario.name, key)
    if plots:
        from mj_transport.plots import write_overlay_plots

        result["plots"] = [p.name for p in write_overlay_plots(runs, out)]
    if video is not None:
        from mj_transport.render import render_side_by_side

        result["video"] = render_side_by_side(runs, out / "side_by_side.mp4", video)
    (out / "comparison.json").write_text(json.dumps(result, indent=2))
    return result
