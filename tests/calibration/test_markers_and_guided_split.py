"""The images of the plate step (``ballplate.calibration.markers``) as functions, and the old
import path of the guided servo procedure (``ballplate.calibration.cli``) after the split."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ballplate.calibration import cli, guided_servo
from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.markers import aruco_sheet, click_corners
from ballplate.calibration.plate import ArucoLayout


def test_the_sheet_holds_each_marker_at_its_layout_position() -> None:
    half, dpi = 0.12, 120
    layout = ArucoLayout.corners_of_plate(half, 0.04, 0.01, "DICT_5X5_50")
    sheet = aruco_sheet(layout, half, dpi)
    px_per_m = dpi / 0.0254
    assert sheet.dtype == np.uint8 and sheet.shape == (round(0.24 * px_per_m),) * 2
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_50))
    corners, ids, _ = detector.detectMarkers(sheet)
    assert sorted(ids.ravel().tolist()) == [0, 1, 2, 3]
    for quad, marker_id in zip(corners, ids.ravel(), strict=True):
        marker = layout.markers[int(marker_id)]
        centre_px = quad.reshape(4, 2).mean(axis=0)
        expected = ((marker.center_m[0] + half) * px_per_m, (half - marker.center_m[1]) * px_per_m)
        assert centre_px == pytest.approx(expected, abs=1.5)  # +x right, +y up on the sheet
        side_px = np.linalg.norm(quad.reshape(4, 2)[0] - quad.reshape(4, 2)[1])
        assert side_px == pytest.approx(0.04 * px_per_m, rel=0.03)


def test_clicking_without_a_gui_is_refused_with_the_typed_alternative(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def no_gui(*_: object) -> None:
        raise cv2.error("no GUI")

    monkeypatch.setattr(cv2, "namedWindow", no_gui)
    with pytest.raises(CalibrationError, match="--corners"):
        click_corners(np.zeros((10, 10, 3), np.uint8))


def test_the_cli_still_exports_the_guided_procedure() -> None:
    assert cli.guided_servo_procedure is guided_servo.guided_servo_procedure
    assert cli.guided_servo_over_link is guided_servo.guided_servo_over_link


def test_the_servo_options_default_to_the_librarys_values(tmp_path) -> None:
    from ballplate.calibration.file import read_sections
    from ballplate.calibration.servo import ServoCalibration

    for mechanism, expected in (("direct", ServoCalibration()),
                                ("linkage", ServoCalibration.linkage_preset(0.15))):
        path = tmp_path / f"{mechanism}.json"
        assert cli.main(["servo", "--mechanism", mechanism, "-c", str(path)]) == 0
        assert read_sections(path)["servo"] == expected


def test_the_servo_help_is_the_fields_docstrings(capsys: pytest.CaptureFixture[str]) -> None:
    from ballplate.calibration.servo import ServoCalibration
    from ballplate.fielddoc import field_docs

    with pytest.raises(SystemExit):
        cli.main(["servo", "--help"])
    shown = " ".join(capsys.readouterr().out.split())
    for name in ("mechanism", "zero_offset_deg", "sign", "gain", "limit_deg", "max_tilt_rad"):
        assert field_docs(ServoCalibration)[name] in shown


def test_images_are_written_atomically_with_a_one_line_error_for_a_bad_suffix(tmp_path) -> None:
    import subprocess
    import sys

    from ballplate.simulated.frames import main as render

    link_target = tmp_path / "elsewhere.png"
    link = tmp_path / "frame.png"
    link.symlink_to(link_target)
    assert render(["-o", str(link)]) == 0
    assert not link.is_symlink() and link.stat().st_size > 0  # the link replaced, not followed
    assert not link_target.exists()
    assert not list(tmp_path.glob(".*.tmp"))
    done = subprocess.run([sys.executable, "-m", "ballplate.calibration.cli", "markers", "-o",
                           str(tmp_path / "sheet.nope")], capture_output=True, text=True)
    assert done.returncode == 2
    assert "suffix .nope" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "sheet.nope").exists()
