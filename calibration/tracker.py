"""Finding the ball in a camera frame, and turning its pixel position into plate metres.

:func:`detect_ball` is a pure function of one frame: colour threshold in HSV, morphological
opening (specks) and closing (the highlight's hole), external contours, and for each blob the
circle of the ball's expected apparent radius (:class:`RadiusModel`, from the calibration's camera
and plate geometry and the ball size) that the longest runs of its outline lie on: hypotheses
from triples of outline points that bend like the ball's edge, scored by their inliers in runs
that hold enough such points, refitted by least squares. A straight edge that touches the circle
(a finger's side, the frame border), a fingertip or a palm do not count, so a ball merged with a
ball-coloured hand is resolved into the ball's own arc. A blob whose arc covers too little of the
circle (30 %, or 50 % when the blob reaches well beyond it: merged with something of the ball's
colour) is no ball: the tracker would rather report "not found" than a position it cannot
vouch for. A whole ball (possibly a motion-blur streak) is located by the centroid of its pixels;
a partly hidden one by its arc, moved to the sub-pixel edge of the ball's chroma and fitted with
the known radius, within about a pixel with 60 % of the ball hidden.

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
from typing import NamedTuple

import cv2
import numpy as np

from ballplate.calibration.color import ColorCalibration, hsv_mask
from ballplate.calibration.file import Calibration
from ballplate.calibration.plate import detect_plate_pose_aruco, pixel_to_plate, plate_to_pixel
from ballplate.validation import require_range

__all__ = ["BallLocator", "BallMeasurement", "Detection", "FrameError", "RadiusModel",
           "TrackerConfig", "detect_ball", "validate_frame"]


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
    min_visible_fraction: float = 0.3
    """Smallest share of the ball's outline that must be seen as its own edge, on one circle of
    the expected radius (occlusion limit); a blob with less is reported not found."""
    radius_model: RadiusModel | None = None
    """The ball's apparent radius at each pixel (from the calibration's geometry); None to use
    ``expected_radius_px`` everywhere (or only the radius gates when that is None too)."""
    min_merged_fraction: float = 0.5
    """The same limit when the blob reaches well beyond the ball's circle (the ball merged with
    something of its colour, such as a hand, whose outline could complete a short arc)."""
    radius_tolerance: float = 0.15
    """Relative deviation from the expected radius a fitted circle may have."""
    edge_tolerance_px: float = 1.2
    """Largest distance of an outline point from the fitted circle for it to count as the
    ball's edge (pixels)."""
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
        for name in ("min_circularity", "min_visible_fraction"):
            require_range("TrackerConfig", name, getattr(self, name), lo=0, hi=1, lo_open=True)
        if self.roi_half_size_px < 2 * self.min_radius_px:
            raise ValueError(f"TrackerConfig.roi_half_size_px must be at least twice "
                             f"min_radius_px, got {self.roi_half_size_px!r}")
        if self.coarse_scale not in (1, 2, 4):
            raise ValueError(f"TrackerConfig.coarse_scale must be 1, 2 or 4, "
                             f"got {self.coarse_scale!r}")
        if self.morph_kernel_px < 1 or self.morph_kernel_px % 2 == 0:
            raise ValueError(f"TrackerConfig.morph_kernel_px must be odd and >= 1, "
                             f"got {self.morph_kernel_px!r}")
        if self.radius_model is not None and not isinstance(self.radius_model, RadiusModel):
            raise ValueError(f"TrackerConfig.radius_model must be a RadiusModel or None, "
                             f"got {type(self.radius_model).__name__}")
        require_range("TrackerConfig", "radius_tolerance", self.radius_tolerance, lo=0, hi=1,
                      lo_open=True, hi_open=True)
        require_range("TrackerConfig", "edge_tolerance_px", self.edge_tolerance_px, lo=0.2, hi=5)
        require_range("TrackerConfig", "min_confidence", self.min_confidence, lo=0, hi=1,
                      hi_open=True)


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
    """0..1: how much of the ball's edge was seen, times how well the radius matches the
    expected one; 0 when not found."""
    circularity: float
    """``4π·area/perimeter²`` of the blob."""
    visible_fraction: float
    """Share of the ball's circle seen as its own edge (1 for a whole ball)."""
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


