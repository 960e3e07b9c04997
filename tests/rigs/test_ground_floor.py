"""ballplate.rigs is on the ground floor: it imports no other room of the toolkit and nothing a
small board lacks (torch, pybullet, scipy, OpenCV), and matplotlib only when drawing."""

from __future__ import annotations

import subprocess
import sys

FORBIDDEN = ("torch", "pybullet", "scipy", "cv2", "gymnasium", "ballplate.sim",
             "ballplate.deploy", "ballplate.training", "ballplate.calibration",
             "ballplate.firmware_protocol", "matplotlib")


def test_importing_rigs_and_its_command_pulls_in_no_upper_floor() -> None:
    code = ("import sys, ballplate.rigs, ballplate.rigs.cli\n"
            "from ballplate.rigs import load_rig, check_rig, device_servo_angles\n"
            "for name in ('rig', 'moab'):\n"
            "    rig = load_rig(name); check_rig(rig); device_servo_angles(rig, 0.1, 0.0)\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r} "
            f"or any(m == f or m.startswith(f + '.') for f in {FORBIDDEN!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
