"""The command line: ``mj-transport run | check | compare | render | bench | list | campaign | falsify``.

A thin shell over :mod:`mj_transport.experiment`: it parses, calls and prints. Nothing but the
entry point (:mod:`mj_transport.__main__`) imports it. Bad input prints one line naming the
field, the value and what is allowed, and exits 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import platform
import re
import sys
import warnings
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TextIO

from mj_transport.errors import MjTransportError, ScenarioError, UnusedScenarioKeyWarning
from mj_transport.io import output_file, output_folder
from mj_transport.plants import registry
from mj_transport.plants.registry import PLUGINS_VARIABLE
from mj_transport.scenario import Scenario, bundled_scenarios, load_scenario

if TYPE_CHECKING:
    from mj_transport.experiment import Run

__all__ = ["main"]

log = logging.getLogger("mj_transport")

EXIT_OK, EXIT_VIOLATION, EXIT_USAGE = 0, 1, 2
EXIT_INTERRUPTED = 130  # Ctrl-C, as the shell reports a SIGINT (and as `campaign` returns)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse hook: usage errors exit 2
        # "argument --fps: --fps: got ..." (argparse's prefix before a message that names the option)
        message = re.sub(r"^argument (\S+): \1: ", r"\1: ", message)
        self.exit(EXIT_USAGE, f"mj-transport: error: {message}\n")


def resolution(text: str) -> tuple[int, int]:
    """Parses ``--resolution WxH``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--resolution: got {text!r}; expected WxH, e.g. 640x480") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"--resolution: got {text!r}; width and height must be in 16..4096")
    if w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"--resolution: got {text!r}; H.264 needs an even width and height")
    return w, h


def _positive(name: str, convert: Callable[[str], Any], unparsable: str, non_positive: str) -> Callable[[str], Any]:
    """A parser of option ``name``: ``convert(text)``, finite and above 0, else the expectation named."""

    def parse(text: str) -> Any:
        try:
            v = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; expected {unparsable}") from None
        if not math.isfinite(v) or v <= 0:
            raise argparse.ArgumentTypeError(f"{name}: got {text!r}; expected {non_positive}")
        return v

    return parse


def positive_int(name: str) -> Callable[[str], int]:
    """A parser of option ``name`` that accepts integers of at least 1."""
    return _positive(name, int, "a positive integer", "a positive integer")


def check_camera(scenario: Scenario, camera: str) -> None:
    """Raises a ScenarioError for ``--camera`` unless the scenario's scene has it (or it is ``free``),
    before anything is simulated or rendered."""
    if camera == "free":
        return
    from mj_transport.mjcf_model import camera_names

    names = camera_names(scenario)
    if camera not in names:
        raise ScenarioError("--camera", camera, f"expected one of {', '.join(names)} or free")


MUJOCO_GL_OFF = ("disable", "disabled", "off", "false", "0")
"""The values of ``MUJOCO_GL`` with which MuJoCo loads no OpenGL at all (no video, no stills)."""


def mujoco_gl_values(system: str | None = None) -> tuple[str, ...]:
    """The values of ``MUJOCO_GL`` that ``import mujoco`` accepts on ``system`` (this one by
    default), as ``mujoco/rendering/classic/gl_context.py`` lists them (after ``.strip().lower()``)."""
    system = platform.system() if system is None else system
    native = {"Linux": ("egl", "osmesa", "glx"), "Windows": ("wgl",), "Darwin": ("cgl",)}.get(system, ())
    return (*native, "glfw", "enable", "enabled", "on", "true", "1", "", *MUJOCO_GL_OFF)


def check_mujoco_gl(environ: Mapping[str, str] | None = None) -> None:
    """Raises a ScenarioError naming ``MUJOCO_GL`` when MuJoCo would refuse its value: its import
    raises a RuntimeError (a traceback, or every campaign run an error) wherever it comes."""
    value = (os.environ if environ is None else environ).get("MUJOCO_GL")
    accepted = mujoco_gl_values()
    if value is None or value.strip().lower() in accepted:
        return
    backends = accepted[: accepted.index("glfw") + 1]
    raise ScenarioError(
        "MUJOCO_GL",
        value,
        f"the environment variable must be one of MuJoCo's OpenGL backends on {platform.system()} "
        f"({', '.join(backends)}) or disable/off for none; unset, it is egl",
    )


