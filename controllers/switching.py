r"""The performance index (16) and the logic switching mechanism of Sec. III-B.

Performance index of model j (:math:`\omega_j` a vector, so :math:`\omega_j^2` reads
:math:`\|\omega_j\|^2`):

.. math::

    J_j(t) = \alpha\|\omega_j(t)\|^2 + \beta\int_0^t \|\omega_j(\tau)\|^2 d\tau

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

__all__ = ["LogicSwitch", "PerformanceIndex", "SwitchingParams"]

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
    """

    enabled: bool = True
    alpha: float = 10.0
    beta: float = 10.0
    t_min: float = 0.001
    xi: float = 0.005

    def __post_init__(self) -> None:
        if self.alpha <= 0 or self.beta <= 0:
            raise ValueError("alpha and beta must be positive")
        if self.t_min < 0 or self.xi < 0:
            raise ValueError("t_min and xi must be non-negative")


class PerformanceIndex:
    r"""Performance index (16) of every model, integrated with the rectangle rule."""

    def __init__(self, n_models: int, params: SwitchingParams) -> None:
        self.params = params
        self.integral = np.zeros(n_models)

    def evaluate(self, errors: FloatArray) -> FloatArray:
        r""":math:`J_j` at the current step from :math:`\omega_j` (N, 12); does not advance."""
        sq = np.einsum("ij,ij->i", errors, errors)
        self._last_sq = sq
        return self.params.alpha * sq + self.params.beta * self.integral

    def advance(self, dt: float) -> None:
        r"""Adds :math:`\|\omega_j\|^2\,\Delta t` of the last :meth:`evaluate` to the integral."""
        self.integral += self._last_sq * dt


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
            best = int(np.argmin(J))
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
