"""Forward kinematics undoes the inverse over each rig's whole tilt range, and out-of-reach
poses are refused by name."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.rigs import OutOfReachError, check_rig, load_rig, rig_kinematics
from ballplate.rigs.kinematics import tilt_rotation

RIGS = ("rig", "rig-linkage", "seed", "moab")


def _range(name: str) -> float:
    rig = load_rig(name)
    return min(rig.control.tilt_limit_rad, check_rig(rig).reach_rad)


@pytest.mark.parametrize("name", RIGS)
def test_forward_undoes_inverse_over_the_tilt_range(name: str) -> None:
    kin, limit = rig_kinematics(load_rig(name)), _range(name)
    for tx in np.linspace(-limit, limit, 7):
        for ty in np.linspace(-limit, limit, 7):
            if name == "moab" and math.hypot(tx, ty) > limit:
                continue  # the reach is a disc; corners beyond it are out of reach
            pose = kin.plate_pose(kin.servo_angles(tx, ty))
            assert pose.tilt_rad == pytest.approx((tx, ty), abs=1e-9)


_moab_limit = None


@settings(max_examples=60, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(0.0, 2 * math.pi), st.floats(-0.008, 0.008))
def test_three_servo_round_trip_with_height(radius: float, angle: float, dz: float) -> None:
    global _moab_limit
    rig = load_rig("moab")
    kin = rig_kinematics(rig)
    if _moab_limit is None:
        _moab_limit = check_rig(rig).reach_rad
    # Lowered or raised plates reach less far: stay inside 80 % of the level reach.
    t = 0.8 * _moab_limit * radius
    tx, ty = t * math.cos(angle), t * math.sin(angle)
    h = rig.mechanism.nominal_height_m + dz
    servo = kin.servo_angles(tx, ty, h, check_range=False)
    pose = kin.plate_pose(servo)
    assert (pose.theta_x_rad, pose.theta_y_rad, pose.height_m) == pytest.approx((tx, ty, h),
                                                                               abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.25, 0.25), st.floats(-0.25, 0.25))
def test_linkage_round_trip(tx: float, ty: float) -> None:
    kin = rig_kinematics(load_rig("rig-linkage"))
    assert kin.plate_pose(kin.servo_angles(tx, ty)).tilt_rad == pytest.approx((tx, ty),
                                                                              abs=1e-9)


def test_three_servo_joints_stay_in_their_arms_planes_and_keep_the_normal() -> None:
    rig = load_rig("moab")
    kin = rig_kinematics(rig)
    tx, ty = 0.2, -0.15
    bases, elbows, joints = kin.elbows(tx, ty)
    m = rig.mechanism
    for i, az in enumerate(m.arm_azimuths_rad()):
        t = np.array([-math.sin(az), math.cos(az), 0.0])
        for point in (bases[i], elbows[i], joints[i]):
            assert abs(point @ t) < 1e-12
        assert np.linalg.norm(elbows[i] - bases[i]) == pytest.approx(m.arm_length_m)
        assert np.linalg.norm(joints[i] - elbows[i]) == pytest.approx(m.rod_length_m)
    # The joints' plane has the tilt's normal.
    normal = np.cross(joints[1] - joints[0], joints[2] - joints[0])
    normal /= np.linalg.norm(normal)
    assert normal == pytest.approx(tilt_rotation(tx, ty) @ np.array([0, 0, 1.0]), abs=1e-12)


def test_out_of_reach_is_refused_with_the_pose_and_servo() -> None:
    kin = rig_kinematics(load_rig("rig-linkage"))
    with pytest.raises(OutOfReachError, match=r"tilt \(0\.9000, 0\.0000\) rad .* servo 1"):
        kin.servo_angles(0.9, 0.0)
    with pytest.raises(OutOfReachError, match="finite"):
        kin.servo_angles(math.nan, 0.0)
    with pytest.raises(OutOfReachError, match="no height"):
        kin.servo_angles(0.0, 0.0, 0.05)
    with pytest.raises(OutOfReachError, match="2 finite servo angles"):
        kin.plate_pose([1.0, 2.0, 3.0])
    moab = rig_kinematics(load_rig("moab"))
    with pytest.raises(OutOfReachError, match="match no reachable plate pose"):
        moab.plate_pose([20.0, 20.0, 20.0])
    with pytest.raises(OutOfReachError, match="out of reach of servo"):
        moab.servo_angles(0.0, 0.0, 0.2)


def test_direct_servo_convention() -> None:
    rig = load_rig("rig")
    kin = rig_kinematics(rig)
    assert list(kin.servo_angles(math.radians(10), math.radians(-4))) == pytest.approx([10, -4])
    with pytest.raises(OutOfReachError, match=r"beyond servos.range_deg \[-80, 80\]"):
        kin.servo_angles(math.radians(81), 0.0)
