"""The world a MuJoCo plant can simulate: positions within :data:`MAX_POSITION` of the origin.

MuJoCo refuses larger numbers: ``mj_step`` warns (``mjWARN_BADQPOS``) and resets the state once
a coordinate passes ``mjMAXVAL`` = 1e10, so a transport that starts or must fly beyond it cannot
be run. The scene's set-up computes with the squares of the world's size (the camera's framing),
and those overflow near 1e154 m, with numpy warnings before any message. So a MuJoCo kind refuses
such a scenario when it is read, naming the key. The point-mass plant has no such limit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mj_transport.errors import ScenarioError

if TYPE_CHECKING:
    from mj_transport.scenario import Scenario

__all__ = ["MAX_POSITION", "check_extent"]

MAX_POSITION = 1e10
"""[m] MuJoCo's ``mjMAXVAL``: the largest coordinate it simulates."""


def check_extent(scenario: Scenario) -> None:
    """Refuses start and goal points, and obstacles (centre plus radius), beyond :data:`MAX_POSITION`.

    Raises:
        ScenarioError: naming ``transport.start``, ``transport.goal`` or ``obstacles[i]``.
    """
    tr = scenario.transport
    for key, points in (("transport.start", tr.start), ("transport.goal", tr.goal)):
        far = max(abs(c) for p in points for c in p)
        if far > MAX_POSITION:
            raise ScenarioError(
                key,
                [list(p) for p in points],
                f"a coordinate of {far:.3g} m: MuJoCo simulates positions within {MAX_POSITION:.0e} m of the "
                'origin (mjMAXVAL); plant.kind = "pointmass" has no such limit',
            )
    for i, obstacle in enumerate(scenario.obstacles):
        far = max(abs(c) for c in obstacle.center) + obstacle.radius
        if not math.isfinite(far) or far > MAX_POSITION:
            raise ScenarioError(
                f"obstacles[{i}]",
                {"center": list(obstacle.center), "radius": obstacle.radius},
                f"it reaches {far:.3g} m from the origin along an axis: MuJoCo simulates positions within "
                f"{MAX_POSITION:.0e} m (mjMAXVAL)",
            )
