"""Figures of a recorded run, after Figs. 5-11 of the paper (Sec. V).

:func:`write_plots` writes one PNG per paper figure plus a panel of the QPs' activity;
:func:`write_overlay_plots` overlays several runs (e.g. switching on and off) on the same axes.
Both read only the recorded :class:`~mj_transport.loop.RunLog`. Figures are drawn on
:class:`matplotlib.figure.Figure` objects attached to the Agg canvas explicitly, so no pyplot
state (and no GUI backend) is involved and the module is safe to use from any process.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mj_transport.io import OVERLAY_FILES, PLOT_FILES, QUADROTOR_PLOT
from mj_transport.loop import RunLog

__all__ = [
    "OVERLAY_FILES",
    "PLOT_FILES",
    "QUADROTOR_PLOT",
    "plot_quadrotor",
    "subplots",
    "write_overlay_plots",
    "write_plots",
]

log = logging.getLogger(__name__)

DPI = 120


def _time_axis(ax: Any, t: np.ndarray) -> None:
    """The x range of a time axis: the run's times (a one-step run has one time: left to autoscale)."""
    if len(t) and t[-1] > t[0]:
        ax.set_xlim(t[0], t[-1])


DRONE_COLORS = ("tab:blue", "tab:orange")
OBSTACLE_COLORS = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
RUN_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")
SLACK_FLOOR = 1e-12  # slacks below this are drawn at this value on the log axis
LEGEND_OBSTACLES = 10  # past this many obstacles a legend names only the nearest (or the slack-taking) ones
MAX_OBSTACLE_TICKS = 10  # at most this many obstacle labels on the ACBF-activity axis
SUPTITLE_INCHES = 0.3  # kept free above the panels for a figure title [in]


def _obstacle_color(i: int) -> str:
    return OBSTACLE_COLORS[i % len(OBSTACLE_COLORS)]


def subplots(
    nrows: int = 1, ncols: int = 1, figsize: tuple[float, float] = (8.0, 5.0), squeeze: bool = True
) -> tuple[Figure, Any]:
    """``pyplot.subplots`` without pyplot: a Figure on its own Agg canvas (no backend is chosen
    for the process, nothing to close), and its axes."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=squeeze)


def _figure(width: float = 8.0, height: float = 5.0) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path, title_inches: float = 0.0) -> Path:
    """Lays out and writes the figure; ``title_inches`` keeps that much free above the panels for a
    ``suptitle`` (``tight_layout`` alone draws a tall figure's title over its first row)."""
    height = float(fig.get_figheight())
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - title_inches / height) if title_inches else None)
    fig.savefig(path, dpi=DPI)
    return path


def _labelled(least: np.ndarray, limit: int = LEGEND_OBSTACLES) -> set[int]:
    """The obstacles a legend names: all of them up to ``limit``, else the ``limit`` of least
    ``least`` (clearance), so that a field of many spheres keeps the plot readable."""
    if least.size <= limit:
        return set(range(least.size))
    return {int(i) for i in np.argsort(least, kind="stable")[:limit]}


def _step_times(run: RunLog) -> np.ndarray:
    """Start time of each control step, shape (K,) [s]."""
    return np.asarray(run["t"][:-1])


def _label(run: RunLog) -> str:
    s = run.scenario
    sw = "switching on" if s.controller.switching.enabled else "switching off"
    return f"{s.name}, {s.plant.kind} plant, {sw}, dt = {s.control_dt:g} s"


def _goal_distances(run: RunLog) -> tuple[np.ndarray, np.ndarray]:
    x, goal = run["x"], run["goal"]
    return np.linalg.norm(x[:, 0:3] - goal[0], axis=1), np.linalg.norm(x[:, 6:9] - goal[1], axis=1)


def _margin(run: RunLog) -> float:
    """The clearance the safety filter keeps: collision radius plus the ACBF margin [m]."""
    return float(run.collision_radius + run.scenario.controller.acbf.margin)


