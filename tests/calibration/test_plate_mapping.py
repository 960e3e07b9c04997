"""Pixels <-> plate metres: round trips, parallax, corner and ArUco calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.calibration.errors import CalibrationError, CalibrationQualityError
from ballplate.calibration.file import default_calibration
from ballplate.calibration.plate import (
    PlateCalibration,
    calibrate_plate_aruco,
    calibrate_plate_corners,
    detect_plate_pose_aruco,
    look_at_pose,
    pixel_to_plate,
    plate_rotation,
    plate_to_pixel,
)
from ballplate.observation import plate_rotation as observation_rotation
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene

CAL = default_calibration()
tilts = st.floats(-0.3, 0.3)
coords = st.floats(-0.15, 0.15)


def test_rotation_is_the_observation_contracts() -> None:
    """One ``plate_rotation`` (the ground floor's), bit for bit the three copies it replaced."""
    from ballplate.sim import physics

    assert plate_rotation is observation_rotation
    assert physics.plate_rotation is observation_rotation
    for tx, ty in ((0.1, -0.2), (-0.3, 0.25), (0.0, 0.4), (0.7853981633974483, -1e-9)):
        cx, sx, cy, sy = math.cos(tx), math.sin(tx), math.cos(ty), math.sin(ty)
        written_out = np.array([[cy, 0.0, sy], [sx * sy, cx, -sx * cy],
                                [-cx * sy, sx, cx * cy]])
        assert np.array_equal(plate_rotation(tx, ty), written_out)
        # Rx(θx) @ Ry(θy), the convention of every frame in the tree.
        rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
        ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
        np.testing.assert_allclose(plate_rotation(tx, ty), rx @ ry, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(x=coords, y=coords, h=st.floats(0.0, 0.05), tx=tilts, ty=tilts,
       cam_x=st.floats(-0.1, 0.1), cam_y=st.floats(-0.15, 0.0), cam_z=st.floats(0.35, 0.9))
def test_pixel_to_plate_inverts_plate_to_pixel(x: float, y: float, h: float, tx: float,
                                               ty: float, cam_x: float, cam_y: float,
                                               cam_z: float) -> None:
    pose0 = look_at_pose((cam_x, cam_y, cam_z))
    plate = PlateCalibration(pose0.rvec, pose0.translation_m, 0.15, 0.02)
    pose = plate.pose((tx, ty))
    pixel = plate_to_pixel(np.array([[x, y, h]]), CAL.camera, pose)
    back = pixel_to_plate(pixel, CAL.camera, pose, height_m=h)
    # cv2.undistortPoints iterates a fixed number of times: ~1 µm (0.001 px) is its floor.
    np.testing.assert_allclose(back[0], [x, y], atol=1e-5)


def test_parallax_of_the_ball_centre_is_corrected() -> None:
    pose = CAL.plate.pose()
    r = CAL.plate.ball_radius_m
    centre = np.array([[0.13, 0.12, r]])
    pixel = plate_to_pixel(centre, CAL.camera, pose)
    right = pixel_to_plate(pixel, CAL.camera, pose, height_m=r)[0]
    naive = pixel_to_plate(pixel, CAL.camera, pose, height_m=0.0)[0]
    np.testing.assert_allclose(right, centre[0, :2], atol=1e-7)
    # Mapping onto the surface instead reads the ball several millimetres too far out.
    assert np.linalg.norm(naive - centre[0, :2]) > 4e-3


def test_tilted_pose_moves_the_plate_as_the_joints_do() -> None:
    tilt = (0.2, -0.1)
    pose = CAL.plate.pose(tilt)
    level = CAL.plate.level_pose()
    p = np.array([0.1, -0.05, 0.0])
    world = plate_rotation(*tilt) @ p
    np.testing.assert_allclose(pose.rotation @ p + pose.translation_m,
                               level.rotation @ world + level.translation_m, atol=1e-12)


def test_corner_calibration_recovers_the_pose() -> None:
    h = CAL.plate.plate_half_size_m
    corners = plate_to_pixel(np.array([[h, h], [-h, h], [-h, -h], [h, -h]]), CAL.camera,
                             CAL.plate.pose())
    plate = calibrate_plate_corners(corners, CAL.camera, h, 0.02)
    np.testing.assert_allclose(plate.tvec_m, CAL.plate.tvec_m, atol=1e-6)
    np.testing.assert_allclose(plate.level_pose().rotation, CAL.plate.level_pose().rotation,
                               atol=1e-6)
    assert plate.reprojection_px < 1e-3


def test_corners_in_the_wrong_order_or_size_are_refused() -> None:
    h = CAL.plate.plate_half_size_m
    corners = plate_to_pixel(np.array([[h, h], [-h, h], [-h, -h], [h, -h]]), CAL.camera,
                             CAL.plate.pose())
    with pytest.raises(CalibrationQualityError):
        calibrate_plate_corners(corners[[0, 2, 1, 3]], CAL.camera, h, 0.02)
    with pytest.raises(CalibrationError):
        calibrate_plate_corners(corners[:3], CAL.camera, h, 0.02)


def _level_frame(tilt: tuple[float, float] = (0.0, 0.0), noise: float = 2.0) -> np.ndarray:
    renderer = FrameRenderer(CAL, RenderConfig(noise_std=noise))
    image, _ = renderer.render(Scene(np.array([0.0, 0.0, 0.02]), 0.02, tilt, 0.15, False))
    return image


def _mapping_error_m(pose_a, pose_b) -> float:
    grid = np.array([[x, y, 0.02] for x in np.linspace(-0.15, 0.15, 5)
                     for y in np.linspace(-0.15, 0.15, 5)])
    pixels = plate_to_pixel(grid, CAL.camera, pose_a)
    return float(np.abs(pixel_to_plate(pixels, CAL.camera, pose_b, 0.02) - grid[:, :2]).max())


def test_aruco_calibration_of_the_level_plate() -> None:
    plate = calibrate_plate_aruco(_level_frame(), CAL.camera, CAL.plate.aruco, 0.15, 0.02)
    assert plate.method == "aruco" and plate.extra["markers_used"] == [0, 1, 2, 3]
    assert _mapping_error_m(CAL.plate.pose(), plate.level_pose()) < 1e-3


def test_aruco_pose_per_frame_follows_the_tilt() -> None:
    tilt = (0.12, -0.18)
    found = detect_plate_pose_aruco(_level_frame(tilt), CAL.camera, CAL.plate.aruco)
    assert found is not None
    pose, _, _ = found
    assert _mapping_error_m(CAL.plate.pose(tilt), pose) < 1e-3
    # The measured tilt agrees with the true one to a fraction of a degree.
    relative = CAL.plate.level_pose().rotation.T @ pose.rotation
    true = plate_rotation(*tilt)
    angle = math.acos(min(1.0, (np.trace(true.T @ relative) - 1) / 2))
    assert angle < math.radians(0.5)


def test_aruco_without_markers_in_view_is_refused() -> None:
    blank = np.full((480, 640, 3), 200, np.uint8)
    assert detect_plate_pose_aruco(blank, CAL.camera, CAL.plate.aruco) is None
    with pytest.raises(CalibrationQualityError, match="markers"):
        calibrate_plate_aruco(blank, CAL.camera, CAL.plate.aruco, 0.15, 0.02)


def test_impossible_plate_values_are_rejected() -> None:
    pose = CAL.plate.level_pose()
    with pytest.raises(CalibrationError, match="ball_radius_m"):
        PlateCalibration(pose.rvec, pose.translation_m, 0.15, 0.2)
    with pytest.raises(CalibrationError, match="behind the camera"):
        PlateCalibration(pose.rvec, -pose.translation_m, 0.15, 0.02)
    with pytest.raises(CalibrationError, match="per_frame"):
        PlateCalibration(pose.rvec, pose.translation_m, 0.15, 0.02, per_frame=True)
