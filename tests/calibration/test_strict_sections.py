"""Every calibration section reads its numbers strictly (issue 16): a JSON ``true`` or a quoted
``"0.15"`` where a number belongs is refused with the field's name, in the camera and colour
sections as in the plate and servo ones; and a deploy-only install's ``ballplate-demo`` names
the extra it needs instead of ending in a traceback."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest

from ballplate.calibration.camera import CameraCalibration
from ballplate.calibration.color import ColorCalibration
from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import default_calibration


def _camera() -> dict:
    return default_calibration().camera.to_dict()


def _color() -> dict:
    return default_calibration().color.to_dict()


def test_the_sections_as_written_load_back() -> None:
    camera = CameraCalibration.from_dict(_camera())
    assert camera.image_size == default_calibration().camera.image_size
    assert ColorCalibration.from_dict(_color()) == default_calibration().color


@pytest.mark.parametrize(("path", "bad", "field"), [
    (("rms_px",), True, "camera.rms_px"),
    (("rms_px",), "0.15", "camera.rms_px"),
    (("camera_matrix", 0, 0), "600", "camera.camera_matrix[0]"),
    (("camera_matrix", 1, 1), False, "camera.camera_matrix[1]"),
    (("dist_coeffs", 0), "0.1", "camera.dist_coeffs"),
    (("image_size", 0), 640.5, "camera.image_size"),
    (("image_size", 1), True, "camera.image_size"),
])
def test_camera_numbers_are_numbers(path: tuple, bad: object, field: str) -> None:
    data = copy.deepcopy(_camera())
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = bad
    with pytest.raises(CalibrationError, match=field.replace("[", r"\[").replace("]", r"\]")):
        CameraCalibration.from_dict(data)


@pytest.mark.parametrize("bad", [True, "10", 10.5, None])
def test_color_numbers_are_whole_numbers(bad: object) -> None:
    data = copy.deepcopy(_color())
    data["hsv_lower"][1] = bad
    with pytest.raises(CalibrationError, match="color.hsv_lower"):
        ColorCalibration.from_dict(data)


def test_demo_without_the_train_extra_names_it() -> None:
    code = ("import sys; sys.modules['gymnasium'] = None; sys.modules['pybullet'] = None\n"
            "from ballplate.simulated.demo import main\n"
            "sys.exit(main(['--episodes', '1']))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result.stderr
    assert "pip install 'ballplate[train]'" in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
