"""Metrics of a recorded run, as written to ``metrics.json``."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.identification import filter_euler_factors
from controllers.model import VEL_INDEX, TransportModel
from controllers.safety_filter import SLACK_TOL
from mj_transport.loop import RunLog
from mj_transport.scenario import segment_clearances

if TYPE_CHECKING:
    from mj_transport.experiment import Run

__all__ = [
    "SWEEP_RESOLUTION",
    "arrival_time",
    "compute_metrics",
    "deadlock_episodes",
    "quantile",
    "swept_clearances",
    "true_barrier_h",
]

SWEEP_RESOLUTION = 1e-3  # [m] a step's sweep minimum is resolved to within half this
SWEEP_CHUNK = 2048  # steps resolved together
SWEEP_MAX_INTERVALS = 1_000_000  # live intervals at most (memory); beyond, a coarser value, logged

_log = logging.getLogger(__name__)


def arrival_time(t: np.ndarray, x: np.ndarray, goal: np.ndarray, tol: float) -> float | None:
    """The time after which both drones stay within ``tol`` of their goals, or None [s]."""
    err = np.maximum(np.linalg.norm(x[:, 0:3] - goal[0], axis=1), np.linalg.norm(x[:, 6:9] - goal[1], axis=1))
    outside = np.nonzero(err > tol)[0]
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    return None if last == len(t) - 1 else float(t[last + 1])


def deadlock_episodes(
    t: np.ndarray,
    x: np.ndarray,
    goal: np.ndarray,
    near: np.ndarray,
    speed_tol: float,
    goal_tol: float,
    window: float,
) -> list[tuple[float, float]]:
    """The deadlocks of a recorded run, as ``(start, end)`` times [s].

    A state is stalled when both drone speeds are below ``speed_tol``, the larger goal error is
    above ``goal_tol`` and a barrier is near (``near``, per step: some h below the detector's
    h_tol or an ACBF row active): the detector's test, on the true states (the detector reads the
    measured state and the rows' activity of the step before, and pauses while it perturbs, so
    the first step of a perturbation, still at rest, counts here and not there). Stalled stretches
    separated by less than ``window`` (a perturbation that the transport returns from) are one
    episode, and an episode is a deadlock when it holds at least ``window`` of stalled time.

    Args:
        t: times, shape (K + 1,) [s].
        x: states, shape (K + 1, 12).
        goal: goals, shape (2, 3) [m].
        near: barrier near at step k, shape (K,).
        speed_tol, goal_tol, window: the detector's v_tol [m/s], e_tol [m], T_w [s].
    """
    K = len(near)
    if K == 0:
        return []
    xs = x[:K]
    speed = np.maximum(np.linalg.norm(xs[:, 3:6], axis=1), np.linalg.norm(xs[:, 9:12], axis=1))
    err = np.maximum(np.linalg.norm(xs[:, 0:3] - goal[0], axis=1), np.linalg.norm(xs[:, 6:9] - goal[1], axis=1))
    stalled = (speed < speed_tol) & (err > goal_tol) & near
    dt = float(t[1] - t[0])
    idx = np.nonzero(stalled)[0]
    episodes: list[tuple[float, float]] = []
    if idx.size == 0:
        return episodes
    gap = window / dt
    breaks = np.nonzero(np.diff(idx) > gap)[0]
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [idx.size - 1]))
    for a, b in zip(starts, ends, strict=True):
        if (b - a + 1) * dt >= window - 1e-9:
            episodes.append((float(t[idx[a]]), float(t[idx[b] + 1])))
    return episodes


def true_barrier_h(arrays: Mapping[str, np.ndarray]) -> np.ndarray:
    r"""The barrier values of every recorded true state, shape (K + 1, n_obs) [m].

    :math:`h_l(x) = \min_{\epsilon\in[0,1]} \|x_1 + \epsilon(x_2 - x_1) - o_l\| - r_l`, with
    :math:`r_l` the inflated radius the controller's rows use (``obstacle_radii_controller``). The
    logged ``h`` is the same function at the state the controller measured (bit for bit the same
    without sensor noise); with noise only this one says whether the transport was inside.
    """
    x = np.asarray(arrays["x"])
    centers = np.asarray(arrays["obstacle_centers"], dtype=float).reshape(-1, 3)
    radii = np.asarray(arrays["obstacle_radii_controller"], dtype=float)
    return segment_clearances(x[:, 0:3], x[:, 6:9], centers, radii)


def swept_clearances(
    p1: np.ndarray, p2: np.ndarray, centers: np.ndarray, radii: np.ndarray, floor: np.ndarray | float
) -> np.ndarray:
    r"""The least clearance of the segment over each step's straight-line motion, shape (K, n) [m].

    Between recorded states k and k + 1 each end moves on a straight line (the point-mass plant's
    own forward-Euler motion, :math:`x_{k+1} = x_k + \Delta t\,v_k`), so the segment sweeps
    :math:`S(s, \tau) = (1-\tau)S_k(s) + \tau S_{k+1}(s)`, :math:`s, \tau \in [0, 1]`. Its
    clearance to a sphere, :math:`d(\tau) = \min_s \|S(s, \tau) - o\| - r`, moves no faster
    than the segment's fastest point, so it is Lipschitz in :math:`\tau` with
    :math:`L_k = \max(\|p_{1,k+1} - p_{1,k}\|, \|p_{2,k+1} - p_{2,k}\|)`: over an interval
    :math:`[\tau_a, \tau_b]` it is at least :math:`\min(d(\tau_a), d(\tau_b)) -
    L_k(\tau_b - \tau_a)/2`. A step whose bound over [0, 1] is below ``floor`` is resolved by
    branch and bound: an interval is halved (``d`` measured at its midpoint) while its bound is
    more than half of :data:`SWEEP_RESOLUTION` below the least value found in the step, so the
    value returned is at most that much above the step's true minimum, whatever the step's length
    (a search over the step's own intervals: the same step gives the same value for any
    ``floor`` that makes it a candidate). Elsewhere the entry is :math:`\min(d(0), d(1))`, an
    upper bound of a minimum known to be at least ``floor``. A sphere the segment passes through
    between two states (which the states' own clearances miss) is found this way.

    Args:
        p1: one end of the segment per state, shape (K + 1, 3) [m].
        p2: the other end, shape (K + 1, 3) [m].
        centers: sphere centres, shape (n, 3) [m].
        radii: radii, shape (n,) [m].
        floor: per sphere (shape (n,)) or for all: below this a step's minimum is resolved.
    """
    p1 = np.asarray(p1, dtype=float).reshape(-1, 3)
    p2 = np.asarray(p2, dtype=float).reshape(-1, 3)
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    at = segment_clearances(p1, p2, centers, radii)  # (K + 1, n)
    ends = np.minimum(at[:-1], at[1:])  # (K, n)
    move = np.maximum(np.linalg.norm(np.diff(p1, axis=0), axis=1), np.linalg.norm(np.diff(p2, axis=0), axis=1))
    lower = ends - 0.5 * move[:, None]
    out = ends.copy()
    floors = np.broadcast_to(np.asarray(floor, dtype=float), (centers.shape[0],))
    for i in range(centers.shape[0]):
        steps = np.flatnonzero(lower[:, i] < floors[i])
        if steps.size:
            out[steps, i] = _resolve_steps(p1, p2, centers[i], float(radii[i]), steps, at[:, i], move)
    return out


def _resolve_steps(
    p1: np.ndarray,
    p2: np.ndarray,
    center: np.ndarray,
    radius: float,
    steps: np.ndarray,
    at: np.ndarray,
    move: np.ndarray,
) -> np.ndarray:
    """Branch and bound over the sweep of each of ``steps`` against one sphere (see
    :func:`swept_clearances`): the least clearance found per step, within half of
    :data:`SWEEP_RESOLUTION` above its minimum. Steps go :data:`SWEEP_CHUNK` at a time; a chunk
    whose live intervals pass :data:`SWEEP_MAX_INTERVALS` (steps kilometres long that keep a
    near-constant clearance) stops refining there, and the coarser bound is logged."""
    out = np.empty(steps.size)
    half = 0.5 * SWEEP_RESOLUTION
    for start in range(0, steps.size, SWEEP_CHUNK):
        chunk = steps[start : start + SWEEP_CHUNK]
        best = np.minimum(at[chunk], at[chunk + 1])
        owner = np.arange(chunk.size)  # the step (position in ``chunk``) of each live interval
        k = chunk.copy()
        ta, tb = np.zeros(chunk.size), np.ones(chunk.size)
        da, db = at[chunk], at[chunk + 1]
        while owner.size:
            bound = np.minimum(da, db) - 0.5 * move[k] * (tb - ta)
            live = bound < best[owner] - half
            owner, k, ta, tb, da, db = owner[live], k[live], ta[live], tb[live], da[live], db[live]
            if owner.size > SWEEP_MAX_INTERVALS:
                gap = float(np.max(best[owner] - bound[live]))
                _log.warning("swept clearance: %d steps resolved only to %.3g m (too long)", chunk.size, gap)
                break
            if owner.size == 0:
                break
            tm = 0.5 * (ta + tb)
            q1 = p1[k] + tm[:, None] * (p1[k + 1] - p1[k])
            q2 = p2[k] + tm[:, None] * (p2[k + 1] - p2[k])
            dm = segment_clearances(q1, q2, center[None, :], np.array([radius]))[:, 0]
            np.minimum.at(best, owner, dm)
            owner, k = np.concatenate((owner, owner)), np.concatenate((k, k))
            ta, tb = np.concatenate((ta, tm)), np.concatenate((tm, tb))
            da, db = np.concatenate((da, dm)), np.concatenate((dm, db))
        out[start : start + chunk.size] = best
    return out


def _swept(t: np.ndarray, x: np.ndarray, s: Any, clearance: np.ndarray) -> dict[str, Any]:
    """``min_swept_clearance`` per obstacle [m] (:func:`swept_clearances`, resolved wherever a
    step can fall below the states' own least clearance, the log's ``clearance``) and the start
    of its step [s]."""
    if not s.obstacles or len(t) < 2:
        return {"min_swept_clearance": [], "min_swept_clearance_time": []}
    centers = np.array([o.center for o in s.obstacles], dtype=float)
    radii = np.array([o.radius for o in s.obstacles], dtype=float)
    swept = swept_clearances(x[:, 0:3], x[:, 6:9], centers, radii, clearance.min(axis=0))
    return {"min_swept_clearance": _f(swept.min(axis=0)), "min_swept_clearance_time": _f(t[swept.argmin(axis=0)])}


def _f(v: Any) -> Any:
    """JSON-friendly floats (lists of floats for arrays)."""
    if isinstance(v, np.ndarray):
        return [float(a) for a in v.ravel()]
    return float(v)


def quantile(values: np.ndarray, q: float) -> float | None:
    r"""The q-quantile of ``values`` by numpy's default (``linear``) method, None when empty.

    With the values sorted, :math:`x_{(0)} \le \dots \le x_{(n-1)}`, and :math:`p = q (n - 1)`,
    :math:`i = \lfloor p \rfloor`, :math:`t = p - i`: :math:`x_{(i)} + t (x_{(i+1)} - x_{(i)})`
    (written from the upper end for :math:`t \ge 1/2`, as numpy does). ``np.median`` and
    ``np.percentile`` give the same numbers but import ``numpy.ma`` on first use, 7-10 ms of
    every run's start-up for three timing figures.
    """
    x = np.sort(np.asarray(values, dtype=float).ravel())
    if x.size == 0:
        return None
    p = q * (x.size - 1)
    i = min(int(p), x.size - 1)
    t = p - i
    if t == 0.0:
        return float(x[i])
    a, b = float(x[i]), float(x[i + 1])
    return a + (b - a) * t if t < 0.5 else b - (b - a) * (1.0 - t)


def compute_metrics(run: RunLog | Run) -> dict[str, Any]:
    """The metrics of the run (the keys listed in the README).

    Args:
        run: the recording, a :class:`~mj_transport.loop.RunLog`, or a
            :class:`~mj_transport.experiment.Run` (from ``simulate`` or ``Run.load``), whose log is
            read.

    Raises:
        TypeError: ``run`` is neither.
    """
    if not isinstance(run, RunLog):
        log = getattr(run, "log", None)
        if not isinstance(log, RunLog):
            raise TypeError(
                f"compute_metrics: got {type(run).__name__}; expected a Run (from simulate or Run.load) or a RunLog"
            )
        run = log
    s = run.scenario
    a = run.arrays
    t, x, goal = a["t"], a["x"], a["goal"]
    K = len(t) - 1
    final_err = np.array([np.linalg.norm(x[-1, 0:3] - goal[0]), np.linalg.norm(x[-1, 6:9] - goal[1])])
    # The true drag of every step; theta error is against the truth of the last step.
    theta_true = a["theta_true"][-1] if a["theta_true"].ndim == 2 else a["theta_true"]
    ctl = s.controller
    # theta_hat logged at step k is the estimate used there; the final one is the last row.
    has = set(a)
    # With estimation.disturbance the estimate holds 12 components: drag, then the force.
    theta_all = a["theta_hat"][-1] if "theta_hat" in has else np.full(6, np.nan)
    theta_final = theta_all[0:6]
    m: dict[str, Any] = {
        "scenario": s.name,
        "plant": s.plant.kind,
        "controller": str(a["controller"]) if "controller" in has else "paper",
        "switching": ctl.switching.enabled,
        "rod_constraint": ctl.rod.variant,
        "safety_filter": ctl.safety_filter,
        "control_dt": s.control_dt,
        "duration": s.duration,
        "steps": K,
        "arrival_time": arrival_time(t, x, goal, s.goal_tolerance),
        "goal_tolerance": s.goal_tolerance,
        "final_goal_error": _f(final_err),
        "min_clearance": _f(a["clearance"].min(axis=0)) if a["clearance"].size else [],
        "min_clearance_time": _f(t[a["clearance"].argmin(axis=0)]) if a["clearance"].size else [],
        **_swept(t, x, s, a["clearance"]),
        "collision_radius": run.collision_radius,
        "safety_margin": ctl.acbf.margin,
        "contacts": 0,
        "rod_length_min": float(a["rod_length"].min()),
        "rod_length_max": float(a["rod_length"].max()),
        "rod_length_max_rel_error": float(np.abs(a["rod_length"] / s.transport.rod_length - 1).max()),
        "theta_true": _f(theta_true),
        "theta_hat": _f(theta_final),
        "theta_error": float(np.abs(theta_final - theta_true).max()),
    }
    if theta_all.size > 6:
        wind = np.asarray(s.plant.wind, dtype=float)
        force_true = np.concatenate((wind, wind))
        m["disturbance_true"] = _f(force_true)
        m["disturbance_hat"] = _f(theta_all[6:12])
        m["disturbance_error"] = float(np.abs(theta_all[6:12] - force_true).max())
    if "theta_hat" in has and a["theta_true"].ndim == 2 and np.any(np.diff(a["theta_true"], axis=0)):
        m.update(_reconvergence(t, a["theta_hat"][:, 0:6], a["theta_true"]))
    if "restarted" in has:
        m["restart_times"] = _f(t[np.nonzero(a["restarted"])[0]])
    # h of the true states, for every run whatever its controller logs (and the deadlock test below)
    h_true = true_barrier_h(a) if "obstacle_radii_controller" in has else None
    if h_true is not None:
        m["min_barrier_h"] = _f(h_true.min(axis=0)) if h_true.size else []
        m["min_h"] = float(h_true.min()) if h_true.size else None
    if "h1" in has:
        m["min_barrier_h1"] = _f(a["h1"].min(axis=0)) if a["h1"].size else []
    if "switched" in has:
        switch_idx = np.nonzero(a["switched"])[0]
        m["switch_count"] = int(switch_idx.size)
        m["switch_times"] = _f(t[switch_idx])
    if "j_star" in has:
        m["selected_model"] = int(a["j_star"][-1])
    if "phi" in has:
        m["phi_final"] = float(a["phi"][-1])
    if "phi_discrete_corrections" in has:
        m["phi_discrete_corrections"] = int(a["phi_discrete_corrections"])
    if "bound_ratio" in has:
        # Lemma 1 as measured: max over the run and all models of ||theta_j - theta(t)|| / phi.
        m["bound_ratio_max"] = float(a["bound_ratio"].max())
    if "theta_hat" in has:  # the paper's identification ran: how close its Euler step came to instability
        m.update(_filter_stability(run))
    if "aclf_slack" in has:
        m["aclf_slack_steps"] = int(np.sum(a["aclf_slack"] > SLACK_TOL))
    if "acbf_slack" in has:
        m["acbf_slack_steps"] = int(np.sum(np.any(a["acbf_slack"][:, 1:] > SLACK_TOL, axis=1)))
        m["rod_slack_steps"] = int(np.sum(a["acbf_slack"][:, 0] > SLACK_TOL))
    if "aclf_found" in has:
        m["aclf_failed_steps"] = int(np.sum(~a["aclf_found"]))
    if "acbf_found" in has:
        m["acbf_failed_steps"] = int(np.sum(~a["acbf_found"]))
    if "fallback" in has:
        m["fallback_steps"] = int(np.sum(a["fallback"]))
    if "acbf_active" in has:
        m["acbf_active_steps"] = int(np.sum(np.any(a["acbf_active"], axis=1)))
    m["deadlock_perturbations"] = int(a["deadlock_count"]) if "deadlock_count" in has else 0
    m["deadlock_escapes"] = int(a["deadlock_escape_count"]) if "deadlock_escape_count" in has else 0
    m.update(_deadlock(run, m["arrival_time"], h_true))
    m.update(
        {
            "u_max_abs": float(np.abs(a["u"]).max()),
            "controller_step_us_median": quantile(a["controller_us"], 0.5),
            "controller_step_us_p99": quantile(a["controller_us"], 0.99),
            "plant_step_us_median": quantile(a["plant_us"], 0.5),
            "loop_step_us_median": quantile(a["controller_us"] + a["plant_us"], 0.5),
            "wall_time": run.wall_time,
            "realtime_factor": s.duration / run.wall_time if run.wall_time > 0 else None,
        }
    )
    if s.input_bound is not None:  # the plant lowered controller.u_max to what it can realise
        m["u_max"] = s.controller.u_max
        m["u_max_requested"] = s.input_bound.requested
        m["u_max_reason"] = s.input_bound.reason
        # how often the lowered bound bit: steps with some input component on it
        m["u_max_bound_fraction"] = float(np.mean(np.abs(a["u"]).max(axis=1) >= s.controller.u_max - 1e-9))
    if "x_measured" in has:
        err = a["x_measured"] - a["x"]
        m["sensor_noise_rms"] = {
            "position": float(np.sqrt(np.mean(err[:, [0, 1, 2, 6, 7, 8]] ** 2))),
            "velocity": float(np.sqrt(np.mean(err[:, [3, 4, 5, 9, 10, 11]] ** 2))),
        }
    if "disturbance_force" in has:
        m["disturbance_force_rms"] = float(np.sqrt(np.mean(a["disturbance_force"] ** 2)))
    if "rod_axial_load" in a:
        load = a["rod_axial_load"]
        m["rod_axial_load_max"] = float(np.abs(load).max())
        # The ends' common part is the rod's internal tension, the part a rigid-rod constraint
        # shapes; half their difference accelerates the rod's own mass along its axis.
        tension = load.mean(axis=1)
        m["rod_tension_max"] = float(np.abs(tension).max())
        m["rod_tension_rms"] = float(np.sqrt(np.mean(tension * tension)))
    if "contact_steps" in a:
        m.update(_mujoco_safety(run))
    if "u_realised" in a:
        m.update(_quadrotor_metrics(run))
    return m


def _filter_stability(run: RunLog) -> dict[str, Any]:
    """``filter_euler_factor_min`` and ``filter_unstable_steps``: the least forward-Euler factor of
    the filters (3)-(4) over the states the controller measured, and the steps where some factor
    fell below -1 (:func:`controllers.identification.filter_euler_factors`: there the discrete
    filters grow, and a run of such steps makes the estimates diverge)."""
    s, a = run.scenario, run.arrays
    x = a["x_measured"] if "x_measured" in a else a["x"]
    inv_mass = TransportModel(s.believed_masses()).inv_mass_per_param
    factors = filter_euler_factors(x[:-1][:, VEL_INDEX], inv_mass, s.controller.estimation, s.control_dt)
    return {
        "filter_euler_factor_min": float(factors.min()) if factors.size else None,
        "filter_unstable_steps": int(np.sum(np.any(factors < -1.0, axis=1))),
    }


def _deadlock(run: RunLog, arrival: float | None, h_true: np.ndarray | None) -> dict[str, Any]:
    """``deadlock_time`` [s] and ``deadlocked`` (see :func:`deadlock_episodes`).

    ``deadlocked``: the run did not arrive and its last deadlock lasts until within T_w of the
    end. Needs the barrier values of the true states, ``h_true`` (:func:`true_barrier_h`),
    which every run with obstacles has, and reads ``acbf_active`` where the controller logs it
    (a custom controller's run is judged by the same test: before, it needed the paper's ``h``
    and a stalled baseline counted as no arrival).
    """
    a = run.arrays
    if h_true is None:
        return {}
    p = run.scenario.controller.deadlock
    near = np.any(h_true[: len(a["t"]) - 1] < p.barrier_tol, axis=1)
    if "acbf_active" in a:
        near |= np.any(a["acbf_active"], axis=1)
    t = a["t"]
    episodes = deadlock_episodes(t, a["x"], a["goal"], near, p.speed_tol, p.goal_tol, p.window)
    last = episodes[-1][1] if episodes else -np.inf
    return {
        "deadlock_time": float(sum(b - s for s, b in episodes)),
        "deadlocked": bool(arrival is None and last >= float(t[-1]) - p.window),
    }


def _quadrotor_metrics(run: RunLog) -> dict[str, Any]:
    """The inner loop of thrust-level quadrotors, from the signals the quadrotor plant logs.

    ``tilt_max_deg``: the largest tilt of either drone at any attitude update [deg];
    ``saturation_fraction``: the fraction of control steps in which some attitude update of some
    drone had to desaturate its rotors; ``saturation_update_fraction``: the fraction of attitude
    updates that did (both drones); ``accel_tracking_rms`` / ``accel_tracking_max``: RMS over the
    steps of the norm, and largest component, of the applied command ``u`` (after any delay or
    lag) minus the acceleration the rotors gave the carried mass, ``u_realised`` [m/s^2];
    ``rotor_thrust_max``: the largest rotor thrust [N]; ``tilt_limit_fraction``,
    ``collective_limit_fraction``, ``descent_limit_fraction``: the fraction of control steps in
    which the flight stack's thrust-vector prioritisation cut either drone's desired force at the
    tilt limit, at the collective thrust limit, or raised it to its vertical floor (a command to
    fall faster than about 0.9 g).
    """
    a = run.arrays
    u = a["u_applied"] if "u_applied" in a else a["u"]
    err = u - a["u_realised"]
    sat = a["rotor_saturation"]
    return {
        "tilt_max_deg": float(np.degrees(a["tilt_max"].max())) if a["tilt_max"].size else 0.0,
        "saturation_fraction": float(np.mean(sat.max(axis=1) > 0.0)) if sat.size else 0.0,
        "saturation_update_fraction": float(sat.mean()) if sat.size else 0.0,
        "accel_tracking_rms": float(np.sqrt(np.mean(np.sum(err * err, axis=1)))) if err.size else 0.0,
        "accel_tracking_max": float(np.abs(err).max()) if err.size else 0.0,
        "rotor_thrust_max": float(a["rotor_thrust"].max()) if a["rotor_thrust"].size else 0.0,
    } | {
        f"{name}_limit_fraction": float(np.mean(a[f"{name}_limited"].max(axis=1) > 0.0))
        for name in ("tilt", "collective", "descent")
        if f"{name}_limited" in a and a[f"{name}_limited"].size
    }


RECONVERGENCE_TOL = 0.1  # [N s/m], max-norm theta error of the selected model


def _reconvergence(t: np.ndarray, theta_hat: np.ndarray, theta_true: np.ndarray) -> dict[str, Any]:
    """After each jump of the true drag: when the selected model's error settles below the tolerance.

    ``theta_reconvergence_time[i]`` is the time from jump i until the max-norm error of the
    selected estimate against the truth of that moment falls below ``RECONVERGENCE_TOL`` and stays
    below it until the next jump or the end (None if it never does) [s].
    """
    err = np.abs(theta_hat - theta_true).max(axis=1)
    jumps = (np.nonzero(np.any(np.diff(theta_true, axis=0) != 0.0, axis=1))[0] + 1).tolist()
    out: list[float | None] = []
    for i, k0 in enumerate(jumps):
        k1 = jumps[i + 1] if i + 1 < len(jumps) else len(err)
        above = np.nonzero(err[k0:k1] >= RECONVERGENCE_TOL)[0]
        if above.size == 0:
            out.append(0.0)
        elif above[-1] == k1 - k0 - 1:
            out.append(None)
        else:
            out.append(float(t[k0 + above[-1] + 1] - t[k0]))
    return {"drag_jump_times": _f(t[jumps]), "theta_reconvergence_time": out}


def _mujoco_safety(run: RunLog) -> dict[str, Any]:
    """The plant's own verdict: contacts per obstacle, penetration, and geometric clearance.

    The MuJoCo plants log all three; the geometric clearance is measured by ``mj_geomDistance``
    between the real collision geoms (drone spheres, rod capsule) and each obstacle at every
    recorded state, independently of the controller's segment model. A plant of another kind may
    log ``contact_steps`` alone: without ``penetration`` the ``max_penetration`` entries are None
    (not measured), and without ``geometric_clearance`` those keys are left out, so that ``check``
    falls back on the swept segment clearance between the recorded states.
    """
    from mj_transport.contacts import summarize_contacts

    s, a = run.scenario, run.arrays
    steps = a["contact_steps"]
    pen = a["penetration"] if "penetration" in a else np.zeros_like(steps, dtype=float)
    out = summarize_contacts(steps, pen, s.control_dt, s.plant_step)  # the plant's counts, in its steps
    if "penetration" not in a:
        out["max_penetration"] = [None] * len(out["max_penetration"])
    out["other_contact_steps"] = int(np.sum(a["other_contact_steps"])) if "other_contact_steps" in a else 0
    if "geometric_clearance" in a:  # measured by the MuJoCo plants after the run
        geo = a["geometric_clearance"]
        out["geometric_clearance"] = _f(geo.min(axis=0)) if geo.size else []
        out["geometric_clearance_time"] = _f(a["t"][geo.argmin(axis=0)]) if geo.size else []
    return out
