"""The camera calibration to and from ROS ``camera_info`` YAML and OpenCV FileStorage, round trip
on the calibration of the real chessboard photographs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.calibration.camera import CameraCalibration, calibrate_camera
from ballplate.calibration.camera_formats import (
    export_camera,
    import_camera,
    read_opencv_storage,
    read_ros_camera_info,
    write_opencv_storage,
    write_ros_camera_info,
)
from ballplate.calibration.cli import main
from ballplate.calibration.errors import CalibrationFileError
from ballplate.calibration.file import load_calibration, update_calibration_file

DATA = Path(__file__).resolve().parents[1] / "data" / "chessboard_9x6"


@pytest.fixture(scope="module")
def camera() -> CameraCalibration:
    return calibrate_camera(DATA, (9, 6)).calibration


def same(a: CameraCalibration, b: CameraCalibration, rms: bool = True) -> None:
    np.testing.assert_array_equal(a.camera_matrix, b.camera_matrix)
    np.testing.assert_array_equal(a.dist_coeffs, b.dist_coeffs)
    assert a.image_size == b.image_size
    if rms:
        assert a.rms_px == b.rms_px


def test_ros_camera_info_round_trip(camera: CameraCalibration, tmp_path: Path) -> None:
    path = write_ros_camera_info(camera, tmp_path / "camera.yaml", camera_name="left")
    text = path.read_text()
    assert "distortion_model: plumb_bob" in text and "camera_name: left" in text
    back = read_ros_camera_info(path)
    same(camera, back, rms=False)  # camera_info carries no reprojection error
    assert back.rms_px == 0.0
    assert write_ros_camera_info(back, tmp_path / "again.yaml", "left").read_text() == text
    assert import_camera(path)[1] == "ros"


@pytest.mark.parametrize("suffix", [".yml", ".yaml", ".xml", ".json"])
def test_opencv_filestorage_round_trip(camera: CameraCalibration, tmp_path: Path,
                                       suffix: str) -> None:
    path = write_opencv_storage(camera, tmp_path / f"camera{suffix}")
    same(camera, read_opencv_storage(path))
    back, fmt = import_camera(path)
    assert fmt == "opencv"
    same(camera, back)
    # OpenCV itself reads what was written.
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), camera.camera_matrix)
    assert fs.getNode("image_width").real() == 640
    fs.release()


def test_a_ros_file_as_ros_writes_it_is_read(tmp_path: Path) -> None:
    # The layout of camera_calibration's ost.yaml (rational_polynomial: 8 coefficients).
    path = tmp_path / "ost.yaml"
    path.write_text(
        "image_width: 1280\nimage_height: 720\ncamera_name: narrow_stereo\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [912.5, 0, 641.2, 0, 911.8, 362.7, 0, 0, 1]\n"
        "distortion_model: rational_polynomial\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 8\n"
        "  data: [0.1, -0.2, 0.001, 0.002, 0.05, 0.01, 0.02, 0.003]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
        "projection_matrix:\n  rows: 3\n  cols: 4\n"
        "  data: [900.0, 0, 640.0, 0, 0, 900.0, 360.0, 0, 0, 0, 1, 0]\n")
    cam = read_ros_camera_info(path)
    assert cam.image_size == (1280, 720) and cam.dist_coeffs.size == 8
    assert cam.camera_matrix[0, 0] == 912.5 and cam.camera_matrix[1, 2] == 362.7
    assert "rational_polynomial" in export_camera(cam, tmp_path / "out.yaml", "ros").read_text()


def test_other_opencv_spellings_are_read(tmp_path: Path) -> None:
    path = tmp_path / "calib.xml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("cameraMatrix", np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]))
    fs.write("distCoeffs", np.array([[0.1, 0.01, 0.0, 0.0]]))
    fs.write("image_size", np.array([640, 480]))
    fs.release()
    cam, fmt = import_camera(path)
    assert fmt == "opencv" and cam.image_size == (640, 480) and cam.dist_coeffs.size == 4


@pytest.mark.parametrize(("text", "message"), [
    ("image_width: 640\nimage_height: 480\n", r"no camera_matrix"),
    ("image_width: 640\nimage_height: 480\ndistortion_model: equidistant\n"
     "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n"
     "distortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0, 0, 0, 0]\n",
     r"equidistant.*not supported"),
    ("image_width: 640\nimage_height: 480\ndistortion_model: plumb_bob\n"
     "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500]\n"
     "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n",
     r"camera_matrix is 3x3 but its data holds 5 numbers"),
    ("image_width: 64\nimage_height: 48\ndistortion_model: plumb_bob\n"
     "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n"
     "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n",
     r"principal point.*outside the 64x48 image"),
    ("[1, 2\n", r"not a YAML, XML or JSON file"),
])
def test_bad_files_are_refused_by_name(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationFileError, match=message):
        import_camera(path)


def test_what_a_format_cannot_express_is_refused(tmp_path: Path) -> None:
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    wide = CameraCalibration(K, np.zeros(14), (640, 480), 0.3)
    with pytest.raises(CalibrationFileError, match="14 distortion coefficients has no ROS"):
        export_camera(wide, tmp_path / "c.yaml", "ros")
    with pytest.raises(CalibrationFileError, match=r"ends in \.yml"):
        export_camera(wide, tmp_path / "c.txt", "opencv")
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_cli_import_and_export(camera: CameraCalibration, tmp_path: Path, capsys) -> None:
    source = write_ros_camera_info(camera, tmp_path / "camera_info.yaml")
    rig = tmp_path / "rig.json"
    assert main(["import-camera", str(source), "-c", str(rig)]) == 0
    assert "ROS camera_info, 640x480" in capsys.readouterr().out
    assert main(["export-camera", "-c", str(rig), "-o", str(tmp_path / "cv.yml"),
                 "--format", "opencv"]) == 0
    same(read_ros_camera_info(source), read_opencv_storage(tmp_path / "cv.yml"))
    assert main(["export-camera", "-c", str(tmp_path / "none.json"), "-o",
                 str(tmp_path / "x.yaml")]) == 2
    assert "none.json" in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists()
    sim = tmp_path / "sim.json"
    assert main(["default", "-o", str(sim)]) == 0
    update_calibration_file(rig, camera=load_calibration(sim).camera)
    assert main(["export-camera", "-c", str(rig), "-o", str(tmp_path / "sim.yaml")]) == 0
    same(load_calibration(sim).camera, read_ros_camera_info(tmp_path / "sim.yaml"), rms=False)
