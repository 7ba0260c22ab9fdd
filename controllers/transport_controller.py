r"""The whole control stack of Fig. 2, one step at a time.

Per control step at state :math:`x`:

1. identification errors (5) of every model, performance index (16), switching (Sec. III-B)
   pick :math:`j^*`; :math:`\hat\theta_{j^*}` and :math:`\varphi` (11) are read;
2. ACLF-QP (27)-(29) gives :math:`u_{ref}` (plus a deadlock perturbation when one is due; with
   the ``escape`` deadlock policy the ACLF may be pointed at an intermediate goal instead, see
   :mod:`controllers.deadlock`);
3. the safety filter (37)-(40) gives :math:`u` (or :math:`u = u_{ref}` when it is off);
   with ``structure = "combined"`` steps 2 and 3 are one CLF-CBF-QP instead
   (:mod:`controllers.combined_qp`, the baseline of contribution 3), with no nominal input;
4. filters (3)-(4), update law (10), :math:`\varphi` and the integral of (16) advance with
   :math:`(x, u)`.

Beyond the paper, with ``switching.reseed`` a confirmed jump of the truth
(:class:`~controllers.switching.JumpDetector`) restarts the identification, before item 1 above, at
:math:`t_r`: :math:`\Omega_0 = x(t_r)`, :math:`\Omega^T = 0`, the bank back to its initial
estimates in S with the model nearest the current best replaced by that best (made current, so
the estimate in use does not jump), the integral of (16) to zero and
:math:`\varphi = \|\tilde\vartheta\|`. These are the hypotheses of (9) and Lemma 1 at
:math:`t = 0`, all met again at :math:`t_r` (every estimate and the truth in S), so if the truth
is constant after :math:`t_r` the filter error is zero and :math:`\|\tilde\theta_j\| \le
\varphi` from :math:`t_r` on, and the robust terms of (28) and (36) are valid again. Restarting
only :math:`\varphi` and the estimates would not do: the filter error left by the jump would
drive the update law and the bound could fail. Between the jump and its confirmation no bound
holds (the truth left the hypothesis of the lemma); the run measures by how much.

The controller sees only the 12-vector state; it knows nothing of the plant behind it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from controllers.acbf import AcbfParams, ObstacleBarriers
from controllers.aclf import AclfParams, ClfOverflowError, QuadraticClf, clf_overflow_message
from controllers.combined_qp import CombinedQp
from controllers.deadlock import DeadlockMonitor, DeadlockParams
from controllers.error_bound import AxisErrorBound, ErrorBound
from controllers.identification import (
    EstimationParams,
    IdentificationBank,
    IdentificationDivergedError,
    initial_estimates,
)
from controllers.kernels import KERNELS, Kernels, compiled
from controllers.model import TransportModel
from controllers.qp import QpSettings
from controllers.rod import RodConstraint, RodParams
from controllers.safety_filter import ACTIVE_DUAL, ACTIVE_SET, CLOSED_FORM, AclfQp, SafetyFilterQp
from controllers.switching import JumpDetector, LogicSwitch, PerformanceIndex, SwitchingParams

__all__ = ["STRUCTURES", "ControlStep", "ControllerConfig", "ControllerSettings", "TransportController"]

STRUCTURES = ("split", "combined")


FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ControllerSettings:
    """The controller's gains and options (everything but the geometry it is pointed at).

    Attributes:
        u_max: box bound (25) on each input component [m/s^2].
        safety_filter: False applies u_ref unfiltered (no ACBF, no rod row).
        structure: ``"split"`` (the paper: ACLF-QP, then the safety filter) or ``"combined"``
            (one CLF-CBF-QP with a CLF slack; needs the safety filter on).
        kernels: ``"python"`` or ``"numba"``: the hot loops of the step (barrier rows, CLF row,
            the bank's errors, update law and filters) compiled by numba (:mod:`controllers.kernels`;
            the same bits, about 0.66 s of numba start-up per process).
        h_weight: H = h_weight * I_6 in both (27) and (37) [-].
        estimation, switching, aclf, acbf, rod, deadlock, qp: component settings.
    """

    u_max: float = 20.0
    safety_filter: bool = True
    structure: str = "split"
    kernels: str = "python"
    h_weight: float = 1.0
    estimation: EstimationParams = field(default_factory=EstimationParams)
    switching: SwitchingParams = field(default_factory=SwitchingParams)
    aclf: AclfParams = field(default_factory=AclfParams)
    acbf: AcbfParams = field(default_factory=AcbfParams)
    rod: RodParams = field(default_factory=RodParams)
    deadlock: DeadlockParams = field(default_factory=DeadlockParams)
    qp: QpSettings = field(default_factory=QpSettings)

    def __post_init__(self) -> None:
        if self.u_max <= 0 or self.h_weight <= 0:
            raise ValueError("u_max and h_weight must be positive")
        if self.structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {self.structure!r}")
        if self.kernels not in KERNELS:
            raise ValueError(f"kernels must be one of {KERNELS}, got {self.kernels!r}")
        if self.structure == "combined" and not self.safety_filter:
            raise ValueError("structure 'combined' holds the safety rows: it needs safety_filter = true")


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller knows.

    Attributes:
        masses: drone masses of model (24) [kg], shape (2,).
        goal: goal positions of drone 1 and 2, shape (2, 3) [m].
        rod_length: L [m].
        obstacle_centers: shape (n, 3) [m].
        obstacle_radii: radii to keep clear of (already inflated), shape (n,) [m].
        settings: gains and options.
    """

    masses: tuple[float, float]
    goal: tuple[tuple[float, float, float], tuple[float, float, float]]
    rod_length: float
    obstacle_centers: tuple[tuple[float, float, float], ...]
    obstacle_radii: tuple[float, ...]
    settings: ControllerSettings = field(default_factory=ControllerSettings)


