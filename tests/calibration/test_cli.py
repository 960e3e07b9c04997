"""``ballplate-calibrate`` end to end on the simulated rig and the real chessboard photos."""

from __future__ import annotations

from pathlib import Path

import pytest

from ballplate.calibration.cli import main
from ballplate.calibration.file import load_calibration
from ballplate.calibration.plate import pixel_to_plate
from ballplate.simulated.frames import main as render

DATA = Path(__file__).resolve().parents[1] / "data" / "chessboard_9x6"


def test_whole_procedure_on_the_simulated_rig(tmp_path: Path, capsys) -> None:
    rig, sim = tmp_path / "rig.json", tmp_path / "sim.json"
    level, ball = tmp_path / "level.png", tmp_path / "ball.png"
    assert main(["default", "-o", str(sim)]) == 0
    assert render(["-o", str(level), "--no-ball"]) == 0
    assert render(["-o", str(ball), "--ball-x-m", "0.05", "--ball-y-m", "-0.04"]) == 0
    out = capsys.readouterr().out
    centre = out.split("ball centre at pixel (")[1].split(")")[0]
    # Start a real rig's file from the simulated camera, then calibrate the other sections.
    simulated = load_calibration(sim)
    from ballplate.calibration.file import update_calibration_file

    update_calibration_file(rig, camera=simulated.camera)
    assert main(["plate", "--image", str(level), "--aruco", "-c", str(rig)]) == 0
    assert main(["color", "--image", str(ball), "--point", centre, "-c", str(rig)]) == 0
    assert main(["servo", "--mechanism", "linkage", "--layout", "edges", "--zero-deg", "1.5,-2",
                 "-c", str(rig)]) == 0
    assert main(["show", str(rig)]) == 0
    cal = load_calibration(rig)
    x, y = (float(v) for v in centre.split(","))
    position = pixel_to_plate([x, y], cal.camera, cal.plate.pose(), cal.plate.ball_radius_m)
    assert position == pytest.approx([0.05, -0.04], abs=1e-3)
    assert cal.servo.zero_offset_deg == (1.5, -2.0)


def test_camera_step_on_the_real_photos(tmp_path: Path, capsys) -> None:
    rig = tmp_path / "rig.json"
    assert main(["camera", "--images", str(DATA), "--pattern", "9x6", "--square-mm", "25",
                 "-c", str(rig)]) == 0
    assert "RMS reprojection error 0.4" in capsys.readouterr().out
    assert main(["show", str(rig)]) == 1  # plate, color and servo still missing


def test_failures_are_reported_not_raised(tmp_path: Path, capsys) -> None:
    rig = tmp_path / "rig.json"
    assert main(["plate", "--image", str(tmp_path / "x.png"), "--aruco", "-c", str(rig)]) == 2
    assert "no camera section yet" in capsys.readouterr().err
    assert main(["camera", "--images", str(tmp_path), "-c", str(rig)]) == 2
    assert "no images" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{")
    assert main(["show", str(tmp_path / "bad.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_printed_marker_template_is_detected_at_the_layout_positions(tmp_path: Path) -> None:
    """Photograph the printed template head-on (a pinhole camera) and recover the layout."""
    import cv2
    import numpy as np

    from ballplate.calibration.camera import CameraCalibration
    from ballplate.calibration.plate import ArucoLayout, detect_plate_pose_aruco

    sheet = tmp_path / "plate.png"
    assert main(["markers", "-o", str(sheet), "--dpi", "100"]) == 0
    image = cv2.imread(str(sheet))
    side = image.shape[1]
    px_per_m = side / 0.30
    # A camera 1 m in front of the sheet whose focal length maps the sheet 1:1 onto pixels.
    K = np.array([[px_per_m, 0, side / 2], [0, px_per_m, side / 2], [0, 0, 1.0]])
    camera = CameraCalibration(K, np.zeros(5), (side, side), 0.0)
    found = detect_plate_pose_aruco(image, camera, ArucoLayout.corners_of_plate(0.15))
    assert found is not None and found[2] == [0, 1, 2, 3]
    pose = found[0]
    # Plate +y is up on the sheet, so the camera sees the plate from its +z side at 1 m.
    assert pose.translation_m == pytest.approx([0.0, 0.0, 1.0], abs=2e-3)


def test_default_refuses_to_overwrite_a_file_that_is_not_a_calibration(tmp_path: Path,
                                                                        capsys) -> None:
    import json

    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"schema": "something-else"}))
    for path in (notes, other):
        before = path.read_bytes()
        assert main(["default", "-o", str(path)]) == 2
        err = capsys.readouterr().err
        assert "not a ballplate calibration file" in err and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1, err
        assert path.read_bytes() == before
    rig = tmp_path / "rig.json"  # a calibration file is replaced, as before
    assert main(["default", "-o", str(rig), "--plate-size-m", "0.2"]) == 0
    assert main(["default", "-o", str(rig)]) == 0
    assert load_calibration(rig).plate.plate_half_size_m == pytest.approx(0.15)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "other.json", "rig.json"]


@pytest.mark.timeout(20)
@pytest.mark.parametrize("argv", [["default", "-o", "{fifo}"], ["show", "{fifo}"],
                                  ["import-camera", "{fifo}", "-c", "{rig}"],
                                  ["plate", "--image", "{png}", "--aruco", "-c", "{fifo}"]])
def test_a_fifo_given_as_a_file_is_refused_not_waited_on(tmp_path: Path, capsys,
                                                         argv) -> None:
    import os

    fifo, rig, png = tmp_path / "fifo", tmp_path / "rig.json", tmp_path / "level.png"
    os.mkfifo(fifo)
    assert main(["default", "-o", str(rig)]) == 0
    assert main(["synthetic-frame", "-o", str(png), "--no-ball"]) == 0
    capsys.readouterr()
    code = main([a.format(fifo=fifo, rig=rig, png=png) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert fifo.exists() and not fifo.is_file()  # still the FIFO, nothing written over it
