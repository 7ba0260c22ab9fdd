"""The controller step's shortcuts against the plain computation they replace, on random states."""

from __future__ import annotations

import numpy as np
import pytest

import controllers.transport_controller as tc
from controllers import TransportController
from mj_transport.loop import simulate
from mj_transport.scenario import load_scenario


def test_closed_form_shortcut_equals_the_clip_slack_and_dual_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """A closed-form safety-filter solution taken as is gives the step the clip, slack floor and dual
    test would: two controllers, one with the shortcut switched off, stay equal bit for bit on
    recorded states with random perturbations (closed-form and OSQP steps both occur)."""
    sc = load_scenario("paper", {"plant.kind": "pointmass", "duration": 8.0})
    xs = np.asarray(simulate(sc)["x"])
    config = sc.controller_config(sc.believed_masses(), 0.0)
    fast = TransportController(config, xs[0], sc.control_dt)
    plain = TransportController(config, xs[0], sc.control_dt)
    rng = np.random.default_rng(11)
    closed = 0
    for k, x in enumerate(xs[:-1]):
        x = x + rng.normal(scale=0.02, size=12) * (k % 3 == 0)
        a = fast.step(x)
        monkeypatch.setattr(tc, "CLOSED_FORM", "never matches")
        b = plain.step(x)
        monkeypatch.undo()
        closed += a.acbf_active is fast._no_row_active  # the shortcut was taken
        for name in ("u", "u_ref", "acbf_slack", "acbf_active", "h", "h1", "eps", "J", "theta_hat"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} at step {k}")
        assert (a.j_star, a.phi, a.aclf_slack, a.fallback) == (b.j_star, b.phi, b.aclf_slack, b.fallback)
    assert 0 < closed < len(xs) - 1  # both paths ran
