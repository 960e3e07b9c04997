"""Checks shared by the configuration dataclasses: errors name the field and the bad value."""

from __future__ import annotations

import math

__all__ = ["require_positive"]


def require_positive(owner: str, **values: float) -> None:
    """Raise ``ValueError`` naming ``owner.field`` for any value that is not a finite number > 0."""
    for name, value in values.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}.{name} must be a positive finite number, got {value!r}")