@dataclass(frozen=True)
class RadiusModel:
    """The ball's apparent radius at each pixel, from the camera and the plate's pose.

    A ball resting on the plate has its centre on the plane one ball radius above the plate; the
    pixel's viewing ray meets that plane at depth ``z``, and the ball appears with radius
    ``f·R/z`` (pinhole; the lens distortion changes it by under 2 % on the simulated rig).
    """

    focal_px: float
    """Mean focal length (pixels)."""
    principal_px: tuple[float, float]
    """Principal point (cx, cy), pixels."""
    normal_cam: tuple[float, float, float]
    """Unit normal of the plane of ball centres, camera frame."""
    offset_m: float
    """``normal · X`` of the points X of that plane (metres)."""
    ball_radius_m: float
    """Ball radius (metres)."""

    @classmethod
    def of(cls, calibration: Calibration, tilt_rad: Sequence[float] | None = None
           ) -> RadiusModel:
        """The model of a calibrated rig at a plate tilt (level when None)."""
        K = calibration.camera.camera_matrix
        pose = calibration.plate.pose(tilt_rad)
        n = pose.rotation[:, 2]
        r = calibration.plate.ball_radius_m
        offset = float(n @ pose.translation_m) + r
        return cls(float((K[0, 0] + K[1, 1]) / 2), (float(K[0, 2]), float(K[1, 2])),
                   (float(n[0]), float(n[1]), float(n[2])), offset, r)

    def radius_px(self, u: float, v: float) -> float:
        """Apparent radius (pixels) of the ball whose centre images at pixel (u, v)."""
        f, (cx, cy) = self.focal_px, self.principal_px
        nx, ny, nz = self.normal_cam
        dot = nx * (u - cx) / f + ny * (v - cy) / f + nz
        if abs(dot) < 1e-6:
            return float("nan")
        z = self.offset_m / dot
        return f * self.ball_radius_m / z if z > 0 else float("nan")


class _Circle(NamedTuple):
    """A ball candidate in window pixels of one scale."""

    confidence: float
    centre: np.ndarray
    radius: float
    circularity: float
    arc_fraction: float


def _circumcircles(a: np.ndarray, b: np.ndarray, c: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Centres (m, 2) and radii (m,) of the circles through point triples (NaN if collinear)."""
    ax, ay, bx, by, cx, cy = a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1]
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    with np.errstate(divide="ignore", invalid="ignore"):
        a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    centres = np.column_stack([ux, uy])
    return centres, np.hypot(ax - ux, ay - uy)


def _arc_fraction(points: np.ndarray, centre: np.ndarray, bins: int = 36) -> float:
    """Share of the circle's angular sectors that hold at least one of ``points``."""
    if len(points) == 0:
        return 0.0
    angles = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    occupied = np.unique(((angles + math.pi) * (bins / (2 * math.pi))).astype(int) % bins)
    return len(occupied) / bins


def _curved_like_ball(pts: np.ndarray, r_lo: float, r_hi: float, orientation: float
                      ) -> np.ndarray:
    """Which outline points bend like the ball's edge: convex, with a local radius (of the
    circle through the points half a ball radius before and after) near the ball's. Straight
    edges (a finger's side, the frame border), tight tips and concave joints are left out."""
    n = len(pts)
    k = max(3, int(round(0.25 * (r_lo + r_hi))))
    if 2 * k >= n:
        return np.zeros(n, bool)
    a, c = np.roll(pts, k, axis=0), np.roll(pts, -k, axis=0)
    ab, bc, ca = pts - a, c - pts, a - c
    cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]
    lengths = np.hypot(*ab.T) * np.hypot(*bc.T) * np.hypot(*ca.T)
    with np.errstate(divide="ignore", invalid="ignore"):
        local = lengths / (2 * np.abs(cross))
    return (cross * orientation > 0) & (local >= 0.65 * r_lo) & (local <= 1.5 * r_hi)


def _runs(flags: np.ndarray, curved: np.ndarray, min_run: int, max_gap: int = 2
          ) -> np.ndarray:
    """The flags that belong to cyclic runs (gaps of up to ``max_gap`` unset flags bridged)
    holding at least ``min_run`` ``curved`` points: a straight edge that happens to touch the
    circle is no run of the ball's edge, the ends of a real run (near an occluder's corner,
    where the local curvature is not the ball's) still are."""
    n = len(flags)
    idx = np.flatnonzero(flags)
    if len(idx) == 0:
        return flags.copy()
    run_id = np.concatenate([[0], np.cumsum(np.diff(idx) > max_gap + 1)])
    runs = int(run_id[-1]) + 1
    if runs > 1 and idx[0] + n - idx[-1] <= max_gap + 1:
        run_id[run_id == runs - 1] = 0  # the run through the outline's start
    support = np.bincount(run_id, weights=curved[idx], minlength=runs)
    keep = np.zeros(n, bool)
    keep[idx[support[run_id] >= min_run]] = True
    return keep


