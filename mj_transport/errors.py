"""The project's own error types."""

from __future__ import annotations

__all__ = ["MjTransportError", "ScenarioError"]


class MjTransportError(Exception):
    """Base of the errors that the command line reports as one line."""


class ScenarioError(MjTransportError, ValueError):
    """A scenario field is missing, malformed or out of range; the message names it."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field}: got {value!r}; {allowed}")