def _sphere(ax: Any, center: np.ndarray, radius: float, color: str, alpha: float = 0.18) -> None:
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    ax.plot_surface(
        center[0] + radius * np.cos(u) * np.sin(v),
        center[1] + radius * np.sin(u) * np.sin(v),
        center[2] + radius * np.cos(v),
        color=color,
        alpha=alpha,
        linewidth=0,
        shade=True,
    )


def _equal_3d(ax: Any, points: np.ndarray) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.5) * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))


def _obstacles_3d(ax: Any, run: RunLog, labels: bool = True) -> list[np.ndarray]:
    centers, radii = run["obstacle_centers"], run["obstacle_radii"]
    extent = []
    for i, (c, r) in enumerate(zip(centers, radii, strict=True)):
        _sphere(ax, c, float(r), _obstacle_color(i))
        if labels:
            ax.text(c[0], c[1], c[2] + r + 0.15, f"O{i + 1}", color=_obstacle_color(i), fontsize=9)
        extent += [c - r, c + r]
    return extent


def _axes_3d(ax: Any) -> None:
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=22, azim=-60)


def plot_trajectory(run: RunLog, path: Path) -> Path:
    """Figs. 5/6: both drones' paths, the rod every ~1 s, obstacles, start and goal."""
    fig = _figure(8.0, 6.5)
    ax: Any = fig.add_subplot(projection="3d")
    t, x, goal = run["t"], run["x"], run["goal"]
    extent = _obstacles_3d(ax, run)
    for d, off in enumerate((0, 6)):
        p = x[:, off : off + 3]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=DRONE_COLORS[d], lw=1.6, label=f"drone {d + 1}")
        ax.scatter(*p[0], color=DRONE_COLORS[d], marker="o", s=30)
        ax.scatter(*goal[d], color=DRONE_COLORS[d], marker="*", s=120, edgecolor="k", linewidth=0.5)
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    every = max(1, round(1.0 / dt))
    for k in range(0, len(t), every):
        ax.plot(x[k, [0, 6]], x[k, [1, 7]], x[k, [2, 8]], color="k", lw=2.2, alpha=0.9, solid_capstyle="round")
    # proxies for the legend
    ax.plot([], [], color="k", lw=2.2, label="rod, every 1 s")
    ax.scatter([], [], color="0.5", marker="o", s=30, label="start")
    ax.scatter([], [], color="0.5", marker="*", s=120, edgecolor="k", linewidth=0.5, label="goal")
    _equal_3d(ax, np.vstack([x[:, 0:3], x[:, 6:9], goal, *extent]))
    _axes_3d(ax)
    fig_no = "Fig. 6" if run.scenario.controller.switching.enabled else "Fig. 5"
    ax.set_title(f"{fig_no}: transport trajectory past the obstacles\n{_label(run)}", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plot_goal_distance(run: RunLog, path: Path, arrival: float | None) -> Path:
    """Fig. 7: d_1r and d_2r against time, the goal tolerance and the arrival time."""
    fig = _figure()
    ax = fig.add_subplot()
    t = run["t"]
    d1, d2 = _goal_distances(run)
    ax.plot(t, d1, color=DRONE_COLORS[0], label=r"$d_{1r}$ (drone 1)")
    ax.plot(t, d2, color=DRONE_COLORS[1], label=r"$d_{2r}$ (drone 2)", ls="--")
    tol = run.scenario.goal_tolerance
    ax.axhline(tol, color="k", lw=0.8, ls=":", label=f"goal tolerance {tol:g} m")
    if arrival is not None:
        ax.axvline(arrival, color="tab:green", lw=1.0, ls="-.", label=f"arrival {arrival:.2f} s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance to goal [m]")
    _time_axis(ax, t)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"Fig. 7: distances of the drones to their goals\n{_label(run)}", fontsize=10)
    return _save(fig, path)


