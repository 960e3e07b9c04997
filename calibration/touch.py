"""Touch panel calibration: raw ADC values of a 4-wire resistive panel to plate metres.

A panel reads ``raw = full_scale · (offset + gain · s)`` along each axis with its own gain and
offset, bent near the edges (1-2 % of the side) and a little across (the bus bars'
pincushion). :func:`fit_touch` fits the map from touches at known points (the ball set down on
marks of known plate-frame position, each the mean of its readings): with 3 or more points an
affine map, with at least 9 a full quadratic, with at least 15 a cubic, each in both raw
values together, by least squares. The fit's residual at every point is in the report; the map
is :class:`TouchCalibration`, the calibration file's ``touch`` section::

    "touch": {"full_scale": 1023, "degree": 3, "coef_x": [...], "coef_y": [...],
              "residual_rms_m": 0.0004, "residual_max_m": 0.0009, "points": 25,
              "pressure_min": 64}

Pure numpy: deploy maps every reading through :meth:`TouchCalibration.to_plate`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ballplate.calibration.errors import CalibrationError

__all__ = ["MIN_POINTS_FOR_DEGREE", "TouchCalibration", "TouchFit", "TouchPoint",
           "average_touches", "fit_touch", "grid_points"]

MIN_POINTS_FOR_DEGREE = {1: 3, 2: 9, 3: 15}
"""Fewest points each polynomial degree is fitted from (3, 6, 10 terms: at least 1.5 points a
term beyond the affine map, so a bad point shows in the residuals instead of being fitted)."""


def _terms(degree: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The polynomial terms ``u^i v^j``, ``i + j <= degree``, as columns."""
    cols = [u ** (d - j) * v ** j for d in range(degree + 1) for j in range(d + 1)]
    return np.stack(cols, axis=-1)


