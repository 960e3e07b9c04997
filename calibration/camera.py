"""Camera intrinsics and lens distortion from photographs of a chessboard.

The model is OpenCV's pinhole camera with radial and tangential distortion (k1, k2, p1, p2, k3),
the same model the synthetic camera renders through (:mod:`ballplate.simulated.render`), so a
calibration of the
simulated rig and of a real camera are interchangeable.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ballplate.calibration.errors import CalibrationError, CalibrationQualityError
from ballplate.calibration.values import number, numbers
from ballplate.validation import require_range

__all__ = ["CameraCalibration", "CameraCalibrationReport", "calibrate_camera",
           "find_chessboard", "parse_pattern"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics and distortion of one camera at one resolution."""

    camera_matrix: np.ndarray
    """3×3 intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (pixels)."""
    dist_coeffs: np.ndarray
    """OpenCV distortion coefficients ``(k1, k2, p1, p2[, k3[, ...]])``, shape (n,)."""
    image_size: tuple[int, int]
    """Image ``(width, height)`` in pixels the intrinsics belong to."""
    rms_px: float
    """RMS reprojection error of the calibration (pixels); 0 for a synthetic camera."""

    def __post_init__(self) -> None:
        K = np.asarray(self.camera_matrix, dtype=float)
        d = np.asarray(self.dist_coeffs, dtype=float).reshape(-1)
        object.__setattr__(self, "camera_matrix", K)
        object.__setattr__(self, "dist_coeffs", d)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        w, h = self.image_size
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise CalibrationError(f"camera.camera_matrix must be a finite 3x3 matrix, got {K!r}")
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        if not (fx > 0 and fy > 0):
            raise CalibrationError(f"camera.camera_matrix focal lengths must be positive, "
                                   f"got fx={fx!r}, fy={fy!r}")
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise CalibrationError(f"camera.camera_matrix must have the form "
                                   f"[[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()!r}")
        if w <= 0 or h <= 0:
            raise CalibrationError(f"camera.image_size must be positive (width, height), "
                                   f"got {self.image_size!r}")
        if not (0 <= cx <= w and 0 <= cy <= h):
            raise CalibrationError(f"camera principal point ({cx:.1f}, {cy:.1f}) lies outside "
                                   f"the {w}x{h} image: the calibration is not of this camera")
        if d.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
            raise CalibrationError(f"camera.dist_coeffs must hold 4, 5, 8, 12 or 14 finite "
                                   f"numbers, got {d.tolist()!r}")
        require_range("camera", "rms_px", self.rms_px, lo=0, error=CalibrationError)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form of this section."""
        return {"camera_matrix": self.camera_matrix.tolist(),
                "dist_coeffs": self.dist_coeffs.tolist(),
                "image_size": list(self.image_size), "rms_px": float(self.rms_px)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraCalibration:
        """Build from the JSON form; raises CalibrationError on a missing or bad field."""
        _require(data, "camera", ("camera_matrix", "dist_coeffs", "image_size", "rms_px"))
        try:
            matrix = data["camera_matrix"]
            if not (isinstance(matrix, list) and len(matrix) == 3):
                raise CalibrationError("camera.camera_matrix must be 3 rows of 3 numbers")
            rows = [numbers(row, f"camera.camera_matrix[{i}]", 3) for i, row in enumerate(matrix)]
            size = numbers(data["image_size"], "camera.image_size", 2)
            if any(v != int(v) or v < 1 for v in size):
                raise CalibrationError(f"camera.image_size must be two positive whole numbers "
                                       f"(width, height), found {data['image_size']!r}")
            return cls(np.array(rows, dtype=float),
                       np.array(numbers(data["dist_coeffs"], "camera.dist_coeffs"), dtype=float),
                       (int(size[0]), int(size[1])), number(data["rms_px"], "camera.rms_px"))
        except (TypeError, ValueError, IndexError) as exc:
            raise CalibrationError(f"camera section holds a value of the wrong type: {exc}") \
                from exc


def _require(data: Any, section: str, keys: Sequence[str]) -> None:
    if not isinstance(data, dict):
        raise CalibrationError(f"{section} section must be a JSON object, got "
                               f"{type(data).__name__}")
    missing = [k for k in keys if k not in data]
    if missing:
        raise CalibrationError(f"{section} section lacks {', '.join(missing)}: re-run "
                               f"`ballplate-calibrate {section}`")


@dataclass(frozen=True)
class CameraCalibrationReport:
    """What a chessboard calibration found, image by image."""

    calibration: CameraCalibration
    """The fitted intrinsics and distortion."""
    used: list[str]
    """Images whose board was found and used."""
    per_image_rms_px: list[float]
    """RMS reprojection error of each used image (pixels), in the order of ``used``."""
    skipped: list[str] = field(default_factory=list)
    """Images where no board was found (listed and left out)."""

    def summary(self) -> str:
        """A human-readable report: figures, per-image errors, skipped images."""
        K = self.calibration.camera_matrix
        lines = [f"RMS reprojection error {self.calibration.rms_px:.3f} px over "
                 f"{len(self.used)} images",
                 f"fx={K[0, 0]:.1f} fy={K[1, 1]:.1f} cx={K[0, 2]:.1f} cy={K[1, 2]:.1f} px",
                 "dist_coeffs " + " ".join(f"{c:+.4f}" for c in self.calibration.dist_coeffs)]
        pairs = zip(self.used, self.per_image_rms_px, strict=True)
        lines += [f"  {name}: {err:.3f} px" for name, err in pairs]
        lines += [f"  {name}: no board found, skipped" for name in self.skipped]
        return "\n".join(lines)


def parse_pattern(text: str) -> tuple[int, int]:
    """``"9x6"`` -> ``(9, 6)`` inner corners (columns, rows)."""
    try:
        cols, rows = (int(p) for p in text.lower().split("x"))
    except ValueError as exc:
        raise CalibrationError(f"pattern must look like 9x6 (inner corners), got {text!r}") \
            from exc
    if cols < 2 or rows < 2:
        raise CalibrationError(f"pattern needs at least 2x2 inner corners, got {text!r}")
    return cols, rows


def find_chessboard(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners of a chessboard in a grey image, shape (n, 1, 2), or None."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    refined = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)
    return np.asarray(refined, np.float32).reshape(-1, 1, 2)


def _image_paths(images: Path | Sequence[Path | str]) -> list[Path]:
    if isinstance(images, (str, Path)):
        folder = Path(images)
        if not folder.is_dir():
            raise CalibrationError(f"--images must be a folder of chessboard photos, "
                                   f"{folder} is not a folder")
        paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    else:
        paths = [Path(p) for p in images]
    if not paths:
        raise CalibrationQualityError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {images}")
    return paths


def calibrate_camera(images: Path | Sequence[Path | str], pattern: tuple[int, int],
                     square_size: float = 1.0, min_images: int = 5,
                     max_rms_px: float = 1.0) -> CameraCalibrationReport:
    """Fit intrinsics and distortion to chessboard photographs.

    ``images`` is a folder or a list of files, ``pattern`` the inner corners (columns, rows) and
    ``square_size`` the side of one square in any unit (only extrinsics depend on it). Images with
    no board found are listed in the report and skipped. Raises CalibrationQualityError when fewer
    than ``min_images`` are usable, when the images differ in size, or when the RMS reprojection
    error exceeds ``max_rms_px``.
    """
    require_range("", "square_size", square_size, lo=0, lo_open=True, error=CalibrationError)
    cols, rows = pattern
    board = np.zeros((cols * rows, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_size
    object_points, image_points, used, skipped = [], [], [], []
    size: tuple[int, int] | None = None
    for path in _image_paths(images):
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            skipped.append(path.name)
            continue
        this_size = (gray.shape[1], gray.shape[0])
        if size is None:
            size = this_size
        elif this_size != size:
            raise CalibrationQualityError(f"{path.name} is {this_size[0]}x{this_size[1]} but "
                                          f"earlier images are {size[0]}x{size[1]}: calibrate "
                                          f"one resolution at a time")
        corners = find_chessboard(gray, pattern)
        if corners is None:
            skipped.append(path.name)
            continue
        object_points.append(board)
        image_points.append(corners)
        used.append(path.name)
    if len(used) < min_images or size is None:
        raise CalibrationQualityError(
            f"a {cols}x{rows} board was found in {len(used)} image(s), at least {min_images} are "
            f"needed; not found in: {', '.join(skipped) or '-'}. Take more photos with the whole "
            f"board visible, at different angles and distances")
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(object_points, image_points, size, None,
                                                     None)
    per_image = []
    for obj, img, rvec, tvec in zip(object_points, image_points, rvecs, tvecs, strict=True):
        projected, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
        residual = projected.reshape(-1, 2) - img.reshape(-1, 2)
        per_image.append(float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))))
    if not rms <= max_rms_px:
        worst = sorted(zip(per_image, used, strict=True), reverse=True)[:3]
        raise CalibrationQualityError(
            f"RMS reprojection error {rms:.3f} px exceeds the limit {max_rms_px} px; worst "
            f"images: {', '.join(f'{n} ({e:.2f} px)' for e, n in worst)}. Remove blurred "
            f"photos or check the pattern size")
    calib = CameraCalibration(K, dist.reshape(-1), size, float(rms))
    return CameraCalibrationReport(calib, used, per_image, skipped)
