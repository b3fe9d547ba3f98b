"""Pure computation: static maps, identification, inverse filters, control laws (Sections II-III)."""
from .errors import ControllerError, IdentificationError, LawError, ModelError

__all__ = ["ControllerError", "IdentificationError", "LawError", "ModelError"]
