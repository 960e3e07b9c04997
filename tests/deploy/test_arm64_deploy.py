"""The Raspberry Pi path: ``pip install .`` and ``ballplate-deploy`` on Debian arm64 (64-bit
Raspberry Pi OS's userland) under qemu-user, against the simulated device on this host over a
pseudo-terminal.

The root is ``tools/arm64_root.py``'s (cached in ``~/.cache/ballplate``; the first build takes a
few minutes, later runs reuse it); where it cannot be built the test skips, naming what is
missing. Emulated code runs tens of times slower than native code (see docs/RESULTS.md), so the
loop cannot keep the shipped policy's 50 Hz here: the test checks what the deploy path does, not
how fast. Two settings of the test bring the emulated loop near its deadlines and are settings a
rig may have: the link runs at 115200 baud (qemu-user before 11.0 lacks the termios2 ioctls
pyserial sets the default 250000 baud with: ENOSYS; a Pi's kernel has them) and the camera gives
320x240 frames (the simulated rig's calibration at half the resolution: a quarter of the
rendering and tracking).
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ballplate.deploy.telemetry import load_telemetry
from tools.arm64_root import (
    ARM64_PYTHON,
    ARM64_VENV,
    Arm64RootUnavailableError,
    build_root,
    install_checkout,
    run_in_root,
)

pytestmark = [pytest.mark.hil, pytest.mark.slow, pytest.mark.timeout(3600)]

REPO = Path(__file__).resolve().parents[2]
BAUD = 115200
RUN_S = 20.0
"""Seconds of loop: the first few emulated cycles translate code and miss every deadline."""

_PROBE = """
import importlib.metadata as md, json, platform
from pathlib import Path
import cv2, onnxruntime, serial, numpy, ballplate

def wheel(dist):
    d = md.distribution(dist)
    lines = (d.read_text("WHEEL") or "").splitlines()
    return {"version": d.version, "file": str(d.locate_file("")),
            "tags": [line.split(":", 1)[1].strip() for line in lines if line.startswith("Tag:")]}

def elf_machine(path):
    with open(path, "rb") as f:
        head = f.read(20)
    return int.from_bytes(head[18:20], "little")  # e_machine: 183 = EM_AARCH64