def plot_clearance(run: RunLog, path: Path) -> Path:
    """Fig. 8: clearance d_o1..d_on of the rod to each obstacle surface, zero and the margin."""
    fig = _figure()
    ax = fig.add_subplot()
    t, c = run["t"], run["clearance"]
    named = _labelled(c.min(axis=0)) if c.size else set()
    for i in range(c.shape[1]):
        k = int(np.argmin(c[:, i]))
        label = f"$d_{{o{i + 1}}}$ (min {c[k, i]:.3f} m)" if i in named else None
        ax.plot(t, c[:, i], color=_obstacle_color(i), lw=1.5 if i in named else 0.7, label=label)
        ax.plot(t[k], c[k, i], "v", color=_obstacle_color(i), ms=5)
    if c.shape[1] > len(named):
        rest = [i for i in range(c.shape[1]) if i not in named]
        ax.plot([], [], color="0.5", lw=0.7, label=f"{len(rest)} more, each min >= {float(c[:, rest].min()):.3f} m")
    ax.axhline(0.0, color="k", lw=1.0, label="contact (0 m)")
    m = _margin(run)
    ax.axhline(m, color="k", lw=0.8, ls="--", label=f"safety bound {m:.3f} m")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rod-to-surface clearance [m]")
    _time_axis(ax, t)
    if c.size:
        top = float(c.max())
        ax.set_ylim(min(float(c.min()), 0.0) - 0.03 * top, top * 1.05)
    ax.grid(alpha=0.3)
    ax.legend(ncol=2, fontsize=8)
    ax.set_title(f"Fig. 8: closest distance of the rod to each obstacle\n{_label(run)}", fontsize=10)
    return _save(fig, path)


def plot_switching(run: RunLog, path: Path) -> Path:
    """Fig. 9: switching signal (a jump at each switch) and the selected model j* against time."""
    fig = _figure()
    ax1, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": (1, 2)})
    ts = _step_times(run)
    sw = run["switched"].astype(float)
    ax1.plot(ts, sw, color="tab:red", drawstyle="steps-post", lw=1.0)
    ax1.set_ylim(-0.1, 1.2)
    ax1.set_yticks([0, 1])
    ax1.set_ylabel("switch [0/1]")
    n_sw = int(sw.sum())
    ax1.set_title(
        f"Fig. 9: switching signal and selected model ({n_sw} switch{'es' if n_sw != 1 else ''})\n{_label(run)}",
        fontsize=10,
    )
    ax1.grid(alpha=0.3)
    ax2.plot(ts, run["j_star"], color="tab:blue", drawstyle="steps-post", label="selected model $j^*$")
    js = run["j_star"]
    idx = np.nonzero(run["switched"])[0]
    for k in idx:
        ax2.axvline(ts[k], color="tab:red", lw=0.6, alpha=0.5)
    if 0 < idx.size <= 4:
        text = "\n".join(f"t = {ts[k]:.2f} s: model {int(js[k - 1]) if k > 0 else 1} -> {int(js[k])}" for k in idx)
        ax2.text(
            0.02,
            0.95,
            text,
            transform=ax2.transAxes,
            va="top",
            fontsize=8,
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.7"},
        )
    ax2.set_ylabel("model index $j^*$ [-]")
    ax2.set_xlabel("time [s]")
    ax2.set_ylim(0, run["theta_initial"].shape[0] + 1)
    _time_axis(ax2, ts)
    ax2.grid(alpha=0.3)
    ax2.legend(loc="lower right")
    return _save(fig, path)


THETA_NAMES = tuple(rf"$\theta_{{{i + 1}}}$" for i in range(6))