def _ransac_circle(pts: np.ndarray, curved: np.ndarray, r_lo: float, r_hi: float, tol: float
                   ) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The circle of radius in [r_lo, r_hi] that the longest runs of the outline lie on.

    Hypotheses are circles through triples of ball-like curved points spaced along the outline
    (the ball's own edge is one contiguous run of it, or two when a finger lies across it);
    deterministic, so the tracker stays a pure function. A circle is scored by its inliers
    (within ``tol``) that form runs of at least a sixth of a radian of arc, so a circle through
    pieces of different things (part of the ball's edge and a finger's tip) loses to the circle
    of one whole edge. Returns centre, radius and the run inliers after least-squares refits.
    """
    n = len(pts)
    mean_r = 0.5 * (r_lo + r_hi)
    starts = np.flatnonzero(curved)
    starts = starts[::max(1, len(starts) // 28)]
    hyps = []
    for span in (0.6, 1.0):
        k = max(2, int(round(span * mean_r)))  # outline points are ~1 px apart
        if 2 * k >= n:
            continue
        t = np.column_stack([starts, (starts + k) % n, (starts + 2 * k) % n])
        hyps.append(t[curved[t[:, 1]] & curved[t[:, 2]]])
    if not hyps:
        return None
    idx = np.concatenate(hyps)
    if len(idx) == 0:
        return None
    centres, radii = _circumcircles(pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]])
    ok = np.isfinite(radii) & (radii >= r_lo) & (radii <= r_hi)
    if not ok.any():
        return None
    centres, radii = centres[ok], radii[ok]
    dist = np.hypot(pts[None, :, 0] - centres[:, 0:1], pts[None, :, 1] - centres[:, 1:2])
    inliers = np.abs(dist - radii[:, None]) < tol
    min_run = max(6, int(round(mean_r / 6)))
    scored = []
    for h in np.argsort(-inliers.sum(axis=1))[:4]:
        run = _runs(inliers[h], curved, min_run)
        scored.append((int(run.sum()), h, run))
    best_count, h, mask = max(scored, key=lambda item: item[0])
    if best_count == 0:
        return None
    centre, radius = centres[h], float(radii[h])
    for _ in range(2):
        if mask.sum() < 6:
            break
        fit = _kasa(pts[mask])
        if fit is None or not (r_lo <= fit[1] <= r_hi):
            break
        centre, radius = fit
        mask = _runs(np.abs(np.hypot(*(pts - centre).T) - radius) < tol, curved, min_run)
    return centre, radius, mask


class _Blob(NamedTuple):
    """One outline of the colour mask, as the candidate tests read it (window pixels)."""

    contour: np.ndarray
    points: np.ndarray
    """The outline's pixel centres, float (n, 2)."""
    area: float
    rect: tuple[int, int, int, int]
    """Bounding box x, y, width, height."""


def _best_blob(bgr: np.ndarray, cfg: TrackerConfig, scale: float, origin: np.ndarray,
               radius_model: RadiusModel | None, prefer_px: np.ndarray | None) -> _Circle | None:
    """Best ball candidate in a BGR window at ``scale`` (1 = full resolution) whose top-left
    corner is full-resolution pixel ``origin``; positions in window pixels of this scale.

    Each outline of the colour mask is first tried as a whole ball of the expected size
    (:func:`_whole_ball`, the common case, no fit), else fitted as a circle through the curved
    parts of its edge (:func:`_fitted_ball`); the best score wins (confidence, less a penalty
    for the distance from ``prefer_px``).
    """
    mask = _ball_mask(bgr, cfg, scale)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    r_min = cfg.min_radius_px * scale
    # The smallest visible arc of the smallest ball still spans a chord of ~r·1.2.
    area_min = 0.2 * math.pi * r_min**2
    best: _Circle | None = None
    best_score = -math.inf
    for contour in contours:
        area = cv2.contourArea(contour)
        if area < area_min or len(contour) < 10:
            continue
        x, y, w, h = cv2.boundingRect(contour)
        if max(w, h) < 1.2 * r_min:
            continue
        band = _radius_band(cfg, scale, origin, radius_model, (x, y, w, h))
        if band is None:
            continue
        r_lo, r_hi, expected = band
        if max(w, h) < 1.2 * r_lo:
            continue
        blob = _Blob(contour, contour.reshape(-1, 2).astype(np.float64), area, (x, y, w, h))
        found = None
        if expected is not None and max(w, h) <= 3.2 * expected:
            found = _whole_ball(blob, mask, expected)
        if found is None:
            found = _fitted_ball(bgr, mask, blob, cfg, scale, r_lo, r_hi, expected)
        if found is None:
            continue
        score = found.confidence
        if prefer_px is not None:
            score -= 0.2 * float(np.hypot(*(found.centre - prefer_px))) / (
                cfg.roi_half_size_px * scale)
        if score > best_score:
            best_score = score
            best = found
    return best


def _ball_mask(bgr: np.ndarray, cfg: TrackerConfig, scale: float) -> np.ndarray:
    """The ball-colour mask of a window, opened and closed at full resolution."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask = hsv_mask(hsv, cfg.color)
    if cfg.morph_kernel_px > 1 and scale >= 1:
        k = _kernel(cfg.morph_kernel_px)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    return mask


def _radius_band(cfg: TrackerConfig, scale: float, origin: np.ndarray,
                 radius_model: RadiusModel | None, rect: tuple[int, int, int, int]
                 ) -> tuple[float, float, float | None] | None:
    """``(r_lo, r_hi, expected)`` radius of a ball at the box ``rect`` (window pixels of this
    scale): the gates, narrowed around the expected radius where the geometry gives one;
    None where no ball fits there."""
    r_lo, r_hi = cfg.min_radius_px * scale, cfg.max_radius_px * scale
    if radius_model is None and cfg.expected_radius_px is None:
        return r_lo, r_hi, None
    x, y, w, h = rect
    bx, by = origin + (np.array([x + w / 2, y + h / 2]) / scale)
    expected = (radius_model.radius_px(float(bx), float(by)) if radius_model is not None
                else cfg.expected_radius_px)
    if expected is None or not math.isfinite(expected):
        return None
    expected *= scale
    r_lo = max(r_lo, expected * (1 - cfg.radius_tolerance))
    r_hi = min(r_hi, expected * (1 + cfg.radius_tolerance))
    if r_lo > r_hi:
        return None
    return r_lo, r_hi, expected


def _whole_ball(blob: _Blob, mask: np.ndarray, expected: float) -> _Circle | None:
    """The fast path: a solid blob whose pixels form a whole ball of the ``expected`` radius
    needs no fit (its centroid is the centre); None where it is not one."""
    x, y, w, h = blob.rect
    hull = cv2.contourArea(cv2.convexHull(blob.contour))
    if not (hull > 0 and blob.area / hull > 0.95):
        return None
    whole = _whole_ball_centre(mask[y:y + h, x:x + w], blob.points - (x, y), expected)
    if whole is None:
        return None
    centre = whole + (x, y)
    perimeter = cv2.arcLength(blob.contour, True)
    circularity = min(1.0, 4 * math.pi * blob.area / (perimeter * perimeter))
    return _Circle(1.0, centre, expected, circularity, 1.0)


def _fitted_ball(bgr: np.ndarray, mask: np.ndarray, blob: _Blob, cfg: TrackerConfig,
                 scale: float, r_lo: float, r_hi: float, expected: float | None
                 ) -> _Circle | None:
    """The slow path: a circle fitted (RANSAC) through the curved parts of the blob's edge, its
    short arcs refined on the sub-pixel edge; None where too little of a ball's edge is seen."""
    contour, pts, area = blob.contour, blob.points, blob.area
    x, y, w, h = blob.rect
    tol = cfg.edge_tolerance_px * max(scale, 0.5)
    # Pixel-centre contours run half a pixel inside the blob's edge.
    curved = _curved_like_ball(pts, r_lo, r_hi, cv2.contourArea(contour, True))
    if curved.sum() < 8:
        return None
    fit = _ransac_circle(pts, curved, r_lo - 0.5 * min(scale, 1), r_hi, tol)
    if fit is None:
        return None
    centre, radius, inliers = fit
    arc = _arc_fraction(pts[inliers], centre)
    # An outline reaching well beyond the circle is the ball merged with something of its
    # colour (a hand): there a short arc may be part of that thing's own outline, so more
    # of the ball's edge must be seen.
    merged = bool(np.any(np.hypot(*(pts - centre).T) > 1.5 * radius))
    if arc < (cfg.min_merged_fraction if merged else cfg.min_visible_fraction):
        return None
    radius += 0.5 * min(scale, 1)
    if scale >= 1 and arc < 0.75:
        # A short arc trades radius against centre, so its points are moved onto the
        # ball's true edge (the threshold's edge sits up to 2 px off it where JPEG's
        # half-resolution colour bleeds into a white plate, or a dark table darkens it)...
        edge = _subpixel_edge(bgr, cfg.color, pts[inliers], centre)
        if len(edge) >= 8:
            if expected is not None:
                # ... and with the radius known from the geometry only the centre is fitted.
                centre, radius = _fixed_radius_centre(edge, centre, expected), expected
            else:
                refit = _kasa(edge)
                if refit is not None and r_lo <= refit[1] <= r_hi:
                    centre, radius = refit
    perimeter = cv2.arcLength(contour, True)
    circularity = min(1.0, 4 * math.pi * area / (perimeter * perimeter)) \
        if perimeter > 0 else 0.0
    residual = np.hypot(*(pts - centre).T) - (radius - 0.5 * min(scale, 1))
    cut = float(np.mean(residual < -2 * tol))
    hull = cv2.contourArea(cv2.convexHull(contour))
    solidity = area / hull if hull > 0 else 0.0
    if scale >= 1 and cut < 0.03 and solidity > 0.95 and \
            circularity >= cfg.min_circularity:
        whole = _whole_ball_centre(mask[y:y + h, x:x + w], pts - (x, y), radius)
        if whole is not None:
            # A whole (possibly motion-blurred) ball: the centroid of its pixels is the most
            # precise centre, and the middle of the blur streak.
            centre = whole + (x, y)
    confidence = min(1.0, arc / 0.9)
    if expected is not None:
        ratio = radius / expected
        confidence *= min(ratio, 1 / ratio) ** 0.5
    return _Circle(confidence, centre, radius, circularity, arc)


def _whole_ball_centre(mask: np.ndarray, outline: np.ndarray, radius: float
                       ) -> np.ndarray | None:
    """The centroid of a blob if it is the whole ball, possibly smeared by motion blur into a
    stadium (a disc swept along a streak): its area gives the streak's length, and every outline
    point must lie between the ball's radius and the radius plus half the streak from the
    centroid. None for anything else (a ball merged with a finger, a cut disc)."""
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] <= 0:
        return None
    centroid = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
    streak = max(0.0, (m["m00"] - math.pi * radius**2) / (2 * radius))
    if streak > radius:
        return None
    d = np.hypot(*(outline - centroid).T) + 0.5
    if d.max() > radius + streak / 2 + 1.5 or d.min() < radius - 1.5:
        return None
    return centroid


