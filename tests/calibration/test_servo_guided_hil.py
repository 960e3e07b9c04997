"""The guided servo procedure against the simulated device over a real pty.

The device's plate is driven through a "true" servo map the procedure does not know (off level,
one servo mounted backwards, one needing 10 % more horn angle). A scripted person reads the
plate's tilt (the spirit level and inclinometer) and answers by trying nudges and seeing whether
they helped. The procedure must recover a map that puts the plate where it is told.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from ballplate.calibration.cli import guided_servo_over_link
from ballplate.calibration.file import default_calibration, save_calibration
from ballplate.calibration.servo import ServoCalibration, ServoMap

pytestmark = pytest.mark.hil

TRUE_SERVO = ServoCalibration(zero_offset_deg=(1.5, -1.0), sign=(1, -1), gain=(1.1, 1.0))


@pytest.fixture
def device(tmp_path: Path):
    pytest.importorskip("pybullet")
    device_sim = pytest.importorskip("ballplate.simulated.device_sim")
    rig = tmp_path / "true_rig.json"
    save_calibration(default_calibration().with_section(servo=TRUE_SERVO), rig)
    handle = device_sim.start_device_sim(calibration_path=str(rig))
    try:
        yield handle
    finally:
        handle.stop()


class Person:
    """Answers the procedure's questions from what the plate does."""

    def __init__(self, device) -> None:
        self.device = device
        self.last: dict[int, tuple[str, float]] = {}

    def tilt_deg(self) -> tuple[float, float]:
        """The tilt once the plate has stopped moving (a person waits for the bubble)."""
        previous = None
        deadline = time.monotonic() + 3.0
        while True:
            time.sleep(0.1)
            tilt = tuple(math.degrees(v) for v in self.device.status()["tilt_rad"])
            if previous is not None and max(abs(a - b) for a, b in zip(tilt, previous,
                                                                        strict=True)) < 0.02:
                return tilt
            if time.monotonic() > deadline:
                return tilt
            previous = tilt

    def __call__(self, prompt: str) -> str:
        tx, ty = self.tilt_deg()
        if "level?" in prompt:
            axis = 0 if prompt.startswith("servo 1") else 1
            error = abs((tx, ty)[axis])
            if error < 0.2:
                return ""
            answer = "+"
            if axis in self.last:
                previous, previous_error = self.last[axis]
                better = error < previous_error
                answer = previous if better else ("-" if previous == "+" else "+")
            self.last[axis] = (answer, error)
            return answer
        if "+y edge go UP" in prompt:
            return "y" if tx > 0 else "n"  # positive θx raises the +y edge
        if "+x edge go DOWN" in prompt:
            return "y" if ty > 0 else "n"  # positive θy lowers the +x edge
        if "Measured tilt" in prompt:
            return f"{max(abs(tx), abs(ty)):.3f}"
        raise AssertionError(f"unexpected question {prompt!r}")


@pytest.mark.timeout(180)
def test_guided_procedure_recovers_the_rigs_servo_map(device) -> None:
    person = Person(device)
    found = guided_servo_over_link(ServoCalibration(), device.device_path, person,
                                   say=lambda _: None)
    assert found.sign == TRUE_SERVO.sign
    assert found.zero_offset_deg == pytest.approx(TRUE_SERVO.zero_offset_deg, abs=0.51)
    assert found.gain == pytest.approx(TRUE_SERVO.gain, rel=0.05)
    # The recovered map puts the plate where it is told, through the real link and device.
    target = (math.radians(4.0), math.radians(-3.0))
    s1, s2 = ServoMap(found).tilt_to_servo(*target)
    true_tilt = ServoMap(TRUE_SERVO).servo_to_tilt(s1, s2)
    assert true_tilt == pytest.approx(target, abs=math.radians(0.4))
