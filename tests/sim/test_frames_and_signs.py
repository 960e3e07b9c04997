"""Frame and sign conventions: the physics agrees with deploy.observation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate.observation import plate_rotation, rolling_acceleration
from ballplate.sim.physics import PhysicsParams, PlatePhysics


@pytest.fixture
def physics():
    ph = PlatePhysics(PhysicsParams(rolling_friction=0.0, spinning_friction=0.0))
    yield ph
    ph.close()


def _roll(ph: PlatePhysics, tilt: tuple[float, float], seconds: float = 0.4) -> np.ndarray:
    ph.reset((0.0, 0.0), 0.0, tilt_rad=tilt)
    ph.step(int(seconds / ph.dt_s))
    return ph.ball_state().position_plate_m


def test_positive_theta_y_rolls_the_ball_towards_plus_x(physics: PlatePhysics) -> None:
    p = _roll(physics, (0.0, 0.05))
    assert p[0] > 0.01 and abs(p[1]) < 1e-4


def test_positive_theta_x_rolls_the_ball_towards_minus_y(physics: PlatePhysics) -> None:
    p = _roll(physics, (0.05, 0.0))
    assert p[1] < -0.01 and abs(p[0]) < 1e-4


@pytest.mark.parametrize("hollow", [True, False])
def test_rolling_acceleration_matches_the_contract(hollow: bool) -> None:
    params = PhysicsParams(ball_hollow=hollow, rolling_friction=0.0, spinning_friction=0.0)
    with PlatePhysics(params) as ph:
        tilt = (0.03, -0.04)
        ph.reset((0.0, 0.0), 0.0, tilt_rad=tilt)
        t = 0.3
        ph.step(int(round(t / ph.dt_s)))
        p = ph.ball_state().position_plate_m[:2]
        expected = 0.5 * rolling_acceleration(*tilt, params.rolling_factor) * t * t
        np.testing.assert_allclose(p, expected, rtol=0.05)


def test_plate_frame_is_r_transpose_of_world(physics: PlatePhysics) -> None:
    physics.reset((0.05, -0.03), 0.0, tilt_rad=(0.1, -0.07))
    physics.step(1)
    s = physics.ball_state()
    qx, qy = physics.tilt()
    np.testing.assert_allclose(plate_rotation(qx, qy) @ s.position_plate_m, s.position_world_m,
                               atol=1e-12)
    assert abs(s.position_plate_m[2] - physics.params.ball_radius_m) < 1e-3


def test_joints_slew_at_the_speed_limit() -> None:
    params = PhysicsParams(joint_max_speed_radps=2.0)
    with PlatePhysics(params) as ph:
        ph.reset((0.0, 0.0), 0.0)
        ph.set_tilt(0.0, 0.2)
        ph.step(12)  # 50 ms at 2 rad/s: 0.1 rad at most
        assert math.isclose(ph.tilt()[1], 12 * ph.dt_s * 2.0, rel_tol=0.02)
        ph.step(240)
        assert math.isclose(ph.tilt()[1], 0.2, abs_tol=1e-3)


def test_mount_offset_tilts_the_plate_at_zero_command() -> None:
    params = PhysicsParams(mount_offset_rad=(0.0, 0.02), rolling_friction=0.0)
    with PlatePhysics(params) as ph:
        p = _roll(ph, (0.0, 0.0))
        assert p[0] > 0.001
        assert math.isclose(ph.tilt()[1], 0.02, abs_tol=1e-6)


def test_ball_inertia_hollow_and_solid() -> None:
    hollow = PhysicsParams(ball_hollow=True)
    solid = PhysicsParams(ball_hollow=False)
    assert math.isclose(hollow.rolling_factor, 3 / 5)
    assert math.isclose(solid.rolling_factor, 5 / 7)
