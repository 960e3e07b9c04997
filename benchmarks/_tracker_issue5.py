# ruff: noqa
# The tracker as issue 5 left it (commit 8475270), kept unchanged as the baseline of
# benchmarks/bench_vision.py. Not part of the package.
"""Finding the ball in a camera frame, and turning its pixel position into plate metres.

:func:`detect_ball` is a pure function of one frame: colour threshold in HSV, morphological
opening (specks) and closing (the highlight's hole), external contours gated by area and
circularity, and a sub-pixel centre. The centre is the centroid (image moments) of the blob when
the blob is a full disc; when something covers part of the ball (the plate rim, a hand, a servo
arm) the blob is a disc with a chord cut off and its centroid moves away from the cut, so then the
centre comes from a circle fitted to the outline without the points that lie inside the circle
(the occluder's edge); it stays within about a pixel of the true centre with 40 % of the diameter
hidden.

Search: with a predicted position, only a window around it is examined (region-of-interest mode);
without one, or when the window holds no ball, the whole frame is searched at half resolution and
the best candidate refined in a full-resolution window. "Not found" is a :class:`Detection` with
``found=False``, never an exception; a frame that is not an image raises :class:`FrameError`.

:class:`BallLocator` combines the tracker with a :class:`~ballplate.calibration.file.Calibration`:
it keeps
the prediction between frames, undistorts the centre and intersects its ray with the plane one ball
radius above the (tilted) plate (:func:`ballplate.calibration.plate.pixel_to_plate`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from ballplate.calibration.color import ColorCalibration, hsv_mask
from ballplate.calibration.file import Calibration
from ballplate.calibration.plate import detect_plate_pose_aruco, pixel_to_plate, plate_to_pixel

__all__ = ["BallLocator", "BallMeasurement", "Detection", "FrameError", "TrackerConfig",
           "detect_ball", "validate_frame"]


class FrameError(ValueError):
    """A frame is not a usable image (wrong type, shape, dtype, or empty)."""


@dataclass(frozen=True)
class TrackerConfig:
    """Colour range, blob gates and search windows of the ball tracker."""

    color: ColorCalibration
    """HSV range of the ball."""
    min_radius_px: float = 4.0
    """Smallest apparent ball radius accepted (pixels)."""
    max_radius_px: float = 80.0
    """Largest apparent ball radius accepted (pixels)."""
    expected_radius_px: float | None = None
    """Typical apparent radius (pixels), used to score candidates; None to not score size."""
    min_circularity: float = 0.55
    """Smallest ``4π·area/perimeter²`` of a blob (1 for a disc, ~0.2 for a 1:10 strip)."""
    min_visible_fraction: float = 0.45
    """Smallest blob area relative to the disc of its enclosing circle (occlusion limit)."""
    roi_half_size_px: int = 48
    """Half side of the search window around a predicted position (pixels)."""
    coarse_scale: int = 2
    """Full-frame search runs at 1/coarse_scale resolution before refining (1 = full)."""
    morph_kernel_px: int = 3
    """Side of the elliptical kernel for opening and closing the mask (pixels, odd)."""
    min_confidence: float = 0.3
    """Detections with a lower confidence count as not found."""

    def __post_init__(self) -> None:
        if not isinstance(self.color, ColorCalibration):
            raise ValueError(f"TrackerConfig.color must be a ColorCalibration, "
                             f"got {type(self.color).__name__}")
        if not (0 < self.min_radius_px < self.max_radius_px):
            raise ValueError(f"TrackerConfig radius gates must satisfy 0 < min_radius_px < "
                             f"max_radius_px, got {self.min_radius_px!r}, {self.max_radius_px!r}")
        if self.expected_radius_px is not None and not (
                self.min_radius_px <= self.expected_radius_px <= self.max_radius_px):
            raise ValueError(f"TrackerConfig.expected_radius_px {self.expected_radius_px!r} lies "
                             f"outside [min_radius_px, max_radius_px]")
        if not (0 < self.min_circularity <= 1):
            raise ValueError(f"TrackerConfig.min_circularity must be in (0, 1], "
                             f"got {self.min_circularity!r}")
        if not (0 < self.min_visible_fraction <= 1):
            raise ValueError(f"TrackerConfig.min_visible_fraction must be in (0, 1], "
                             f"got {self.min_visible_fraction!r}")
        if self.roi_half_size_px < 2 * self.min_radius_px:
            raise ValueError(f"TrackerConfig.roi_half_size_px must be at least twice "
                             f"min_radius_px, got {self.roi_half_size_px!r}")
        if self.coarse_scale not in (1, 2, 4):
            raise ValueError(f"TrackerConfig.coarse_scale must be 1, 2 or 4, "
                             f"got {self.coarse_scale!r}")
        if self.morph_kernel_px < 1 or self.morph_kernel_px % 2 == 0:
            raise ValueError(f"TrackerConfig.morph_kernel_px must be odd and >= 1, "
                             f"got {self.morph_kernel_px!r}")
        if not (0 <= self.min_confidence < 1):
            raise ValueError(f"TrackerConfig.min_confidence must be in [0, 1), "
                             f"got {self.min_confidence!r}")


@dataclass(frozen=True)
class Detection:
    """The ball in one frame, in pixels."""

    found: bool
    """Whether a ball was found."""
    center_px: np.ndarray
    """Ball centre (x, y) in pixels, sub-pixel; NaN when not found."""
    radius_px: float
    """Apparent radius (pixels); NaN when not found."""
    confidence: float
    """0..1: how ball-like the blob is (circularity, completeness, size); 0 when not found."""
    circularity: float
    """``4π·area/perimeter²`` of the blob."""
    visible_fraction: float
    """Blob area over the area of its enclosing circle (1 for an unoccluded disc)."""
    used_roi: bool
    """True when found in the window around the prediction (no full-frame search)."""

    @staticmethod
    def not_found(used_roi: bool = False) -> Detection:
        """The "no ball" detection."""
        nan = float("nan")
        return Detection(False, np.full(2, np.nan), nan, 0.0, 0.0, 0.0, used_roi)


def validate_frame(image: object) -> np.ndarray:
    """The image if it is a non-empty uint8 BGR array (H, W, 3); raises FrameError otherwise."""
    if not isinstance(image, np.ndarray):
        raise FrameError(f"a frame must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise FrameError(f"a frame must be uint8 BGR, got dtype {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise FrameError(f"a frame must have shape (height, width, 3) BGR, got {image.shape}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise FrameError(f"a frame of {image.shape[1]}x{image.shape[0]} pixels is empty or too "
                         f"small to hold a ball")
    return image


_KERNELS: dict[int, np.ndarray] = {}


def _kernel(size: int) -> np.ndarray:
    k = _KERNELS.get(size)
    if k is None:
        k = _KERNELS[size] = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    return k


_Blob = tuple[float, np.ndarray, float, float, float]


def _best_blob(bgr: np.ndarray, cfg: TrackerConfig, scale: float,
               prefer_px: np.ndarray | None) -> _Blob | None:
    """Best ball candidate in a BGR window: (score, centre, radius, circularity, visible), in
    window pixels of this ``scale`` (1 = full resolution)."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask = hsv_mask(hsv, cfg.color)
    if cfg.morph_kernel_px > 1 and scale >= 1:
        k = _kernel(cfg.morph_kernel_px)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    r_min, r_max = cfg.min_radius_px * scale, cfg.max_radius_px * scale
    area_min = cfg.min_visible_fraction * math.pi * r_min**2
    area_max = math.pi * r_max**2 * 1.1
    best = None
    for contour in contours:
        m = cv2.moments(contour)
        area = m["m00"]
        if not (area_min <= area <= area_max):
            continue
        (ex, ey), r_enc = cv2.minEnclosingCircle(contour)
        if not (r_min <= r_enc <= r_max * 1.1):
            continue
        perimeter = cv2.arcLength(contour, True)
        circularity = 4 * math.pi * area / (perimeter * perimeter) if perimeter > 0 else 0.0
        # Pixel-centre contours shrink a disc by about half a pixel all round.
        visible = min(1.0, area / (math.pi * max(r_enc - 0.5, 0.5) ** 2))
        if visible < cfg.min_visible_fraction:
            continue
        if circularity < cfg.min_circularity and visible > 0.9:
            continue  # a full blob that is not round (a strip, a blot)
        centre, radius = _centre(contour, mask, np.array([ex, ey]), r_enc, visible, scale)
        circ_score = min(1.0, circularity / 0.85)
        size_score = 1.0
        if cfg.expected_radius_px is not None:
            ratio = radius / (cfg.expected_radius_px * scale)
            size_score = min(ratio, 1 / ratio) ** 0.5
        confidence = circ_score * min(1.0, visible / 0.9) * size_score
        score = confidence
        if prefer_px is not None:
            score -= 0.2 * float(np.hypot(*(centre - prefer_px))) / (cfg.roi_half_size_px * scale)
        if best is None or score > best[0]:
            best = (score, centre, radius, min(circularity, 1.0), visible, confidence)
    if best is None:
        return None
    return best[5], best[1], best[2], best[3], best[4]


