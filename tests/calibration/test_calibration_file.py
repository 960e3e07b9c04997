"""The versioned calibration file: round trips, clear errors, atomic writes, fuzzing."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ballplate.calibration.errors import CalibrationError, CalibrationFileError
from ballplate.calibration.file import (
    SCHEMA_VERSION,
    default_calibration,
    load_calibration,
    read_sections,
    save_calibration,
    update_calibration_file,
)
from ballplate.calibration.servo import ServoCalibration


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    path = tmp_path / "rig.json"
    save_calibration(default_calibration(), path)
    return path


def _edit(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_round_trip_keeps_every_value(saved: Path) -> None:
    a, b = default_calibration(), load_calibration(saved)
    np.testing.assert_array_equal(a.camera.camera_matrix, b.camera.camera_matrix)
    np.testing.assert_array_equal(a.camera.dist_coeffs, b.camera.dist_coeffs)
    np.testing.assert_array_equal(a.plate.rvec, b.plate.rvec)
    np.testing.assert_array_equal(a.plate.tvec_m, b.plate.tvec_m)
    assert a.plate.aruco == b.plate.aruco
    assert a.color == b.color and a.servo == b.servo
    assert b.to_dict() == a.to_dict()


def test_default_calibration_is_the_simulated_rig() -> None:
    cal = default_calibration()
    assert cal.camera.image_size == (640, 480)
    assert cal.plate.plate_half_size_m == pytest.approx(0.15)
    assert cal.servo.mechanism == "direct"
    assert cal.servo_map().tilt_to_servo(0.1, -0.05) == pytest.approx((5.7296, -2.8648),
                                                                      abs=1e-3)


@pytest.mark.parametrize("section", ["camera", "plate", "color", "servo"])
def test_a_missing_section_is_named(saved: Path, section: str) -> None:
    _edit(saved, lambda d: d.pop(section))
    with pytest.raises(CalibrationFileError, match=f"lacks the section.*{section}"):
        load_calibration(saved)


def test_wrong_schema_version_is_refused(saved: Path) -> None:
    _edit(saved, lambda d: d.update(schema_version=SCHEMA_VERSION + 1))
    with pytest.raises(CalibrationFileError, match="schema_version"):
        load_calibration(saved)
    _edit(saved, lambda d: d.update(schema="something-else", schema_version=SCHEMA_VERSION))
    with pytest.raises(CalibrationFileError, match="not a ballplate calibration"):
        load_calibration(saved)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["camera"].update(camera_matrix=[[0, 0, 320], [0, 500, 240], [0, 0, 1]]),
     "focal"),
    (lambda d: d["camera"].pop("dist_coeffs"), "dist_coeffs"),
    (lambda d: d["camera"].update(image_size="640x480"), "camera"),
    (lambda d: d["plate"].update(ball_radius_m=-0.02), "ball_radius_m"),
    (lambda d: d["plate"].update(tvec_m=[0, 0]), "tvec_m"),
    (lambda d: d["color"].update(hsv_lower=[5, 300, 0]), "outside"),
    (lambda d: d["servo"].update(sign=[1, 0]), "sign"),
    (lambda d: d["servo"].update(mechanism="linkage"), "linkage"),
    (lambda d: d.update(extra_section={}), "unknown sections"),
])
def test_impossible_values_are_clear_errors(saved: Path, change, message: str) -> None:
    _edit(saved, change)
    with pytest.raises(CalibrationFileError, match=message):
        load_calibration(saved)


def test_nan_and_broken_json_are_refused(saved: Path) -> None:
    saved.write_text(saved.read_text().replace('"rms_px": 0.0', '"rms_px": NaN'))
    with pytest.raises(CalibrationFileError, match="NaN"):
        load_calibration(saved)
    saved.write_text('{"schema": "ballplate-calibration", ')
    with pytest.raises(CalibrationFileError, match="not valid JSON"):
        load_calibration(saved)
    with pytest.raises(CalibrationFileError, match="does not exist"):
        load_calibration(saved.with_name("nope.json"))


def test_partial_files_build_up_section_by_section(tmp_path: Path) -> None:
    path = tmp_path / "new.json"
    full = default_calibration()
    update_calibration_file(path, camera=full.camera)
    assert set(read_sections(path)) == {"camera"}
    with pytest.raises(CalibrationFileError, match="plate, color, servo"):
        load_calibration(path)
    update_calibration_file(path, plate=full.plate, color=full.color)
    update_calibration_file(path, servo=ServoCalibration.linkage_preset())
    cal = load_calibration(path)
    assert cal.servo.mechanism == "linkage"
    with pytest.raises(CalibrationError, match="unknown"):
        update_calibration_file(path, lens=full.camera)


def test_write_is_atomic(saved: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = saved.read_text()

    def failing_replace(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        save_calibration(default_calibration().with_section(servo=ServoCalibration(
            zero_offset_deg=(3.0, 0.0))), saved)
    assert saved.read_text() == before
    assert [p.name for p in saved.parent.iterdir()] == [saved.name]


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_corrupted_files_never_crash_or_load_wrong(tmp_path: Path, data) -> None:
    path = tmp_path / "fuzz.json"
    path.unlink(missing_ok=True)  # the previous example's damaged file: not replaced by a save
    save_calibration(default_calibration(), path)
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    path.write_bytes(bytes(raw))
    try:
        cal = load_calibration(path)
    except CalibrationFileError:
        return
    # A corruption that still loads must have produced a valid calibration (e.g. a digit changed).
    assert cal.camera.camera_matrix[0, 0] > 0 and cal.plate.ball_radius_m > 0


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make a folder of another user")
def test_a_calibration_is_not_written_into_another_users_folder(tmp_path: Path) -> None:
    import subprocess
    import sys

    shared = tmp_path / "shared"
    shared.mkdir()
    os.chown(shared, 12345, 12345)
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    for target, says in ((shared / "rig.json", "another user"),
                         (not_a_folder / "rig.json", "not a folder")):
        done = subprocess.run([sys.executable, "-m", "ballplate.calibration.cli", "default",
                               "-o", str(target)], capture_output=True, text=True)
        assert done.returncode == 2, done.stderr
        assert says in done.stderr and "Traceback" not in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
    assert list(shared.iterdir()) == []
