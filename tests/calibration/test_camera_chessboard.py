"""Camera calibration on the real chessboard photographs in tests/data/chessboard_9x6/."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.calibration.camera import CameraCalibration, calibrate_camera, parse_pattern
from ballplate.calibration.errors import CalibrationError, CalibrationQualityError

DATA = Path(__file__).resolve().parents[1] / "data" / "chessboard_9x6"


@pytest.fixture(scope="module")
def photos() -> Path:
    # Part of the repository's test data: missing photographs are a failure, not a skip.
    assert (DATA / "left01.jpg").is_file(), f"chessboard photographs missing from {DATA}"
    return DATA


@pytest.fixture(scope="module")
def report(photos: Path):
    return calibrate_camera(photos, (9, 6))


def test_matches_the_reference_figures_of_the_readme(report) -> None:
    # README: RMS about 0.41 px, fx 536.1, fy 536.0, cx 342.4, cy 235.5 (OpenCV's own pipeline).
    cal = report.calibration
    K = cal.camera_matrix
    assert cal.rms_px == pytest.approx(0.41, abs=0.03)
    assert K[0, 0] == pytest.approx(536.1, rel=0.01)
    assert K[1, 1] == pytest.approx(536.0, rel=0.01)
    assert K[0, 2] == pytest.approx(342.4, abs=3.0)
    assert K[1, 2] == pytest.approx(235.5, abs=3.0)
    assert cal.image_size == (640, 480)
    assert len(report.used) == 13 and report.skipped == []


def test_per_image_errors_are_consistent_with_the_total(report) -> None:
    errors = np.array(report.per_image_rms_px)
    assert len(errors) == len(report.used)
    assert np.all(errors > 0) and np.all(errors < 2.0)
    # Every image has the same 54 corners, so the total RMS is the quadratic mean of the images'.
    assert np.sqrt(np.mean(errors**2)) == pytest.approx(report.calibration.rms_px, rel=0.02)


def test_undistortion_straightens_a_board_row(report, photos: Path) -> None:
    from ballplate.calibration.camera import find_chessboard

    gray = cv2.imread(str(photos / "left12.jpg"), cv2.IMREAD_GRAYSCALE)
    corners = find_chessboard(gray, (9, 6)).reshape(6, 9, 2)
    cal = report.calibration

    def bow(points: np.ndarray) -> float:
        a, b = points[0], points[-1]
        d = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-d[1], d[0]])
        return float(np.abs((points - a) @ normal).max())

    raw = max(bow(corners[0]), bow(corners[-1]))
    und = cv2.undistortPoints(corners.reshape(-1, 1, 2), cal.camera_matrix, cal.dist_coeffs,
                              P=cal.camera_matrix).reshape(6, 9, 2)
    straight = max(bow(und[0]), bow(und[-1]))
    assert straight < 0.5 * raw


def test_images_without_a_board_are_listed_and_skipped(photos: Path, tmp_path: Path) -> None:
    for name in ("left01.jpg", "left02.jpg", "left03.jpg", "left04.jpg", "left05.jpg",
                 "left06.jpg"):
        shutil.copy(photos / name, tmp_path / name)
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((480, 640), 128, np.uint8))
    (tmp_path / "broken.jpg").write_bytes(b"not a jpeg")
    report = calibrate_camera(tmp_path, (9, 6))
    assert sorted(report.skipped) == ["blank.png", "broken.jpg"]
    assert len(report.used) == 6
    assert "blank.png: no board found, skipped" in report.summary()


def test_too_few_usable_images_is_refused(photos: Path, tmp_path: Path) -> None:
    for name in ("left01.jpg", "left02.jpg"):
        shutil.copy(photos / name, tmp_path / name)
    with pytest.raises(CalibrationQualityError, match="found in 2 image"):
        calibrate_camera(tmp_path, (9, 6), min_images=5)


def test_wrong_pattern_finds_nothing_and_is_refused(photos: Path) -> None:
    with pytest.raises(CalibrationQualityError, match="found in 0 image"):
        calibrate_camera(sorted(photos.glob("left0[1-3].jpg")), (7, 7), min_images=1)


def test_error_above_the_limit_is_refused(photos: Path) -> None:
    with pytest.raises(CalibrationQualityError, match="exceeds the limit"):
        calibrate_camera(photos, (9, 6), max_rms_px=0.1)


def test_pattern_parsing() -> None:
    assert parse_pattern("9x6") == (9, 6)
    with pytest.raises(CalibrationError):
        parse_pattern("nine by six")
    with pytest.raises(CalibrationError):
        parse_pattern("1x6")


def test_impossible_intrinsics_are_rejected() -> None:
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    with pytest.raises(CalibrationError, match="focal"):
        CameraCalibration(np.diag([-1.0, 500, 1]), np.zeros(5), (640, 480), 0.3)
    with pytest.raises(CalibrationError, match="principal point"):
        CameraCalibration(K, np.zeros(5), (320, 200), 0.3)
    with pytest.raises(CalibrationError, match="dist_coeffs"):
        CameraCalibration(K, np.zeros(3), (640, 480), 0.3)
    with pytest.raises(CalibrationError, match="rms_px"):
        CameraCalibration(K, np.zeros(5), (640, 480), float("nan"))
