"""Tracker + locator against rendered ground truth: accuracy, ROI mode, robustness, bad frames."""

from __future__ import annotations

import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.calibration.tracker import BallLocator, FrameError, TrackerConfig, detect_ball
from ballplate.simulated.render import FrameRenderer, RenderConfig

from ._scenes import ball_on_plate

CAL = default_calibration()
ROBUST = RenderConfig(noise_std=4.0, gain_range=(0.6, 1.3), gradient_levels=35.0,
                      exposure_s=0.008, distractors=5, occlusion_fraction=(0.0, 0.35), seed=7)


def _errors(config: RenderConfig, n: int, seed: int, speed: float = 0.0):
    rng = np.random.default_rng(seed)
    renderer, locator = FrameRenderer(CAL, config), BallLocator(CAL)
    errors, missed = [], 0
    for _ in range(n):
        scene = ball_on_plate(rng, speed_mps=speed)
        image, truth = renderer.render(scene)
        locator.reset()
        m = locator.locate(image, scene.tilt_rad)
        if not m.found:
            missed += 1
            continue
        errors.append(m.position_m - truth.ball_plate_m)
    return np.array(errors), missed


def test_position_error_is_below_a_millimetre_rms() -> None:
    errors, missed = _errors(RenderConfig(seed=3), 150, seed=1)
    assert missed == 0
    rms = float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))
    assert rms < 1e-3
    assert np.abs(errors.mean(axis=0)).max() < 0.3e-3  # no systematic offset


def test_ignoring_the_tilt_costs_accuracy() -> None:
    """The plate pose at the frame's tilt matters: mapping with the level pose is worse."""
    rng = np.random.default_rng(2)
    renderer, locator = FrameRenderer(CAL, RenderConfig(seed=4)), BallLocator(CAL)
    right, wrong = [], []
    for _ in range(40):
        scene = ball_on_plate(rng, tilt_rad=0.25)
        image, truth = renderer.render(scene)
        locator.reset()
        right.append(np.linalg.norm(locator.locate(image, scene.tilt_rad).position_m
                                    - truth.ball_plate_m))
        locator.reset()
        wrong.append(np.linalg.norm(locator.locate(image).position_m - truth.ball_plate_m))
    assert np.sqrt(np.mean(np.square(right))) < 1e-3 < np.sqrt(np.mean(np.square(wrong)))


def test_tilt_source_supplies_the_tilt() -> None:
    rng = np.random.default_rng(3)
    scene = ball_on_plate(rng, tilt_rad=0.25)
    image, truth = FrameRenderer(CAL, RenderConfig()).render(scene)
    locator = BallLocator(CAL, tilt_source=lambda: scene.tilt_rad)
    assert np.linalg.norm(locator.locate(image).position_m - truth.ball_plate_m) < 1.5e-3


def test_roi_search_agrees_with_the_full_frame_and_follows_a_moving_ball() -> None:
    renderer, locator = FrameRenderer(CAL, RenderConfig(seed=5)), BallLocator(CAL)
    from ballplate.calibration.plate import plate_rotation
    from ballplate.simulated.render import Scene

    used_roi = []
    for k in range(60):
        t = k / 60
        xy = np.array([0.1 * np.cos(2 * np.pi * t), 0.08 * np.sin(2 * np.pi * t)])
        tilt = (0.05, -0.05)
        scene = Scene(plate_rotation(*tilt) @ np.array([*xy, 0.02]), 0.02, tilt, 0.15)
        image, truth = renderer.render(scene)
        m = locator.locate(image, tilt)
        full = detect_ball(image, locator.config)
        assert m.found and full.found
        np.testing.assert_allclose(m.detection.center_px, full.center_px, atol=0.05)
        assert np.linalg.norm(m.position_m - truth.ball_plate_m) < 2e-3
        used_roi.append(m.detection.used_roi)
    assert not used_roi[0] and all(used_roi[1:])


def test_a_wrong_prediction_falls_back_to_the_full_frame() -> None:
    rng = np.random.default_rng(6)
    image, truth = FrameRenderer(CAL, RenderConfig()).render(ball_on_plate(rng))
    far = truth.ball_center_px + np.array([200.0, 0.0])
    det = detect_ball(image, BallLocator(CAL).config, predicted_px=far)
    assert det.found and not det.used_roi
    assert np.linalg.norm(det.center_px - truth.ball_center_px) < 0.5