def _centre(contour: np.ndarray, mask: np.ndarray, enclosing_centre: np.ndarray, r_enc: float,
            visible: float, scale: float) -> tuple[np.ndarray, float]:
    """Sub-pixel centre and radius of one candidate blob (window pixels)."""
    if scale < 1:
        return enclosing_centre, r_enc  # coarse pass: only where to look
    fit_centre, fit_radius, cut = _fit_outline(contour, enclosing_centre, r_enc, visible)
    if visible > 0.9 and cut < 0.03:
        # Whole disc: the centroid of its pixels is the most precise centre.
        x, y, w, h = cv2.boundingRect(contour)
        m = cv2.moments(mask[y:y + h, x:x + w], binaryImage=True)
        if m["m00"] > 0:
            return (np.array([x + m["m10"] / m["m00"], y + m["m01"] / m["m00"]]),
                    math.sqrt(m["m00"] / math.pi))
    return fit_centre, fit_radius


def _kasa(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Algebraic least-squares circle (Kåsa) through points (n, 2): centre and radius."""
    # Normal equations of [x y 1]·a = x²+y², centred for conditioning (3x3, cheaper than lstsq).
    mean = points.mean(axis=0)
    p = points - mean
    A = np.column_stack([p, np.ones(len(p))])
    b = (p * p).sum(axis=1)
    try:
        a0, a1, a2 = np.linalg.solve(A.T @ A, A.T @ b)
    except np.linalg.LinAlgError:
        return None
    centre = np.array([a0 / 2, a1 / 2])
    r2 = a2 + centre @ centre
    return (centre + mean, float(np.sqrt(r2))) if r2 > 0 else None


def _fit_outline(contour: np.ndarray, enclosing_centre: np.ndarray, r_enc: float,
                 visible: float) -> tuple[np.ndarray, float, float]:
    """Circle through the part of a blob's outline that is the ball's own edge.

    Whatever hides part of the ball (a rim, a hand) cuts into the disc, so its edge lies inside
    the ball's circle. Starting from the points near the enclosing circle (or all points for a
    nearly whole blob), the fit is repeated without the points more than a pixel inside it.
    Returns the centre, the radius and the share of outline points found cut away.
    """
    pts = contour.reshape(-1, 2).astype(np.float64)
    keep = pts[np.hypot(*(pts - enclosing_centre).T) > r_enc - 2.0] if visible < 0.9 else pts
    fit = _kasa(keep) if len(keep) >= 8 else None
    if fit is None:
        return enclosing_centre, r_enc + 0.5, 1.0
    for _ in range(4):
        residual = np.hypot(*(pts - fit[0]).T) - fit[1]
        inside = residual < -1.0
        if not inside.any() or (~inside).sum() < 8:
            break
        refit = _kasa(pts[~inside])
        if refit is None:
            break
        moved = np.hypot(*(refit[0] - fit[0])) > 1e-3
        fit = refit
        if not moved:
            break
    residual = np.hypot(*(pts - fit[0]).T) - fit[1]
    if np.hypot(*(fit[0] - enclosing_centre)) > 0.5 * r_enc:
        return enclosing_centre, r_enc + 0.5, 1.0
    # Pixel-centre contours run half a pixel inside the blob's edge.
    return fit[0], fit[1] + 0.5, float(np.mean(residual < -1.0))


def _window(center: Sequence[float], half: int, width: int, height: int
            ) -> tuple[int, int, int, int]:
    x0 = max(int(round(center[0])) - half, 0)
    y0 = max(int(round(center[1])) - half, 0)
    x1 = min(int(round(center[0])) + half + 1, width)
    y1 = min(int(round(center[1])) + half + 1, height)
    return x0, y0, x1, y1


def _detect_window(image: np.ndarray, cfg: TrackerConfig, center: Sequence[float], half: int,
                   used_roi: bool) -> Detection | None:
    h, w = image.shape[:2]
    x0, y0, x1, y1 = _window(center, half, w, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    prefer = np.array([center[0] - x0, center[1] - y0], dtype=float)
    found = _best_blob(image[y0:y1, x0:x1], cfg, 1.0, prefer)
    if found is None or found[0] < cfg.min_confidence:
        return None
    confidence, centre, radius, circularity, visible = found
    return Detection(True, centre + np.array([x0, y0]), radius, confidence, circularity, visible,
                     used_roi)


def detect_ball(image: np.ndarray, config: TrackerConfig,
                predicted_px: Sequence[float] | None = None) -> Detection:
    """Find the ball in a BGR frame (pure function of its arguments).

    With ``predicted_px`` the window of ``roi_half_size_px`` around it is searched first; the whole
    frame is searched when there is no prediction or the window holds no ball.
    """
    image = validate_frame(image)
    h, w = image.shape[:2]
    cfg = config
    margin = cfg.roi_half_size_px
    if predicted_px is not None and np.all(np.isfinite(predicted_px)) and \
            -margin <= predicted_px[0] < w + margin and -margin <= predicted_px[1] < h + margin:
        det = _detect_window(image, cfg, predicted_px, cfg.roi_half_size_px, True)
        if det is not None:
            return det
    s = cfg.coarse_scale
    small = image if s == 1 else cv2.resize(image, (w // s, h // s),
                                            interpolation=cv2.INTER_AREA)
    coarse = _best_blob(small, cfg, 1.0 / s, None)
    if coarse is None:
        return Detection.not_found()
    centre = coarse[1] * s + (s - 1) / 2
    half = int(math.ceil(coarse[2] * s * 1.5)) + 6
    det = _detect_window(image, cfg, centre, half, False)
    return det if det is not None else Detection.not_found()


@dataclass(frozen=True)
class BallMeasurement:
    """The ball's position on the plate from one frame: what the deploy loop consumes."""

    found: bool
    """Whether the ball was found."""
    position_m: np.ndarray
    """Ball centre in the plate frame (x, y), metres; NaN when not found."""
    confidence: float
    """Tracker confidence 0..1."""
    detection: Detection
    """The pixel-level detection behind it."""
    plate_pose_measured: bool = False
    """True when the plate pose came from the markers in this frame (else from the tilt)."""


