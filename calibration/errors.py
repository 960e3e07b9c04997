"""The calibration error tree: every failure of a calibration step or file is one of these."""

from __future__ import annotations

__all__ = ["CalibrationError", "CalibrationFileError", "CalibrationQualityError",
           "ServoRangeError"]


class CalibrationError(Exception):
    """Base of all calibration errors; the message says what was expected, found, and what to do."""


class CalibrationFileError(CalibrationError):
    """A calibration file is missing, malformed, of another schema version, or holds bad values."""


class CalibrationQualityError(CalibrationError):
    """A calibration step ran but its data are too poor to trust (too few images, error too big)."""


class ServoRangeError(CalibrationError):
    """A tilt or servo angle lies outside what the mechanism can reach."""
