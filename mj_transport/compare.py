"""``mj-transport compare``: one scenario with the logic switching on and off (Figs. 5 and 6).

Writes ``DIR/on/`` and ``DIR/off/`` (``metrics.json``, ``log.npz``), the overlay plots of
:func:`mj_transport.plots.write_overlay_plots` in ``DIR``, ``DIR/side_by_side.mp4`` and
``DIR/comparison.json`` with both runs' key metrics.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from mj_transport.cli import add_run_options, execute, overrides, video_options
from mj_transport.loop import RunLog
from mj_transport.scenario import Scenario, load_scenario

__all__ = ["KEY_METRICS", "add_compare_parser", "cmd_compare", "run_compare"]

log = logging.getLogger(__name__)

KEY_METRICS = ("arrival_time", "min_clearance", "switch_count", "theta_error", "selected_model", "contacts")
LABELS = {"on": "switching on", "off": "switching off"}


def add_compare_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``compare`` on the command line's subparsers.

    Args:
        subparsers: the object returned by ``ArgumentParser.add_subparsers``.

    Returns:
        The new subparser.
    """
    p: argparse.ArgumentParser = subparsers.add_parser(
        "compare", help="run a scenario with switching on and off; overlay plots and a side-by-side video"
    )
    add_run_options(p, switching=False)
    p.set_defaults(func=cmd_compare)
    return p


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
        overrides: scenario overrides applied to both runs (``"controller.switching.enabled"``
            is set by this function).
        plots: write the overlay plots.
        video: a :class:`mj_transport.render.VideoOptions` for ``side_by_side.mp4``, or None.

    Returns:
        The content of ``comparison.json``.

    Raises:
        ScenarioError: bad scenario or override.
    """
    out = Path(out)
    base = dict(overrides or {})
    scenarios: dict[str, Scenario] = {
        key: load_scenario(name, {**base, "controller.switching.enabled": key == "on"}) for key in ("on", "off")
    }
    runs: dict[str, RunLog] = {}
    result: dict[str, Any] = {"scenario": scenarios["on"].name, "plant": scenarios["on"].plant.kind, "runs": {}}
    for key, scenario in scenarios.items():
        run, m = execute(scenario, out / key, None)
        runs[LABELS[key]] = run
        result["runs"][key] = _key(m)
        log.info("compare %s: switching %s done", scenario.name, key)
    if plots:
        from mj_transport.plots import write_overlay_plots

        result["plots"] = [p.name for p in write_overlay_plots(runs, out)]
    if video is not None:
        from mj_transport.render import render_side_by_side

        result["video"] = render_side_by_side(runs, out / "side_by_side.mp4", video)
    (out / "comparison.json").write_text(json.dumps(result, indent=2))
    return result


def _fmt(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, list):
        return f"{min(v):.3f}" if v else "-"
    return str(v)


def cmd_compare(args: argparse.Namespace) -> int:
    """``mj-transport compare``: exit 0 once everything is written."""
    video = None if args.no_video else video_options(args)
    name = Path(args.scenario).stem if args.scenario.endswith(".toml") else args.scenario
    out = args.out or Path("renders") / f"{name}-compare"
    result = run_compare(args.scenario, out, overrides(args), plots=not args.no_plots, video=video)
    for key in ("on", "off"):
        r = result["runs"][key]
        print(f"switching {key:3s}: " + ", ".join(f"{k} {_fmt(r[k])}" for k in KEY_METRICS))
    print(f"wrote {out}/")
    return 0