def plot_estimates(run: RunLog, path: Path) -> Path:
    """Fig. 10: the six components of the selected estimate, true values dashed, and phi."""
    force = run["theta_hat"].shape[1] > 6  # estimation.disturbance: the force part in a panel of its own
    fig = _figure(8.0, 8.0 if force else 6.0)
    axes = fig.subplots(
        3 if force else 2, 1, sharex=True, gridspec_kw={"height_ratios": (2, 1.5, 1) if force else (2, 1)}
    )
    ax1, ax2 = axes[0], axes[-1]
    ts = _step_times(run)
    th, true = run["theta_hat"][:, 0:6], run["theta_true"]
    if force:
        wind = np.tile(np.asarray(run.scenario.plant.wind, dtype=float), 2)
        for i in range(6):
            label = f"$F_{{{i // 3 + 1},{'xyz'[i % 3]}}}$"
            axes[1].plot(ts, run["theta_hat"][:, 6 + i], color=f"C{i}", lw=1.2, label=label)
            axes[1].axhline(wind[i], color=f"C{i}", lw=0.9, ls="--", alpha=0.8)
        axes[1].set_ylabel("force estimate [N]")
        axes[1].grid(alpha=0.3)
        axes[1].legend(ncol=6, fontsize=8, loc="lower right")
    for i in range(th.shape[1]):
        color = f"C{i}"
        ax1.plot(ts, th[:, i], color=color, lw=1.2, label=THETA_NAMES[i])
        ax1.step(ts, true[:, i], where="post", color=color, lw=0.9, ls="--", alpha=0.8)  # truth of each step
    ax1.plot([], [], color="0.4", ls="--", label="true value")
    ax1.set_ylabel(r"estimate $\hat\theta_{j^*}$ [N s/m]")
    ax1.grid(alpha=0.3)
    ax1.legend(ncol=4, fontsize=8, loc="lower right")
    ax1.set_title(f"Fig. 10: estimate of the selected model and error bound\n{_label(run)}", fontsize=10)
    ax2.plot(ts, run["phi"], color="k", lw=1.0, label=r"error bound $\phi$")
    ax2.set_ylabel(r"$\phi$ [-]")
    ax2.set_xlabel("time [s]")
    _time_axis(ax2, ts)
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper right")
    return _save(fig, path)


def plot_rod(run: RunLog, path: Path) -> Path:
    """Fig. 11: rod length (distance between the drones) and, on MuJoCo, the rod's axial load."""
    loads = run.arrays.get("rod_axial_load")
    fig = _figure(8.0, 6.0 if loads is not None else 5.0)
    axes = fig.subplots(2, 1, sharex=True) if loads is not None else [fig.add_subplot()]
    t = run["t"]
    L = run.scenario.transport.rod_length
    ax = axes[0]
    ax.plot(t, run["rod_length"], color="k", lw=1.2, label="distance between the drones")
    ax.axhline(L, color="tab:green", ls="--", lw=0.9, label=f"rod length L = {L:g} m")
    dev = float(np.abs(run["rod_length"] - L).max())
    ax.set_ylabel("rod length [m]")
    ax.ticklabel_format(axis="y", useOffset=False)
    if dev < 1e-3:  # exact rods (MuJoCo): show a +-1 mm band, not round-off magnified
        ax.set_ylim(L - 1e-3, L + 1e-3)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    ax.set_title(f"Fig. 11: rod length (max deviation {dev:.2e} m)\n{_label(run)}", fontsize=10)
    if loads is not None:
        ts = _step_times(run)
        for d in range(loads.shape[1]):
            axes[1].plot(ts, loads[:, d], color=DRONE_COLORS[d], lw=1.0, label=f"end at drone {d + 1}")
        # The common part is the rod's internal tension; the rest accelerates the rod's own mass.
        axes[1].plot(ts, loads.mean(axis=1), color="k", lw=1.3, label="internal tension (T1 + T2)/2")
        axes[1].axhline(0.0, color="k", lw=0.6)
        axes[1].set_ylabel("rod axial load [N]\n(+ tension)")
        axes[1].grid(alpha=0.3)
        axes[1].legend(loc="upper right")
    axes[-1].set_xlabel("time [s]")
    _time_axis(axes[-1], t)
    return _save(fig, path)