@dataclass(slots=True)
class ControlStep:
    """What one controller step decided, for the log (made positionally by
    :meth:`TransportController.step`: a new field goes last, or into that call too).

    Attributes:
        u: applied input, shape (6,) [m/s^2].
        u_ref: nominal (ACLF) input, perturbation included, shape (6,) [m/s^2]; with the
            combined structure, which has no nominal input, the combined QP's input itself.
        j_star: selected model, 1-based as in the paper.
        switched: the selection changed at this step.
        theta_hat: estimate of the selected model, shape (p,): drag [N s/m], then with
            ``estimation.disturbance`` the force on drone 1 and 2 [N].
        phi: bound (11) used at this step.
        J: performance index of every model, shape (N,).
        h: clearance to every (inflated) obstacle, shape (n,) [m].
        h1: ACBF h1 per obstacle, shape (n,) [m/s].
        eps: closest-point parameter per obstacle, shape (n,).
        aclf_found, acbf_found: the QP solved.
        aclf_slack: CLF slack.
        acbf_slack: rod slack then obstacle slacks, shape (n + 1,).
        acbf_active: obstacle rows active at the solution, shape (n,).
        perturbed: a deadlock perturbation is applied.
        stalled: the deadlock detector counts this step as at rest, off the goal, next to a
            barrier.
        escaping: an escape route is followed (the ACLF's goal is an intermediate one).
        fallback: the safety filter's (or the combined) QP failed and ``u`` is the held last input (see
            :mod:`controllers.safety_filter`).
        aclf_us, acbf_us: QP update + solve time [us], OSQP's one-time set-up excluded.
        theta_models: estimates of every model used at this step, shape (N, p), same layout
            as ``theta_hat`` (for checking Lemma 1 against the truth; the array is not modified
            afterwards).
        restarted: the identification was restarted at this step (a confirmed jump); None
            unless ``switching.reseed``.
        bank_us: identification errors, performance index and switching [us].
        rows_us: barrier rows, deadlock check, CLF row and rod row (the QPs' inputs) [us].
        advance_us: filters, update law, phi and the index integral advanced [us].
        setup_us: OSQP's one-time set-up done in this step (the first step that needs OSQP, in
            each QP) [us], 0 at the others; part of the step's time, not of ``aclf_us`` or
            ``acbf_us`` (``mj-transport bench`` reports it apart from the per-step figures).
    """

    u: FloatArray
    u_ref: FloatArray
    j_star: int
    switched: bool
    theta_hat: FloatArray
    phi: float
    J: FloatArray
    h: FloatArray
    h1: FloatArray
    eps: FloatArray
    aclf_found: bool
    acbf_found: bool
    aclf_slack: float
    acbf_slack: FloatArray
    acbf_active: NDArray[np.bool_]
    perturbed: bool
    aclf_us: float
    acbf_us: float
    theta_models: FloatArray | None = None
    fallback: bool = False
    bank_us: float = 0.0
    rows_us: float = 0.0
    advance_us: float = 0.0
    setup_us: float = 0.0
    restarted: bool | None = None
    stalled: bool | None = None
    escaping: bool | None = None


