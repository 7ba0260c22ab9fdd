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

from mj_transport.scenario import PLANTS, Scenario, load_scenario

__all__ = ["KEY_METRICS", "add_compare_parser", "cmd_compare", "run_compare"]

log = logging.getLogger(__name__)

KEY_METRICS = ("arrival_time", "min_clearance", "switch_count", "theta_error", "selected_model", "contacts")
LABELS = {"on": "switching on", "off": "switching off"}


def _positive(name: str) -> Any:
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; expected a number") from None
        if not v > 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; expected a positive number")
        return v

    return parse


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--resolution: got {text!r}; expected WxH, e.g. 640x480") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"--resolution: got {text!r}; width and height must be in 16..4096")
    return w, h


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
    p.add_argument("scenario", help="bundled scenario name or path to a .toml file")
    p.add_argument("--out", type=Path, help="output folder (default renders/<scenario>-compare)")
    p.add_argument("--plant", help=f"override plant.kind ({' | '.join(PLANTS)})")
    p.add_argument("--rod-constraint", help="override controller.rod_constraint (literal | velocity | exact)")
    p.add_argument("--dt", type=_positive("--dt"), help="override control_dt [s]")
    p.add_argument("--duration", type=_positive("--duration"), help="override duration [s]")
    p.add_argument("--no-video", action="store_true", help="skip side_by_side.mp4")
    p.add_argument("--no-plots", action="store_true", help="skip the overlay plots")
    p.add_argument("--resolution", type=_resolution, default=(640, 480), help="size of each panel WxH (640x480)")
    p.add_argument("--fps", type=int, default=30, help="video frame rate (30)")
    p.add_argument("--camera", default="follow", help="camera: follow, overview or any camera of the model")
    p.add_argument("--quality", choices=("fast", "high"), default="fast", help="render look (fast)")
    p.set_defaults(func=cmd_compare)
    return p


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    o: dict[str, Any] = {}
    if args.plant is not None:
        o["plant.kind"] = args.plant
    if args.rod_constraint is not None:
        o["controller.rod_constraint"] = args.rod_constraint
    if args.dt is not None:
        o["control_dt"] = args.dt
    if args.duration is not None:
        o["duration"] = args.duration
    return o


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
    from mj_transport.loop import RunLog, simulate
    from mj_transport.metrics import compute_metrics

    out = Path(out)
    base = dict(overrides or {})
    scenarios: dict[str, Scenario] = {
        key: load_scenario(name, {**base, "controller.switching.enabled": key == "on"}) for key in ("on", "off")
    }
    runs: dict[str, RunLog] = {}
    result: dict[str, Any] = {"scenario": scenarios["on"].name, "plant": scenarios["on"].plant.kind, "runs": {}}
    for key, scenario in scenarios.items():
        run = simulate(scenario)
        m = compute_metrics(run)
        d = out / key
        d.mkdir(parents=True, exist_ok=True)
        run.save(d / "log.npz")
        (d / "metrics.json").write_text(json.dumps(m, indent=2))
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
    video = None
    if not args.no_video:
        from mj_transport.render import VideoOptions

        video = VideoOptions(width=args.resolution[0], height=args.resolution[1], fps=args.fps,
                             camera=args.camera, quality=args.quality)
    name = Path(args.scenario).stem if args.scenario.endswith(".toml") else args.scenario
    out = args.out or Path("renders") / f"{name}-compare"
    result = run_compare(args.scenario, out, _overrides(args), plots=not args.no_plots, video=video)
    for key in ("on", "off"):
        r = result["runs"][key]
        print(f"switching {key:3s}: " + ", ".join(f"{k} {_fmt(r[k])}" for k in KEY_METRICS))
    print(f"wrote {out}/")
    return 0
