"""The deploy loop degrades safely: no frames, no ball, a dead link; telemetry records it all."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.deploy.cli import DeploySession, main
from ballplate.deploy.link import SupervisedLink
from ballplate.deploy.runtime import load_policy
from ballplate.deploy.telemetry import TELEMETRY_COLUMNS, load_telemetry
from ballplate.simulated.camera import SyntheticCamera
from ballplate.simulated.device_sim import start_device_sim

pytestmark = pytest.mark.hil


@pytest.fixture
def device():
    handle = start_device_sim(115200, physics=False)
    try:
        yield handle
    finally:
        handle.stop()


def blind_pid_session(device, out_dir) -> DeploySession:
    """A PID session on the device whose camera never delivers a frame."""
    calibration = default_calibration()
    camera = SyntheticCamera(calibration, lambda: None, fps=100)
    return DeploySession(load_policy("pid"), calibration, camera,
                         SupervisedLink(device.device_path, 115200,
                                        can_reopen=lambda: device.process.poll() is None),
                         out_dir)


def test_camera_that_returns_nothing_keeps_the_plate_level(device, tmp_path) -> None:
    session = blind_pid_session(device, tmp_path)
    with session:
        session.run(1.0)
    cols = load_telemetry(tmp_path / "telemetry.csv")
    assert cols["cycle"].size >= 40
    # After the grace cycles nothing but levelling: never the policy's command.
    assert "active" not in set(cols["mode"][6:].astype(str))
    assert np.all(cols["tilt_x_rad"] == 0.0) and np.all(cols["tilt_y_rad"] == 0.0)
    assert np.nanmax(np.abs(cols["servo1_deg"])) == 0.0
    assert np.nanmax(cols["link_ok"]) == 1  # the device was there and armed
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ball_detected_fraction"] == 0.0
    for png in ("trajectory.png", "tilt.png", "latency_hist.png"):
        assert (tmp_path / png).stat().st_size > 1000


def test_device_that_dies_mid_run_is_link_loss_not_a_crash(device, tmp_path) -> None:
    session = blind_pid_session(device, tmp_path)
    with session:
        session.run(0.3)
        device.process.kill()
        device.process.wait()
        session.run(0.5)
    cols = load_telemetry(tmp_path / "telemetry.csv")
    assert cols["link_ok"][-1] == 0
    assert "level_link_lost" in set(cols["mode"].astype(str))
    assert list(load_telemetry(tmp_path / "telemetry.csv")) == list(TELEMETRY_COLUMNS)


def test_cli_reports_missing_device_and_bad_calibration(tmp_path, capsys) -> None:
    (tmp_path / "w.bin").write_bytes(b"")
    assert main(["--policy", "pid", "--port", str(tmp_path / "no-such-tty"), "--camera", "sim",
                 "--world-state", str(tmp_path / "w.bin"), "--duration", "0.1",
                 "--calibration", "sim", "--out", str(tmp_path / "o")]) == 2  # a wrong --port
    assert "cannot open" in capsys.readouterr().err
    # A start-up failure leaves no header-only telemetry behind.
    assert not list((tmp_path / "o").glob("telemetry.csv*"))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["--policy", "pid", "--port", "x", "--calibration", str(bad),
                 "--out", str(tmp_path / "o2")]) == 2
    assert "bad.json" in capsys.readouterr().err
    assert main(["--policy", str(tmp_path / "missing.onnx"), "--port", "x", "--calibration", "sim",
                 "--out", str(tmp_path / "o3")]) == 2
    assert "missing.onnx" in capsys.readouterr().err


def test_a_killed_deploy_leaves_its_telemetry_up_to_the_last_second(tmp_path) -> None:
    """Issue 21 item 6: ``ballplate-deploy`` killed with SIGKILL (no close, no flush at exit)
    leaves a ``.partial`` log whose rows reach to within a second of the kill."""
    import csv
    import signal
    import subprocess
    import sys
    import time

    handle = start_device_sim(115200, world_state_path=tmp_path / "world.bin")
    out = tmp_path / "out"
    try:
        deploy = subprocess.Popen(
            [sys.executable, "-m", "ballplate.deploy.cli", "--policy", "pid", "--port",
             handle.device_path, "--camera", "sim", "--world-state", str(tmp_path / "world.bin"),
             "--calibration", "sim", "--duration", "60", "--out", str(out)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while not list(out.glob("telemetry.csv.*.partial")):  # the loop's first row
                assert deploy.poll() is None, deploy.stderr.read()
                assert time.monotonic() < deadline, "ballplate-deploy never started its loop"
                time.sleep(0.05)
            # A few seconds of loop: about 200 rows, less than the 64 KiB a buffer would hold.
            running_until = time.monotonic() + 4.0
            while time.monotonic() < running_until:
                assert deploy.poll() is None, deploy.stderr.read()
                time.sleep(0.05)
            # The scheduler's clock is CLOCK_MONOTONIC, the same in both processes.
            killed_at = time.monotonic()
            deploy.send_signal(signal.SIGKILL)
            deploy.wait()
        finally:
            if deploy.poll() is None:
                deploy.kill()
                deploy.wait()
    finally:
        handle.stop()
    (partial,) = out.glob("telemetry.csv.*.partial")
    with open(partial, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("device_losses")]  # whole rows only
    assert len(rows) > 100, partial.stat().st_size
    last = float(rows[-1]["t_s"])
    assert last >= killed_at - 1.0, (f"the last row is {killed_at - last:.2f} s older than the "
                                     f"kill ({len(rows)} rows, {partial.stat().st_size} bytes)")


def test_a_camera_gone_blind_with_its_device_is_not_a_ball_seen(tmp_path) -> None:
    """Issue 21 item 7: the device killed mid-run takes its world state, and with it the sim
    camera's frames; the cycles without a fresh detection count against
    ``ball_detected_fraction`` (which counted only the frames that came: 1.0)."""
    from ballplate.simulated.camera import world_state_camera

    handle = start_device_sim(115200, world_state_path=tmp_path / "world.bin")
    try:
        handle.drop_ball(0.0, 0.0)
        calibration = default_calibration()
        camera = world_state_camera(calibration, {"world_state": str(tmp_path / "world.bin"),
                                                  "fps": 60})
        session = DeploySession(load_policy("lqr"), calibration, camera,
                                SupervisedLink(handle.device_path, 115200,
                                               can_reopen=lambda: handle.process.poll() is None),
                                tmp_path / "out")
        with session:
            session.run(1.5)
            handle.process.kill()
            handle.process.wait()
            session.run(2.0)
    finally:
        handle.stop()
    summary = session.summary
    assert summary is not None and summary["device_losses"] >= 1
    cols = load_telemetry(tmp_path / "out" / "telemetry.csv")
    new_frame = np.isfinite(cols["ball_found"])
    assert np.all(cols["ball_found"][new_frame][3:] == 1)  # every frame that came saw the ball
    after_last_frame = cols["t_s"] > cols["t_s"][new_frame][-1] + 0.1
    assert after_last_frame.mean() > 0.25, "the camera never went blind (nothing to check)"
    assert summary["ball_detected_fraction"] <= 1.0 - after_last_frame.mean() + 1e-9
    assert summary["ball_detected_fraction"] > 0.2  # the ball was seen before the kill
