"""The ball's HSV range from a sample frame and a point or region."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ballplate.calibration.color import ColorCalibration, calibrate_color, hsv_mask
from ballplate.calibration.errors import CalibrationError, CalibrationQualityError
from ballplate.calibration.file import default_calibration
from ballplate.calibration.plate import plate_rotation
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene

CAL = default_calibration()


def _frame(config: RenderConfig, ball_xy=(0.04, -0.03), tilt=(0.0, 0.0)):
    position = plate_rotation(*tilt) @ np.array([*ball_xy, 0.02])
    return FrameRenderer(CAL, config).render(Scene(position, 0.02, tilt, 0.15, True))


def _ball_mask(truth, shape) -> np.ndarray:
    mask = np.zeros(shape[:2], np.uint8)
    c = tuple(int(round(v)) for v in truth.ball_center_px)
    cv2.circle(mask, c, int(truth.ball_radius_px - 2), 255, -1)
    return mask > 0


def test_range_from_a_point_covers_the_ball_and_not_the_plate() -> None:
    image, truth = _frame(RenderConfig(noise_std=2.0))
    color = calibrate_color(image, truth.ball_center_px, radius_px=8)
    mask = hsv_mask(cv2.cvtColor(image, cv2.COLOR_BGR2HSV), color) > 0
    ball = _ball_mask(truth, image.shape)
    assert mask[ball].mean() > 0.97
    assert mask[~ball].mean() < 0.002  # white plate, black markers and the table stay out


def test_range_from_a_region_survives_darker_lighting() -> None:
    image, truth = _frame(RenderConfig(noise_std=2.0))
    x, y = (int(v) for v in truth.ball_center_px)
    color = calibrate_color(image, region_px=(x - 8, y - 8, 16, 16))
    dark, dark_truth = _frame(RenderConfig(noise_std=2.0, gain_range=(0.65, 0.65)),
                              ball_xy=(-0.05, 0.06))
    mask = hsv_mask(cv2.cvtColor(dark, cv2.COLOR_BGR2HSV), color) > 0
    assert mask[_ball_mask(dark_truth, dark.shape)].mean() > 0.95


def test_red_hue_wraps_through_zero() -> None:
    image = np.zeros((40, 40, 3), np.uint8)
    image[:, :20] = (20, 10, 220)  # hue ~177
    image[:, 20:] = (10, 30, 220)  # hue ~3
    color = calibrate_color(image, region_px=(10, 10, 20, 20))
    assert color.wraps
    mask = hsv_mask(cv2.cvtColor(image, cv2.COLOR_BGR2HSV), color)
    assert mask.mean() > 250


def test_a_grey_sample_is_refused() -> None:
    image, _ = _frame(RenderConfig())
    with pytest.raises(CalibrationQualityError, match="too grey"):
        calibrate_color(image, (320, 100))  # on the white plate


def test_bad_points_regions_and_ranges_are_rejected() -> None:
    image, _ = _frame(RenderConfig())
    with pytest.raises(CalibrationError, match="outside"):
        calibrate_color(image, (900, 10))
    with pytest.raises(CalibrationError, match="inside"):
        calibrate_color(image, region_px=(630, 470, 20, 20))
    with pytest.raises(CalibrationError):
        calibrate_color(image)
    with pytest.raises(CalibrationError, match="outside"):
        ColorCalibration((200, 0, 0), (10, 255, 255))
    with pytest.raises(CalibrationError, match="empty"):
        ColorCalibration((10, 200, 0), (20, 100, 255))
