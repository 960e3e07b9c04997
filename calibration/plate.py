"""Where the plate is seen from the camera: pixels to plate coordinates in metres.

The plate calibration is the pose of the camera relative to the level plate (the world frame: origin
at the centre of the plate's top surface, z up), found with ``cv2.solvePnP`` from the four plate
corners (given or clicked) or from ArUco markers at known places on the plate. With the tilt
``(θx, θy)`` the plate's pose in the camera follows from the joint model of
:func:`ballplate.observation.plate_rotation` (rotation about a pivot ``pivot_height_m`` above the
surface centre; 0 when the joint axes lie in the top surface); with ArUco markers the pose can
instead be measured in every frame.

A pixel is mapped to the plate by casting its undistorted ray and intersecting it with the plane
parallel to the plate at the height of the ball centre (one radius above the surface). Without this
parallax correction a ball 20 mm above a plate seen from 0.5 m would read up to 6 % too far from
the camera axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ballplate.calibration.camera import CameraCalibration
from ballplate.calibration.errors import CalibrationError, CalibrationQualityError
from ballplate.calibration.values import number, numbers
from ballplate.observation import plate_rotation
from ballplate.validation import require_range

__all__ = ["ArucoLayout", "ArucoMarker", "PlateCalibration", "PlatePose", "calibrate_plate_aruco",
           "calibrate_plate_corners", "detect_plate_pose_aruco", "look_at_pose",
           "pixel_to_plate", "plate_rotation", "plate_to_pixel"]


@dataclass(frozen=True)
class PlatePose:
    """A rigid transform from the plate frame into the camera frame: ``X_cam = R @ X + t``."""

    rotation: np.ndarray
    """3×3 rotation matrix plate -> camera."""
    translation_m: np.ndarray
    """Plate origin in the camera frame, shape (3,), metres."""

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues vector of the rotation, shape (3,)."""
        return cv2.Rodrigues(self.rotation)[0].reshape(3)

    @classmethod
    def from_rvec(cls, rvec: Sequence[float], tvec: Sequence[float]) -> PlatePose:
        """From OpenCV's (rvec, tvec) pair."""
        R = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))[0]
        return cls(R, np.asarray(tvec, dtype=float).reshape(3))


def look_at_pose(camera_position_m: Sequence[float], target_m: Sequence[float] = (0, 0, 0),
                 image_up_world: Sequence[float] = (0.0, 1.0, 0.0)) -> PlatePose:
    """Pose world -> camera for a camera at ``camera_position_m`` looking at ``target_m``.

    ``image_up_world`` is the world direction that should point up in the image (world +y by
    default, so world x runs to the right of the image).
    """
    c = np.asarray(camera_position_m, dtype=float)
    z = np.asarray(target_m, dtype=float) - c
    z /= np.linalg.norm(z)
    up = np.asarray(image_up_world, dtype=float)
    y = -(up - np.dot(up, z) * z)  # image y runs down
    if np.linalg.norm(y) < 1e-9:
        raise CalibrationError("image_up_world is parallel to the viewing direction")
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.stack([x, y, z])
    return PlatePose(R, -R @ c)


@dataclass(frozen=True)
class ArucoMarker:
    """One square ArUco marker glued flat on the plate."""

    marker_id: int
    """Marker id in the layout's dictionary."""
    center_m: tuple[float, float]
    """Marker centre in the plate frame (x, y), metres."""
    size_m: float
    """Side of the black square (metres)."""

    def corners_m(self) -> np.ndarray:
        """Plate-frame corners (4, 3) in ArUco's order: top-left, top-right, bottom-right,
        bottom-left, where "top" is the plate's +y side and "right" its +x side."""
        cx, cy, h = self.center_m[0], self.center_m[1], self.size_m / 2
        return np.array([[cx - h, cy + h, 0], [cx + h, cy + h, 0], [cx + h, cy - h, 0],
                         [cx - h, cy - h, 0]], dtype=float)


