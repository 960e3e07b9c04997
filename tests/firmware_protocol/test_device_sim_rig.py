"""The simulated device on a rig: servo count, the rig's servos, its forward kinematics, and a
round plate's rim (``ballplate-device-sim --rig``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate.rigs import RigError, load_rig, rig_kinematics
from ballplate.simulated.device_sim.config import DeviceSimConfig
from ballplate.simulated.device_sim.rig import RigDevice, ServoModel


def test_moab_device_pose_is_the_rigs_forward_kinematics() -> None:
    dev = RigDevice("moab")
    kin = rig_kinematics(load_rig("moab"))
    assert dev.servo_count == 3 and dev.centre_deg == 125.0
    # the host's commands for a 10°, -6° tilt, as the wire carries them (relative to 125°)
    wire = kin.servo_angles(math.radians(10), math.radians(-6)) - 125.0
    for ch, deg in enumerate(wire):
        dev.command(ch, float(deg))
    horns = dev.advance(1.0)  # long enough to arrive at the rig's speed
    # whole-degree servos: each horn sits on the nearest whole degree of the command
    assert horns == tuple(float(round(v + 125.0)) for v in wire)
    assert dev.tilt(horns) == pytest.approx(kin.plate_pose(list(horns)).tilt_rad, abs=1e-12)
    assert np.degrees(dev.tilt(horns)) == pytest.approx((10.0, -6.0), abs=1.0)


def test_servo_model_speed_deadband_and_resolution() -> None:
    servo = ServoModel(speed_deg_per_s=100.0, deadband_deg=0.35, resolution_deg=1.0,
                       start_deg=150.0)
    servo.command(150.3)  # rounds to 150: no move
    assert servo.advance(0.1) == 150.0
    servo.command(152.4)  # 152, beyond the deadband
    assert servo.advance(0.01) == pytest.approx(151.0)  # 100 °/s for 10 ms
    assert servo.advance(1.0) == 152.0
    free = ServoModel(speed_deg_per_s=400.0, deadband_deg=0.0, resolution_deg=0.0, start_deg=0.0)
    free.command(0.123)
    assert free.advance(1.0) == 0.123


def test_round_plate_loses_the_ball_past_its_rim() -> None:
    moab, square = RigDevice("moab"), RigDevice("rig")
    assert not moab.lost(0.07, 0.07)          # 99 mm from the centre, inside 112.5 mm
    assert moab.lost(0.08, 0.08)              # 113 mm: past the rim, though inside the square
    assert not square.lost(0.14, 0.14) and square.lost(0.151, 0.0)
    assert moab.physics_overrides()["plate_half_size_m"] == 0.1125


def test_rig_config_errors_are_one_line() -> None:
    with pytest.raises(RigError, match="neither a built-in rig"):
        DeviceSimConfig(rig="nosuchrig")
    with pytest.raises(ValueError, match="rig and calibration_path"):
        DeviceSimConfig(rig="moab", calibration_path="cal.json")
    assert DeviceSimConfig(rig="moab").rig == "moab"


@pytest.mark.slow
def test_moab_scene_tilts_as_the_forward_kinematics_says() -> None:
    pytest.importorskip("pybullet")
    from ballplate.simulated.device_sim.plate import Plate

    dev = RigDevice("moab")
    kin = dev.kinematics
    plate = Plate(lambda *deg: kin.plate_pose(list(deg)).tilt_rad, dev.physics_overrides(),
                  dev.lost)
    try:
        horns = (140.0, 152.0, 147.0)
        plate.set_servos(horns)
        for k in range(1, 11):
            plate.advance_to(0.1 * k)
        assert plate.physics.tilt() == pytest.approx(kin.plate_pose(list(horns)).tilt_rad,
                                                     abs=2e-3)
        plate.drop(0.0, 0.0, 0.0, 0.0, 0.0)
        t = 1.0
        while not plate.off_plate and t < 6.0:  # tilted, no control: the ball rolls off
            t += plate.dt_s
            plate.advance_to(t)
        assert plate.off_plate
        x, y = plate.physics.ball_state().position_plate_m[:2]
        # lost at the rim, still over the square scene plate
        assert 0.1125 < math.hypot(x, y) < 0.1125 + 0.005 and max(abs(x), abs(y)) < 0.1125
    finally:
        plate.close()
