"""The moab rig reproduces Project Moab's own servo mapping (moabian's
``plate_angles_to_servo_positions``, run on a grid and kept in tests/data), and the exact
inverse kinematics stays near it for small tilts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ballplate.rigs import (
    OutOfReachError,
    device_servo_angles,
    load_rig,
    moabian_servo_angles,
    moabian_to_tilt,
    rig_kinematics,
    tilt_to_moabian,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "moab_servo_reference.json"


def _reference() -> tuple[dict, np.ndarray]:
    data = json.loads(DATA.read_text())
    return data["source"], np.array(data["rows"])


def test_the_reference_names_its_source() -> None:
    source, rows = _reference()
    assert source["repository"].endswith("microsoft/moabian")
    assert source["file"] == "sw/hardware.py"
    assert len(source["commit"]) == 40
    assert rows.shape == (45 * 45, 5)
    assert rows[:, :2].min() == -22 and rows[:, :2].max() == 22


def test_device_mapping_matches_moabian_within_half_a_degree() -> None:
    rig = load_rig("moab")
    _, rows = _reference()
    worst = 0.0
    for pitch, roll, *expected in rows:
        got = moabian_servo_angles(rig.mechanism, rig.servos, pitch, roll)
        worst = max(worst, float(np.max(np.abs(got - expected))))
        # Through the toolkit's tilt, as every other room will call it.
        theta = moabian_to_tilt(pitch, roll)
        assert np.max(np.abs(device_servo_angles(rig, *theta) - expected)) < 0.5
    assert worst < 1e-6  # the requirement is 0.5°; the formula is the same


def test_moabian_conventions_round_trip() -> None:
    for pitch, roll in ((3.0, -7.0), (-22.0, 22.0), (0.0, 0.0)):
        assert tilt_to_moabian(*moabian_to_tilt(pitch, roll)) == pytest.approx((pitch, roll))


def test_exact_inverse_kinematics_is_near_moabian_for_small_tilts() -> None:
    """moabian moves each ball joint only vertically; in the exact 3-RRS geometry a tilted
    joint also moves inwards (R (1 - cos t)) and the plate shifts and turns a little. Measured
    on the 1° grid (both axes at once): 0.03° within ±1°, 0.12° within ±2°, 0.84° within ±5°,
    3.95° within ±10°, worst at pitch = -roll."""
    rig = load_rig("moab")
    kin = rig_kinematics(rig)
    _, rows = _reference()
    for limit, bound in ((1.0, 0.05), (2.0, 0.15), (5.0, 1.0), (10.0, 4.5)):
        worst = 0.0
        for pitch, roll, *expected in rows:
            if abs(pitch) > limit or abs(roll) > limit:
                continue
            exact = kin.servo_angles(*moabian_to_tilt(pitch, roll))
            worst = max(worst, float(np.max(np.abs(exact - expected))))
        assert 0.0 < worst < bound, (limit, worst)


def test_moab_reach_is_below_its_tilt_limit_and_the_device_clips() -> None:
    rig = load_rig("moab")
    kin = rig_kinematics(rig)
    with pytest.raises(OutOfReachError, match="out of reach of servo 1"):
        kin.servo_angles(math.radians(22), 0.0)  # the stretched arm is 110 mm; 117 needed
    servo = device_servo_angles(rig, math.radians(22), 0.0)
    assert servo.min() == 90.0
