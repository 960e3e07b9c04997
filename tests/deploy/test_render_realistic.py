"""The realistic options of the renderer: each one does what it says, with its ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene

CAL = default_calibration()
STILL = Scene(np.array([0.0, 0.0, 0.02]), 0.02, (0.0, 0.0), 0.15)
QUIET = {"noise_std": 0.0, "markers": False}


def _render(scene: Scene = STILL, **kwargs) -> tuple[np.ndarray, object]:
    return FrameRenderer(CAL, RenderConfig(**{**QUIET, **kwargs})).render(scene)


def test_physical_shading_has_a_highlight_and_a_dark_limb() -> None:
    image, truth = _render(physical_shading=True)
    c, r = truth.ball_center_px, truth.ball_radius_px
    ys, xs = np.mgrid[0:480, 0:640]
    inside = np.hypot(xs - c[0], ys - c[1]) < r - 2
    v = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)[..., 2][inside]
    s = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)[..., 1][inside]
    assert v.max() >= 250 and s.min() < 150  # a near-white specular highlight
    assert np.percentile(v, 5) < 0.6 * np.percentile(v, 95)  # the side away from the light


def test_soft_shadow_falls_away_from_the_light() -> None:
    flat, truth = _render()
    shadowed, _ = _render(shadow_strength=0.6)
    diff = flat.astype(int).sum(axis=2) - shadowed.astype(int).sum(axis=2)
    ys, xs = np.nonzero(diff > 30)
    assert len(xs) > 100
    # The light is at -x, +y of the world; the shadow lies on the other side of the ball.
    offset = np.array([xs.mean(), ys.mean()]) - truth.ball_center_px
    light_img = CAL.plate.level_pose().rotation @ np.array([-0.35, 0.45, 1.0])
    assert offset @ light_img[:2] < 0


def test_vignetting_and_uneven_light_darken_the_corners() -> None:
    image, _ = _render(STILL.__class__(STILL.ball_position_world_m, 0.02, (0, 0), 0.15, False),
                       vignetting=0.4)
    grey = image.astype(float).mean(axis=2)
    assert grey[:20, :20].mean() < 0.75 * grey[230:250, 310:330].mean()
    a, _ = _render(uneven_light=0.3, seed=1)
    b, _ = _render(uneven_light=0.3, seed=2)
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 3


def test_jpeg_compression_changes_the_frame_like_a_camera_would() -> None:
    raw, _ = _render()
    jpeg, _ = _render(jpeg_quality=60)
    err = np.abs(raw.astype(int) - jpeg.astype(int))
    assert 0.2 < err.mean() < 5 and err.max() > 10


def test_rolling_shutter_moves_the_ball_by_its_speed_times_the_row_time() -> None:
    scene = Scene(np.array([0.0, 0.08, 0.02]), 0.02, (0.0, 0.0), 0.15, True,
                  np.array([1.0, 0.0, 0.0]))
    _, truth = _render(scene, rolling_shutter_s=0.02)
    assert truth.row_time_s == pytest.approx((truth.ball_center_px[1] / 480 - 0.5) * 0.02)
    shift = truth.ball_center_seen_px - truth.ball_center_px
    assert abs(shift[0]) > 1.0 and abs(shift[1]) < 0.5 * abs(shift[0])


def test_hands_cover_the_ball_and_say_how_much() -> None:
    renderer = FrameRenderer(CAL, RenderConfig.realistic(hand_probability=1.0, seed=3))
    covered = [renderer.render(STILL)[1] for _ in range(40)]
    assert all(t.hand_in_view for t in covered)
    fractions = np.array([t.covered_fraction for t in covered])
    assert (fractions > 0.2).sum() >= 8 and (fractions == 0).sum() >= 8


def test_realistic_config_and_its_validation() -> None:
    cfg = RenderConfig.realistic(jpeg_quality=90)
    assert cfg.physical_shading and cfg.jpeg_quality == 90 and cfg.hand_probability == 0.1
    for bad in ({"jpeg_quality": 101}, {"vignetting": 1.5}, {"light_direction": (0, 0, -1)},
                {"rolling_shutter_s": 1.0}, {"hand_probability": -0.1}, {"shininess": 0.0}):
        with pytest.raises(ValueError, match="RenderConfig"):
            RenderConfig(**bad)
