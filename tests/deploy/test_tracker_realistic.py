"""The tracker on realistic frames (issue 14): shading, highlight, shadow, blur, noise, uneven
light, MJPEG, a dark arm over 60 % of the ball, ball-coloured hands over it; the colour
calibrated on the first frame as a user would. Never off by more than 3 px while reporting
found."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from ballplate.calibration.color import calibrate_color, hsv_mask
from ballplate.calibration.file import default_calibration
from ballplate.calibration.tracker import BallLocator, RadiusModel, detect_ball
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene

from ._scenes import ball_on_plate

BASE = default_calibration()
_FIRST, _TRUTH = FrameRenderer(BASE, RenderConfig.realistic(hand_probability=0.0, seed=40)).render(
    Scene(np.array([0.03, -0.02, 0.02]), 0.02, (0.0, 0.0), 0.15))
CAL = replace(BASE, color=calibrate_color(_FIRST, _TRUTH.ball_center_px, 6))
CONFIG = BallLocator(CAL).config


def _run(config: RenderConfig, n: int, seed: int) -> tuple[np.ndarray, int, list[float]]:
    """Pixel errors of the found balls, how many were found, covered shares of all frames."""
    renderer = FrameRenderer(CAL, config)
    rng = np.random.default_rng(seed)
    errors, covered = [], []
    for _ in range(n):
        scene = ball_on_plate(rng, speed_mps=0.4)
        image, truth = renderer.render(scene)
        covered.append(truth.covered_fraction)
        d = detect_ball(image, CONFIG, None, RadiusModel.of(CAL, scene.tilt_rad))
        if d.found:
            errors.append(float(np.hypot(*(d.center_px - truth.ball_center_seen_px))))
    return np.array(errors), len(errors), covered


def test_clear_realistic_frames_are_found_with_sub_pixel_error() -> None:
    errors, found, _ = _run(RenderConfig.realistic(hand_probability=0.0, seed=41), 200, 41)
    assert found >= 198  # >= 99 %
    assert np.percentile(errors, 95) <= 1.5 and errors.max() <= 3.0


def test_ball_60_percent_under_a_dark_arm_is_within_3_px() -> None:
    config = RenderConfig.realistic(hand_probability=0.0, occlusion_fraction=(0.6, 0.6), seed=42)
    errors, found, covered = _run(config, 150, 42)
    assert np.mean(covered) > 0.55
    assert np.sum(errors <= 3.0) >= 0.9 * 150
    assert found == 0 or errors.max() <= 3.0


def test_ball_coloured_fingers_over_the_ball_never_fool_it() -> None:
    config = RenderConfig.realistic(hand_probability=1.0, seed=43)
    # The hand is of the ball's colour: it is inside the calibrated range.
    hand = np.zeros((40, 40, 3), np.uint8)
    hand[:] = config.hand_bgr
    assert hsv_mask(cv2.cvtColor(hand, cv2.COLOR_BGR2HSV), CAL.color).all()
    errors, found, covered = _run(config, 200, 43)
    assert sum(c > 0.2 for c in covered) > 60  # fingers over the ball in many frames
    assert found >= 0.7 * 200
    assert errors.max() <= 3.0


def test_rolling_shutter_frames_are_located_where_the_ball_was_seen() -> None:
    errors, found, _ = _run(RenderConfig.realistic(hand_probability=0.0,
                                                   rolling_shutter_s=0.02, seed=44), 100, 44)
    assert found >= 99 and errors.max() <= 3.0


@pytest.mark.parametrize("hands", [0.0, 1.0])
def test_no_ball_no_detection_even_with_hands(hands: float) -> None:
    renderer = FrameRenderer(CAL, RenderConfig.realistic(hand_probability=hands, seed=45))
    rng = np.random.default_rng(45)
    for _ in range(100):
        image, truth = renderer.render(ball_on_plate(rng, visible=False))
        assert not truth.ball_visible and not detect_ball(image, CONFIG).found