class BallLocator:
    """Tracker + calibration: frames in, plate-frame ball positions (metres) out.

    Keeps the last two detections to predict where the next search window goes. The plate tilt
    the frame was taken at (commanded or measured) is needed for the plate-frame position: pass it
    to :meth:`locate` or give a ``tilt_source``; without either the plate counts as level, which
    at 0.2 rad of tilt costs ~3 mm RMS (15 mm at the rim). With
    ``ballplate.calibration.plate.per_frame``
    the pose is measured from the ArUco markers in each frame instead (~1.6 ms more per frame).
    """

    def __init__(self, calibration: Calibration, config: TrackerConfig | None = None,
                 tilt_source: Callable[[], Sequence[float]] | None = None) -> None:
        self.calibration = calibration
        self.config = config or self.default_config(calibration)
        self.tilt_source = tilt_source
        """Called for the tilt when :meth:`locate` gets none (e.g. the commanded tilt)."""
        self._last: np.ndarray | None = None
        self._velocity = np.zeros(2)

    @staticmethod
    def default_config(calibration: Calibration, **overrides: object) -> TrackerConfig:
        """Tracker settings derived from the calibration (ball size in pixels from the geometry)."""
        plate, camera = calibration.plate, calibration.camera
        h = plate.plate_half_size_m
        radii = []
        for tilt in ((0.0, 0.0), (0.3, 0.3), (-0.3, -0.3), (0.3, -0.3), (-0.3, 0.3)):
            pose = plate.pose(tilt)
            for x, y in ((0, 0), (h, h), (-h, h), (-h, -h), (h, -h)):
                centre = pose.rotation @ np.array([x, y, plate.ball_radius_m]) + \
                    pose.translation_m
                radii.append(camera.camera_matrix[0, 0] * plate.ball_radius_m / centre[2])
        expected = float(np.median(radii))
        settings: dict[str, object] = {
            "color": calibration.color, "min_radius_px": max(2.0, 0.6 * min(radii)),
            "max_radius_px": 1.5 * max(radii), "expected_radius_px": expected,
            "roi_half_size_px": int(max(24, math.ceil(2.2 * max(radii))))}
        settings.update(overrides)
        return TrackerConfig(**settings)  # type: ignore[arg-type]

    def reset(self) -> None:
        """Forget the prediction: the next frame is searched in full."""
        self._last = None
        self._velocity = np.zeros(2)

    def predicted_px(self) -> np.ndarray | None:
        """Where the ball is expected in the next frame (pixels), or None."""
        if self._last is None:
            return None
        return self._last + self._velocity

    def locate(self, image: np.ndarray, tilt_rad: Sequence[float] | None = None
               ) -> BallMeasurement:
        """The ball's plate-frame position in this frame (``found=False`` when not seen)."""
        det = detect_ball(image, self.config, self.predicted_px())
        if not det.found:
            self.reset()
            return BallMeasurement(False, np.full(2, np.nan), 0.0, det)
        if self._last is not None:
            self._velocity = det.center_px - self._last
        self._last = det.center_px
        plate = self.calibration.plate
        pose, measured = None, False
        if plate.per_frame and plate.aruco is not None:
            # One marker alone (the ball hides the others) gives a poorly constrained pose.
            found = detect_plate_pose_aruco(image, self.calibration.camera, plate.aruco,
                                            min_markers=2)
            if found is not None:
                pose, measured = found[0], True
        if pose is None:
            if tilt_rad is None and self.tilt_source is not None:
                tilt_rad = self.tilt_source()
            pose = plate.pose(tilt_rad)
        position = pixel_to_plate(det.center_px, self.calibration.camera, pose,
                                  plate.ball_radius_m)
        if not np.all(np.isfinite(position)):
            return BallMeasurement(False, np.full(2, np.nan), 0.0, det, measured)
        return BallMeasurement(True, position, det.confidence, det, measured)

    def project(self, position_m: Sequence[float], tilt_rad: Sequence[float] | None = None
                ) -> np.ndarray:
        """Pixel of a ball centre at plate position (x, y) (the inverse of :meth:`locate`)."""
        plate = self.calibration.plate
        point = np.array([[position_m[0], position_m[1], plate.ball_radius_m]])
        return plate_to_pixel(point, self.calibration.camera, plate.pose(tilt_rad))[0]
