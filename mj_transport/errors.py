"""The project's own error types."""

from __future__ import annotations

__all__ = ["ControllerError", "MjTransportError", "RunDivergedError", "ScenarioError", "UnusedScenarioKeyWarning"]


class MjTransportError(Exception):
    """Base of the errors that the command line reports as one line."""


class RunDivergedError(MjTransportError, RuntimeError):
    """A run stopped because the plant or the controller produced non-finite numbers; the message
    says when and what to change (:class:`~mj_transport.plants.PlantDivergedError` is one kind)."""


class ControllerError(MjTransportError, TypeError, ValueError):
    """A custom controller's step returned what the loop cannot apply (no input, the wrong shape,
    a non-finite one, or a logged field that comes and goes); the message says when and what
    came back. The controller's fault, not the plant's (a campaign counts it as ``error``, not
    ``diverged``). A TypeError and a ValueError too, as these were before."""


class ScenarioError(MjTransportError, ValueError):
    """A scenario field is missing, malformed or out of range; the message names it."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field}: got {_plain(value)!r}; {allowed}")


class UnusedScenarioKeyWarning(UserWarning):
    """A scenario key or table was checked, but the scenario's plant kind does not read it (an
    options table of another kind, ``plant.physics_dt`` on a kind without a physics step).

    Given through :mod:`warnings`, so Python's filters decide how often it shows (by default once
    per message in a process) and a user can silence it
    (``warnings.simplefilter("ignore", UnusedScenarioKeyWarning)``) or see every one (``"always"``).
    ``mj-transport`` shows each as one ``WARNING`` line, once per command.
    """


def _plain(value: object) -> object:
    """numpy scalars and arrays as Python numbers and lists, tuples as lists (a readable repr)."""
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays, without importing numpy here
    return tolist() if callable(tolist) else value
