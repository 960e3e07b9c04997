"""The ball's colour as an HSV range (OpenCV units: H 0–179, S and V 0–255).

A hue range whose lower bound is above its upper bound wraps through 0 (red balls). The range is
measured from one or several sample frames and a point or region on the ball in each: the sample
is grown over the whole visible ball (dark limb included, specular highlight left out), and robust
percentiles of the sampled pixels are widened by margins, so shading and lighting changes stay
inside it while the plate (low saturation) stays out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ballplate.calibration.errors import CalibrationError, CalibrationQualityError
from ballplate.calibration.values import numbers

__all__ = ["ColorCalibration", "calibrate_color", "color_range", "hsv_mask", "sample_ball_pixels"]


@dataclass(frozen=True)
class ColorCalibration:
    """The HSV range that counts as "ball"."""

    hsv_lower: tuple[int, int, int]
    """Lower bound (H, S, V), OpenCV units (H 0–179, S and V 0–255)."""
    hsv_upper: tuple[int, int, int]
    """Upper bound (H, S, V); H below ``hsv_lower[0]`` means the hue range wraps through 0."""

    def __post_init__(self) -> None:
        lo = tuple(int(v) for v in self.hsv_lower)
        hi = tuple(int(v) for v in self.hsv_upper)
        object.__setattr__(self, "hsv_lower", lo)
        object.__setattr__(self, "hsv_upper", hi)
        if len(lo) != 3 or len(hi) != 3:
            raise CalibrationError(f"color.hsv_lower/hsv_upper must be 3 numbers each, "
                                   f"got {lo!r}, {hi!r}")
        for name, bound in (("hsv_lower", lo), ("hsv_upper", hi)):
            if not (0 <= bound[0] <= 179 and 0 <= bound[1] <= 255 and 0 <= bound[2] <= 255):
                raise CalibrationError(f"color.{name} {bound!r} is outside H 0-179, S 0-255, "
                                       f"V 0-255 (OpenCV HSV units)")
        if lo[1] > hi[1] or lo[2] > hi[2]:
            raise CalibrationError(f"color range is empty: S or V lower bound above upper "
                                   f"({lo!r} > {hi!r})")
        if hi[1] - lo[1] < 10 or hi[2] - lo[2] < 10:
            raise CalibrationError(f"color range {lo!r}..{hi!r} is narrower than 10 in S or V: "
                                   f"no real ball stays inside it; re-run "
                                   f"`ballplate-calibrate color`")

    @property
    def wraps(self) -> bool:
        """True when the hue range runs through 0 (e.g. 170..10 for red)."""
        return self.hsv_lower[0] > self.hsv_upper[0]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form of this section."""
        return {"hsv_lower": list(self.hsv_lower), "hsv_upper": list(self.hsv_upper)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ColorCalibration:
        """From the JSON form; raises CalibrationError on a missing or bad field."""
        if not isinstance(data, dict) or "hsv_lower" not in data or "hsv_upper" not in data:
            raise CalibrationError("color section must hold hsv_lower and hsv_upper: re-run "
                                   "`ballplate-calibrate color`")
        try:
            bounds = [numbers(data[k], f"color.{k}", 3) for k in ("hsv_lower", "hsv_upper")]
            for k, values in zip(("hsv_lower", "hsv_upper"), bounds, strict=True):
                if any(v != int(v) for v in values):
                    raise CalibrationError(f"color.{k} must be three whole numbers (H 0-179, "
                                           f"S and V 0-255), found {data[k]!r}")
            return cls(tuple(int(v) for v in bounds[0]),  # type: ignore[arg-type]
                       tuple(int(v) for v in bounds[1]))  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"color section holds a value of the wrong type: {exc}") \
                from exc


def hsv_mask(hsv: np.ndarray, color: ColorCalibration) -> np.ndarray:
    """Binary mask (uint8 0/255) of the pixels of an HSV image inside the colour range."""
    lo, hi = color.hsv_lower, color.hsv_upper
    if not color.wraps:
        return cv2.inRange(hsv, lo, hi)
    low_part = cv2.inRange(hsv, (0, lo[1], lo[2]), (hi[0], hi[1], hi[2]))
    high_part = cv2.inRange(hsv, (lo[0], lo[1], lo[2]), (179, hi[1], hi[2]))
    return cv2.bitwise_or(low_part, high_part)


def sample_ball_pixels(image_bgr: np.ndarray, point_px: Sequence[float] | None = None,
                       radius_px: float = 6.0, region_px: Sequence[int] | None = None,
                       grow: bool = True) -> np.ndarray:
    """HSV pixels (n, 3) of the ball in one frame, from a point (with radius) or region on it.

    ``region_px`` is ``(x, y, width, height)``; otherwise a disc of ``radius_px`` around
    ``point_px``. With ``grow`` the sample is grown from there over the connected pixels of
    about the same hue and saturation, so it holds the whole visible ball, its dark limb
    included: the darkest part of the ball sets the brightness floor, not the bright middle a
    click lands on. Pixels of a specular highlight (grey-white) are left out by the same rule.

    Raises:
        CalibrationError: the image is not BGR, or the point or region lies outside it.
    """
    if not isinstance(image_bgr, np.ndarray) or image_bgr.ndim != 3 or image_bgr.shape[2] != 3 \
            or image_bgr.dtype != np.uint8:
        raise CalibrationError("the colour sample must be a uint8 BGR image (H, W, 3)")
    h, w = image_bgr.shape[:2]
    seed = np.zeros((h, w), np.uint8)
    if region_px is not None:
        x, y, rw, rh = (int(v) for v in region_px)
        if rw <= 0 or rh <= 0 or x < 0 or y < 0 or x + rw > w or y + rh > h:
            raise CalibrationError(f"region {tuple(region_px)} does not lie inside the "
                                   f"{w}x{h} image")
        seed[y:y + rh, x:x + rw] = 255
    elif point_px is not None:
        px, py = float(point_px[0]), float(point_px[1])
        if not (0 <= px < w and 0 <= py < h):
            raise CalibrationError(f"point ({px}, {py}) lies outside the {w}x{h} image")
        cv2.circle(seed, (int(round(px)), int(round(py))), max(1, int(round(radius_px))), 255,
                   -1)
    else:
        raise CalibrationError("give a point on the ball or a region around it")
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    if grow:
        seed = _grow(hsv, seed)
    return hsv[seed > 0]


