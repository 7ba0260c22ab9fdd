"""mj_transport: adaptive safe control of two-drone rigid-payload transport, in MuJoCo.

Public face: :func:`load_scenario` and :func:`bundled_scenarios` (the scenario registry),
:func:`simulate` (one experiment: a scenario in, a :class:`Run` out, with ``Run.save``/``Run.load``),
:func:`compute_metrics`, and :func:`load`, a dm_control environment of a scenario for your own
controllers. MuJoCo is imported only by what needs it, and importing the package itself loads
no numpy: every name but the errors is resolved on first use, so the command's Ctrl-C handling
(:mod:`mj_transport.__main__`) covers nearly all of its start-up.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

# Headless by default: MuJoCo and dm_control read MUJOCO_GL when they are first imported, and
# every MuJoCo import of this package comes after this line. The renderer falls back to osmesa.
os.environ.setdefault("MUJOCO_GL", "egl")

from mj_transport.errors import MjTransportError, ScenarioError

if TYPE_CHECKING:
    from mj_transport.env import load
    from mj_transport.experiment import Run, simulate
    from mj_transport.metrics import compute_metrics
    from mj_transport.scenario import Scenario, bundled_scenarios, load_scenario

__all__ = [
    "MjTransportError",
    "Run",
    "Scenario",
    "ScenarioError",
    "bundled_scenarios",
    "compute_metrics",
    "load",
    "load_scenario",
    "simulate",
]


def __getattr__(name: str) -> Any:
    # Lazy: importing the package must not import MuJoCo (the loop imports it only for the MuJoCo
    # plant, the environment always), nor numpy (the scenario module).
    if name in ("Scenario", "bundled_scenarios", "load_scenario"):
        from mj_transport import scenario

        return getattr(scenario, name)
    if name == "load":
        from mj_transport.env import load

        return load
    if name in ("simulate", "Run"):
        from mj_transport import experiment

        return getattr(experiment, name)
    if name == "compute_metrics":
        from mj_transport.metrics import compute_metrics

        return compute_metrics
    raise AttributeError(f"module 'mj_transport' has no attribute {name!r}")
