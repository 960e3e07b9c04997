"""The Moab's conventions in the simulator, written from moabian's own statements, and the
mechanism at the edge of its reach (microsoft/moabian at 4298a6b4).

moabian's statements used here:
- ``sw/controllers.py`` ``pid_controller``: ``action_x = Kp * x + ...`` and ``action_y = Kp * y +
  ...``, returned as ``Vector2(action_x, action_y)``; ``sw/env.py`` ``MoabEnv.step`` unpacks the
  action as ``pitch, roll = action``: the PID's pitch grows with x, its roll with y.
- ``sw/hardware.py`` ``plate_angles_to_servo_positions``: ``z1 = pivot + sin(roll) · side/√3``,
  ``z2 = r + sin(-pitch) · side/2``, ``z3 = r - sin(-pitch) · side/2`` and ``servo = 180° -
  asin(z / (2 · arm))``: a positive roll raises arm 1 (smaller servo 1 angle), a positive pitch
  raises arm 3 and lowers arm 2.
- A PID with positive gains keeps the ball only if a positive pitch makes a ball at +x roll
  back towards the centre, and a positive roll a ball at +y.
"""

from __future__ import annotations

import numpy as np
import pytest

from ballplate.controllers import MoabPIDConfig, MoabPIDController
from ballplate.rigs import device_servo_angles, load_rig, moabian_to_tilt
from ballplate.sim.env import BallPlateEnv
from ballplate.sim.mechanism import ServoDrive

# Every random servo, level and camera error off, the ball placed on the surface.
EXACT = {"mount_offset_rad": [0.0, 0.0], "servo_gain": [1.0, 1.0],
         "servo_offset_rad": [0.0, 0.0], "action_delay_s": 0.0, "drop_height_m": 0.0,
         "observation_noise_m": 0.0, "dropout_probability": 0.0}


def _level() -> np.ndarray:
    return device_servo_angles(load_rig("moab"), 0.0, 0.0)


def test_moabs_pid_pitches_with_x_and_rolls_with_y() -> None:
    c = MoabPIDController(MoabPIDConfig(velocity="difference"))
    pitch, roll = c.angles_deg(0.03, 0.0)
    assert pitch > 0.0 and roll == 0.0
    c.reset()
    pitch, roll = c.angles_deg(0.0, 0.03)
    assert roll > 0.0 and pitch == 0.0


def test_a_positive_roll_raises_arm_1_only() -> None:
    servo = device_servo_angles(load_rig("moab"), *moabian_to_tilt(0.0, 10.0))
    level = _level()
    assert servo[0] < level[0]  # arm 1 up: a smaller servo angle
    assert servo[1] > level[1] and servo[2] > level[2]  # arms 2 and 3 down, alike
    assert servo[1] == pytest.approx(servo[2])


def test_a_positive_pitch_raises_arm_3_and_lowers_arm_2() -> None:
    servo = device_servo_angles(load_rig("moab"), *moabian_to_tilt(10.0, 0.0))
    level = _level()
    assert servo[2] < level[2] and servo[1] > level[1]
    assert servo[0] == pytest.approx(level[0])


@pytest.mark.parametrize("axis", [0, 1])
def test_moab_pid_rolls_a_ball_at_rest_back_towards_the_centre(axis: int) -> None:
    """Through the environment: a ball at rest 4 cm out along +x (or +y) on the moab rig."""
    start = [0.0, 0.0]
    start[axis] = 0.04
    env = BallPlateEnv(preset="moab")
    controller = MoabPIDController(MoabPIDConfig(control_hz=30.0))
    try:
        obs, info = env.reset(seed=3, options={"ball_xy_m": start, "ball_velocity_mps": [0, 0],
                                               "tilt_rad": [0.0, 0.0], "params": EXACT})
        controller.reset()
        first = controller.act(obs)
        # x: θy < 0 raises the +x side; y: θx > 0 raises the +y side.
        assert (first[1] < 0.0) if axis == 0 else (first[0] > 0.0)
        obs, *_, info = env.step(first)
        for _ in range(14):  # half a second
            obs, _, terminated, _, info = env.step(controller.act(obs))
            assert not terminated
        position = info["position_plate_m"]
        assert position[axis] < 0.03  # on its way back, not out
        assert abs(position[1 - axis]) < 0.005
    finally:
        env.close()


def _settle(drive: ServoDrive, pitch_deg: float, roll_deg: float) -> tuple[float, float]:
    drive.command(*moabian_to_tilt(pitch_deg, roll_deg))
    for _ in range(240):  # one second of physics steps
        tx, ty, _ = drive.advance(1 / 240)
    return tx, ty


def test_servos_clipped_beyond_the_reach_take_the_plate_to_its_edge_not_freeze_it() -> None:
    """moabian clips each servo to 90..160° on its own; at pitch = roll = -22° the clipped
    commands match no pose of the mechanism. The servos turn as far as the rods let them and
    the plate ends at the edge of its reach, tilted the commanded way; a next command that is
    out of reach too moves it along that edge (the servos do not freeze where they bound)."""
    rig = load_rig("moab")
    drive = ServoDrive(rig)
    drive.reset(0.0, 0.0)
    target = moabian_to_tilt(-22.0, -22.0)
    tx, ty = _settle(drive, -22.0, -22.0)
    assert 90.0 in drive.held_deg  # one servo clipped at its range
    # Most of the way there (the mechanism reaches about 15° about both axes at once).
    assert tx * target[0] > 0 and abs(tx) > 0.2 and ty * target[1] > 0 and abs(ty) > 0.2
    tx2, ty2 = _settle(drive, -22.0, -14.0)
    fresh = ServoDrive(rig)
    fresh.reset(0.0, 0.0)
    fx, fy = _settle(fresh, -22.0, -14.0)
    assert abs(tx2 - tx) > 0.05  # it moved on
    assert tx2 == pytest.approx(fx, abs=0.01) and ty2 == pytest.approx(fy, abs=0.02)
    tx, ty = _settle(drive, 0.0, 0.0)
    assert abs(tx) < 0.01 and abs(ty) < 0.01
