"""Error tree of the controller package."""
from __future__ import annotations

__all__ = ["ControllerError", "IdentificationError", "ModelError", "LawError"]


class ControllerError(ValueError):
    """Root of all controller errors."""


class IdentificationError(ControllerError):
    """Calibration data cannot give a model; the message names the segment and the problem."""

    def __init__(self, message: str, segment: str | None = None):
        self.segment = segment
        super().__init__(f"{segment}: {message}" if segment else message)


class ModelError(ControllerError):
    """A model's parameters or model file are invalid (unstable, wrong shape, ...)."""


class LawError(ControllerError):
    """A control law cannot be built from the given models or settings."""
