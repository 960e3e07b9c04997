"""The built-in rigs hold today's numbers: each value equals the constant it was taken from."""

from __future__ import annotations

import math
from dataclasses import fields

import pytest

from ballplate.calibration.file import (
    SIM_CAMERA_POSITION_M,
    SIM_FOCAL_PX,
    SIM_IMAGE_SIZE,
    default_calibration,
)
from ballplate.calibration.plate import ArucoLayout
from ballplate.calibration.servo import ServoCalibration, ServoMap
from ballplate.rigs import BUILTIN_RIGS, check_rig, load_rig, rig_kinematics
from ballplate.rigs.schema import RANDOMIZATION_KEYS
from ballplate.sim.config import EnvConfig
from ballplate.sim.physics import PhysicsParams
from ballplate.sim.presets import PRESETS
from ballplate.sim.randomization import EpisodeParams, RandomizationConfig


def _physics_of(rig) -> dict[str, object]:
    return {"plate_half_size_m": rig.plate.size_m, "plate_thickness_m": rig.plate.thickness_m,
            "plate_mass_kg": rig.plate.mass_kg, "ball_radius_m": rig.ball.radius_m,
            "ball_mass_kg": rig.ball.mass_kg, "ball_hollow": rig.ball.hollow,
            "lateral_friction": rig.contact.lateral_friction,
            "rolling_friction": rig.contact.rolling_friction_m,
            "spinning_friction": rig.contact.spinning_friction_m,
            "restitution": rig.contact.restitution,
            "joint_max_speed_radps": rig.servos.speed_rad_per_s}


@pytest.mark.parametrize("name", ["rig", "rig-linkage"])
def test_rig_holds_todays_simulated_rig(name: str) -> None:
    rig = load_rig(name)
    physics, env = PhysicsParams(), EnvConfig()
    for key, value in _physics_of(rig).items():
        assert value == getattr(physics, key), key
    assert rig.plate.ball_lost_beyond_m == physics.plate_half_size_m
    assert rig.control.rate_hz == env.control_hz
    assert rig.control.tilt_limit_rad == env.tilt_limit_rad
    assert rig.sensor.latency_s == env.assumed_latency_s
    assert rig.sensor.rate_hz == sum(RandomizationConfig().camera_hz) / 2
    assert rig.sensor.mount == "above"
    assert rig.sensor.resolution_px == SIM_IMAGE_SIZE
    assert rig.sensor.position_m == SIM_CAMERA_POSITION_M
    assert rig.sensor.focal_px == SIM_FOCAL_PX
    defaults = EpisodeParams.__dataclass_fields__
    assert rig.servos.deadband_deg == defaults["servo_deadband_rad"].default
    assert rig.servos.resolution_deg == defaults["servo_quantum_rad"].default
    servo = ServoCalibration()
    assert rig.servos.range_deg == (-servo.limit_deg, servo.limit_deg)
    layout = default_calibration().plate.aruco
    assert [(m.id, m.center_m, m.size_m) for m in rig.plate.markers] == [
        (m.marker_id, tuple(m.center_m), m.size_m) for m in layout.markers]
    assert layout.to_dict() == ArucoLayout.corners_of_plate(0.15).to_dict()
    assert rig.randomization == RandomizationConfig().to_dict() | {
        k: tuple(v) for k, v in RandomizationConfig().to_dict().items() if isinstance(v, list)}


def test_rig_mechanism_is_the_simulated_direct_gimbal() -> None:
    rig, servo = load_rig("rig"), ServoCalibration()
    assert rig.mechanism.kind == "two-servo-direct"
    assert servo.mechanism == "direct"
    assert rig.mechanism.offset_deg == servo.zero_offset_deg
    assert rig.mechanism.direction == servo.sign
    assert rig.mechanism.pivot_height_m == servo.pivot_height_m
    kin, today = rig_kinematics(rig), ServoMap(servo)
    for tx, ty in ((0.1, -0.2), (0.25, 0.25), (-0.05, 0.0)):
        assert list(kin.servo_angles(tx, ty)) == pytest.approx(today.tilt_to_servo(tx, ty),
                                                               abs=1e-12)


def test_rig_linkage_is_todays_linkage_preset() -> None:
    rig = load_rig("rig-linkage")
    preset = ServoCalibration.linkage_preset()
    assert preset.linkage is not None
    for arm, g in zip(rig.mechanism.arms, preset.linkage, strict=True):
        assert arm.attachment_m == g.attachment_m
        assert arm.horn_length_m == g.horn_length_m
        assert arm.rod_length_m == g.rod_length_m
        assert arm.horn_azimuth_rad == g.horn_azimuth_rad
    assert rig.control.tilt_limit_rad == preset.max_tilt_rad
    kin, today = rig_kinematics(rig), ServoMap(preset)
    for tx in (-0.25, -0.1, 0.0, 0.13, 0.25):
        for ty in (-0.25, 0.0, 0.2, 0.25):
            assert list(kin.servo_angles(tx, ty)) == pytest.approx(today.tilt_to_servo(tx, ty),
                                                                   abs=1e-9)


def test_seed_holds_the_seed_preset() -> None:
    rig, seed = load_rig("seed"), PRESETS["seed"]()
    for key, value in _physics_of(rig).items():
        assert value == getattr(seed.physics, key), key
    assert rig.control.rate_hz == seed.control_hz
    assert rig.control.tilt_limit_rad == seed.tilt_limit_rad == math.pi / 4
    assert rig.sensor.latency_s == seed.assumed_latency_s
    assert rig.sensor.rate_hz == seed.randomization.camera_hz[0]
    expected = {k: tuple(v) if isinstance(v, list) else v
                for k, v in seed.randomization.to_dict().items()}
    assert dict(rig.randomization) == expected


def test_randomization_keys_are_the_simulators() -> None:
    assert set(RANDOMIZATION_KEYS) == {f.name for f in fields(RandomizationConfig)}


@pytest.mark.parametrize("name", BUILTIN_RIGS)
def test_every_builtin_rig_passes_its_check(name: str) -> None:
    rig = load_rig(name)
    report = check_rig(rig)
    assert report.content_hash == rig.content_hash()
    assert report.level_servo_deg == pytest.approx(
        tuple(rig_kinematics(rig).level_servo_angles()))


def test_moab_published_numbers() -> None:
    rig = load_rig("moab")
    m = rig.mechanism
    assert rig.plate.shape == "round" and rig.plate.size_m == pytest.approx(0.225 / 2)
    assert m.kind == "three-servo"
    assert m.arm_length_m == m.rod_length_m == pytest.approx(0.055)
    assert m.attachment_radius_m == pytest.approx(0.17087 / math.sqrt(3), abs=1e-12)
    assert m.nominal_height_m == pytest.approx(0.080)
    assert rig.servos.range_deg == (90.0, 160.0)
    assert rig.servos.resolution_deg == 1.0
    assert rig.control.tilt_limit_rad == pytest.approx(math.radians(22))
    assert rig.control.rate_hz == rig.sensor.rate_hz == 30.0
    assert rig.sensor.mount == "below"
    # 300°/s at the plate (the makers' simulator), within 1 %.
    assert check_rig(rig).plate_speed_rad_per_s == pytest.approx(math.radians(300), rel=0.01)
    # moabian's level: 180 - asin(80 / 110) degrees.
    level = 180 - math.degrees(math.asin(80 / 110))
    assert rig_kinematics(rig).level_servo_angles() == pytest.approx([level] * 3, abs=1e-9)
