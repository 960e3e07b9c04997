"""Issue 16, safety: the calibrated level pose and limits reach the device, link recovery never
blocks a cycle, every kind of reset is recovered, a noisy line still connects, and the summary
tells the truth about a lost device. Against the simulated device over a real pty."""

from __future__ import annotations

import functools
import json
import time

import numpy as np
import pytest

from ballplate.calibration.file import default_calibration, save_calibration
from ballplate.calibration.servo import ServoCalibration
from ballplate.deploy import cli
from ballplate.deploy.link import SupervisedLink, link_config_for
from ballplate.deploy.runtime import load_policy
from ballplate.deploy.session import DeploySession
from ballplate.deploy.telemetry import load_telemetry
from ballplate.firmware_protocol.client import LinkConfig, ServoLink
from ballplate.simulated.camera import SyntheticCamera
from ballplate.simulated.device_sim import FaultConfig, start_device_sim

pytestmark = pytest.mark.hil

LEVEL = (6.0, -4.0)


def offset_calibration():
    """A rig whose plate is level with the servos 6° and -4° off their centres."""
    return default_calibration().with_section(servo=ServoCalibration(zero_offset_deg=LEVEL))


@pytest.fixture
def device():
    handle = start_device_sim(115200, physics=False)
    try:
        yield handle
    finally:
        handle.stop()


def blind_session(device, out_dir, calibration, **link_kw) -> DeploySession:
    camera = SyntheticCamera(calibration, lambda: None, fps=100)
    return DeploySession(load_policy("pid"), calibration, camera,
                         SupervisedLink(device.device_path, 115200, **link_kw), out_dir)


def test_failsafe_and_disarm_level_the_plate_to_the_calibrated_level(device, tmp_path) -> None:
    # A 400 ms watchdog: a loaded test machine deschedules the loop for up to ~110 ms.
    session = blind_session(device, tmp_path, offset_calibration(),
                            config=LinkConfig(watchdog_ms=400, rearm_after_failsafe=True))
    with session:
        session.run(0.5)
        st = device.status()
        assert st["state"] == "armed"
        assert st["level_cdeg"] == [600, -400]
        # The servo box of the ±0.25 rad tilt limit around the level pose, not ±45°.
        lo, hi = st["servo_min_cdeg"], st["servo_max_cdeg"]
        assert lo[0] < 600 < hi[0] and lo[1] < -400 < hi[1]
        assert hi[0] - lo[0] < 2 * 1600 and hi[0] <= 600 + 14.4 * 100 + 60
        # The host stops sending: the device's own watchdog must level to the calibrated level.
        time.sleep(1.0)
        st = device.status()
        assert st["state"] == "failsafe"
        assert st["servo_cmd_deg"] == pytest.approx(list(LEVEL), abs=0.011)
        session.run(0.3)  # the link re-arms after the failsafe
    st = device.status()
    assert st["state"] == "idle"  # disarmed on exit ...
    assert st["servo_cmd_deg"] == pytest.approx(list(LEVEL), abs=0.011)  # ... at level


def test_link_config_is_the_calibrated_level_and_tilt_box() -> None:
    cfg = link_config_for(offset_calibration().servo_map(), 0.2)
    assert cfg.level_deg == LEVEL
    assert cfg.servo_min_deg[0] == pytest.approx(6.0 - np.degrees(0.2) - 0.5)
    assert cfg.servo_max_deg[1] == pytest.approx(-4.0 + np.degrees(0.2) + 0.5)


def test_set_points_outside_the_limits_are_counted_not_silently_clipped(device) -> None:
    with ServoLink(device.device_path, 115200, LinkConfig(disarm_wait_s=0)) as link:
        link.arm()
        assert link.send(60.0, -3.0) == (45.0, -3.0)
        assert link.stats.clipped_setpoints == 1


def test_reset_that_answers_no_hello_is_recovered_by_arm(device) -> None:
    with ServoLink(device.device_path, 115200, LinkConfig(disarm_wait_s=0)) as link:
        first = link.boot_id
        device.reset_device()
        time.sleep(0.3)  # booted again; the host has not read anything since
        link.arm()  # the device answers NO_HELLO: the link must say HELLO again and arm
        assert link.boot_id != first
        assert device.status()["state"] == "armed"


