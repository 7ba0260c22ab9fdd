r"""Disturbances and the true parameters as functions of time, owned by the plant.

Every plant builds one :class:`Disturbances` from its scenario and asks it, at control step
:math:`k` (time :math:`t_k = k\,\Delta t`), for what the world does beyond the controller's model:

* the true drag :math:`\theta(t_k)`: ``plant.drag`` until the first time of ``plant.drag_schedule``,
  then each scheduled value from its time on (piecewise constant);
* the disturbance force on each drone, world frame, held over the step:
  :math:`w + g_k` with ``plant.wind`` :math:`w` and the gust :math:`g_k`, an Ornstein-Uhlenbeck
  process independent per drone and axis, sampled exactly at the control step,

  .. math::

      g_{k+1} = a\,g_k + \sigma\sqrt{1-a^2}\,\xi_k,\qquad a = e^{-\Delta t/\tau},\quad
      \xi_k \sim \mathcal N(0, I_6),\quad g_0 \sim \mathcal N(0, \sigma^2 I_6),

  stationary with standard deviation :math:`\sigma` (``plant.gust.intensity``) and correlation
  time :math:`\tau` (``plant.gust.time_constant``);
* the applied input: the commanded :math:`u` delayed by :math:`d` whole control steps
  (``plant.input_delay``; zero input before the first command arrives) and passed through a
  first-order lag of time constant :math:`\tau_a` (``plant.actuator_tau``), discretised exactly
  for an input held over the step:
  :math:`u^a_k = u^a_{k-1} + (1 - e^{-\Delta t/\tau_a})(u_{k-d} - u^a_{k-1})`, :math:`u^a_{-1} = 0`;
* the measured state :math:`y_k = x_k + n_k`, Gaussian noise of standard deviation
  ``plant.sensor_noise.position`` on both positions and ``.velocity`` on both velocities: the
  controller sees :math:`y`; metrics, contacts and clearances use :math:`x`.

All random sequences are drawn at construction from independent streams of
``numpy.random.SeedSequence(plant.seed)`` (gust, noise), so turning one disturbance on does not
change another, and the same seed gives the same run bit for bit. With every key at its default
the plant's arithmetic is exactly the undisturbed one (no term is added).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from mj_transport.scenario import PlantConfig

__all__ = ["Disturbances", "Gust", "SensorNoise"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Gust:
    """Ornstein-Uhlenbeck gust force on each drone.

    Attributes:
        intensity: stationary standard deviation per drone and axis [N]; 0 turns it off.
        time_constant: correlation time tau [s].
    """

    intensity: float = 0.0
    time_constant: float = 1.0


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian noise on the state the controller sees.

    Attributes:
        position: standard deviation on each position component [m].
        velocity: standard deviation on each velocity component [m/s].
    """

    position: float = 0.0
    velocity: float = 0.0