class TransportController:
    """ACLF-QP nominal controller, rigid-rod row and ACBF-QP safety filter, with adaptation."""

    def __init__(self, config: ControllerConfig, x0: FloatArray, dt: float) -> None:
        """Sets it up.

        Args:
            config: what the controller knows.
            x0: initial state, shape (12,); sets Omega_0(0) = x0.
            dt: control step [s].
        """
        self.config = config
        self.dt = dt
        st = config.settings
        est = st.estimation
        self.model = TransportModel(tuple(config.masses), est.disturbance)  # type: ignore[arg-type]
        self.kernels: Kernels | None = compiled() if st.kernels == "numba" else None
        self.bank = IdentificationBank(self.model, est, np.asarray(x0, dtype=float), self.kernels)
        self.bound: ErrorBound | AxisErrorBound = (
            AxisErrorBound(*est.box(), est.rho) if est.bound == "per_axis" else ErrorBound(*est.box(), est.rho)
        )
        # phi never exceeds its initial value while each Euler step of (10) contracts (factor <= 1);
        # beyond it the estimates say less than S itself: the identification has diverged.
        self._phi_initial = self.bound.phi
        self._phi_limit = self._phi_initial * (1.0 + 1e-9)
        self.index = PerformanceIndex(est.models, st.switching, self.kernels)
        self.switch = LogicSwitch(st.switching, dt)
        self.jumps = JumpDetector(st.switching, dt)
        self._reseed = st.switching.reseed
        goal = np.asarray(config.goal, dtype=float)
        self.clf = QuadraticClf(self.model, st.aclf, goal, self.kernels)
        self.rod = RodConstraint(self.model, st.rod, config.rod_length, dt)
        self.barriers = ObstacleBarriers(
            self.model,
            st.acbf,
            np.asarray(config.obstacle_centers).reshape(-1, 3),
            np.asarray(config.obstacle_radii),
            self.kernels,
        )
        self.deadlock = DeadlockMonitor(
            st.deadlock,
            goal,
            dt,
            self.barriers.centers,
            self.barriers.radii,
            config.rod_length,
            np.asarray(x0, dtype=float),
        )
        self.aclf_qp = AclfQp(st.h_weight, st.aclf.slack_penalty, st.u_max, st.qp)
        self.safety_qp = SafetyFilterQp(self.barriers.count, st.h_weight, st.acbf.slack_penalty, st.u_max, st.qp)
        self._active = np.zeros(self.barriers.count, dtype=bool)  # ACBF rows active at the last step
        self._no_row_active = np.zeros(self.barriers.count, dtype=bool)
        self._no_row_active.flags.writeable = False  # shared by the closed-form steps
        self._safety_filter = st.safety_filter  # read once here, not through config.settings per step
        self._u_max = st.u_max
        self.combined_qp: CombinedQp | None = None
        if st.structure == "combined":
            self.combined_qp = CombinedQp(
                self.barriers.count, st.h_weight, st.aclf.combined_slack_penalty, st.acbf.slack_penalty, st.u_max, st.qp
            )

    def step(self, x: FloatArray) -> ControlStep:
        """One control step at state x (shape (12,)); advances the adaptation with the result.

        Raises:
            IdentificationDivergedError: the selected estimate or the bound phi is not finite, or
                phi grew past its initial value (the width of S: each Euler step of (10) that
                contracts keeps phi at or below it); the message gives the filters' Euler factor,
                see :func:`~controllers.identification.filter_euler_factors`.
            ClfOverflowError: the CLF row (28) is not finite (the state error is beyond about
                1e154: V overflowed).
        """
        clock = time.perf_counter
        t0 = clock()
        x = np.asarray(x, dtype=float)
        # x and the estimate in use as Python lists once, for every scalar path of the step (the
        # bank's errors and filters, the barrier table, the deadlock check, the CLF and rod rows):
        # each made its own, about 1.5 us a step more.
        x_list = x.tolist()
        sq, errors = self.bank.squared_errors(x, x_list)  # ||omega_j||^2 and the velocity part of omega_j
        J = self.index.evaluate_squared(sq)
        switched = self.switch.update(J)
        j = self.switch.current
        restarted = self._reseed and self.jumps.update(float(self.index.mean_square()[j]))
        if restarted:
            j_before, j = j, self._restart(x, j)
            switched = switched or j != j_before
            sq, errors = self.bank.squared_errors(x, x_list)
            J = self.index.evaluate_squared(sq)
        theta_models = self.bank.theta_hat  # replaced, never written in place, by bank.advance
        theta_hat = theta_models[j].copy()
        theta_list = theta_hat.tolist()
        phi = self.bound.phi
        # No NaN or inf reaches the QPs or the log. The sum on Python floats: numpy's sum of the
        # six values costs about 1.5 us more (a reduction's set-up).
        if not math.isfinite(phi + sum(theta_list)):
            raise IdentificationDivergedError(self.bank.divergence_message(x, self.dt, j))
        if phi > self._phi_limit:  # the Euler step of (10) expanded the error past the width of S
            raise IdentificationDivergedError(
                f"identification diverged: the error bound phi = {phi:.3g} grew past its initial value "
                f"{self._phi_initial:.3g}, the width of S (the Euler step of the update law (10) expands the "
                "estimation error where dt lambda_max(Omega Omega^T) / c > 2); "
                + self.bank.divergence_message(x, self.dt, j).split("; ", 1)[-1]
            )
        t1 = clock()

        u_max = self._u_max
        G = bh = None
        if self._safety_filter:  # the rows (36) with the barrier values, in one pass
            rows, G, bh = self.barriers.constraints_at(x, theta_hat, phi, x_list, theta_list)
        else:
            rows = self.barriers.rows(x)
        # Deadlock: only at rest next to a barrier (h close, or a row active at the last step).
        active_before = self._active
        push = self.deadlock.perturbation(x, lambda: self.deadlock.barrier_near(rows.h, active_before), x_list)
        perturbed = self.deadlock.active
        target = self.deadlock.target(x)
        clf = self.clf if target is None else QuadraticClf(self.model, self.config.settings.aclf, target, self.kernels)
        # a and the rod row below as lists where they are computed in Python floats: the QPs work
        # on those (an array made and converted back cost about 0.8 us each)
        a, b = clf.constraint_row(x, theta_hat, phi, x_list, theta_list)
        if not math.isfinite(b):  # V overflowed (a non-finite a makes b so): the QP would refuse it, u = 0
            raise ClfOverflowError(clf_overflow_message(x, clf.goal))
        if self.combined_qp is not None:
            assert G is not None and bh is not None
            rod_a, rod_b = self.rod.row(x, theta_hat, x_list, theta_list)
            t2 = clock()
            both = self.combined_qp.solve(np.asarray(a), b, rod_a, rod_b, G, bh, push)
            t3 = t4 = clock()
            u = np.minimum(np.maximum(both.u, -u_max), u_max)
            u_ref = u
            aclf_found = acbf_found = both.result.found
            aclf_slack = float(max(both.slack[0], 0.0))
            acbf_slack = np.maximum(both.slack[1:], 0.0)
            active = both.result.duals[self.combined_qp.obstacle_rows] > ACTIVE_DUAL
            aclf_us, acbf_us = 0.0, both.result.solve_time_us
            setup_us = both.result.setup_us
            fallback = both.fallback
        else:
            t2 = clock()
            nominal = self.aclf_qp.solve(a, b)
            t3 = clock()
            u_ref = np.minimum(np.maximum(nominal.u + push, -u_max), u_max) if perturbed else nominal.u
            aclf_found, aclf_us = nominal.result.found, nominal.result.solve_time_us
            setup_us = nominal.result.setup_us
            aclf_slack = float(max(nominal.slack[0], 0.0))
            if G is not None and bh is not None:
                rod_list, rod_b = self.rod.row_list(x, theta_hat, x_list, theta_list)
                t4 = clock()
                safe = self.safety_qp.solve(u_ref, rod_list, rod_b, G, bh)
                status = safe.result.status
                if status == CLOSED_FORM:  # in the box, slacks zero, no row active
                    u, acbf_slack, active = safe.u, safe.slack, self._no_row_active
                else:
                    if status == ACTIVE_SET:  # in the box (checked exactly), slacks zero
                        u, acbf_slack = safe.u, safe.slack
                    else:  # OSQP meets the box to its tolerance; clip so the plant never sees more than u_max
                        u = np.minimum(np.maximum(safe.u, -u_max), u_max)
                        acbf_slack = np.maximum(safe.slack, 0.0)
                    active = safe.result.duals[self.safety_qp.obstacle_rows] > ACTIVE_DUAL
                acbf_found, acbf_us = safe.result.found, safe.result.solve_time_us
                setup_us += safe.result.setup_us
                fallback = safe.fallback
            else:
                u = u_ref
                n_obs = self.barriers.count
                acbf_slack = np.zeros(n_obs + 1)
                active = np.zeros(n_obs, dtype=bool)
                acbf_found, acbf_us = True, 0.0
                fallback = False
                t4 = clock()
        self._active = active

        # (11) over [t_k, t_k+1] with the Omega_k the Euler step of (10) uses:
        # theta_tilde_k+1 = (I - dt Omega_k Omega_k^T / c_k) theta_tilde_k. Read it before advance.
        t6 = clock()
        spectrum = self.bank.gram_spectrum()
        if isinstance(self.bound, AxisErrorBound):  # the same step, axis by axis
            self.bound.advance(self.bank.axis_entries(), spectrum[2], self.dt)
        else:
            self.bound.advance(*spectrum, self.dt)
        self.bank.advance(x, u, self.dt, errors, x_list)
        self.index.advance(self.dt)
        t7 = clock()
        # Positionally, in the field order of ControlStep (26 keywords cost about 1 us more a step).
        return ControlStep(
            u, u_ref, j + 1, switched, theta_hat, phi, J, rows.h, rows.h1, rows.eps,
            aclf_found, acbf_found, aclf_slack, acbf_slack, active, perturbed, aclf_us, acbf_us,
            theta_models, fallback,
            (t1 - t0) * 1e6,  # bank_us
            (t2 - t1 + t4 - t3) * 1e6,  # rows_us
            (t7 - t6) * 1e6,  # advance_us
            setup_us,
            restarted if self._reseed else None,
            self.deadlock.stalled,
            target is not None,  # escaping
        )  # fmt: skip

    def _restart(self, x: FloatArray, j: int) -> int:
        """Restarts filters, bank, bound and index at x around the current best; returns its index.

        The current best replaces the fresh model nearest to it, or, with switching off (model 1
        throughout), model 1 itself.
        """
        best = self.bank.theta_hat[j]
        st = self.config.settings
        fresh = initial_estimates(st.estimation)
        lo, hi = st.estimation.box()
        near = int(np.argmin(np.einsum("ij,ij->i", fresh - best, fresh - best))) if st.switching.enabled else j
        fresh[near] = np.minimum(np.maximum(best, lo), hi)
        self.bank.restart(x, fresh)
        self.bound.reset()
        self.index.reset()
        self.switch.select(near)
        return near
