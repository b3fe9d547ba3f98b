"""One check for the controller's numeric parameters: a finite number greater than zero."""
from __future__ import annotations

import math

from .errors import ControllerError, ModelError


def positive(owner: str, name: str, value: object, *, what: str = "number", unit: str = "",
             error: type[ControllerError] = ModelError) -> float:
    """``float(value)`` when it is finite and > 0; otherwise ``error`` naming ``owner`` and ``name``.

    Messages read ``"<owner> <name>: not a number (...)"`` or
    ``"<owner> <name>: must be a finite <what> > 0<unit>, got <value>"``.
    """
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise error(f"{owner} {name}: not a number ({value!r})") from exc
    if not math.isfinite(number) or number <= 0.0:
        raise error(f"{owner} {name}: must be a finite {what} > 0{unit}, got {number}")
    return number
