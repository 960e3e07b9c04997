"""The guided servo calibration of a rig file, three servos included: per-arm direction and
the plate levelled arm by arm, with a scripted person looking at a plate whose servos are
mounted with unknown trims and one servo the other way round."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.guided_servo import arm_points, guided_rig_servo_procedure
from ballplate.calibration.servo import RigServoMap, rig_servo_centre_deg
from ballplate.rigs import RigError, load_rig, rig_kinematics, tilt_rotation


class _Plate:
    """A rig whose servos really sit at ``device = (wire − trim) / direction + centre``."""

    def __init__(self, rig_name: str, direction: tuple[int, ...], trim_deg: tuple[float, ...]):
        self.rig = load_rig(rig_name)
        self.kin = rig_kinematics(self.rig)
        self.centre = rig_servo_centre_deg(self.rig)
        self.direction, self.trim = direction, trim_deg
        self.wire: tuple[float, ...] = ()
        self.previous: tuple[float, ...] = ()

    def send(self, *wire: float) -> None:
        self.previous, self.wire = self.wire, wire

    def pose(self, wire: tuple[float, ...]) -> tuple[float, float]:
        device = [(w - t) / d + self.centre for w, d, t in
                  zip(wire, self.direction, self.trim, strict=True)]
        return self.kin.plate_pose(device).tilt_rad

    def height_at(self, point: tuple[float, float], wire: tuple[float, ...]) -> float:
        return float((tilt_rotation(*self.pose(wire)) @ np.array([*point, 0.0]))[2])


def _person(plate: _Plate, points: list[tuple[float, float]], answers: list[str]):
    """Answers as a person with a spirit level reading 0.05°: + when the arm's side is low."""

    def ask(prompt: str) -> str:
        if "go UP" in prompt:
            i = int(prompt.split()[1]) - 1
            up = plate.height_at(points[i], plate.wire) > plate.height_at(points[i],
                                                                           plate.previous)
            answer = "y" if up else "n"
        else:
            i = int(prompt.split("arm ")[1].split()[0]) - 1
            z = plate.height_at(points[i], plate.wire)
            slope_deg = math.degrees(math.atan2(z, math.hypot(*points[i])))
            # a person with a digital inclinometer nudges by about the slope it shows (a
            # servo degree tilts an arm's side by about half a degree), "+"/"-" when close
            if abs(slope_deg) < 0.05:
                answer = ""
            elif abs(slope_deg) < 0.2:
                answer = f"{-slope_deg:.2f}"
            else:
                answer = "+" if slope_deg < 0 else "-"
                if abs(slope_deg) > 0.5:
                    answer = f"{-1.5 * slope_deg:.2f}"
        answers.append(answer)
        return answer

    return ask


@pytest.mark.parametrize(("rig", "direction", "trim"), [
    ("moab", (1, -1, 1), (2.0, -1.5, 0.8)),
    ("rig", (-1, 1), (1.2, -0.7)),
])
def test_arm_by_arm_levelling_finds_each_arms_direction_and_offset(
        rig: str, direction: tuple[int, ...], trim: tuple[float, ...]) -> None:
    plate = _Plate(rig, direction, trim)
    start = RigServoMap(plate.rig)
    plate.send(*start.tilt_to_servo(0.0, 0.0))
    answers: list[str] = []
    said: list[str] = []
    cal = guided_rig_servo_procedure(start, plate.send, _person(plate, arm_points(start),
                                                                answers), said.append)
    assert cal.direction == direction
    # levelled: the plate the person sees at the calibrated level is level within 0.1°
    tx, ty = plate.pose(cal.tilt_to_servo(0.0, 0.0))
    assert math.degrees(abs(tx)) < 0.1 and math.degrees(abs(ty)) < 0.1
    assert said[-1].startswith("level on every arm")
    # and a commanded tilt is the tilt the plate takes, through the trims (moab's own formula
    # is within 0.5° of its exact mechanism, the bound of the rig issue)
    tx, ty = plate.pose(cal.tilt_to_servo(0.1, -0.05))
    assert (tx, ty) == pytest.approx((0.1, -0.05), abs=math.radians(0.5))


def test_a_rig_that_cannot_reach_its_tilt_limit_is_refused_before_anything_moves() -> None:
    from ballplate.rigs import rig_from_dict

    data = load_rig("rig-linkage").to_dict()
    data["control"]["tilt_limit_rad"] = 0.6
    bad = rig_from_dict(data)
    moved: list[tuple[float, ...]] = []
    with pytest.raises(RigError, match="cannot reach its own tilt limit"):
        guided_rig_servo_procedure(RigServoMap(bad), lambda *d: moved.append(d),
                                   lambda prompt: "")
    assert not moved


def test_bad_per_arm_values_are_one_line_errors() -> None:
    rig = load_rig("moab")
    with pytest.raises(CalibrationError, match="3 values of \\+1 or -1"):
        RigServoMap(rig, direction=(1, 1))
    with pytest.raises(CalibrationError, match="within ±30°"):
        RigServoMap(rig, offset_deg=(0.0, 45.0, 0.0))


def test_moab_wire_angles_are_relative_to_the_middle_of_its_range() -> None:
    rig = load_rig("moab")
    m = RigServoMap(rig)
    assert m.centre_deg == 125.0 and m.limit_deg == 35.0
    level = m.tilt_to_servo(0.0, 0.0)
    assert len(level) == 3 and all(abs(v) < 35.0 for v in level)
    # the exact forward kinematics undo the device's own formula (moabian's) to within its
    # error at moderate tilts (it grows to about 1° at 11°: measured, docs/rigs.md)
    tx, ty = m.servo_to_tilt(*m.tilt_to_servo(0.08, -0.05))
    assert (tx, ty) == pytest.approx((0.08, -0.05), abs=math.radians(0.5))


@pytest.mark.hil
def test_guided_rig_calibration_over_the_simulated_three_servo_device() -> None:
    from ballplate.calibration.guided_servo import guided_rig_servo_over_link
    from ballplate.simulated.device_sim import start_device_sim

    handle = start_device_sim(physics=False, rig="moab")
    try:
        m = RigServoMap(load_rig("moab"))
        # a person who sees every arm go up and the plate level at once
        cal = guided_rig_servo_over_link(m, handle.device_path,
                                         lambda p: "y" if "UP" in p else "", say=lambda s: None)
        assert cal.direction == (1, 1, 1) and cal.offset_deg == (0.0, 0.0, 0.0)
        status = handle.status()
        assert status["servo_count"] == 3 and status["state"] == "idle"  # levelled on exit
        assert status["level_cdeg"] == [round(v * 100) for v in m.tilt_to_servo(0.0, 0.0)]
        # the wrong rig for this device: one line, before anything moves
        with pytest.raises(CalibrationError, match="drives 3 servos, this host wants 2"):
            guided_rig_servo_over_link(RigServoMap(load_rig("rig")), handle.device_path,
                                       lambda p: "", say=lambda s: None)
    finally:
        handle.stop()
