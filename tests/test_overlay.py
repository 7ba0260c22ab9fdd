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


@pytest.mark.parametrize("size", [(240, 180), (360, 640), (480, 640), (640, 480)])
def test_every_hud_line_fits_a_narrow_frame(short_run: RunLog, size: tuple[int, int]) -> None:
    """The font followed the height only: a 240 px side-by-side panel or a portrait video cut
    theta_j* and phi off at the right edge (``phi = 4.8`` for 4.81x)."""
    arrays = dict(short_run.arrays)
    steps = len(arrays["t"]) - 1
    arrays["tilt_max"] = np.full((steps, 2), 0.5)  # the quadrotor's tilt line, the widest
    arrays["rotor_saturation"] = np.ones((steps, 2))
    run = RunLog(short_run.scenario, arrays, short_run.collision_radius, short_run.wall_time)
    p = panel(run, frame_times(0.2, 10), "x")
    width, height = size
    overlay = Overlay(width, height)
    lines, _ = overlay.lines(p, 0)
    pad = overlay.font.size // 2
    assert len(lines) == 5
    assert all(overlay.font.width(s) + 2 * pad <= width for s in lines), (overlay.font.size, lines)
    assert overlay.font.size >= 8


def test_a_controller_that_logs_no_acbf_rows_gets_no_acbf_line(short_run: RunLog) -> None:
    """'ACBF active: -' read as 'no row active' for a controller that logs none (a custom one, or
    the paper's without its filter logging them): the HUD says nothing of rows it was not told."""
    overlay = Overlay(640, 480)
    logged, _ = overlay.lines(panel(short_run, frame_times(0.2, 10), "x"), 0)
    assert any("ACBF active: " in line for line in logged)
    bare = RunLog(
        short_run.scenario,
        {k: v for k, v in short_run.arrays.items() if k != "acbf_active"},
        short_run.collision_radius,
        short_run.wall_time,
    )
    lines, _ = overlay.lines(panel(bare, frame_times(0.2, 10), "x"), 0)
    assert not any("ACBF" in line for line in lines)
    assert any(line.startswith("contact: none") for line in lines)


def test_a_floor_contact_is_shown_as_a_contact(short_run: RunLog) -> None:
    """A transport resting on the floor (MuJoCo's ``other_contact_steps``, which ``check`` counts as
    a violation) was drawn ``contact: none`` with no red border: the HUD saw obstacle contacts only."""
    arrays = dict(short_run.arrays)
    steps = len(arrays["t"]) - 1
    arrays["contact_steps"] = np.zeros((steps, arrays["clearance"].shape[1]))
    arrays["other_contact_steps"] = np.zeros(steps)
    arrays["other_contact_steps"][5:] = 3.0  # on the floor from the sixth step
    run = RunLog(short_run.scenario, arrays, short_run.collision_radius, short_run.wall_time)
    p = panel(run, frame_times(0.2, 10), "x")
    overlay = Overlay(640, 480)
    free, free_contact = overlay.lines(p, 0)
    assert not free_contact and any(s.startswith("contact: none") for s in free)
    lines, contact = overlay.lines(p, 1)  # t = 0.1 s: the floor touched
    assert contact
    assert any(s.startswith("contact: floor") for s in lines)
    frame = np.zeros((480, 640, 3), dtype=np.uint8)
    overlay.draw(frame, p, 1, None)
    assert (frame[0, :, 0] == 255).all() and (frame[0, :, 1] == 0).all()  # the red border
