r"""The performance index (16) and the logic switching mechanism of Sec. III-B.

Performance index of model j (:math:`\omega_j` a vector, so :math:`\omega_j^2` reads
:math:`\|\omega_j\|^2`):

.. math::

    J_j(t) = \alpha\|\omega_j(t)\|^2 + \beta\int_0^t \|\omega_j(\tau)\|^2 d\tau

Beyond the paper, a forgetting rate :math:`\lambda \ge 0` (``forgetting``; 0 is (16)):

.. math::

    J_j(t) = \alpha\|\omega_j(t)\|^2 + \beta\,I_j(t),\qquad
    I_j(t) = \int_0^t e^{-\lambda(t-\tau)}\|\omega_j(\tau)\|^2 d\tau .

With :math:`\|\omega_j\|^2 = s_{j,k}` held over each step (the rectangle rule of (16)), the
integral is advanced exactly: :math:`I_{j,k+1} = a\,I_{j,k} + \frac{1-a}{\lambda}s_{j,k}`,
:math:`a = e^{-\lambda\Delta t}`, which tends to :math:`I_{j,k} + \Delta t\,s_{j,k}` as
:math:`\lambda \to 0` (that branch is used for :math:`\lambda = 0`, so the paper's index is
unchanged bit for bit). The integral then weighs the last :math:`1/\lambda` seconds, and its
normalised value :math:`\bar s_j = I_j\,\lambda/(1 - e^{-\lambda t})` is the weighted mean of
:math:`\|\omega_j\|^2` over that window (:meth:`PerformanceIndex.mean_square`).

A jump of the true parameters shows as a rise of that mean for the selected model; with
``reseed`` on, :class:`JumpDetector` confirms one when :math:`\sqrt{\bar s_{j^*}}` exceeds both
``jump_threshold`` and ``jump_ratio`` times its least value since the hold-off ended, for
``jump_confirm`` seconds, at least ``jump_holdoff`` seconds after the start or the last restart.
The ratio makes the test relative to the error level the bank has reached (a bank with no model
near the truth keeps a large error without any jump; MuJoCo's rod forces, outside (24), add
one). The thresholds are empirical (REPRODUCTION.md): a false alarm costs re-convergence, not
safety. What the controller then does (restart the filters, the bank and :math:`\varphi`) is in
:mod:`controllers.transport_controller`.

Switching: model 1 is current at t = 0 and is kept for at least :math:`T_{min}`. When
:math:`\min_j J_j \le J_c - \xi` (hysteresis :math:`\xi`), the minimiser :math:`j^*` becomes a
candidate; if :math:`J_{j^*} \le J_c - \xi` keeps holding over the following :math:`T_{min}`
(confirmation), the current model becomes :math:`j^*`, which is then kept for at least
:math:`T_{min}` (dwell). Time is counted in control steps:
:math:`\lceil T_{min}/\Delta t\rceil` steps, at least one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.kernels import Kernels

__all__ = ["JumpDetector", "LogicSwitch", "PerformanceIndex", "SwitchingParams"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SwitchingParams:
    """Settings of (16) and of the switching logic.

    Attributes:
        enabled: False keeps model 1 at all times (the paper's Fig. 5 case).
        alpha: weight alpha of the instantaneous error in (16) [-].
        beta: weight beta of the integrated error in (16) [1/s].
        t_min: confirmation and dwell time T_min [s].
        xi: hysteresis xi [same unit as J].
        forgetting: forgetting rate lambda of the integral in J (0: the paper's (16)) [1/s].
        reseed: restart the identification at a confirmed jump (the test reads the forgetting
            window; with ``forgetting`` = 0 the window is the whole past since the last restart).
        jump_threshold: RMS of the selected model's identification error over the forgetting
            window above which a jump is suspected [state units, m and m/s].
        jump_ratio: ... and above this many times its least value since the hold-off ended [-].
        jump_confirm: how long the suspicion must hold to confirm the jump [s].
        jump_holdoff: no jump is confirmed this soon after the start or a restart [s].
    """

    enabled: bool = True
    alpha: float = 10.0
    beta: float = 10.0
    t_min: float = 0.001
    xi: float = 0.005
    forgetting: float = 0.0
    reseed: bool = False
    jump_threshold: float = 0.1
    jump_ratio: float = 1.5
    jump_confirm: float = 0.2
    jump_holdoff: float = 3.0

    def __post_init__(self) -> None:
        if self.alpha <= 0 or self.beta <= 0:
            raise ValueError("alpha and beta must be positive")
        if self.t_min < 0 or self.xi < 0:
            raise ValueError("t_min and xi must be non-negative")
        if self.forgetting < 0:
            raise ValueError("forgetting must be non-negative [1/s]")
        if self.jump_threshold <= 0 or self.jump_ratio < 1 or self.jump_confirm < 0 or self.jump_holdoff < 0:
            raise ValueError(
                "jump_threshold must be positive, jump_ratio at least 1, jump_confirm and jump_holdoff non-negative"
            )


class PerformanceIndex:
    r"""Performance index (16) of every model, integrated with the rectangle rule (exactly
    discounted with ``forgetting`` > 0)."""

    def __init__(self, n_models: int, params: SwitchingParams, kernels: Kernels | None = None) -> None:
        """Sets it up for ``n_models`` models; ``kernels`` (:mod:`controllers.kernels`): the index
        and the integral's step without forgetting compiled, the same bits."""
        self.params = params
        self._kernels = kernels
        self.integral = np.zeros(n_models)
        self._elapsed = 0.0  # [s] since the start or the last reset
        self._decay = 1.0
        self._gain = 0.0
        self._dt = 0.0

    def evaluate(self, errors: FloatArray) -> FloatArray:
        r""":math:`J_j` at the current step from :math:`\omega_j` (N, 12); does not advance."""
        return self.evaluate_squared(np.einsum("ij,ij->i", errors, errors))

    def evaluate_squared(self, sq: FloatArray) -> FloatArray:
        r""":math:`J_j` from :math:`\|\omega_j\|^2`, shape (N,) (kept for :meth:`advance`); does not advance."""
        self._last_sq = sq
        if self._kernels is not None:
            J = np.empty(sq.shape[0])
            self._kernels.index_value(sq, self.integral, self.params.alpha, self.params.beta, J)
            return J
        return self.params.alpha * sq + self.params.beta * self.integral

    def advance(self, dt: float) -> None:
        r"""Adds :math:`\|\omega_j\|^2\,\Delta t` of the last :meth:`evaluate` to the integral
        (with forgetting: :math:`I \leftarrow aI + \frac{1-a}{\lambda}\|\omega_j\|^2`)."""
        self._elapsed += dt
        lam = self.params.forgetting
        if lam == 0.0:
            if self._kernels is not None:
                self._kernels.index_advance(self.integral, self._last_sq, dt)
            else:
                self.integral += self._last_sq * dt
            return
        if dt != self._dt:
            self._dt, self._decay = dt, math.exp(-lam * dt)
            self._gain = -math.expm1(-lam * dt) / lam
        self.integral = self._decay * self.integral + self._gain * self._last_sq

    def mean_square(self) -> FloatArray:
        r"""Weighted mean :math:`\bar s_j` of :math:`\|\omega_j\|^2` over the window, shape (N,).

        :math:`I_j` divided by the total weight :math:`(1 - e^{-\lambda t})/\lambda` (by
        :math:`t` without forgetting); zeros before the first step.
        """
        lam, t = self.params.forgetting, self._elapsed
        if t == 0.0:
            return np.zeros_like(self.integral)
        weight = -math.expm1(-lam * t) / lam if lam > 0.0 else t
        return self.integral / weight

    def reset(self) -> None:
        """Forgets the whole past (a restart of the identification)."""
        self.integral = np.zeros_like(self.integral)
        self._elapsed = 0.0


class JumpDetector:
    """Confirms a jump of the true parameters from the selected model's windowed error."""

    def __init__(self, params: SwitchingParams, dt: float) -> None:
        self.params = params
        self.confirm_steps = max(1, math.ceil(params.jump_confirm / dt - 1e-9))
        self.holdoff_steps = math.ceil(params.jump_holdoff / dt - 1e-9)
        self.count = 0  # confirmed jumps
        self._since_restart = 0
        self._suspect = 0
        self._floor = math.inf  # least mean square since the hold-off ended

    def update(self, mean_square: float) -> bool:
        """Takes the selected model's :math:`\bar s_{j^*}`; True when a jump is confirmed now."""
        self._since_restart += 1
        p = self.params
        if not p.reseed or self._since_restart <= self.holdoff_steps:
            return False
        self._floor = min(self._floor, mean_square)
        if mean_square > p.jump_threshold**2 and mean_square > p.jump_ratio**2 * self._floor:
            self._suspect += 1
        else:
            self._suspect = 0
        if self._suspect >= self.confirm_steps:
            self.count += 1
            self._since_restart, self._suspect, self._floor = 0, 0, math.inf
            return True
        return False


class LogicSwitch:
    """The switching logic of Sec. III-B over model indices 0..N-1 (paper's 1..N)."""

    def __init__(self, params: SwitchingParams, dt: float) -> None:
        self.params = params
        self.steps_min = max(1, math.ceil(params.t_min / dt - 1e-9))
        self.current = 0
        self._candidate: int | None = None
        self._candidate_steps = 0
        self._since_switch = -1  # becomes 0 at the first update (t = 0)

    def update(self, J: FloatArray) -> bool:
        """Takes this step's performance indices and returns whether the current model changed.

        Args:
            J: performance index of every model, shape (N,).
        """
        self._since_switch += 1
        if not self.params.enabled:
            return False
        c = self.current
        threshold = J[c] - self.params.xi
        if self._candidate is not None and J[self._candidate] <= threshold:
            self._candidate_steps += 1
        else:
            best = int(J.argmin())
            if J[best] <= threshold and best != c:
                self._candidate, self._candidate_steps = best, 0
            else:
                self._candidate, self._candidate_steps = None, 0
                return False
        confirmed = self._candidate_steps >= self.steps_min
        if confirmed and self._since_switch >= self.steps_min and self._candidate is not None:
            self.current = self._candidate
            self._candidate, self._candidate_steps, self._since_switch = None, 0, 0
            return True
        return False

    def select(self, j: int) -> None:
        """Makes model j current now (a restart of the bank); it is kept for the dwell time."""
        self.current = j
        self._candidate, self._candidate_steps, self._since_switch = None, 0, 0