@dataclass(frozen=True)
class ArucoLayout:
    """The markers on the plate and the dictionary they come from."""

    dictionary: str = "DICT_4X4_50"
    """Name of the OpenCV predefined dictionary (``cv2.aruco.<name>``)."""
    markers: tuple[ArucoMarker, ...] = ()
    """The markers and where they are."""

    def __post_init__(self) -> None:
        if not hasattr(cv2.aruco, self.dictionary):
            raise CalibrationError(f"plate.aruco.dictionary {self.dictionary!r} is not an OpenCV "
                                   f"predefined dictionary (e.g. DICT_4X4_50)")
        ids = [m.marker_id for m in self.markers]
        if len(set(ids)) != len(ids):
            raise CalibrationError(f"plate.aruco.markers repeat an id: {ids}")
        for m in self.markers:
            if not (m.size_m > 0 and math.isfinite(m.size_m)):
                raise CalibrationError(f"ArUco marker {m.marker_id} size_m must be positive, "
                                       f"got {m.size_m!r}")

    @classmethod
    def corners_of_plate(cls, plate_half_size_m: float, marker_size_m: float = 0.03,
                         inset_m: float = 0.01, dictionary: str = "DICT_4X4_50") -> ArucoLayout:
        """Markers 0..3 in the four corners of a square plate (+x+y, -x+y, -x-y, +x-y).

        ``inset_m`` is the white gap to the plate edges: ArUco needs a quiet zone around a marker.
        """
        c = plate_half_size_m - inset_m - marker_size_m / 2
        centres = [(c, c), (-c, c), (-c, -c), (c, -c)]
        return cls(dictionary, tuple(ArucoMarker(i, xy, marker_size_m)
                                     for i, xy in enumerate(centres)))

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        return {"dictionary": self.dictionary,
                "markers": [{"id": m.marker_id, "center_m": list(m.center_m), "size_m": m.size_m}
                            for m in self.markers]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArucoLayout:
        """From the JSON form; raises CalibrationError on a bad entry."""
        try:
            markers = tuple(ArucoMarker(_marker_id(m["id"]),
                                        numbers(m["center_m"], "plate.aruco center_m", 2),
                                        number(m["size_m"], "plate.aruco size_m"))
                            for m in data["markers"])
            return cls(str(data["dictionary"]), markers)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise CalibrationError(f"plate.aruco must hold 'dictionary' and 'markers' "
                                   f"[{{id, center_m, size_m}}], got {data!r}") from exc


def _marker_id(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 1000:
        raise CalibrationError(f"plate.aruco marker id must be an integer in 0..999, found "
                               f"{value!r}")
    return value


@dataclass(frozen=True)
class PlateCalibration:
    """How the camera sees the plate, and the geometry the parallax correction needs."""

    rvec: np.ndarray
    """Rodrigues rotation world (level plate) -> camera, shape (3,)."""
    tvec_m: np.ndarray
    """World origin (plate surface centre) in the camera frame, shape (3,), metres."""
    plate_half_size_m: float
    """Half the side of the square plate (metres)."""
    ball_radius_m: float
    """Ball radius (metres): the ball centre lies this far above the plate surface."""
    pivot_height_m: float = 0.0
    """Height of the tilt joints' crossing point above the plate's top surface (metres)."""
    method: str = "corners"
    """How the pose was found: "corners", "aruco" or "synthetic"."""
    aruco: ArucoLayout | None = None
    """Marker layout, when the plate carries ArUco markers."""
    per_frame: bool = False
    """Measure the plate pose from the markers in every frame instead of from the tilt."""
    reprojection_px: float = 0.0
    """RMS reprojection error of the points the pose was solved from (pixels)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes (e.g. the image the calibration was taken from)."""

    def __post_init__(self) -> None:
        rvec = np.asarray(self.rvec, dtype=float).reshape(-1)
        tvec = np.asarray(self.tvec_m, dtype=float).reshape(-1)
        object.__setattr__(self, "rvec", rvec)
        object.__setattr__(self, "tvec_m", tvec)
        if rvec.shape != (3,) or not np.all(np.isfinite(rvec)):
            raise CalibrationError(f"plate.rvec must be 3 finite numbers, got {rvec.tolist()!r}")
        if tvec.shape != (3,) or not np.all(np.isfinite(tvec)):
            raise CalibrationError(f"plate.tvec_m must be 3 finite numbers, "
                                   f"got {tvec.tolist()!r}")
        require_range("plate", "plate_half_size_m", self.plate_half_size_m, lo=0, hi=5,
                      lo_open=True, hi_open=True, unit="m", error=CalibrationError)
        if not (math.isfinite(self.ball_radius_m)
                and 0 < self.ball_radius_m < self.plate_half_size_m):
            raise CalibrationError(f"plate.ball_radius_m must be positive and smaller than the "
                                   f"plate half size, got {self.ball_radius_m!r}")
        require_range("plate", "pivot_height_m", self.pivot_height_m, lo=-1, hi=1, lo_open=True,
                      hi_open=True, unit="m", error=CalibrationError)
        if self.method not in ("corners", "aruco", "synthetic"):
            raise CalibrationError(f"plate.method must be corners, aruco or synthetic, "
                                   f"got {self.method!r}")
        if self.per_frame and (self.aruco is None or not self.aruco.markers):
            raise CalibrationError("plate.per_frame needs plate.aruco markers to measure the "
                                   "pose in every frame")
        # The plate must lie in front of the camera, or every ray intersection is meaningless.
        if self.level_pose().translation_m[2] <= 0:
            raise CalibrationError(f"plate centre lies behind the camera (z = "
                                   f"{self.level_pose().translation_m[2]:.3f} m): "
                                   f"re-run `ballplate-calibrate plate`")
        distance = float(np.linalg.norm(tvec))
        if not distance <= MAX_CAMERA_DISTANCE_M:
            raise CalibrationError(f"the camera is {distance:.1f} m from the plate centre, more "
                                   f"than the plausible {MAX_CAMERA_DISTANCE_M:g} m for a rig: "
                                   f"the pose is wrong (corners in the wrong order or "
                                   f"degenerate?); re-run `ballplate-calibrate plate`")

    def level_pose(self) -> PlatePose:
        """Plate -> camera pose of the level plate."""
        return PlatePose.from_rvec(self.rvec, self.tvec_m)

    def pose(self, tilt_rad: Sequence[float] | None = None) -> PlatePose:
        """Plate -> camera pose at the tilt ``(θx, θy)`` (level when None)."""
        world = self.level_pose()
        if tilt_rad is None or (tilt_rad[0] == 0 and tilt_rad[1] == 0):
            return world
        R = plate_rotation(float(tilt_rad[0]), float(tilt_rad[1]))
        c = np.array([0.0, 0.0, self.pivot_height_m])
        # plate -> world: X_w = R (X_p - c) + c ; world -> camera: X_c = Rw X_w + tw
        return PlatePose(world.rotation @ R,
                         world.rotation @ (c - R @ c) + world.translation_m)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form of this section."""
        out: dict[str, Any] = {
            "rvec": self.rvec.tolist(), "tvec_m": self.tvec_m.tolist(),
            "plate_half_size_m": self.plate_half_size_m, "ball_radius_m": self.ball_radius_m,
            "pivot_height_m": self.pivot_height_m, "method": self.method,
            "per_frame": self.per_frame, "reprojection_px": self.reprojection_px,
            "extra": dict(self.extra)}
        out["aruco"] = self.aruco.to_dict() if self.aruco is not None else None
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlateCalibration:
        """From the JSON form; raises CalibrationError on a missing or bad field."""
        if not isinstance(data, dict):
            raise CalibrationError("plate section must be a JSON object")
        missing = [k for k in ("rvec", "tvec_m", "plate_half_size_m", "ball_radius_m")
                   if k not in data]
        if missing:
            raise CalibrationError(f"plate section lacks {', '.join(missing)}: re-run "
                                   f"`ballplate-calibrate plate`")
        try:
            aruco = ArucoLayout.from_dict(data["aruco"]) if data.get("aruco") else None
            per_frame = data.get("per_frame", False)
            if not isinstance(per_frame, bool):
                raise CalibrationError(f"plate.per_frame must be true or false, found "
                                       f"{per_frame!r}")
            method = data.get("method", "corners")
            if not isinstance(method, str):
                raise CalibrationError(f"plate.method must be a string, found {method!r}")
            return cls(np.array(numbers(data["rvec"], "plate.rvec", 3)),
                       np.array(numbers(data["tvec_m"], "plate.tvec_m", 3)),
                       number(data["plate_half_size_m"], "plate.plate_half_size_m"),
                       number(data["ball_radius_m"], "plate.ball_radius_m"),
                       number(data.get("pivot_height_m", 0.0), "plate.pivot_height_m"), method,
                       aruco, per_frame,
                       number(data.get("reprojection_px", 0.0), "plate.reprojection_px"),
                       dict(data.get("extra", {})))
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"plate section holds a value of the wrong type: {exc}") \
                from exc


def pixel_to_plate(pixels_px: np.ndarray, camera: CameraCalibration, pose: PlatePose,
                   height_m: float = 0.0) -> np.ndarray:
    """Plate-frame (x, y) in metres of the points seen at ``pixels_px`` (shape (n, 2) or (2,)).

    Each pixel is undistorted into a ray and intersected with the plane ``z = height_m`` of the
    plate frame (the ball radius for the ball centre). Rays parallel to the plane give NaN.
    """
    pix = np.asarray(pixels_px, dtype=np.float64)
    single = pix.ndim == 1
    pix = pix.reshape(-1, 1, 2)
    normalized = cv2.undistortPoints(pix, camera.camera_matrix, camera.dist_coeffs).reshape(-1, 2)
    rays = np.column_stack([normalized, np.ones(len(normalized))])
    Rt = pose.rotation.T
    origin = -Rt @ pose.translation_m  # camera centre in the plate frame
    directions = rays @ Rt.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (height_m - origin[2]) / directions[:, 2]
    s = np.where(s > 0, s, np.nan)
    points = origin[:2] + s[:, None] * directions[:, :2]
    return points[0] if single else points


def plate_to_pixel(points_m: np.ndarray, camera: CameraCalibration, pose: PlatePose) -> np.ndarray:
    """Pixels (n, 2) of plate-frame points (n, 3) (or (n, 2) on the surface), with distortion."""
    pts = np.asarray(points_m, dtype=np.float64)
    if pts.ndim == 1:
        pts = pts[None]
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    projected, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), pose.rvec, pose.translation_m,
                                     camera.camera_matrix, camera.dist_coeffs)
    return projected.reshape(-1, 2)


def _solve_pose(object_m: np.ndarray, image_px: np.ndarray,
                camera: CameraCalibration) -> tuple[PlatePose, float]:
    obj = np.ascontiguousarray(object_m, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(image_px, dtype=np.float64).reshape(-1, 1, 2)
    flag = cv2.SOLVEPNP_IPPE if len(obj) >= 4 else cv2.SOLVEPNP_ITERATIVE
    ok, rvec, tvec = cv2.solvePnP(obj, img, camera.camera_matrix, camera.dist_coeffs, flags=flag)
    if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        raise CalibrationQualityError("no plate pose fits the given points: check that they are "
                                      "in the documented order and belong to the plate")
    if len(obj) > 4:
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.camera_matrix, camera.dist_coeffs,
                                          rvec, tvec)
    pose = PlatePose.from_rvec(rvec, tvec)
    err = plate_to_pixel(obj.reshape(-1, 3), camera, pose) - img.reshape(-1, 2)
    return pose, float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


MAX_CAMERA_DISTANCE_M = 10.0
"""Farthest a rig's camera can plausibly be from the plate centre (a calibration past it is a
wrong pose, e.g. from degenerate corners)."""

MIN_CORNER_TRIANGLE_PX2 = 25.0
"""Smallest area (px²) of the triangle of any three plate corners: below it they are collinear
and no pose follows from them."""


def _check_quadrilateral(pix: np.ndarray) -> None:
    """Refuse four corners of which three are (nearly) collinear, or that do not form a convex
    quadrilateral in the documented order."""
    signs = []
    for i in range(4):
        a, b, c = pix[i], pix[(i + 1) % 4], pix[(i + 2) % 4]
        cross = float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        if abs(cross) / 2 < MIN_CORNER_TRIANGLE_PX2:
            raise CalibrationQualityError(
                f"plate corners {pix.tolist()} have three (nearly) on one line: click the four "
                f"corners of the plate, in the order top-right, top-left, bottom-left, "
                f"bottom-right")
        signs.append(cross > 0)
    if len(set(signs)) != 1:
        raise CalibrationQualityError(
            f"plate corners {pix.tolist()} do not form a convex quadrilateral in order: click "
            f"them as top-right, top-left, bottom-left, bottom-right")


def calibrate_plate_corners(corners_px: Sequence[Sequence[float]], camera: CameraCalibration,
                            plate_half_size_m: float, ball_radius_m: float,
                            pivot_height_m: float = 0.0,
                            max_reprojection_px: float = 3.0) -> PlateCalibration:
    """Plate calibration from the pixels of the plate's four top-surface corners, level plate.

    Corners in the order (+x,+y), (-x,+y), (-x,-y), (+x,-y) of the plate frame: with the camera
    above and image-up along plate +y that is top-right, top-left, bottom-left, bottom-right.
    """
    pix = np.asarray(corners_px, dtype=float)
    if pix.shape != (4, 2) or not np.all(np.isfinite(pix)):
        raise CalibrationError(f"plate corners must be 4 (x, y) pixel pairs, got {pix.tolist()!r}")
    _check_quadrilateral(pix)
    h = plate_half_size_m
    obj = np.array([[h, h, 0], [-h, h, 0], [-h, -h, 0], [h, -h, 0]], dtype=float)
    pose, err = _solve_pose(obj, pix, camera)
    if not err <= max_reprojection_px:
        raise CalibrationQualityError(f"the four corners do not fit a square plate of side "
                                      f"{2 * h:.3f} m (reprojection error {err:.1f} px > "
                                      f"{max_reprojection_px} px): check their order and the "
                                      f"plate size")
    return PlateCalibration(pose.rvec, pose.translation_m, plate_half_size_m, ball_radius_m,
                            pivot_height_m, "corners", reprojection_px=err)


def _aruco_detector(layout: ArucoLayout) -> Any:
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary))
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    # Small markers (5-6 px per cell at 640x480) are misread at the default 4 px per cell when
    # foreshortened by the tilt: 94 % of markers found at 0.25 rad with 4, 100 % with 8.
    params.perspectiveRemovePixelPerCell = 8
    return cv2.aruco.ArucoDetector(dictionary, params)


_DETECTORS: dict[str, Any] = {}


def detect_plate_pose_aruco(image: np.ndarray, camera: CameraCalibration, layout: ArucoLayout,
                            min_markers: int = 1) -> tuple[PlatePose, float, list[int]] | None:
    """Plate -> camera pose from the layout's markers seen in ``image`` (any tilt), or None.

    Returns the pose, the RMS reprojection error (pixels) and the ids used. Markers the ball
    hides are simply missing; fewer than ``min_markers`` found gives None.
    """
    detector = _DETECTORS.get(layout.dictionary)
    if detector is None:
        detector = _DETECTORS[layout.dictionary] = _aruco_detector(layout)
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return None
    by_id = {m.marker_id: m for m in layout.markers}
    obj, img, used = [], [], []
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        marker = by_id.get(int(i))
        if marker is None:
            continue
        obj.append(marker.corners_m())
        img.append(np.asarray(c, dtype=float).reshape(4, 2))
        used.append(int(i))
    if len(used) < min_markers:
        return None
    pose, err = _solve_pose(np.concatenate(obj), np.concatenate(img), camera)
    return pose, err, sorted(used)


def calibrate_plate_aruco(image: np.ndarray, camera: CameraCalibration, layout: ArucoLayout,
                          plate_half_size_m: float, ball_radius_m: float,
                          pivot_height_m: float = 0.0, per_frame: bool = False,
                          min_markers: int = 2,
                          max_reprojection_px: float = 2.0) -> PlateCalibration:
    """Plate calibration from ArUco markers in a photo of the level plate."""
    found = detect_plate_pose_aruco(image, camera, layout, min_markers=min_markers)
    if found is None:
        ids = [m.marker_id for m in layout.markers]
        raise CalibrationQualityError(f"fewer than {min_markers} of the markers {ids} "
                                      f"({layout.dictionary}) were found: check the lighting, "
                                      f"the dictionary and that the whole plate is in view")
    pose, err, used = found
    if not err <= max_reprojection_px:
        raise CalibrationQualityError(f"marker reprojection error {err:.2f} px exceeds "
                                      f"{max_reprojection_px} px: check the marker positions "
                                      f"and sizes in the layout")
    return PlateCalibration(pose.rvec, pose.translation_m, plate_half_size_m, ball_radius_m,
                            pivot_height_m, "aruco", layout, per_frame, err,
                            {"markers_used": used})