def test_robustness_set_detects_at_least_99_percent() -> None:
    """Noise, blur, lighting gain and gradient, distractors and partial occlusion together."""
    errors, missed = _errors(ROBUST, 400, seed=11, speed=0.4)
    assert missed <= 4  # >= 99 %
    # Occluded and blurred balls are still located to a few millimetres.
    assert np.percentile(np.linalg.norm(errors, axis=1), 95) < 4e-3


def test_no_ball_means_no_detection_even_with_distractors() -> None:
    rng = np.random.default_rng(12)
    renderer = FrameRenderer(CAL, ROBUST)
    locator = BallLocator(CAL)
    for _ in range(300):
        image, truth = renderer.render(ball_on_plate(rng, visible=False))
        assert not truth.ball_visible
        locator.reset()
        m = locator.locate(image)
        assert not m.found and np.all(np.isnan(m.position_m)) and m.confidence == 0.0


@pytest.mark.parametrize("fraction", [0.04, 0.1, 0.25, 0.45])
def test_partly_hidden_ball_is_found_at_its_centre(fraction: float) -> None:
    """A bar over ``fraction`` of the ball's diameter (rim, hand, servo arm): the centroid would
    move away by up to 8 px; the outline fit stays on the true centre."""
    config = RenderConfig(occlusion_fraction=(fraction, fraction), seed=13)
    renderer, locator = FrameRenderer(CAL, config), BallLocator(CAL)
    rng = np.random.default_rng(13)
    errors = []
    for _ in range(25):
        image, truth = renderer.render(ball_on_plate(rng, tilt_rad=0.0))
        locator.reset()
        m = locator.locate(image)
        assert m.found
        errors.append(np.linalg.norm(m.detection.center_px - truth.ball_center_px))
    assert np.percentile(errors, 90) < 1.0 and max(errors) < 1.6


@pytest.mark.parametrize("frame, message", [
    (None, "numpy array"),
    (np.zeros((480, 640), np.uint8), "shape"),
    (np.zeros((480, 640, 3), np.float32), "uint8"),
    (np.zeros((0, 0, 3), np.uint8), "empty"),
    (np.zeros((480, 640, 4), np.uint8), "shape"),
])
def test_corrupt_and_empty_frames_raise(frame, message: str) -> None:
    with pytest.raises(FrameError, match=message):
        BallLocator(CAL).locate(frame)


def test_blank_and_random_frames_hold_no_ball() -> None:
    cfg = BallLocator(CAL).config
    assert not detect_ball(np.zeros((480, 640, 3), np.uint8), cfg).found
    assert not detect_ball(np.full((480, 640, 3), 255, np.uint8), cfg).found
    noise = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    assert not detect_ball(noise, cfg).found


def test_tracker_config_is_validated() -> None:
    with pytest.raises(ValueError, match="min_radius_px"):
        TrackerConfig(CAL.color, min_radius_px=10, max_radius_px=5)
    with pytest.raises(ValueError, match="coarse_scale"):
        TrackerConfig(CAL.color, coarse_scale=3)
    with pytest.raises(ValueError, match="color"):
        TrackerConfig(color=(0, 0, 0))  # type: ignore[arg-type]


def test_plate_pose_measured_per_frame_from_the_markers() -> None:
    from dataclasses import replace

    cal = CAL.with_section(plate=replace(CAL.plate, per_frame=True))
    rng = np.random.default_rng(21)
    renderer, locator = FrameRenderer(cal, RenderConfig(seed=21)), BallLocator(cal)
    errors = []
    for _ in range(20):
        scene = ball_on_plate(rng, tilt_rad=0.25)
        image, truth = renderer.render(scene)
        locator.reset()
        m = locator.locate(image)  # no tilt given: the markers tell it
        assert m.found and m.plate_pose_measured
        errors.append(np.linalg.norm(m.position_m - truth.ball_plate_m))
    assert np.sqrt(np.mean(np.square(errors))) < 1.5e-3
