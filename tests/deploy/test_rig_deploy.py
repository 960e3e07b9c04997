"""The deploy loop on any rig: one servo angle per servo, the rig's servo map, the rig's camera."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.calibration.servo import RigServoMap, ServoMap
from ballplate.calibration.tracker import BallLocator
from ballplate.deploy.cli import main
from ballplate.deploy.link import SupervisedLink
from ballplate.deploy.runtime import load_policy
from ballplate.deploy.session import DeploySession
from ballplate.deploy.telemetry import TELEMETRY_COLUMNS, load_telemetry, telemetry_columns
from ballplate.observation import plate_rotation
from ballplate.rigs import load_rig
from ballplate.simulated.camera import SyntheticCamera
from ballplate.simulated.device_sim import start_device_sim
from ballplate.simulated.render import FrameRenderer, RenderConfig


def test_two_servo_telemetry_columns_are_unchanged_and_three_servos_add_servo3() -> None:
    assert telemetry_columns(2) == TELEMETRY_COLUMNS
    assert "servo3_deg" not in TELEMETRY_COLUMNS
    three = telemetry_columns(3)
    assert three.index("servo3_deg") == three.index("servo2_deg") + 1
    assert [c for c in three if c != "servo3_deg"] == list(TELEMETRY_COLUMNS)


def _blind_session(rig_name: str, port: str, out_dir) -> DeploySession:
    rig = load_rig(rig_name)
    calibration = default_calibration(rig=rig)
    camera = SyntheticCamera(calibration, lambda: None, fps=30)
    return DeploySession(load_policy("pid", rig=rig), calibration, camera,
                         SupervisedLink(port, 115200), out_dir, rig=rig)


def test_the_session_maps_through_the_rig_for_three_servos_and_the_calibration_for_two(
        tmp_path) -> None:
    two = _blind_session("rig", str(tmp_path / "no-tty"), tmp_path / "a")
    assert isinstance(two.servo_map, ServoMap) and two.servo_count == 2
    three = _blind_session("moab", str(tmp_path / "no-tty"), tmp_path / "b")
    assert isinstance(three.servo_map, RigServoMap) and three.servo_count == 3
    assert three.telemetry.columns == telemetry_columns(3)
    # a two-servo rig's own simulated calibration: the device moves the plate by the rig's
    # linkage, so the host maps through the same one
    linkage = _blind_session("rig-linkage", str(tmp_path / "no-tty"), tmp_path / "c")
    assert isinstance(linkage.servo_map, RigServoMap) and linkage.servo_count == 2
    assert linkage.telemetry.columns == TELEMETRY_COLUMNS
    # moab's level: 133.34° on each arm, +8.34° on the wire (docs/rigs.md)
    assert three.servo_map.tilt_to_servo(0.0, 0.0) == pytest.approx((8.34,) * 3, abs=0.01)


@pytest.mark.hil
def test_a_three_servo_session_sends_three_angles_to_the_moab_device(tmp_path) -> None:
    handle = start_device_sim(115200, physics=False, rig="moab")
    try:
        session = _blind_session("moab", handle.device_path, tmp_path)
        with session:
            session.run(0.5)
            status = handle.status()
    finally:
        handle.stop()
    assert status["servo_count"] == 3 and len(status["servo_cmd_deg"]) == 3
    cols = load_telemetry(tmp_path / "telemetry.csv")
    assert list(cols) == list(telemetry_columns(3))
    level = session.servo_map.tilt_to_servo(0.0, 0.0)
    for i in range(3):  # a blind loop holds the plate level: each arm at its level angle,
        sent = cols[f"servo{i + 1}_deg"]  # in the protocol's 0.01° steps
        assert np.all(np.isfinite(sent)) and sent == pytest.approx(level[i], abs=0.005)


@pytest.mark.hil
def test_deploy_on_a_three_servo_rig_refuses_a_two_servo_device_in_one_line(
        tmp_path, capsys) -> None:
    handle = start_device_sim(115200, physics=False)  # the default build: two servos
    (tmp_path / "w.bin").write_bytes(b"")
    try:
        code = main(["--rig", "moab", "--policy", "lqr", "--port", handle.device_path,
                     "--camera", "sim", "--world-state", str(tmp_path / "w.bin"),
                     "--calibration", "sim", "--duration", "0.2", "--out", str(tmp_path / "o")])
    finally:
        handle.stop()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "drives 2 servos, this host wants 3" in err[0]


def test_deploy_refuses_the_shipped_policy_on_another_rig(tmp_path, capsys) -> None:
    assert main(["--rig", "moab", "--port", "x", "--calibration", "sim",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "made for rig 'rig'" in err and "not rig 'moab'" in err


def test_the_rig_rig_keeps_the_simulated_calibration() -> None:
    assert default_calibration(rig=load_rig("rig")).to_dict() == default_calibration().to_dict()


def test_the_moab_camera_looks_up_through_a_round_plate_and_the_tracker_finds_the_ball() -> None:
    rig = load_rig("moab")
    calibration = default_calibration(rig=rig)
    assert calibration.camera.image_size == (384, 288)
    renderer = FrameRenderer(calibration, RenderConfig.realistic(seed=3))
    locator = BallLocator(calibration)
    radius = rig.ball.radius_m
    seen_x = []
    for x, y, tilt in [(0.0, 0.0, (0.0, 0.0)), (0.05, 0.02, (0.1, -0.05)),
                       (-0.06, 0.07, (0.0, 0.2)), (0.08, -0.05, (-0.15, 0.1))]:
        ball = plate_rotation(*tilt) @ np.array([x, y, radius])
        scene = SimpleNamespace(ball_position_world_m=ball, ball_radius_m=radius, tilt_rad=tilt,
                                plate_half_size_m=rig.plate.size_m, ball_visible=True, t_s=0.0)
        image, truth = renderer.render(scene)
        found = locator.locate(image, tilt)
        assert found.found
        assert math.dist(found.position_m, (x, y)) < 0.005
        seen_x.append((x, truth.ball_center_px[0]))
    # Seen from below, world +x runs to the left of the image (a mirror of the view from above).
    (_, centre_px), (_, right_px) = seen_x[0], seen_x[1]
    assert right_px < centre_px
    # The plate is drawn round: its rim, not a square's corner, bounds the plate's pixels.
    level = SimpleNamespace(ball_position_world_m=np.array([0.0, 0.0, radius]),
                            ball_radius_m=radius, tilt_rad=(0.0, 0.0),
                            plate_half_size_m=rig.plate.size_m, ball_visible=False, t_s=0.0)
    outline = FrameRenderer(calibration)._project_plate_outline(
        calibration.plate.pose((0.0, 0.0)), half_size_m=rig.plate.size_m)
    r = np.linalg.norm(outline - np.array([192.0, 144.0]), axis=1)
    assert r.max() - r.min() < 0.5
    assert level.ball_visible is False
