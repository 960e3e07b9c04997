"""The synthetic frame renderer: geometry through the calibrated model, ground truth, options."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.calibration.plate import plate_rotation, plate_to_pixel
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene

from ._scenes import ball_on_plate

CAL = default_calibration()


def test_frame_shape_and_ground_truth_agree_with_the_calibration() -> None:
    rng = np.random.default_rng(0)
    renderer = FrameRenderer(CAL, RenderConfig())
    for _ in range(20):
        scene = ball_on_plate(rng, tilt_rad=0.3)
        image, truth = renderer.render(scene)
        assert image.shape == (480, 640, 3) and image.dtype == np.uint8
        assert truth.ball_height_m == pytest.approx(0.02, abs=1e-12)
        pose = CAL.plate.pose(scene.tilt_rad)
        expected = plate_to_pixel(np.array([[*truth.ball_plate_m, 0.02]]), CAL.camera, pose)[0]
        np.testing.assert_allclose(truth.ball_center_px, expected, atol=1e-6)
        # The apparent radius is f·r/depth to within the lens distortion.
        depth = (pose.rotation @ np.array([*truth.ball_plate_m, 0.02]) + pose.translation_m)[2]
        assert truth.ball_radius_px == pytest.approx(600 * 0.02 / depth, rel=0.08)


def test_ball_pixels_have_the_ball_colour_and_the_plate_is_grey() -> None:
    scene = Scene(np.array([0.0, 0.05, 0.02]), 0.02, (0.0, 0.0), 0.15)
    image, truth = FrameRenderer(CAL, RenderConfig(noise_std=0.0)).render(scene)
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    x, y = (int(round(v)) for v in truth.ball_center_px)
    lo, hi = CAL.color.hsv_lower, CAL.color.hsv_upper
    assert lo[0] <= hsv[y, x, 0] <= hi[0] and hsv[y, x, 1] >= lo[1]
    plate_px = plate_to_pixel(np.array([[-0.05, -0.05]]), CAL.camera, CAL.plate.pose())[0]
    assert hsv[int(plate_px[1]), int(plate_px[0]), 1] < 30


def test_off_axis_sphere_is_elongated_away_from_the_centre() -> None:
    """Perspective: a sphere far off the optical axis images as an ellipse stretched radially."""
    renderer = FrameRenderer(CAL, RenderConfig())
    centre_cam = np.array([0.25, 0.2, 0.4])
    outline = renderer.ball_silhouette(centre_cam, 0.02)
    assert outline is not None
    c = outline[-1]
    radial = (c - CAL.camera.camera_matrix[:2, 2])
    radial /= np.linalg.norm(radial)
    spans = outline[:-1] - outline[:-1].mean(axis=0)
    along = np.ptp(spans @ radial)
    across = np.ptp(spans @ np.array([-radial[1], radial[0]]))
    assert along > across * 1.03


def test_same_seed_same_frames_other_seed_other_noise() -> None:
    scene = ball_on_plate(np.random.default_rng(1))
    a = FrameRenderer(CAL, RenderConfig(seed=5)).render(scene)[0]
    b = FrameRenderer(CAL, RenderConfig(seed=5)).render(scene)[0]
    c = FrameRenderer(CAL, RenderConfig(seed=6)).render(scene)[0]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_lighting_gain_and_motion_blur_change_the_frame() -> None:
    R = plate_rotation(0.0, 0.0)
    still = Scene(R @ np.array([0.0, 0.0, 0.02]), 0.02, (0.0, 0.0), 0.15)
    moving = Scene(still.ball_position_world_m, 0.02, (0.0, 0.0), 0.15, True,
                   np.array([1.0, 0.0, 0.0]))
    base, _ = FrameRenderer(CAL, RenderConfig(noise_std=0)).render(still)
    dim, truth = FrameRenderer(CAL, RenderConfig(noise_std=0, gain_range=(0.5, 0.5))).render(
        still)
    assert truth.gain == 0.5 and dim.mean() < 0.6 * base.mean()
    blurred, _ = FrameRenderer(CAL, RenderConfig(noise_std=0, exposure_s=0.01)).render(moving)
    x, y = (int(round(v)) for v in truth.ball_center_px)

    def tinted_width(img: np.ndarray, axis: int) -> int:
        saturation = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[y - 40:y + 41, x - 40:x + 41, 1]
        return int((saturation > 30).any(axis=axis).sum())

    # 1 m/s for 10 ms smears the ball ~11 px along the image x axis, not along y.
    assert tinted_width(blurred, 0) >= tinted_width(base, 0) + 8
    assert abs(tinted_width(blurred, 1) - tinted_width(base, 1)) <= 2


def test_invisible_ball_and_camera_inside_the_ball() -> None:
    renderer = FrameRenderer(CAL, RenderConfig())
    _, truth = renderer.render(Scene(np.array([0.0, 0.0, 0.02]), 0.02, (0.0, 0.0), 0.15, False))
    assert not truth.ball_visible and np.all(np.isnan(truth.ball_center_px))
    camera_position = -CAL.plate.level_pose().rotation.T @ CAL.plate.tvec_m
    _, truth = renderer.render(Scene(camera_position, 0.02, (0.0, 0.0), 0.15))
    assert not truth.ball_visible


@pytest.mark.parametrize("kwargs", [{"noise_std": -1.0}, {"gain_range": (1.2, 0.8)},
                                    {"exposure_s": 1.0}, {"occlusion_fraction": (0.2, 1.0)},
                                    {"distractors": 99}])
def test_render_config_is_validated(kwargs) -> None:
    with pytest.raises(ValueError, match="RenderConfig"):
        RenderConfig(**kwargs)


def test_scene_values_are_validated() -> None:
    with pytest.raises(ValueError, match="ball_position_world_m"):
        Scene(np.array([np.nan, 0.0, 0.0]), 0.02, (0.0, 0.0), 0.15)
    with pytest.raises(ValueError, match="ball_radius_m"):
        Scene(np.zeros(3), 0.0, (0.0, 0.0), 0.15)


def test_plate_is_drawn_at_the_scenes_size() -> None:
    renderer = FrameRenderer(CAL, RenderConfig(noise_std=0, markers=False))
    small, _ = renderer.render(Scene(np.array([0.0, 0.0, 0.02]), 0.02, (0.0, 0.0), 0.10, False))
    large, _ = renderer.render(Scene(np.array([0.0, 0.0, 0.02]), 0.02, (0.0, 0.0), 0.15, False))
    bright = lambda img: int((img.min(axis=2) > 150).sum())  # noqa: E731
    assert bright(small) == pytest.approx(bright(large) * (0.10 / 0.15) ** 2, rel=0.05)