@dataclass(frozen=True)
class TouchCalibration:
    """The map from raw panel values to plate-frame metres (the file's ``touch`` section)."""

    full_scale: int
    """The ADC's largest value (1023 for 10 bits)."""
    degree: int
    """Polynomial degree of the map (1: affine, 2, 3)."""
    coef_x: tuple[float, ...]
    """Coefficients of x (metres) over the terms ``u^i v^j`` of the raw values scaled to
    ``[-1, 1]`` (``u = 2 raw_x / full_scale - 1``), ordered by degree, then by the power of v."""
    coef_y: tuple[float, ...]
    """Coefficients of y, likewise."""
    residual_rms_m: float = 0.0
    """RMS distance between the known points and where the map puts their readings (m)."""
    residual_max_m: float = 0.0
    """Largest such distance (m)."""
    points: int = 0
    """How many known points the map was fitted from."""
    pressure_min: int = 64
    """Pressure from which the firmware flags a touch (ADC counts; informative)."""

    def __post_init__(self) -> None:
        if (isinstance(self.full_scale, bool) or not isinstance(self.full_scale, int)
                or not 255 <= self.full_scale <= 65535):
            raise CalibrationError(f"touch.full_scale = {self.full_scale!r} must be an integer "
                                   f"in 255..65535 (1023 for a 10-bit ADC)")
        if self.degree not in MIN_POINTS_FOR_DEGREE:
            raise CalibrationError(f"touch.degree = {self.degree!r} must be 1, 2 or 3")
        n = (self.degree + 1) * (self.degree + 2) // 2
        for name in ("coef_x", "coef_y"):
            coef = tuple(float(c) for c in getattr(self, name))
            if len(coef) != n or not all(math.isfinite(c) for c in coef):
                raise CalibrationError(f"touch.{name} must hold {n} finite numbers for degree "
                                       f"{self.degree}, got {getattr(self, name)!r}")
            object.__setattr__(self, name, coef)
        for name in ("residual_rms_m", "residual_max_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise CalibrationError(f"touch.{name} = {value!r} must be a number >= 0")

    def to_plate(self, raw_x: Any, raw_y: Any) -> tuple[Any, Any]:
        """Plate-frame metres of raw values (scalars or arrays)."""
        u = 2.0 * np.asarray(raw_x, float) / self.full_scale - 1.0
        v = 2.0 * np.asarray(raw_y, float) / self.full_scale - 1.0
        t = _terms(self.degree, u, v)
        x, y = t @ np.asarray(self.coef_x), t @ np.asarray(self.coef_y)
        if np.ndim(x) == 0:
            return float(x), float(y)
        return x, y

    def to_dict(self) -> dict[str, Any]:
        """JSON form of the section."""
        return {"full_scale": self.full_scale, "degree": self.degree,
                "coef_x": list(self.coef_x), "coef_y": list(self.coef_y),
                "residual_rms_m": self.residual_rms_m, "residual_max_m": self.residual_max_m,
                "points": self.points, "pressure_min": self.pressure_min}

    @classmethod
    def from_dict(cls, data: Any) -> TouchCalibration:
        """Read the section back.

        Raises:
            CalibrationError: a missing or unknown key, or a bad value (named).
        """
        if not isinstance(data, dict):
            raise CalibrationError(f"the touch section must be an object, found "
                                   f"{type(data).__name__}")
        keys = {"full_scale", "degree", "coef_x", "coef_y", "residual_rms_m", "residual_max_m",
                "points", "pressure_min"}
        unknown = sorted(set(data) - keys)
        if unknown:
            raise CalibrationError(f"touch section: unknown key(s) {unknown}")
        missing = sorted({"full_scale", "degree", "coef_x", "coef_y"} - set(data))
        if missing:
            raise CalibrationError(f"touch section lacks {', '.join(missing)}: re-run "
                                   f"`ballplate-calibrate touch`")
        try:
            return cls(**data)
        except TypeError as exc:
            raise CalibrationError(f"touch section: {exc}") from None


@dataclass(frozen=True)
class TouchPoint:
    """A known point and the panel's mean reading there."""

    x_m: float
    y_m: float
    raw_x: float
    raw_y: float


@dataclass(frozen=True)
class TouchFit:
    """A fitted map and how well it fits its points."""

    calibration: TouchCalibration
    residuals_m: tuple[float, ...]
    """Distance from each known point to where the map puts its reading (m), in input order."""

    def report(self, points: Sequence[TouchPoint]) -> str:
        """A few lines for a person: the map's degree and the residual at every point."""
        c = self.calibration
        kind = {1: "affine", 2: "quadratic", 3: "cubic"}[c.degree]
        lines = [f"touch map: {kind} (degree {c.degree}) from {c.points} points; residual RMS "
                 f"{c.residual_rms_m * 1e3:.2f} mm, max {c.residual_max_m * 1e3:.2f} mm"]
        for p, r in zip(points, self.residuals_m, strict=True):
            lines.append(f"  ({p.x_m * 1e3:7.1f}, {p.y_m * 1e3:7.1f}) mm  raw ({p.raw_x:7.1f}, "
                         f"{p.raw_y:7.1f})  residual {r * 1e3:5.2f} mm")
        return "\n".join(lines)


def grid_points(half_x_m: float, half_y_m: float, n: int = 5) -> list[tuple[float, float]]:
    """An ``n`` × ``n`` grid of known points over ``[-half, half]`` on both axes (metres)."""
    if n < 2:
        raise CalibrationError(f"a grid needs at least 2 points a side, got {n}")
    xs = np.linspace(-half_x_m, half_x_m, n)
    ys = np.linspace(-half_y_m, half_y_m, n)
    return [(float(x), float(y)) for y in ys for x in xs]


def average_touches(x_m: float, y_m: float, readings: Iterable[tuple[int, int, bool]],
                    full_scale: int, min_touched: int = 5) -> TouchPoint:
    """The mean of the touched readings ``(raw_x, raw_y, touched)`` taken with the ball at
    ``(x_m, y_m)``.

    Raises:
        CalibrationError: fewer than ``min_touched`` of them were touches (a panel that never
            reports a touch: wiring, pull-downs or a ball too light), or a value is outside the
            ADC's range.
    """
    rows = list(readings)
    touched = [(rx, ry) for rx, ry, t in rows if t]
    if len(touched) < min_touched:
        raise CalibrationError(
            f"the panel reported {len(touched)} touches in {len(rows)} readings with the ball "
            f"at ({x_m * 1e3:.1f}, {y_m * 1e3:.1f}) mm, fewer than {min_touched}: check the "
            f"panel's wiring and pull-downs and that the ball is heavy enough to press it "
            f"(docs/hardware.md)")
    arr = np.asarray(touched, float)
    _check_range(arr, full_scale, f"at ({x_m * 1e3:.1f}, {y_m * 1e3:.1f}) mm")
    return TouchPoint(float(x_m), float(y_m), float(arr[:, 0].mean()), float(arr[:, 1].mean()))


def _check_range(raw: np.ndarray, full_scale: int, where: str) -> None:
    bad = (raw < 0) | (raw > full_scale) | ~np.isfinite(raw)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise CalibrationError(f"raw_{'xy'[j]} = {raw[i, j]:g} {where} is outside the ADC's "
                               f"range 0..{full_scale}: wrong --adc-bits, or not raw values")


def fit_touch(points: Sequence[TouchPoint], full_scale: int = 1023,
              degree: int | None = None, pressure_min: int | None = None) -> TouchFit:
    """Fit the raw-to-metres map from known points.

    ``degree`` None takes the highest the number of points allows
    (:data:`MIN_POINTS_FOR_DEGREE`).

    Raises:
        CalibrationError: fewer than 3 points, known points on one line, readings that do not
            span a plane (the panel read the same everywhere), a value outside the ADC's range,
            or a degree the points cannot support.
    """
    pts = list(points)
    if len(pts) < 3:
        raise CalibrationError(f"a touch calibration needs at least 3 known points, got "
                               f"{len(pts)}")
    known = np.array([(p.x_m, p.y_m) for p in pts], float)
    raw = np.array([(p.raw_x, p.raw_y) for p in pts], float)
    _check_range(raw, full_scale, "at a known point")
    if _spans_plane(known) is False:
        raise CalibrationError(f"the {len(pts)} known points lie on one line: a map needs "
                               f"points that span the plate (at least 3 not in a row)")
    if _spans_plane(raw / full_scale) is False:
        raise CalibrationError("the panel's readings lie on one line (or are all the same) "
                               "although the points do not: a layer is not driven or not "
                               "read; check the wiring (docs/hardware.md)")
    if degree is None:
        degree = max(d for d, n in MIN_POINTS_FOR_DEGREE.items() if len(pts) >= n)
    elif degree not in MIN_POINTS_FOR_DEGREE:
        raise CalibrationError(f"degree {degree!r} must be 1, 2 or 3")
    elif len(pts) < MIN_POINTS_FOR_DEGREE[degree]:
        raise CalibrationError(f"degree {degree} needs at least {MIN_POINTS_FOR_DEGREE[degree]} "
                               f"points, got {len(pts)}")
    u = 2.0 * raw[:, 0] / full_scale - 1.0
    v = 2.0 * raw[:, 1] / full_scale - 1.0
    t = _terms(degree, u, v)
    coef, *_ = np.linalg.lstsq(t, known, rcond=None)
    resid = np.hypot(*(t @ coef - known).T)
    cal = TouchCalibration(full_scale, degree, tuple(coef[:, 0]), tuple(coef[:, 1]),
                           float(np.sqrt(np.mean(resid ** 2))), float(resid.max()), len(pts),
                           (full_scale + 1) >> 4 if pressure_min is None else pressure_min)
    return TouchFit(cal, tuple(float(r) for r in resid))


def _spans_plane(xy: np.ndarray) -> bool:
    """False when the points lie on one line (relative to their spread)."""
    centred = xy - xy.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return bool(s[0] > 0 and s[-1] / s[0] > 1e-3)
