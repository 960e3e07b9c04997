"""Tilt <-> servo angle maps: round trips, the exact linkage, limits, the guided procedure."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.calibration.cli import guided_servo_procedure
from ballplate.calibration.errors import CalibrationError, ServoRangeError
from ballplate.calibration.plate import plate_rotation
from ballplate.calibration.servo import LinkageGeometry, ServoCalibration, ServoMap

offsets = st.tuples(st.floats(-10, 10), st.floats(-10, 10))
signs = st.tuples(st.sampled_from([-1, 1]), st.sampled_from([-1, 1]))
gains = st.tuples(st.floats(0.7, 1.4), st.floats(0.7, 1.4))


@settings(max_examples=150, deadline=None)
@given(tx=st.floats(-0.35, 0.35), ty=st.floats(-0.35, 0.35), zero=offsets, sign=signs,
       gain=gains)
def test_direct_drive_round_trip(tx: float, ty: float, zero, sign, gain) -> None:
    smap = ServoMap(ServoCalibration("direct", zero, sign, gain))
    s1, s2 = smap.tilt_to_servo(tx, ty)
    assert s1 == pytest.approx(zero[0] + sign[0] * gain[0] * math.degrees(tx))
    back = smap.servo_to_tilt(s1, s2)
    np.testing.assert_allclose(back, (tx, ty), atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(tx=st.floats(-0.25, 0.25), ty=st.floats(-0.25, 0.25), zero=offsets, sign=signs,
       gain=gains, layout=st.sampled_from(["edges", "corners"]))
def test_linkage_round_trip(tx: float, ty: float, zero, sign, gain, layout: str) -> None:
    # Rods towards the corners mix both tilts: a corner moves up to twice as far.
    cal = ServoCalibration.linkage_preset(0.15, layout, zero_offset_deg=zero, sign=sign,
                                          gain=gain, max_tilt_rad=0.25 if layout == "edges"
                                          else 0.18)
    tx, ty = (tx, ty) if layout == "edges" else (0.7 * tx, 0.7 * ty)
    smap = ServoMap(cal)
    s1, s2 = smap.tilt_to_servo(tx, ty)
    back = smap.servo_to_tilt(s1, s2)
    np.testing.assert_allclose(back, (tx, ty), atol=1e-9)


def test_linkage_angles_close_the_rod_exactly() -> None:
    """Independent check of the closed form: the rod length holds at the solved horn angle."""
    cal = ServoCalibration.linkage_preset(0.15, "corners")
    smap = ServoMap(cal)
    for tilt in ((0.2, -0.1), (-0.15, 0.22), (0.05, 0.05)):
        servo = smap.tilt_to_servo(*tilt)
        for g, angle_deg in zip(cal.linkage, servo, strict=True):
            phi = math.radians(angle_deg)
            e = np.array([math.cos(g.horn_azimuth_rad), math.sin(g.horn_azimuth_rad), 0.0])
            a = np.array(g.attachment_m)
            base = a - g.rod_length_m * np.array([0, 0, 1.0]) - g.horn_length_m * e
            tip = base + g.horn_length_m * (math.cos(phi) * e + math.sin(phi) * np.array([0, 0,
                                                                                       1.0]))
            end = plate_rotation(*tilt) @ a
            assert np.linalg.norm(end - tip) == pytest.approx(g.rod_length_m, abs=1e-12)


def test_linkage_is_nonlinear_and_levels_at_zero() -> None:
    smap = ServoMap(ServoCalibration.linkage_preset(0.15, "edges"))
    assert smap.tilt_to_servo(0.0, 0.0) == pytest.approx((0.0, 0.0), abs=1e-9)
    slope = smap.tilt_to_servo(0.001, 0.0)[0] / 0.001
    exact = smap.tilt_to_servo(0.24, 0.0)[0]
    # A linear map would be off by about half a degree of horn angle at the largest tilt.
    assert abs(exact - slope * 0.24) > 0.3


def test_out_of_reach_tilts_and_angles_raise() -> None:
    smap = ServoMap(ServoCalibration.linkage_preset(0.15, "edges"))
    with pytest.raises(ServoRangeError):
        smap.tilt_to_servo(0.9, 0.0)
    with pytest.raises(ServoRangeError):
        smap.servo_to_tilt(170.0, 0.0)
    with pytest.raises(ServoRangeError):
        smap.tilt_to_servo(float("nan"), 0.0)
    direct = ServoMap(ServoCalibration(limit_deg=30))
    with pytest.raises(ServoRangeError, match="beyond"):
        direct.tilt_to_servo(0.0, 0.6)


def test_impossible_servo_calibrations_are_rejected() -> None:
    with pytest.raises(CalibrationError, match="sign"):
        ServoCalibration(sign=(1, 2))
    with pytest.raises(CalibrationError, match="gain"):
        ServoCalibration(gain=(0.0, 1.0))
    with pytest.raises(CalibrationError, match="mechanism"):
        ServoCalibration(mechanism="hydraulic")
    with pytest.raises(CalibrationError, match="cannot reach"):
        ServoCalibration.linkage_preset(0.15, "edges", horn_length_m=0.005, max_tilt_rad=0.3)
    same_axis = (LinkageGeometry((0.0, 0.06, 0.0), 0.03, 0.08, math.pi / 2),
                 LinkageGeometry((0.0, -0.06, 0.0), 0.03, 0.08, -math.pi / 2))
    with pytest.raises(CalibrationError, match="independently"):
        ServoCalibration("linkage", linkage=same_axis, max_tilt_rad=0.1)


def test_guided_procedure_levels_flips_and_scales() -> None:
    """A simulated person: the rig is off level by (1.5°, -1°), servo 2 is mounted backwards and
    servo 1 turns 10 % too far. The procedure must find all three."""
    true_zero, true_sign, true_gain = (1.5, -1.0), (1, -1), (1.1, 1.0)
    sent: list[tuple[float, float]] = []

    def plate_tilt_deg() -> tuple[float, float]:
        s1, s2 = sent[-1]
        return ((s1 - true_zero[0]) * true_sign[0] * true_gain[0],
                (s2 - true_zero[1]) * true_sign[1] * true_gain[1])

    def ask(prompt: str) -> str:
        tx, ty = plate_tilt_deg()
        if "level?" in prompt:
            # The person nudges the servo the way that brings the plate towards level.
            value, slope = (tx, true_sign[0] * true_gain[0]) if prompt.startswith("servo 1") \
                else (ty, true_sign[1] * true_gain[1])
            if abs(value) < 0.05:
                return ""
            return "-" if value * slope > 0 else "+"
        if "+y edge go UP" in prompt:
            return "y" if tx > 0 else "n"
        if "+x edge go DOWN" in prompt:
            return "y" if ty > 0 else "n"
        if "Measured tilt" in prompt:
            return f"{max(abs(tx), abs(ty)):.4f}"
        raise AssertionError(prompt)

    cal = guided_servo_procedure(ServoCalibration(), lambda a, b: sent.append((a, b)), ask,
                                 say=lambda _: None)
    assert cal.sign == (1, -1)
    assert cal.gain[0] == pytest.approx(1 / 1.1, rel=0.01)  # it turns too far: command less
    assert cal.gain[1] == pytest.approx(1.0, rel=0.01)
    smap = ServoMap(cal)
    sent.append(smap.tilt_to_servo(0.0, 0.0))
    assert plate_tilt_deg() == pytest.approx((0.0, 0.0), abs=0.06)
    sent.append(smap.tilt_to_servo(math.radians(5), math.radians(-3)))
    assert plate_tilt_deg() == pytest.approx((5.0, -3.0), abs=0.1)