def test_device_lost_mid_run_is_reported_and_exits_non_zero(tmp_path, capsys,
                                                           monkeypatch) -> None:
    ws = tmp_path / "w.bin"
    handle = start_device_sim(115200, physics=False, link_path=str(tmp_path / "tty"),
                              world_state_path=ws)
    cal = tmp_path / "cal.json"
    save_calibration(default_calibration(), cal)
    # The dead device's pty number may go to another process on a shared machine: never reopen.
    monkeypatch.setattr(cli, "SupervisedLink", functools.partial(
        SupervisedLink, can_reopen=lambda: handle.process.poll() is None))
    def kill_once_running() -> None:
        # The telemetry file appears with the first cycle: the loop is running, the device armed.
        deadline = time.monotonic() + 60
        while not list((tmp_path / "o").glob("telemetry.csv.*.partial")):
            if time.monotonic() > deadline:
                return
            time.sleep(0.01)
        time.sleep(0.8)
        handle.process.kill()

    try:
        import threading

        killer = threading.Thread(target=kill_once_running)
        killer.start()
        code = cli.main(["--policy", "pid", "--port", str(tmp_path / "tty"), "--camera", "sim",
                         "--world-state", str(ws), "--calibration", str(cal), "--duration",
                         "4", "--out", str(tmp_path / "o")])
        killer.join()
    finally:
        handle.stop()
    err = capsys.readouterr().err
    assert code == 1, err
    assert "lost" in err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["device_losses"] == 1
    assert summary["link_errors"] >= 1
    assert summary["device_lost_at_end"] is True
    assert summary["levelled_s"] > 1.0 and summary["link_down_s"] > 1.0
    cols = load_telemetry(tmp_path / "o" / "telemetry.csv")
    assert cols["device_state"][-1] == "lost"
    assert np.isfinite(cols["frame_index"][:20]).any()  # the camera saw the live scene ...
    assert np.all(np.isnan(cols["frame_index"][-30:]))  # ... and not the dead device's last one


def test_loop_keeps_its_period_while_the_device_is_gone_and_rearms_when_back(
        tmp_path) -> None:
    link_path = str(tmp_path / "tty")
    handle = start_device_sim(115200, physics=False, link_path=link_path)
    holder = [handle]  # reopen only while our own device process runs (a pty path is reusable)
    calibration = default_calibration()
    session = DeploySession(load_policy("pid"), calibration,
                            SyntheticCamera(calibration, lambda: None, fps=100),
                            SupervisedLink(link_path, 115200,
                                           can_reopen=lambda: holder[0].process.poll() is None),
                            tmp_path / "o")
    try:
        with session:
            session.run(0.5)
            handle.process.kill()
            handle.process.wait()
            handle.stop()
            session.run(1.5)  # the device is gone: reopen attempts must not stall the loop
            handle = start_device_sim(115200, physics=False, link_path=link_path)
            holder[0] = handle
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not session.link.status().ok:
                session.run(0.5)
            session.run(0.5)
    finally:
        handle.stop()
    cols = load_telemetry(tmp_path / "o" / "telemetry.csv")
    gone = cols["device_state"].astype(str) == "lost"
    assert gone.sum() > 50
    # A reopen attempt inside the loop took >= 100 ms per cycle; in the background it takes none.
    assert np.nanpercentile(cols["send_ms"][gone], 99) < 20.0
    assert cols["link_ok"][-1] == 1 and cols["device_state"][-1] == "armed"
    summary = session.summary
    assert summary["device_losses"] == 1 and summary["reconnects"] >= 1
    assert summary["device_lost_at_end"] is False


def test_connect_and_arm_survive_five_percent_bit_flips() -> None:
    ok = 0
    handle = start_device_sim(115200, physics=False,
                              faults=FaultConfig(flip_rate=0.05, seed=5))
    try:
        for _ in range(8):
            with ServoLink(handle.device_path, 115200, LinkConfig(disarm_wait_s=0)) as link:
                link.arm()
                ok += 1
    finally:
        handle.stop()
    assert ok == 8


def test_a_link_told_not_to_reopen_leaves_a_new_device_at_the_path_alone(tmp_path) -> None:
    # A dead device's pty path can be handed to another program; the demo forbids reopening it.
    link_path = str(tmp_path / "tty")
    handle = start_device_sim(115200, physics=False, link_path=link_path)
    link = SupervisedLink(link_path, 115200, can_reopen=lambda: False)
    try:
        link.connect()
        handle.process.kill()
        handle.process.wait()
        handle.stop()
        handle = start_device_sim(115200, physics=False, link_path=link_path)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            link.send(0.0, 0.0)
            link.read()
            time.sleep(0.02)
        assert link.status().device_state == "lost" and link.reopened == 0
        assert handle.status()["state"] == "idle"  # the other device was never armed
    finally:
        link.close()
        handle.stop()