def _grow(hsv: np.ndarray, seed: np.ndarray, hue_tol: float = 10.0,
          sat_fraction: float = 0.6, min_value: int = 25) -> np.ndarray:
    """The seed plus the pixels connected to it of the seed's hue (± ``hue_tol``) and at least
    ``sat_fraction`` of its saturation."""
    samples = hsv[seed > 0].astype(float)
    if len(samples) < 5:
        return seed
    angles = samples[:, 0] * (2 * math.pi / 180)
    hue = math.atan2(np.sin(angles).mean(), np.cos(angles).mean()) * (180 / (2 * math.pi))
    sat = float(np.median(samples[:, 1]))
    ys, xs = np.nonzero(seed)
    extent = max(int(xs.max() - xs.min()), int(ys.max() - ys.min()), 1)
    pad = 4 * extent + 40  # the ball is at most a few seed sizes across
    x0, y0 = max(int(xs.min()) - pad, 0), max(int(ys.min()) - pad, 0)
    x1, y1 = min(int(xs.max()) + pad + 1, hsv.shape[1]), min(int(ys.max()) + pad + 1,
                                                              hsv.shape[0])
    window = hsv[y0:y1, x0:x1].astype(np.float32)
    dh = np.abs((window[..., 0] - hue + 90) % 180 - 90)
    like = (dh <= hue_tol) & (window[..., 1] >= sat_fraction * sat) & \
        (window[..., 2] >= min_value)
    like = like.astype(np.uint8)
    count, labels = cv2.connectedComponents(like, connectivity=4)
    inside = labels[seed[y0:y1, x0:x1] > 0]
    ids = np.unique(inside[inside > 0])
    grown = seed.copy()
    if len(ids):
        grown[y0:y1, x0:x1][np.isin(labels, ids)] = 255
    return grown


def color_range(samples_hsv: np.ndarray, hue_margin: int = 8, sat_margin: int = 50,
                value_fraction: float = 0.45, min_saturation: int = 70) -> ColorCalibration:
    """HSV range covering sampled ball pixels (n, 3), from one frame or several.

    The 2nd–98th percentiles of hue and saturation are widened by the margins; the value
    (brightness) floor is ``value_fraction`` of the darkest samples (1st percentile), so the
    ball stays inside the range when the light dims to that fraction (saturation and hue do not
    change with it).

    Raises:
        CalibrationQualityError: too few samples, or too grey to separate from a white plate.
    """
    samples = np.asarray(samples_hsv, dtype=float).reshape(-1, 3)
    if len(samples) < 5:
        raise CalibrationQualityError(f"only {len(samples)} pixels sampled: give a larger "
                                      f"region or radius")
    s_lo = float(np.percentile(samples[:, 1], 2))
    v_lo = float(np.percentile(samples[:, 2], 1))
    if s_lo < min_saturation:
        raise CalibrationQualityError(
            f"the sampled pixels are too grey (saturation {s_lo:.0f} < {min_saturation}): a ball "
            f"of this colour cannot be told from the plate by colour. Sample only the ball, or "
            f"use a more colourful ball")
    # Hue is an angle: measure the spread around the circular mean so red (0/179) works.
    angles = samples[:, 0] * (2 * math.pi / 180)
    mean = math.atan2(np.sin(angles).mean(), np.cos(angles).mean())
    offsets = (angles - mean + math.pi) % (2 * math.pi) - math.pi
    o_lo, o_hi = np.percentile(offsets, [2, 98]) * (180 / (2 * math.pi))
    centre = mean * (180 / (2 * math.pi))
    h_lo = int(math.floor(centre + o_lo - hue_margin)) % 180
    h_hi = int(math.ceil(centre + o_hi + hue_margin)) % 180
    lower = (h_lo, int(max(min_saturation, s_lo - sat_margin)), int(max(30, v_lo * value_fraction)))
    upper = (h_hi, 255, 255)
    return ColorCalibration(lower, upper)


def calibrate_color(image_bgr: np.ndarray, point_px: Sequence[float] | None = None,
                    radius_px: float = 6.0, region_px: Sequence[int] | None = None,
                    hue_margin: int = 8, sat_margin: int = 50, value_fraction: float = 0.45,
                    min_saturation: int = 70, grow: bool = True) -> ColorCalibration:
    """HSV range of the ball from a sample frame and a point (with radius) or region on it
    (:func:`sample_ball_pixels`, then :func:`color_range`).

    Raises:
        CalibrationError: bad image, point or region.
        CalibrationQualityError: the sample is too small or too grey to separate from a white
            plate.
    """
    samples = sample_ball_pixels(image_bgr, point_px, radius_px, region_px, grow)
    return color_range(samples, hue_margin, sat_margin, value_fraction, min_saturation)
