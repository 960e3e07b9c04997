"""The synthetic frame of a rig is the simulated room's (``ballplate-render``); the old spelling
``ballplate-calibrate synthetic-frame`` hands over to it for one release without calibration
importing that room."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import default_calibration
from ballplate.simulated.frames import synthetic_frame

ARGS = ["--ball-x-m", "0.05", "--ball-y-m", "-0.03", "--tilt-rad", "0.02,-0.01", "--seed", "3"]


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=120)


def test_the_synthetic_frame_shows_the_ball_where_its_truth_says() -> None:
    cal = default_calibration()
    image, truth = synthetic_frame(cal, (0.0, 0.0), (0.05, -0.03))
    assert image.shape[:2] == (cal.camera.image_size[1], cal.camera.image_size[0])
    assert truth.ball_visible
    u, v = (int(round(c)) for c in truth.ball_center_px)
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    assert cal.color.hsv_lower[0] <= hsv[v, u, 0] <= cal.color.hsv_upper[0]
    plate_only, none = synthetic_frame(cal, (0.0, 0.0), (0.05, -0.03), ball=False)
    assert not none.ball_visible
    assert not np.array_equal(plate_only, image)


def test_a_gain_the_renderer_refuses_names_the_flag() -> None:
    with pytest.raises(CalibrationError, match=r"^--gain -1\.0: "):
        synthetic_frame(default_calibration(), (0.0, 0.0), (0.0, 0.0), gain=-1.0)


def test_both_spellings_write_the_same_frame_and_the_old_one_says_it_is_deprecated(
        tmp_path: Path) -> None:
    new, old = tmp_path / "new.png", tmp_path / "old.png"
    rendered = _run("-m", "ballplate.simulated.frames", "-o", str(new), *ARGS)
    assert rendered.returncode == 0, rendered.stderr
    assert rendered.stderr == ""
    # The old spelling, in an interpreter that reports whether calibration loaded the room.
    probe = ("import sys; from ballplate.calibration.cli import main; code = main(sys.argv[1:]); "
             "print('simulated loaded:', any(m.startswith('ballplate.simulated') "
             "for m in sys.modules)); raise SystemExit(code)")
    handed = _run("-c", probe, "synthetic-frame", "-o", str(old), *ARGS)
    assert handed.returncode == 0, handed.stderr
    assert handed.stderr.splitlines() == [
        "ballplate-calibrate synthetic-frame is deprecated and will be removed in the next "
        "release: run ballplate-render (the same options)"]
    expected = rendered.stdout.replace(str(new), str(old)) + "simulated loaded: False\n"
    assert handed.stdout == expected
    assert "ball centre at pixel (" in rendered.stdout
    assert np.array_equal(cv2.imread(str(new)), cv2.imread(str(old)))


def test_a_bad_option_is_one_line_and_exit_2_in_both_spellings(tmp_path: Path) -> None:
    out = tmp_path / "frame.png"
    for argv in (["-m", "ballplate.simulated.frames"],
                 ["-m", "ballplate.calibration.cli", "synthetic-frame"]):
        done = _run(*argv, "-o", str(out), "--tilt-rad", "0.1")
        assert done.returncode == 2, done.stderr
        assert done.stderr.splitlines()[-1] == (
            "ballplate-render: error: expected 2 numbers, got 1 in '0.1'")
        assert "Traceback" not in done.stderr
        assert not out.exists()