def plot_qp_activity(run: RunLog, path: Path) -> Path:
    """Slacks of both QPs, active ACBF rows per obstacle, ||u - u_ref|| and max |u_i| vs u_max."""
    from controllers.safety_filter import SLACK_TOL

    fig = _figure(8.0, 8.0)
    ax = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": (1.3, 0.9, 1, 1)})
    ts = _step_times(run)
    ax[0].semilogy(ts, np.maximum(run["aclf_slack"], SLACK_FLOOR), color="k", lw=1.0, label="ACLF slack")
    sl = run["acbf_slack"]
    ax[0].semilogy(ts, np.maximum(sl[:, 0], SLACK_FLOOR), color="0.5", lw=1.0, label="rod-row slack")
    n_obs = sl.shape[1] - 1
    # past LEGEND_OBSTACLES rows, name only the (largest) ones that took a slack
    peak = sl[:, 1:].max(axis=0) if sl.shape[0] else np.zeros(n_obs)
    named = _labelled(-peak)
    if n_obs > LEGEND_OBSTACLES:
        named &= {int(i) for i in np.flatnonzero(peak > SLACK_TOL)}
    for i in range(n_obs):
        label = f"ACBF O{i + 1}" if i in named else None
        ax[0].semilogy(ts, np.maximum(sl[:, i + 1], SLACK_FLOOR), color=_obstacle_color(i), lw=0.9, label=label)
    if n_obs > len(named):
        ax[0].plot([], [], color="0.5", lw=0.9, label=f"ACBF, {n_obs - len(named)} more rows")
    ax[0].axhline(SLACK_TOL, color="k", ls=":", lw=0.8, label=f"tolerance {SLACK_TOL:g}")
    ax[0].set_ylabel("QP slack [m/s$^2$]")
    ax[0].legend(ncol=4, fontsize=7, loc="center right")
    ax[0].set_title(f"QP activity: slacks, active barrier rows, filter correction, input\n{_label(run)}", fontsize=10)
    act = run["acbf_active"]
    n = act.shape[1]
    for i in range(n):
        ax[1].fill_between(ts, i + 0.1, i + 0.9, where=act[:, i], step="post", color=_obstacle_color(i), linewidth=0)
    every = max(1, int(np.ceil(n / MAX_OBSTACLE_TICKS)))  # one label per `every` obstacles
    ax[1].set_yticks(np.arange(0, n, every) + 0.5, [f"O{i + 1}" for i in range(0, n, every)])
    ax[1].set_ylim(0, max(n, 1))
    ax[1].set_ylabel("ACBF active")
    du = np.linalg.norm(run["u"] - run["u_ref"], axis=1)
    ax[2].plot(ts, du, color="tab:purple", lw=1.0)
    ax[2].set_ylabel(r"$\|u - u_{ref}\|$ [m/s$^2$]")
    umax = run.scenario.controller.u_max
    ax[3].plot(ts, np.abs(run["u"]).max(axis=1), color="k", lw=1.0, label=r"$\max_i |u_i|$ (filtered)")
    ax[3].plot(ts, np.abs(run["u_ref"]).max(axis=1), color="tab:blue", lw=0.8, alpha=0.6, label=r"$\max_i |u_{ref,i}|$")
    ax[3].axhline(umax, color="tab:red", ls="--", lw=0.9, label=f"$u_{{max}}$ = {umax:g} m/s$^2$")
    ax[3].set_ylabel(r"input [m/s$^2$]")
    ax[3].set_ylim(0, umax * 1.1)
    ax[3].legend(fontsize=7, loc="upper right")
    ax[3].set_xlabel("time [s]")
    _time_axis(ax[3], ts)
    for a in ax:
        a.grid(alpha=0.3)
    return _save(fig, path)