def positive_float(name: str) -> Callable[[str], float]:
    """A parser of option ``name`` that accepts finite positive numbers."""
    return _positive(name, float, "a number", "a positive number")


def setting(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--set``: a dotted scenario key and a TOML value (a bare word is a string)."""
    import tomllib

    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or not value.strip():
        raise argparse.ArgumentTypeError(
            f"got {text!r}; expected KEY=VALUE with a dotted scenario key (controller.u_max=5)"
        )
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()


def add_set_option(p: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE``, repeatable: any scenario key, as in a scenario file."""
    p.add_argument(
        "--set",
        dest="settings",
        type=setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any dotted scenario key with a TOML value, e.g. controller.u_max=5 or "
        "plant.wind=[0.5,0,0] (repeatable; applied after the options above)",
    )


RUN_CONTROLLER_HELP = (
    "a controller factory (config, x0, dt) to run instead of the paper's stack (as for campaign); "
    "the run's scenario.toml names it"
)
COMPARE_CONTROLLER_HELP = (
    "a controller factory (config, x0, dt) to compare with the paper's stack on the same scenario: the arms "
    "are then paper/ (the paper's stack, switching as the scenario sets it; --set may set it) and custom/ "
    "(this controller) instead of switching on/ and off/, which are internals of the paper's stack"
)


def add_run_options(
    p: argparse.ArgumentParser,
    video: bool = True,
    switching: bool = True,
    out: str = "renders/<scenario>",
    controller: str | None = None,
    scenario: str = "bundled scenario name or path to a .toml file",
) -> None:
    """The options shared by ``run``, ``check`` and ``compare`` (``out``: the default output folder;
    ``controller``: the help of ``--controller``, None for no such option; ``scenario``: the
    positional argument's help)."""
    p.add_argument("scenario", help=scenario)
    if controller is not None:
        p.add_argument("--controller", metavar="MODULE:ATTR", help=controller)
    p.add_argument("--plant", help=f"override plant.kind ({' | '.join(registry.names())})")
    if switching:
        p.add_argument("--no-switching", action="store_true", help="keep model 1 (switching.enabled = false)")
    p.add_argument("--rod-constraint", help="override controller.rod_constraint (literal | velocity | exact)")
    p.add_argument("--dt", type=positive_float("--dt"), help="override control_dt [s]")
    p.add_argument("--duration", type=positive_float("--duration"), help="override duration [s]")
    p.add_argument("--out", type=Path, help=f"output folder (default {out})")
    add_set_option(p)
    if video:
        add_video_options(p)


def add_video_options(p: argparse.ArgumentParser) -> None:
    """The video and plot options of ``run``, ``compare`` and ``render``."""
    p.add_argument("--no-video", action="store_true", help="skip the video")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--resolution", type=resolution, default=(640, 480), help="video size WxH (640x480)")
    p.add_argument("--fps", type=positive_int("--fps"), default=30, help="video frame rate (30)")
    p.add_argument("--camera", default="follow", help="camera: follow, overview or any camera of the model")
    p.add_argument("--quality", choices=("fast", "high"), default="fast", help="render look (fast)")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """Scenario overrides (dotted keys) from the shared run options."""
    o: dict[str, Any] = {}
    if args.plant is not None:
        o["plant.kind"] = args.plant
    if getattr(args, "no_switching", False):
        o["controller.switching.enabled"] = False
    if args.rod_constraint is not None:
        o["controller.rod_constraint"] = args.rod_constraint
    if args.dt is not None:
        o["control_dt"] = args.dt
    if args.duration is not None:
        o["duration"] = args.duration
    o.update(getattr(args, "settings", []))
    return o


def _scenario(args: argparse.Namespace, extra: dict[str, Any] | None = None) -> Scenario:
    o = overrides(args)
    o.update(extra or {})
    scenario = load_scenario(args.scenario, o)
    import_plant(scenario.plant.kind)
    return scenario


def import_plant(kind: str) -> None:
    """Imports the module of plant kind ``kind`` ahead of its first use, its MuJoCo without OpenGL.

    Nothing in this process draws: videos and stills come from spawned render workers, which
    import MuJoCo with the backend :mod:`mj_transport.render.backend` chooses from ``MUJOCO_GL`` as
    the user set it. MuJoCo loads its backend on its first import (EGL: 30-60 ms of a run's
    start-up), so that import sees ``MUJOCO_GL=disable`` while it lasts, and the variable is then
    as it was. A MuJoCo imported earlier (by a plugin module) keeps what it loaded.
    """
    if "mujoco" in sys.modules or kind not in registry.names():
        return
    from mj_transport.processes import environment

    with environment({"MUJOCO_GL": MUJOCO_GL_OFF[0]}):
        registry.attribute(registry.get(kind), "factory")


def _progress(label: str):  # type: ignore[no-untyped-def]
    if not sys.stderr.isatty():
        return None  # no bar to draw: tqdm is not even imported
    from tqdm import tqdm

    bar = tqdm(total=100, desc=label, unit="%", leave=False)

    def update(step: int, total: int) -> None:
        bar.n = int(100 * step / total)
        bar.refresh()
        if step == total:
            bar.close()

    return update


def video_options(args: argparse.Namespace) -> Any:
    """The :class:`~mj_transport.render.VideoOptions` of the video options."""
    from mj_transport.render import VideoOptions

    return VideoOptions(
        width=args.resolution[0], height=args.resolution[1], fps=args.fps, camera=args.camera, quality=args.quality
    )


def execute(scenario: Scenario, out: Path, args: argparse.Namespace | None, controller: str | None = None) -> Run:
    """Runs and saves the run (metrics.json, log.npz, scenario.toml), then plots and video if asked
    (``controller``: the ``MODULE:ATTR`` of a factory to run instead of the paper's stack, which
    heads the scenario.toml written).

    Raises:
        ScenarioError: a bad ``--camera`` or ``--controller``, before the folder is made.
    """
    from mj_transport.experiment import clear_run, controller_factory, record_failure, simulate, write_products
    from mj_transport.loop import check_memory

    factory = controller_factory(controller)
    if args is not None and not getattr(args, "no_video", True):
        check_camera(scenario, args.camera)
    check_memory(scenario)  # a recording that cannot fit: refused before the folder is made
    made = not out.exists()
    output_folder(out)  # made here, after the options are checked
    try:
        progress = _progress(f"{scenario.name} [{scenario.plant.kind}]")
        run = simulate(scenario, progress=progress, controller=factory, memory_checked=True)  # checked above
    except MjTransportError as exc:  # diverged: the folder must not show an earlier run as this one
        record_failure(scenario, out, str(exc), controller)
        raise
    except KeyboardInterrupt:  # an earlier run's files must not pass for this one's; no empty folder of ours
        clear_run(out)
        if made:
            with contextlib.suppress(OSError):  # something else wrote there meanwhile: keep it
                out.rmdir()
        raise
    run.save(out, controller=controller)
    if args is not None:
        video = None if getattr(args, "no_video", True) else video_options(args)
        done = write_products(run, out, plots=not getattr(args, "no_plots", True), video=video)
        if "video" in done:
            run.metrics["video"] = done["video"]
            run.write_metrics(out)
    return run


def _physics_summary(m: dict[str, Any]) -> str:
    """Arrival, least clearance, contacts and the rod's length range of the metrics ``m``."""
    arr = m["arrival_time"]
    between = [] if "geometric_clearance" in m else m.get("min_swept_clearance", [])  # the point mass's sweep
    least = min([*m["min_clearance"], *between], default=None)
    # MuJoCo's geometric clearance (the geoms' own surfaces: what a campaign's min_clearance is)
    geometric = min(m.get("geometric_clearance") or [], default=None)
    geo = "" if least is None or geometric is None else f" (geometric {geometric:.3f} m)"
    return (
        f"arrival {'none' if arr is None else f'{arr:.2f} s'}, "
        f"min clearance {'none (no obstacles)' if least is None else f'{least:.3f} m'}{geo}, "
        f"contacts {m['contacts']}"
        + (f" (and the floor in {m['other_contact_steps']} physics steps)" if m.get("other_contact_steps") else "")
        + f", rod length [{m['rod_length_min']:.4f}, {m['rod_length_max']:.4f}] m"
    )


def _summary(m: dict[str, Any]) -> str:
    sw = {True: "on", False: "off", None: "-"}[m.get("switching")]
    # without the safety filter there is no rod row (nor ACBF rows): rod_constraint is not used
    filt = f"rod {m['rod_constraint']}" if m.get("safety_filter", True) else "no safety filter (no ACBF, no rod row)"
    # switching and the rod variant are settings of the paper's stack; a custom controller is named
    stack = m.get("controller", "paper")
    tags = f"switching {sw}, {filt}" if stack == "paper" else f"controller {stack}"
    line = f"{m['scenario']} [{m['plant']}, {tags}]: {_physics_summary(m)}, "
    if "switch_count" in m:
        line += f"switches {m['switch_count']}, model {m.get('selected_model')}, "
    theta = m["theta_error"]
    if theta is not None and math.isfinite(theta):  # a custom controller may log no estimate
        line += f"theta error {_fmt(theta)}, "
    line += f"controller {m['controller_step_us_median']:.0f} us/step"
    if "u_max_requested" in m:
        line += f"\nu_max lowered from {m['u_max_requested']:g} to {m['u_max']:g} m/s^2: {m['u_max_reason']}"
    return line


def cmd_run(args: argparse.Namespace) -> int:
    """``mj-transport run``."""
    scenario = _scenario(args)
    out = args.out or Path("renders") / scenario.name
    run = execute(scenario, out, args, args.controller)
    print(_summary(run.metrics))
    print(f"wrote {out}/")
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    """``mj-transport check``: exit 0 when nothing touched an obstacle, 1 otherwise; given a saved
    run's folder, its replay (:func:`_audit`)."""
    from mj_transport.experiment import violations

    if _is_run_folder(args.scenario):
        return _audit(args)
    scenario = _scenario(args)
    out = args.out or Path("renders") / f"{scenario.name}-check"
    run = execute(scenario, out, None, args.controller)
    bad = violations(run.metrics, scenario)
    print(_summary(run.metrics))
    if bad:
        _print_violations(bad)
        return EXIT_VIOLATION
    print("OK: no contact, every clearance positive")
    _print_notes(run.metrics, scenario.transport.rod_length)
    return EXIT_OK


def _print_violations(lines: Sequence[str]) -> None:
    """``check``'s verdict on a run or a replay that violated: what, where, when."""
    print("VIOLATED:")
    for line in lines:
        print(f"  {line}")


def _print_notes(m: dict[str, Any], rod_length: float) -> None:
    """The notes of a passing ``check`` (a run or a replay, metrics ``m``): a least barrier value
    below zero (inside a safety margin, untouched) and a rod length more than ROD_STRETCH_NOTE off."""
    h = m.get("min_h")
    if h is not None and h < 0.0:  # inside the inflated obstacle, not touching: a campaign's 'clearance'
        print(
            f"note: min h = {h:.4f} < 0: the transport entered an obstacle's safety margin without touching "
            "it (campaigns and falsify count this as the outcome 'clearance')"
        )
    stretch = m["rod_length_max_rel_error"]
    if stretch > ROD_STRETCH_NOTE:  # the point mass: no rod in the physics, only the controller's row
        print(
            f"note: the rod's length ranged over [{m['rod_length_min']:.3f}, {m['rod_length_max']:.3f}] m, "
            f"{100 * stretch:.0f} % off {rod_length:g} m: this plant holds the drones together "
            "only through the controller's rod row, and check counts contacts and clearances, not the rod"
        )


def _is_run_folder(argument: str) -> bool:
    """Whether ``check``'s argument names a saved run's folder rather than a scenario: a folder,
    unless it is written as a bundled scenario's bare name (``check paper`` runs the bundled
    ``paper`` even where a folder ``paper/`` exists; ``check ./paper`` replays the folder)."""
    path = Path(argument)
    return path.is_dir() and (argument != path.name or argument not in bundled_scenarios())


def _audit(args: argparse.Namespace) -> int:
    """``mj-transport check RUN_DIR``: the saved run's logged inputs replayed through a fresh plant
    (:func:`mj_transport.referee.audit`); exit 0 when the replay reproduces the recording and
    nothing touched, 1 otherwise."""
    from mj_transport.referee import audit

    given = [f"--{name.replace('_', '-')}" for name in ("controller", "out") if getattr(args, name, None) is not None]
    if overrides(args):
        given.append("--plant/--set/--dt/--duration/--rod-constraint/--no-switching")
    if given:
        what = ", ".join(given)
        raise ScenarioError(
            "RUN_DIR",
            args.scenario,
            f"a saved run is replayed as it was recorded, without {what}; give a scenario to run it anew",
        )
    run = _load_run(Path(args.scenario))
    import_plant(run.scenario.plant.kind)
    result = audit(run)
    steps, kind = run.scenario.steps, run.scenario.plant.kind
    print(f"{run.scenario.name} [{kind}], replayed: {_physics_summary(result.replay.metrics)}")
    print(
        f"replayed the {steps} logged inputs through a fresh {kind} plant (no controller): "
        + (
            f"the {len(result.compared)} series compared are equal to the log's"
            if result.reproduced
            else f"{len(result.differences)} of the {len(result.compared)} series compared differ from the log's"
        )
    )
    dt = run.scenario.control_dt
    for d in result.differences:
        if d.shapes is not None:
            print(f"  {d.name}: shape {d.shapes[0]} in the log, {d.shapes[1]} in the replay")
            continue
        where = "" if d.first_row is None else f" from row {d.first_row} (t = {d.first_row * dt:.2f} s)"
        print(f"  {d.name}: differs by up to {d.max_abs:.3g}{where}")
    if result.saved_violations != result.violations:
        print(
            f"the saved metrics.json's verdict differs: {len(result.saved_violations)} violation(s) there, "
            f"{len(result.violations)} in the replay"
        )
    if result.violations:
        _print_violations(result.violations)
    if not result.reproduced:
        print("NOT REPRODUCED: the recording does not come from this plant with these inputs (another version of")
        print("  the plant or of MuJoCo, another machine, or an edited log or scenario.toml)")
    if result.violations or not result.reproduced:
        return EXIT_VIOLATION
    print("OK: the recording is the plant's own; no contact, every clearance positive")
    _print_notes(result.replay.metrics, run.scenario.transport.rod_length)
    return EXIT_OK


ROD_STRETCH_NOTE = 0.05
"""[-] the rod length's largest relative error beyond which ``check`` adds a note (the point mass's
``exact`` rod row keeps it below 1 % on ``paper``; MuJoCo's rod is rigid)."""


RENDERED_SERIES = ("t", "x", "goal")  # what every video and the trajectory plots read from a log
VIDEO_SERIES = ("clearance",)  # what a video reads beyond RENDERED_SERIES (the HUD and the obstacles' colours)


def _unregistered_kind(run_dir: Path) -> str | None:
    """The ``plant.kind`` of the run's ``scenario.toml`` when no such kind is registered, else None."""
    from mj_transport.experiment import SCENARIO_FILE
    from mj_transport.scenario import read_toml

    try:
        plant = read_toml(run_dir / SCENARIO_FILE).get("plant")
    except ScenarioError:
        return None
    kind = plant.get("kind") if isinstance(plant, dict) else None
    return kind if isinstance(kind, str) and kind not in registry.names() else None


def _load_run(run_dir: Path, command: str = "check") -> Run:
    """The saved run in ``run_dir`` for ``render`` or ``check``.

    Raises:
        ScenarioError: naming RUN_DIR, with what to do, when it holds no readable run.
    """
    from mj_transport.experiment import Run

    try:
        return Run.load(run_dir)
    except FileNotFoundError as exc:
        from mj_transport.io import COMPARISON_FILE

        arms = sorted(d.name for d in Path(run_dir).iterdir() if (d / "metrics.json").is_file())
        if (Path(run_dir) / COMPARISON_FILE).is_file() and arms:  # compare's folder: its arms are the runs
            where = " or ".join(str(Path(run_dir) / arm) for arm in arms)
            raise ScenarioError(
                "RUN_DIR", str(run_dir), f"a comparison's folder, not a run: give one of its arms, {where}"
            ) from None
        raise ScenarioError("RUN_DIR", str(run_dir), f"{exc}; give a folder written by run") from None
    except ScenarioError as exc:
        kind = _unregistered_kind(Path(run_dir))
        if kind is None:
            raise ScenarioError(
                "RUN_DIR", str(run_dir), f"its scenario.toml is refused ({exc}); run it again"
            ) from None
        raise ScenarioError(
            "RUN_DIR",
            str(run_dir),
            f"its plant kind {kind!r} is not registered here (registered: {', '.join(registry.names())}); "
            f"name the module that registers it in {PLUGINS_VARIABLE} "
            f"({PLUGINS_VARIABLE}=my_module mj-transport {command} ...), its folder on PYTHONPATH",
        ) from None
    except (ValueError, OSError, zipfile.BadZipFile) as exc:  # a torn or foreign metrics.json or log.npz
        raise ScenarioError(
            "RUN_DIR", str(run_dir), f"its files cannot be read ({type(exc).__name__}: {exc}); run it again"
        ) from None


def cmd_render(args: argparse.Namespace) -> int:
    """``mj-transport render RUN_DIR``: the video and plots of a saved run, without simulating."""
    from mj_transport.experiment import write_products

    run = _load_run(args.run_dir, "render")
    needed = RENDERED_SERIES if args.no_video else RENDERED_SERIES + VIDEO_SERIES
    missing = [name for name in needed if name not in run.log.arrays]
    if missing:
        raise ScenarioError(
            "RUN_DIR", str(args.run_dir), f"its log.npz lacks the series {', '.join(missing)}; run it again"
        )
    shape: tuple[int, ...] = getattr(run.log.arrays.get("clearance"), "shape", ())  # (states, obstacles)
    n_obstacles = len(run.scenario.obstacles)
    if not args.no_video and len(shape) == 2 and shape[1] != n_obstacles:  # the HUD reads one column each
        raise ScenarioError(
            "RUN_DIR",
            str(args.run_dir),
            f"its log.npz has the clearance of {shape[1]} obstacles, its scenario.toml {n_obstacles}; run it again",
        )
    import_plant(run.scenario.plant.kind)
    if not args.no_video:
        check_camera(run.scenario, args.camera)
    out = output_folder(args.out or args.run_dir)
    video = None if args.no_video else video_options(args)
    done = write_products(run, out, plots=not args.no_plots, video=video)
    for name in done.get("plots", []):
        print(f"wrote {Path(out) / name}")
    if "video" in done:
        print(f"wrote {Path(out) / 'video.mp4'}")
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    """``mj-transport compare``: exit 0 once everything is written (switching on and off, or with
    ``--controller`` the paper's stack and that controller; see :mod:`mj_transport.compare`)."""
    from mj_transport.compare import KEY_METRICS, check_overrides, run_compare
    from mj_transport.experiment import controller_factory

    video = None if args.no_video else video_options(args)
    check_overrides(overrides(args), args.controller)  # before the output folder is made
    controller_factory(args.controller)  # likewise: a bad path is one line, nothing written
    scenario = _scenario(args)  # the file and every override checked before a folder is made
    if video is not None:
        check_camera(scenario, args.camera)
    out = output_folder(args.out or Path("renders") / f"{scenario.name}-compare")  # run's renders/<name>/
    result = run_compare(scenario, out, plots=not args.no_plots, video=video, controller=args.controller)
    labels: dict[str, str] = result["labels"]
    width = max(len(label) for label in labels.values())
    for key, label in labels.items():
        r = result["runs"][key]
        shown = [k for k in KEY_METRICS if k in r and not (isinstance(r[k], float) and math.isnan(r[k]))]
        print(f"{label:{width}s}: " + ", ".join(f"{k} {_fmt(r[k])}" for k in shown))  # no NaN: not logged
    print(f"wrote {out}/")
    return EXIT_OK


def _fmt(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, list):
        return f"{min(v):.3f}" if v else "-"
    return str(v)


def cmd_list(args: argparse.Namespace) -> int:
    """``mj-transport list``."""
    for name in bundled_scenarios():
        s = load_scenario(name)
        print(f"{name:16s} {s.plant.kind:9s} {s.duration:5.1f} s  {len(s.obstacles)} obstacles  {s.description}")
    from mj_transport.campaign.cli import list_campaigns

    for line in list_campaigns():
        print(line)
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    """``mj-transport bench``: median, mean and p99 of each part of a control step (see mj_transport.bench)."""
    from mj_transport.bench import bench, sweep, sweep_scenarios

    if args.json is not None:
        output_file(args.json, "--json")  # before the benchmark: a bad path must not cost its figures
    if args.sweep:
        # the scenario's own plant.kind unless --plant gives one (as without --sweep)
        scenarios = sweep_scenarios(args.scenario, args.plant, overrides=dict(args.settings))
        import_plant(scenarios[0][1].plant.kind)
        rows = sweep(scenarios, args.repeat)
        cols = ("controller", "bank", "rows", "aclf_qp", "acbf_qp", "advance", "plant", "log", "loop")
        print(f"{'':12s}" + "".join(f"{c:>12s}" for c in cols) + f"{'ctl p99':>10s}")
        for r in rows:
            cells = "".join(f"{r.get(f'{c}_us_median', float('nan')):12.1f}" for c in cols)
            print(f"{r['label']:12s}{cells}{r['controller_us_p99']:10.1f}")
        print("medians [us] per control step" + _setup_note(rows))
        result: Any = rows
    else:
        overrides: dict[str, Any] = {}
        if args.plant is not None:
            overrides["plant.kind"] = args.plant
        overrides.update(args.settings)
        scenario = load_scenario(args.scenario, overrides)
        import_plant(scenario.plant.kind)
        result = bench(scenario, args.repeat)
        for k, v in result.items():
            digits = ".3g" if k.startswith("wall_time") else ".1f"  # wall times are short: keep them
            print(f"{k:28s} {v:{digits}}" if isinstance(v, float) else f"{k:28s} {v}")
        print("per-step figures [us]" + _setup_note([result]))
    if args.json is not None:
        try:
            args.json.write_text(json.dumps(result, indent=2))
        except OSError as exc:  # changed since the check (the figures are printed above)
            raise ScenarioError("--json", str(args.json), f"it cannot be written ({exc.strerror or exc})") from exc
    return EXIT_OK


def _setup_note(rows: Sequence[Mapping[str, Any]]) -> str:
    """What bench's output says of OSQP's one-time set-up, which its per-step figures leave out."""
    if not any("osqp_setups" in r for r in rows):
        return ""
    n = sum(int(r.get("osqp_setups", 0)) for r in rows)
    total = sum(float(r.get("osqp_setup_us_total", 0.0)) for r in rows)
    if n == 0:
        return "; OSQP was not set up (no step needed it)"
    return f"; OSQP's one-time set-up ({n} in all, {total / 1e3:.1f} ms) left out of them (not of the wall time)"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser."""
    p = _Parser(prog="mj-transport", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a scenario; write metrics.json, log.npz, plots and video")
    add_run_options(r, controller=RUN_CONTROLLER_HELP)
    r.set_defaults(func=cmd_run)
    c = sub.add_parser(
        "check",
        help="run a scenario, or replay a saved run's inputs without its controller; exit 1 on any contact or "
        "non-positive clearance (or a replay that does not reproduce the recording)",
    )
    add_run_options(
        c,
        video=False,
        out="renders/<scenario>-check",
        controller=RUN_CONTROLLER_HELP,
        scenario="bundled scenario name, path to a .toml file, or a folder written by run (its logged inputs "
        "replayed through a fresh plant: nothing is written; ./NAME for a folder named as a bundled scenario)",
    )
    c.set_defaults(func=cmd_check)
    ls = sub.add_parser("list", help="the bundled scenarios")
    ls.set_defaults(func=cmd_list)
    b = sub.add_parser("bench", help="time the controller step and the loop step (medians, means, p99)")
    b.add_argument("scenario", nargs="?", default="paper")
    b.add_argument("--plant", help=f"plant ({' | '.join(registry.names())})")
    b.add_argument("--repeat", type=positive_int("--repeat"), default=1, help="number of runs (1)")
    b.add_argument("--json", type=Path, help="write the figures to this JSON file")
    b.add_argument("--sweep", action="store_true", help="1, 4, 20, 60, 100 spheres and 11, 101, 1001 models (a table)")
    add_set_option(b)
    b.set_defaults(func=cmd_bench)
    cmp = sub.add_parser(
        "compare",
        help="run a scenario with switching on and off (with --controller: the paper's stack and that "
        "controller); overlay plots and a side-by-side video",
    )
    add_run_options(cmp, switching=False, out="renders/<scenario>-compare", controller=COMPARE_CONTROLLER_HELP)
    cmp.set_defaults(func=cmd_compare)
    rd = sub.add_parser("render", help="re-render the video and plots of a saved run (no simulation)")
    rd.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="a folder written by run (metrics.json, log.npz, scenario.toml)"
    )
    rd.add_argument("--out", type=Path, help="output folder (default RUN_DIR)")
    add_video_options(rd)
    rd.set_defaults(func=cmd_render)
    from mj_transport.campaign.cli import add_campaign_parser
    from mj_transport.falsify.cli import add_falsify_parser

    add_campaign_parser(sub)
    add_falsify_parser(sub)
    return p


def import_plugins(environ: Mapping[str, str] | None = None) -> None:
    """Imports the modules named in ``MJ_TRANSPORT_PLUGINS`` (comma separated), in order: a module
    that registers a plant kind (:func:`mj_transport.plants.register`) makes it usable by every
    command; a campaign hands the kinds so registered to its workers.

    Raises:
        ScenarioError: naming the variable and the first module that cannot be imported.
    """
    import importlib

    value = (os.environ if environ is None else environ).get(PLUGINS_VARIABLE, "")
    for name in (part.strip() for part in value.split(",")):
        if not name:
            continue
        try:
            importlib.import_module(name)
        except Exception as exc:  # whatever the module raised: one line, not its traceback
            raise ScenarioError(
                PLUGINS_VARIABLE,
                value,
                f"module {name!r} cannot be imported ({type(exc).__name__}: {exc}); put its folder on PYTHONPATH",
            ) from None


def _warning_display(shown: Callable[..., None]) -> Callable[..., None]:
    """A ``warnings.showwarning`` for one command: an
    :class:`~mj_transport.errors.UnusedScenarioKeyWarning` is one ``WARNING`` line of the command's
    log (not the library's file and line), each message once in the command however often the
    scenario is parsed (a campaign parses it for every run); other warnings go to ``shown``."""
    seen: set[str] = set()

    def show(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        if not issubclass(category, UnusedScenarioKeyWarning):
            shown(message, category, filename, lineno, file, line)
        elif str(message) not in seen:
            seen.add(str(message))
            log.warning("%s", message)

    return show


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mj-transport``."""
    try:
        import_plugins()  # before the parser, which lists the plant kinds
    except ScenarioError as exc:
        print(f"mj-transport: {exc}", file=sys.stderr)
        return EXIT_USAGE
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    try:
        check_mujoco_gl()  # before anything imports MuJoCo, here or in a worker
        with warnings.catch_warnings():  # this command's own filters and display, undone after it
            warnings.simplefilter("always", UnusedScenarioKeyWarning)  # each to the display, which shows it once
            warnings.showwarning = _warning_display(warnings.showwarning)
            return int(args.func(args))
    except BrokenPipeError:  # the reader went away (`mj-transport list | head`): not an error
        sys.stderr.close()
        return EXIT_OK
    except KeyboardInterrupt:  # Ctrl-C: one line, no traceback (`campaign` handles its own, to resume)
        print("mj-transport: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ScenarioError as exc:
        print(f"mj-transport: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except MjTransportError as exc:
        print(f"mj-transport: {exc}", file=sys.stderr)
        return EXIT_VIOLATION
    except MemoryError:
        print(
            "mj-transport: out of memory: a run keeps every step (shorten duration), its bank "
            "controller.estimation.models models (fewer), and the escape planner's grid up to 2 GB "
            "(coarsen controller.deadlock.escape_cell)",
            file=sys.stderr,
        )
        return EXIT_VIOLATION


if __name__ == "__main__":
    sys.exit(main())