def _chroma_weights(color: ColorCalibration) -> np.ndarray:
    """BGR weights (3,) summing to zero that project a pixel onto the ball's hue: grey, white
    and black give 0, the ball its saturation times brightness; linear in the pixel, so a pixel
    mixing ball and background gives the mix."""
    lo, hi = color.hsv_lower[0], color.hsv_upper[0]
    mid = ((lo + ((hi - lo) % 180) / 2) % 180)
    hsv = np.uint8([[[int(round(mid)) % 180, 255, 255]]])
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0].astype(np.float32)
    w = bgr - bgr.mean()
    return w / float(np.linalg.norm(w))


def _subpixel_edge(bgr: np.ndarray, color: ColorCalibration, points: np.ndarray,
                   centre: np.ndarray) -> np.ndarray:
    """Outline points moved radially to where the ball's chroma falls halfway between the
    ball just inside and the background just outside (points without a clear step dropped)."""
    chroma = cv2.transform(bgr.astype(np.float32), _chroma_weights(color)[None, :])
    d = points - centre
    n = d / np.maximum(np.hypot(*d.T), 1e-9)[:, None]
    steps = np.arange(-4.0, 4.01, 0.5, dtype=np.float32)
    sx = (points[:, 0:1] + n[:, 0:1] * steps[None, :]).astype(np.float32)
    sy = (points[:, 1:2] + n[:, 1:2] * steps[None, :]).astype(np.float32)
    profile = cv2.remap(chroma, sx, sy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = profile[:, :5].max(axis=1)
    outside = profile[:, -3:].mean(axis=1)
    half = 0.5 * (inside + outside)
    below = profile < half[:, None]
    below[:, :2] = False
    first = np.argmax(below, axis=1)
    ok = below[np.arange(len(points)), first] & (inside - outside > 20)
    i = first[ok]
    p = np.arange(len(points))[ok]
    a, b = profile[p, i - 1], profile[p, i]
    frac = (a - half[ok]) / np.maximum(a - b, 1e-6)
    t = steps[i - 1] + 0.5 * np.clip(frac, 0, 1)
    return points[ok] + n[ok] * t[:, None]


def _fixed_radius_centre(points: np.ndarray, centre: np.ndarray, radius: float,
                         iterations: int = 5) -> np.ndarray:
    """Centre of the circle of a given radius closest (least squares) to points (Gauss-Newton
    from ``centre``)."""
    c = centre.astype(float).copy()
    for _ in range(iterations):
        d = points - c
        dist = np.hypot(*d.T)
        dist[dist < 1e-9] = 1e-9
        J = -d / dist[:, None]  # d(dist)/dc
        r = dist - radius
        try:
            step = np.linalg.solve(J.T @ J, -J.T @ r)
        except np.linalg.LinAlgError:
            break
        c += step
        if np.hypot(*step) < 1e-3:
            break
    return c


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


def _window(center: Sequence[float], half: int, width: int, height: int
            ) -> tuple[int, int, int, int]:
    x0 = max(int(round(center[0])) - half, 0)
    y0 = max(int(round(center[1])) - half, 0)
    x1 = min(int(round(center[0])) + half + 1, width)
    y1 = min(int(round(center[1])) + half + 1, height)
    return x0, y0, x1, y1


def _detect_window(image: np.ndarray, cfg: TrackerConfig, center: Sequence[float], half: int,
                   used_roi: bool, radius_model: RadiusModel | None) -> Detection | None:
    h, w = image.shape[:2]
    x0, y0, x1, y1 = _window(center, half, w, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    prefer = np.array([center[0] - x0, center[1] - y0], dtype=float)
    found = _best_blob(image[y0:y1, x0:x1], cfg, 1.0, np.array([x0, y0], float), radius_model,
                       prefer)
    if found is None or found.confidence < cfg.min_confidence:
        return None
    return Detection(True, found.centre + np.array([x0, y0]), found.radius, found.confidence,
                     found.circularity, found.arc_fraction, used_roi)


def detect_ball(image: np.ndarray, config: TrackerConfig,
                predicted_px: Sequence[float] | None = None,
                radius_model: RadiusModel | None = None) -> Detection:
    """Find the ball in a BGR frame (pure function of its arguments).

    With ``predicted_px`` the window of ``roi_half_size_px`` around it is searched first; the whole
    frame is searched when there is no prediction or the window holds no ball. ``radius_model``
    (default: the config's) gives the ball's apparent radius at each pixel.
    """
    image = validate_frame(image)
    h, w = image.shape[:2]
    cfg = config
    model = radius_model if radius_model is not None else cfg.radius_model
    margin = cfg.roi_half_size_px
    if predicted_px is not None and np.all(np.isfinite(predicted_px)) and \
            -margin <= predicted_px[0] < w + margin and -margin <= predicted_px[1] < h + margin:
        det = _detect_window(image, cfg, predicted_px, cfg.roi_half_size_px, True, model)
        if det is not None:
            return det
    s = cfg.coarse_scale
    small = image if s == 1 else cv2.resize(image, (w // s, h // s),
                                            interpolation=cv2.INTER_AREA)
    coarse = _best_blob(small, cfg, 1.0 / s, np.zeros(2), model, None)
    if coarse is None:
        return Detection.not_found()
    centre = coarse.centre * s + (s - 1) / 2
    half = int(math.ceil(coarse.radius * s * 1.6)) + 6
    det = _detect_window(image, cfg, centre, half, False, model)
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
            "radius_model": RadiusModel.of(calibration),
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
        if tilt_rad is None and self.tilt_source is not None:
            tilt_rad = self.tilt_source()
        model = None
        if self.config.radius_model is not None:
            model = RadiusModel.of(self.calibration, tilt_rad)
        det = detect_ball(image, self.config, self.predicted_px(), model)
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