def plot_quadrotor(run: RunLog, path: Path) -> Path:
    """The inner loop of the quadrotor plant: tilt, rotor thrusts with their limit and saturation,
    and acceleration tracking (applied command against what the rotors realised)."""
    a = run.arrays
    ts = _step_times(run)
    fig = _figure(8.0, 9.0)
    ax = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": (1, 1.2, 1, 1)})
    for d in range(2):
        ax[0].plot(ts, np.degrees(a["tilt_max"][:, d]), color=DRONE_COLORS[d], lw=1.0, label=f"drone {d + 1}")
    ax[0].set_ylabel("tilt [deg]\n(max per step)")
    ax[0].legend(fontsize=7, loc="upper right")
    sat_frac = float(np.mean(a["rotor_saturation"].max(axis=1) > 0.0)) if len(ts) else 0.0
    ax[0].set_title(
        f"Quadrotor inner loop: tilt, rotor thrusts, acceleration tracking (saturated {100 * sat_frac:.1f} % of steps)"
        f"\n{_label(run)}",
        fontsize=10,
    )
    thrust = a["rotor_thrust"]
    n_rot = thrust.shape[1] // 2
    styles = ("-", "--", ":", "-.")
    for d in range(2):
        for i in range(n_rot):
            ax[1].plot(ts, thrust[:, d * n_rot + i], color=DRONE_COLORS[d], ls=styles[i % 4], lw=0.7, alpha=0.8)
    opts = run.scenario.plant.options
    t_max = getattr(opts, "max_thrust", None)
    if t_max is not None:
        ax[1].axhline(t_max, color="tab:red", ls="--", lw=0.9, label=f"limit {t_max:g} N")
    sat = a["rotor_saturation"].max(axis=1) > 0.0
    top = float(t_max if t_max is not None else thrust.max())
    ax[1].fill_between(
        ts, 0.0, top, where=sat, step="post", color="tab:red", alpha=0.12, linewidth=0, label="saturated"
    )
    ax[1].set_ylabel("rotor thrust [N]\n(drone 1, drone 2; rotors 1-4)")
    ax[1].legend(fontsize=7, loc="upper right")
    u = a["u_applied"] if "u_applied" in a else a["u"]
    ur = a["u_realised"]
    for d in range(2):
        ax[2].plot(
            ts,
            np.linalg.norm(u[:, 3 * d : 3 * d + 3], axis=1),
            color=DRONE_COLORS[d],
            lw=1.0,
            label=f"|u{d + 1}| commanded",
        )
        ax[2].plot(
            ts,
            np.linalg.norm(ur[:, 3 * d : 3 * d + 3], axis=1),
            color=DRONE_COLORS[d],
            lw=0.8,
            ls="--",
            alpha=0.8,
            label=f"|u{d + 1}| realised",
        )
    ax[2].set_ylabel("acceleration [m/s$^2$]")
    ax[2].legend(fontsize=7, ncol=2, loc="upper right")
    err = u - ur
    for d in range(2):
        ax[3].plot(
            ts, np.linalg.norm(err[:, 3 * d : 3 * d + 3], axis=1), color=DRONE_COLORS[d], lw=1.0, label=f"drone {d + 1}"
        )
    ax[3].set_ylabel("|commanded - realised|\n[m/s$^2$]")
    ax[3].legend(fontsize=7, loc="upper right")
    ax[3].set_xlabel("time [s]")
    if len(ts):
        _time_axis(ax[3], ts)
    for axis in ax:
        axis.grid(alpha=0.3)
    return _save(fig, path)