print(json.dumps({
    "machine": platform.machine(), "python": platform.python_version(),
    "ballplate": ballplate.__file__,
    "wheels": {d: wheel(d) for d in ("onnxruntime", "opencv-python-headless", "pyserial",
                                     "numpy", "ballplate")},
    "modules": {"cv2": cv2.__file__, "onnxruntime": onnxruntime.__file__,
                "serial": serial.__file__},
    "elf": {name: elf_machine(next(Path(mod.__file__).parent.rglob("*.so")))
            for name, mod in (("cv2", cv2), ("onnxruntime", onnxruntime))},
}))
"""


@pytest.fixture(scope="module")
def arm64_root():
    """The arm64 root with this checkout installed in it (``pip install .``, under qemu)."""
    try:
        root = build_root(REPO)
    except Arm64RootUnavailableError as exc:
        pytest.skip(f"no Debian arm64 root under qemu-user here: {exc}")
    install_checkout(root, REPO)
    return root


def _half_resolution_calibration(path: Path) -> Path:
    from ballplate.calibration.camera import CameraCalibration
    from ballplate.calibration.file import default_calibration, save_calibration

    cal = default_calibration()
    K = cal.camera.camera_matrix.copy()
    K[:2] *= 0.5
    w, h = cal.camera.image_size
    camera = CameraCalibration(K, cal.camera.dist_coeffs, (w // 2, h // 2), 0.0)
    save_calibration(cal.with_section(camera=camera), path)
    return path


def test_deploy_wheels_in_the_root_are_aarch64(arm64_root) -> None:
    done = run_in_root(arm64_root, [ARM64_PYTHON, "-c", _PROBE], timeout_s=1800, check=True)
    probe = json.loads(done.stdout.strip().splitlines()[-1])
    assert probe["machine"] == "aarch64"
    assert probe["ballplate"].startswith(f"{ARM64_VENV}/lib/python")
    for dist in ("onnxruntime", "opencv-python-headless", "numpy"):
        tags = probe["wheels"][dist]["tags"]
        assert tags and all(t.endswith("_aarch64") for t in tags), (dist, tags)
    # pyserial has one wheel for every machine (pure Python): installed as that wheel, imported
    # by the aarch64 interpreter
    assert probe["wheels"]["pyserial"]["tags"] == ["py2-none-any", "py3-none-any"]
    assert probe["modules"]["serial"].startswith(ARM64_VENV)
    # the compiled modules really are aarch64 code
    assert probe["elf"] == {"cv2": 183, "onnxruntime": 183}


def test_ballplate_deploy_runs_the_shipped_policy_on_arm64(arm64_root, tmp_path: Path) -> None:
    from ballplate.simulated.device_sim import start_device_sim

    calibration = _half_resolution_calibration(tmp_path / "rig320.json")
    world = tmp_path / "world"
    out = tmp_path / "out"
    device = start_device_sim(BAUD, physics=True, world_state_path=world,
                              calibration_path=str(calibration))
    seen: list[dict] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            seen.append(device.status())
            stop.wait(0.2)

    try:
        # a ball at rest off centre on the level plate: it stays there until the policy moves it
        device.drop_ball(0.05, -0.04)
        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        t0 = time.monotonic()
        done = run_in_root(arm64_root, [
            f"{ARM64_VENV}/bin/ballplate-deploy", "--port", device.device_path,
            "--baud", str(BAUD), "--calibration", str(calibration), "--policy", "default",
            "--camera", "sim", "--world-state", str(world), "--duration", str(RUN_S),
            "--out", str(out)], binds=[tmp_path], timeout_s=3000)
        wall_s = time.monotonic() - t0
        stop.set()
        watcher.join()
        time.sleep(0.5)  # the servos' last slew to level
        final = device.status()
    finally:
        stop.set()
        device.stop()
    report = f"exit {done.returncode} after {wall_s:.0f} s\n{done.stdout}\n{done.stderr[-3000:]}"
    assert done.returncode == 0, report

    summary = json.loads((out / "summary.json").read_text())
    cols = load_telemetry(out / "telemetry.csv")
    modes = cols["mode"].astype(str)
    active = modes == "active"
    # handshake and arm: the device was armed (ARM carries the boot id of the HELLO reply)
    assert any(s["state"] == "armed" for s in seen), report
    assert final["rx_frames_ok"] > 0 and final["boot_count"] == 1
    # telemetry came back: the link was healthy, the device reported itself armed
    assert np.any(cols["link_ok"] == 1), report
    assert "armed" in set(cols["device_state"].astype(str)), report
    # the policy acted on the tracked ball and its set-points went out... (Emulated, the loop
    # runs at about 8-11 Hz instead of 50, slower still on a loaded host, so the device's
    # watchdog trips now and then and the ball may roll off: what is checked is that the
    # shipped policy ran on the aarch64 onnxruntime whenever the ball was seen, not how well.)
    tracked = active & (cols["ball_found"] == 1)
    assert tracked.sum() > 0, (summary["modes"], report)
    assert np.all(np.isfinite(cols["action_x"][tracked]))
    commanded = np.hypot(cols["servo1_deg"][tracked], cols["servo2_deg"][tracked])
    assert np.nanmax(commanded) > 0.1, summary
    assert summary["ball_detected_fraction"] > 0.0, summary
    # ... and reached the device: it drove its servos away from level while armed
    armed_cmd = [math.hypot(*s["servo_cmd_deg"]) for s in seen if s["state"] == "armed"]
    assert max(armed_cmd) > 0.1, armed_cmd
    # levelled and disarmed at exit
    assert not summary["device_lost_at_end"], summary
    assert final["state"] == "idle", final
    assert max(abs(t) for t in final["tilt_rad"]) < math.radians(0.5), final
    assert max(abs(a) for a in final["servo_cmd_deg"]) < 0.5, final


def test_a_machine_without_the_tools_is_told_which_debian_packages_to_install(monkeypatch) -> None:
    import tools.arm64_root as arm64

    real_which = arm64.shutil.which
    monkeypatch.setattr(arm64.os, "geteuid", lambda: 0)
    monkeypatch.setattr(arm64, "_native", lambda: False)
    monkeypatch.setattr(arm64.shutil, "which", lambda name, path=None: None if name in (
        "mmdebstrap", "qemu-aarch64-static") else real_which(name, path=path))
    reason = arm64.missing_prerequisites()
    assert reason is not None
    assert "mmdebstrap, qemu-aarch64-static not found" in reason
    assert "apt-get install mmdebstrap qemu-user-static" in reason
    with pytest.raises(arm64.Arm64RootUnavailableError, match="mmdebstrap"):
        arm64.build_root(REPO)
