"""Strict readers for the numbers of a calibration file: a number is a JSON number.

``float(True)`` is 1.0 and ``float("0.15")`` is 0.15, so a file holding ``true`` or ``"0.15"``
where a length belongs would pass a plain ``float()``; these readers refuse both, and NaN and
infinities, with the field's name in the message.
"""

from __future__ import annotations

import math
from typing import Any

from ballplate.calibration.errors import CalibrationError

__all__ = ["number", "numbers"]


def number(value: Any, name: str) -> float:
    """``value`` as a float if it is a finite JSON number (not a bool, not a string).

    Raises:
        CalibrationError: naming ``name`` and what was found.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"{name} must be a number, found {type(value).__name__} "
                               f"{value!r}")
    try:
        out = float(value)
    except OverflowError:  # an integer too large for a float
        raise CalibrationError(f"{name} is too large a number: {str(value)[:20]}...") from None
    if not math.isfinite(out):
        raise CalibrationError(f"{name} must be finite, found {value!r}")
    return out


def numbers(value: Any, name: str, count: int | None = None) -> tuple[float, ...]:
    """A JSON list of finite numbers (``count`` of them when given).

    Raises:
        CalibrationError: not a list, the wrong length, or an element that is not a number.
    """
    if not isinstance(value, (list, tuple)):
        raise CalibrationError(f"{name} must be a list of numbers, found "
                               f"{type(value).__name__}")
    if count is not None and len(value) != count:
        raise CalibrationError(f"{name} must hold {count} numbers, found {len(value)}")
    return tuple(number(v, f"{name}[{i}]") for i, v in enumerate(value))