def write_plots(run: RunLog, metrics: Mapping[str, Any], out_dir: Path) -> list[Path]:
    """Writes the figures of one run as PNGs.

    Args:
        run: the recorded run.
        metrics: its metrics (from :func:`mj_transport.metrics.compute_metrics`); the arrival
            time is read from here.
        out_dir: folder to write into (created if missing).

    Returns:
        The written files, in the order of :data:`PLOT_FILES` (then :data:`QUADROTOR_PLOT` for
        runs on the quadrotor plant); a plot whose series the run lacks (a custom controller
        that logs no switching or estimates) is skipped.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    arrival = metrics.get("arrival_time")
    jobs: list[tuple[str, Callable[[Path], Path]]] = [
        ("trajectory_3d.png", lambda p: plot_trajectory(run, p)),
        ("goal_distance.png", lambda p: plot_goal_distance(run, p, arrival)),
        ("clearance.png", lambda p: plot_clearance(run, p)),
        ("switching.png", lambda p: plot_switching(run, p)),
        ("estimates.png", lambda p: plot_estimates(run, p)),
        ("rod.png", lambda p: plot_rod(run, p)),
        ("qp_activity.png", lambda p: plot_qp_activity(run, p)),
    ]
    if "u_realised" in run.arrays:
        jobs.append((QUADROTOR_PLOT, lambda p: plot_quadrotor(run, p)))
    written = []
    for name, fn in jobs:
        try:
            written.append(fn(out_dir / name))
        except KeyError as exc:  # a series this controller does not log (a custom one): no such plot
            log.info("%s skipped: the run has no %s series", name, exc)
    log.info("wrote %d plots to %s in %.2f s", len(written), out_dir, time.perf_counter() - t0)
    return written


# --- overlays ----------------------------------------------------------------------------------


def _run_styles(runs: Mapping[str, RunLog]) -> list[tuple[str, RunLog, str]]:
    return [(label, run, RUN_COLORS[i % len(RUN_COLORS)]) for i, (label, run) in enumerate(runs.items())]


def _overlay_trajectory(runs: Mapping[str, RunLog], path: Path) -> Path:
    fig = _figure(8.0, 6.5)
    ax: Any = fig.add_subplot(projection="3d")
    styles = _run_styles(runs)
    first = styles[0][1]
    pts = _obstacles_3d(ax, first)
    for label, run, color in styles:
        x = run["x"]
        for d, (off, ls) in enumerate(((0, "-"), (6, "--"))):
            p = x[:, off : off + 3]
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, ls=ls, lw=1.4, label=f"{label}: drone {d + 1}")
        pts += [x[:, 0:3], x[:, 6:9]]
    goal = first["goal"]
    ax.scatter(goal[:, 0], goal[:, 1], goal[:, 2], color="k", marker="*", s=100, label="goals")
    x0 = first["x"][0]
    ax.scatter(x0[[0, 6]], x0[[1, 7]], x0[[2, 8]], color="k", marker="o", s=25, label="start")
    _equal_3d(ax, np.vstack([np.atleast_2d(p) for p in [*pts, goal]]))
    _axes_3d(ax)
    ax.set_title(f"Figs. 5 and 6: trajectories, {' vs '.join(runs)}", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def _overlay_goal_distance(runs: Mapping[str, RunLog], path: Path) -> Path:
    from mj_transport.metrics import arrival_time

    fig = _figure()
    ax = fig.add_subplot()
    for label, run, color in _run_styles(runs):
        t = run["t"]
        d1, d2 = _goal_distances(run)
        ax.plot(t, d1, color=color, lw=1.3, label=f"{label}: $d_{{1r}}$")
        ax.plot(t, d2, color=color, lw=1.0, ls="--", label=f"{label}: $d_{{2r}}$")
        arr = arrival_time(t, run["x"], run["goal"], run.scenario.goal_tolerance)
        if arr is not None:
            ax.axvline(arr, color=color, lw=0.9, ls="-.", label=f"{label}: arrival {arr:.2f} s")
    tol = next(iter(runs.values())).scenario.goal_tolerance
    ax.axhline(tol, color="k", lw=0.8, ls=":", label=f"goal tolerance {tol:g} m")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance to goal [m]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Fig. 7: distances to the goals, {' vs '.join(runs)}", fontsize=10)
    return _save(fig, path)


def _overlay_clearance(runs: Mapping[str, RunLog], path: Path) -> Path:
    first = next(iter(runs.values()))
    n = first["clearance"].shape[1]
    cols = 2 if n > 1 else 1
    rows = max(1, int(np.ceil(n / cols)))
    fig = _figure(8.0, 2.4 * rows + 1.0)
    axes: Any = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False)).ravel()
    for i in range(n):
        ax: Axes = axes[i]
        for label, run, color in _run_styles(runs):
            c = run["clearance"][:, i]
            ax.plot(run["t"], c, color=color, lw=1.1, label=f"{label} (min {c.min():.3f} m)")
        ax.axhline(0.0, color="k", lw=0.9)
        ax.axhline(_margin(first), color="k", lw=0.7, ls="--")
        ax.set_title(f"obstacle O{i + 1}", fontsize=9, color=_obstacle_color(i))
        ax.set_ylabel(f"$d_{{o{i + 1}}}$ [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[max(0, n - cols) : n]:
        ax.set_xlabel("time [s]")
    fig.suptitle(
        f"Fig. 8: rod clearance per obstacle (dashed: safety bound {_margin(first):.3f} m), {' vs '.join(runs)}",
        fontsize=10,
        y=1.0 - 0.08 / fig.get_figheight(),  # a fixed distance from the top, not 2 % of a tall figure
        va="top",
    )
    return _save(fig, path, title_inches=SUPTITLE_INCHES)


def _overlay_estimates(runs: Mapping[str, RunLog], path: Path) -> Path:
    """The estimates and ``phi`` of the runs that log them (a custom controller may log neither:
    it is named in the title); a KeyError when none does."""
    everyone = _run_styles(runs)
    styles = [s for s in everyone if "theta_hat" in s[1] and "phi" in s[1]]
    if not styles:
        raise KeyError("theta_hat")
    fig = _figure(8.0, 7.0)
    axes: Any = fig.subplots(4, 2, sharex=True).ravel()
    for i in range(6):
        ax: Axes = axes[i]
        for label, run, color in styles:
            ax.plot(_step_times(run), run["theta_hat"][:, i], color=color, lw=1.1, label=label)
        ax.step(
            _step_times(everyone[0][1]),
            everyone[0][1]["theta_true"][:, i],
            where="post",
            color="k",
            ls="--",
            lw=0.8,
            label="true",
        )
        ax.set_ylabel(f"{THETA_NAMES[i]} [N s/m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    gs = axes[6].get_gridspec()
    axes[6].remove()
    axes[7].remove()
    axp = fig.add_subplot(gs[3, :], sharex=axes[0])
    for label, run, color in styles:
        axp.plot(_step_times(run), run["phi"], color=color, lw=1.0, label=label)
    axp.set_ylabel(r"$\phi$ [-]")
    axp.set_xlabel("time [s]")
    axp.grid(alpha=0.3)
    axp.legend(fontsize=7)
    title = f"Fig. 10: selected estimate and error bound, {' vs '.join(s[0] for s in styles)}"
    silent = [s[0] for s in everyone if s not in styles]
    if silent:
        title += f" ({', '.join(silent)}: no estimate logged)"
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def write_overlay_plots(runs: Mapping[str, RunLog], out_dir: Path) -> list[Path]:
    """Overlays several runs on the same axes: trajectory, goal distance, clearance, estimates.

    Args:
        runs: label -> run (e.g. ``{"switching on": a, "switching off": b}``); the obstacles
            and goals are drawn from the first.
        out_dir: folder to write into (created if missing).

    Returns:
        The written files, in the order of :data:`OVERLAY_FILES`; the estimates are drawn for
        the runs that log them (a custom controller may not), and skipped when none does.

    Raises:
        ValueError: ``runs`` is empty.
    """
    if not runs:
        raise ValueError("write_overlay_plots: runs is empty; give at least one label -> run")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fns = (_overlay_trajectory, _overlay_goal_distance, _overlay_clearance, _overlay_estimates)
    written = []
    for fn, name in zip(fns, OVERLAY_FILES, strict=True):
        try:
            written.append(fn(runs, out_dir / name))
        except KeyError as exc:  # a series no run logs (custom controllers): no such plot
            log.info("%s skipped: no run has the %s series", name, exc)
    return written
