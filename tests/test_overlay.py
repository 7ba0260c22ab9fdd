"""The HUD drawn onto frames (no OpenGL needed: the overlay is numpy and PIL)."""

from __future__ import annotations

import numpy as np
import pytest

from mj_transport.loop import RunLog, simulate
from mj_transport.render.frames import Panel, frame_times, panel
from mj_transport.render.overlay import ALERT_RGB, Overlay
from mj_transport.scenario import load_scenario


@pytest.fixture(scope="module")
def short_run() -> RunLog:
    return simulate(load_scenario("paper", {"plant.kind": "pointmass", "duration": 0.2}))


def _touching(run: RunLog, drop: tuple[str, ...] = ()) -> Panel:
    """The run's panel with obstacle 1 in contact on every step, without the series ``drop``."""
    arrays = {k: v for k, v in run.arrays.items() if k not in drop}
    arrays["contact_steps"] = np.ones((len(arrays["t"]) - 1, arrays["clearance"].shape[1]))
    arrays["contact_steps"][:, 1:] = 0
    touched = RunLog(run.scenario, arrays, run.collision_radius, run.wall_time)
    return panel(touched, frame_times(0.2, 10), "x")


def _alert_rows(overlay: Overlay, p: Panel) -> list[int]:
    """Indices of the HUD lines drawn in the alert colour on a black 640x480 frame."""
    frame = np.zeros((480, 640, 3), dtype=np.uint8)
    overlay.draw(frame, p, 0, None)
    font = overlay.font
    pad, line_h = font.size // 2, int(font.size * 1.25)
    lines, _ = overlay.lines(p, 0)
    red = []
    for n in range(len(lines)):
        band = frame[pad + n * line_h : pad + n * line_h + font.height, pad : pad + font.width(lines[n])]
        reddish = (band[..., 0] > 150) & (band[..., 1] < 0.6 * band[..., 0])
        if reddish.sum() > 20:
            red.append(n)
    return red


@pytest.mark.parametrize("drop", [(), ("j_star", "theta_hat", "phi")])
def test_the_contact_line_is_the_one_drawn_in_the_alert_colour(short_run: RunLog, drop: tuple[str, ...]) -> None:
    """A custom controller logs no theta_hat: its HUD has one line fewer above the status line,
    which was then drawn white while the line after it (or none) took the alert colour."""
    p = _touching(short_run, drop)
    overlay = Overlay(640, 480)
    lines, contact = overlay.lines(p, 0)
    assert contact and ALERT_RGB[0] > 150
    status = next(n for n, s in enumerate(lines) if s.startswith("contact: O1"))
    assert _alert_rows(overlay, p) == [status]
