"""Every settings dataclass of controllers/ rejects what its docstring rules out, and accepts its edges."""

from __future__ import annotations

from typing import Any

import pytest

from controllers import AcbfParams, AclfParams, EstimationParams

INVALID: list[tuple[type, dict[str, Any], str]] = [
    (AclfParams, {"clf_matrix": ((1.0, 0.5), (0.4, 1.0))}, "symmetric positive-definite"),  # not symmetric
    (AclfParams, {"clf_matrix": ((1.0, 2.0), (2.0, 1.0))}, "symmetric positive-definite"),  # indefinite
    (AclfParams, {"clf_matrix": ((1.0, 1.0), (1.0, 1.0))}, "symmetric positive-definite"),  # singular
    (AclfParams, {"c3": 0.0}, "c3, slack_penalty and combined_slack_penalty must be positive"),
    (AclfParams, {"slack_penalty": 0.0}, "c3, slack_penalty and combined_slack_penalty must be positive"),
    (AclfParams, {"combined_slack_penalty": 0.0}, "c3, slack_penalty and combined_slack_penalty must be positive"),
    (AclfParams, {"c3": 0.0, "slack_penalty": 1.0}, "c3, slack_penalty and combined_slack_penalty must be positive"),
    (AcbfParams, {"gamma": 0.0}, "gamma and alpha must be positive"),
    (AcbfParams, {"alpha": 0.0}, "gamma and alpha must be positive"),
    (AcbfParams, {"gamma": 0.0, "alpha": 1.0}, "gamma and alpha must be positive"),
    (AcbfParams, {"margin": -0.01}, "margin must be non-negative and slack_penalty positive"),
    (AcbfParams, {"slack_penalty": 0.0}, "margin must be non-negative and slack_penalty positive"),
    (EstimationParams, {"models": 0}, "models must be at least 1"),
    (EstimationParams, {"theta_min": (0.0,) * 5}, "6 components"),
    (EstimationParams, {"theta_max": (2.0,) * 7}, "6 components"),
    (EstimationParams, {"theta_min": (0.0, 0.0, 3.0, 0.0, 0.0, 0.0)}, "theta_min must not exceed theta_max"),
    (EstimationParams, {"init": "sobol"}, "init must be 'grid' or 'random'"),
    (EstimationParams, {"a0": 0.0}, "a0 must be negative"),
    (EstimationParams, {"mu": 0.0}, "mu must be positive and rho non-negative"),
    (EstimationParams, {"rho": -0.1}, "mu must be positive and rho non-negative"),
]

EDGES: list[tuple[type, dict[str, Any]]] = [
    (AclfParams, {"c3": 0.5, "slack_penalty": 0.5, "combined_slack_penalty": 0.5}),
    (AclfParams, {"clf_matrix": ((1.0, 0.0), (0.0, 0.5))}),
    (AcbfParams, {"gamma": 0.5, "alpha": 0.5, "margin": 0.0, "slack_penalty": 0.5}),
    (EstimationParams, {"models": 1, "theta_min": (1.0,) * 6, "theta_max": (1.0,) * 6, "mu": 0.5, "rho": 0.0}),
    (EstimationParams, {"a0": -0.5, "init": "random"}),
]


@pytest.mark.parametrize(("cls", "kwargs", "message"), INVALID)
def test_params_reject(cls: type, kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        cls(**kwargs)


@pytest.mark.parametrize(("cls", "kwargs"), EDGES)
def test_params_accept_their_edges(cls: type, kwargs: dict[str, Any]) -> None:
    cls(**kwargs)