class Disturbances:
    """The time-varying truth and disturbances of one run (see the module docstring).

    Attributes:
        steps: number of control steps K.
        dt: control step [s].
        theta_steps: true drag at every step, shape (K, 6) [N s/m].
        drag_changes: the steps whose true drag differs from the step before's (step 0: from
            ``drag``), where a plant rewrites its drag.
        force_steps: disturbance force at every step, drone 1 then drone 2, shape (K, 6) [N].
        noise: measurement noise of every state, shape (K + 1, 12), or None.
        delay_steps: input delay d [control steps].
        shapes_input: the applied input differs from the commanded one (delay or lag).
    """

    def __init__(
        self,
        *,
        drag: tuple[float, ...],
        drag_schedule: tuple[tuple[float, tuple[float, ...]], ...],
        wind: tuple[float, float, float],
        gust: Gust,
        sensor_noise: SensorNoise,
        actuator_tau: float,
        input_delay: float,
        seed: int,
        dt: float,
        steps: int,
    ) -> None:
        """Draws every random sequence of the run.

        Args:
            drag: true theta before the schedule's first time, shape (6,) [N s/m].
            drag_schedule: ``(t, theta)`` pairs in increasing time [s], [N s/m].
            wind: constant force on each drone [N].
            gust: the gust process.
            sensor_noise: the measurement noise.
            actuator_tau: lag time constant [s] (0: none).
            input_delay: delay [s], a whole number of control steps.
            seed: seed of every random stream.
            dt: control step [s].
            steps: number of control steps.
        """
        self.steps, self.dt = steps, dt
        t = np.arange(steps) * dt
        theta = np.tile(np.asarray(drag, dtype=float), (steps, 1))
        for t_switch, value in drag_schedule:
            theta[t >= t_switch - 1e-9 * dt] = value
        self.theta_steps = theta
        # A set lookup a step where a plant compared the arrays (2-3 us a step on drag_jump).
        before = np.vstack((np.asarray(drag, dtype=float)[None], theta[:-1]))
        self.drag_changes = frozenset(np.flatnonzero((theta != before).any(axis=1)).tolist())
        self.wind = np.asarray(wind, dtype=float)
        force = np.tile(np.concatenate((self.wind, self.wind)), (steps, 1))
        self.gusty = gust.intensity > 0.0
        self.noisy = sensor_noise.position > 0.0 or sensor_noise.velocity > 0.0
        if self.gusty or self.noisy:  # numpy.random is imported only where it draws (start-up)
            gust_seq, noise_seq = np.random.SeedSequence(seed).spawn(2)
        if self.gusty:
            force += _ornstein_uhlenbeck(np.random.default_rng(gust_seq), gust, dt, steps)
        self.force_steps = force
        self.noise: FloatArray | None = None
        if self.noisy:
            scale = np.array([sensor_noise.position] * 3 + [sensor_noise.velocity] * 3)
            rng = np.random.default_rng(noise_seq)
            self.noise = rng.standard_normal((steps + 1, 12)) * np.tile(scale, 2)
        self.delay_steps = round(input_delay / dt)
        self.lag = 1.0 - math.exp(-dt / actuator_tau) if actuator_tau > 0.0 else 1.0
        self.shapes_input = self.delay_steps > 0 or self.lag < 1.0  # fixed for the run
        self.reset()

    @classmethod
    def from_plant_config(cls, plant: PlantConfig, dt: float, steps: int) -> Disturbances:
        """The disturbances of a :class:`~mj_transport.scenario.PlantConfig`."""
        return cls(
            drag=plant.drag,
            drag_schedule=plant.drag_schedule,
            wind=plant.wind,
            gust=plant.gust,
            sensor_noise=plant.sensor_noise,
            actuator_tau=plant.actuator_tau,
            input_delay=plant.input_delay,
            seed=plant.seed,
            dt=dt,
            steps=steps,
        )

    def reset(self) -> None:
        """Back to step 0 (empty delay line, zero lag state)."""
        self._queue: deque[FloatArray] = deque(np.zeros(6) for _ in range(self.delay_steps))
        self._applied = np.zeros(6)
        self.last_applied = self._applied

    def theta(self, k: int) -> FloatArray:
        """True drag during step k, shape (6,) [N s/m] (the last value past the end)."""
        return self.theta_steps[min(k, self.steps - 1)]

    def force(self, k: int) -> FloatArray:
        """Disturbance force on drone 1 then drone 2 during step k, shape (6,) [N]."""
        return self.force_steps[min(k, self.steps - 1)]

    def apply(self, u: FloatArray) -> FloatArray:
        """The input applied this step for the command ``u`` (delay, then lag), shape (6,)."""
        if not self.shapes_input:
            self.last_applied = u
            return u
        if self.delay_steps:
            self._queue.append(np.array(u, dtype=float))
            u = self._queue.popleft()
        if self.lag < 1.0:
            self._applied = self._applied + self.lag * (u - self._applied)
        else:
            self._applied = np.array(u, dtype=float)
        self.last_applied = self._applied.copy()
        return self.last_applied

    def measure(self, x: FloatArray, k: int) -> FloatArray:
        """The state the controller sees at state index k (``x`` itself when noise is off)."""
        if self.noise is None:
            return x
        return x + self.noise[min(k, self.steps)]


def _ornstein_uhlenbeck(rng: np.random.Generator, gust: Gust, dt: float, steps: int) -> FloatArray:
    """Exact samples of the stationary OU process at the control steps, shape (steps, 6) [N]."""
    a = math.exp(-dt / gust.time_constant)
    b = gust.intensity * math.sqrt(1.0 - a * a)
    xi = rng.standard_normal((steps, 6))
    g = np.empty((steps, 6))
    g[0] = gust.intensity * xi[0]
    for k in range(1, steps):
        g[k] = a * g[k - 1] + b * xi[k]
    return g
