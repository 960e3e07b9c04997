"""The camera calibration in the formats users already have: ROS ``camera_info`` YAML and OpenCV
FileStorage (YAML, XML or JSON).

- ROS: the file ``camera_calibration`` writes and ``camera_info_manager`` loads
  (``image_width``, ``image_height``, ``camera_name``, ``camera_matrix``, ``distortion_model``,
  ``distortion_coefficients``, ``rectification_matrix``, ``projection_matrix``, each matrix as
  ``{rows, cols, data}``). Five coefficients are ``plumb_bob``, eight ``rational_polynomial``.
  The file has no reprojection error: an imported calibration has ``rms_px`` 0. Exported, the
  rectification is the identity and the projection ``[K | 0]`` (a monocular camera, the image
  not rectified).
- OpenCV: what ``cv::FileStorage`` holds after OpenCV's calibration sample and tutorial
  (``camera_matrix``, ``distortion_coefficients`` as matrices, ``image_width``, ``image_height``,
  ``avg_reprojection_error``); reading also takes the other spellings in common use
  (``cameraMatrix``/``K``, ``dist_coeffs``/``distCoeffs``/``D``, ``image_size``).

Both are read with OpenCV's own FileStorage parser (no YAML package needed): a ROS file is YAML
without the ``%YAML:1.0`` line OpenCV wants, which is added before parsing. Files are written
atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ballplate.calibration.camera import CameraCalibration
from ballplate.calibration.errors import CalibrationFileError
from ballplate.calibration.file import write_text_atomic

__all__ = ["FORMATS", "export_camera", "import_camera", "read_opencv_storage",
           "read_ros_camera_info", "ros_camera_info_text", "write_opencv_storage",
           "write_ros_camera_info"]

FORMATS = ("ros", "opencv")
"""Names of the formats, as ``ballplate-calibrate export-camera --format`` takes them."""

_ROS_MODELS = {5: "plumb_bob", 8: "rational_polynomial"}


def _open_storage(path: Path) -> cv2.FileStorage:
    """A FileStorage on ``path``; a YAML file without OpenCV's header gets it in memory."""
    if not path.is_file():
        raise CalibrationFileError(f"{path} does not exist")
    text = path.read_text(encoding="utf-8", errors="replace")
    flags = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY
    stripped = text.lstrip()
    if stripped.startswith("<"):
        flags |= cv2.FILE_STORAGE_FORMAT_XML
    elif stripped.startswith("{"):
        flags |= cv2.FILE_STORAGE_FORMAT_JSON
    else:
        flags |= cv2.FILE_STORAGE_FORMAT_YAML
        if not stripped.startswith("%YAML"):
            text = "%YAML:1.0\n---\n" + text
    try:
        fs = cv2.FileStorage(text, flags)
    except (cv2.error, SystemError) as exc:  # OpenCV's parser reports some errors as these
        detail = " ".join(str(getattr(exc, "err", None) or exc.__cause__ or exc).split())
        raise CalibrationFileError(f"{path} is not a YAML, XML or JSON file OpenCV can parse "
                                   f"({detail})") from None
    if not fs.isOpened():
        raise CalibrationFileError(f"{path} is not a YAML, XML or JSON file OpenCV can parse")
    return fs


def _numbers(node: cv2.FileNode, path: Path, key: str) -> list[float]:
    if not node.isSeq():
        raise CalibrationFileError(f"{path}: {key} must be a list of numbers")
    values = []
    for i in range(node.size()):
        item = node.at(i)
        if not item.isReal() and not item.isInt():
            raise CalibrationFileError(f"{path}: {key}[{i}] is not a number")
        values.append(float(item.real()))
    return values


def _ros_matrix(fs: cv2.FileStorage, path: Path, key: str, required: bool = True
                ) -> np.ndarray | None:
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        if required:
            raise CalibrationFileError(f"{path}: no {key}; is this a ROS camera_info file?")
        return None
    if not node.isMap():
        raise CalibrationFileError(f"{path}: {key} must hold rows, cols and data")
    rows, cols = node.getNode("rows"), node.getNode("cols")
    if not (rows.isInt() and cols.isInt()):
        raise CalibrationFileError(f"{path}: {key}.rows and {key}.cols must be integers")
    data = _numbers(node.getNode("data"), path, f"{key}.data")
    shape = (int(rows.real()), int(cols.real()))
    if len(data) != shape[0] * shape[1]:
        raise CalibrationFileError(f"{path}: {key} is {shape[0]}x{shape[1]} but its data holds "
                                   f"{len(data)} numbers")
    return np.array(data, dtype=float).reshape(shape)


def _int(fs: cv2.FileStorage, path: Path, key: str) -> int:
    node = fs.getNode(key)
    if not node.isInt():
        raise CalibrationFileError(f"{path}: {key} must be an integer (pixels)")
    return int(node.real())


def _calibration(path: Path, K: np.ndarray, dist: np.ndarray, size: tuple[int, int],
                 rms_px: float) -> CameraCalibration:
    try:
        return CameraCalibration(K, dist.reshape(-1), size, rms_px)
    except Exception as exc:  # CalibrationError from the checks, with the file named
        raise CalibrationFileError(f"{path}: {exc}") from exc


def read_ros_camera_info(path: str | Path) -> CameraCalibration:
    """A ROS ``camera_info`` YAML file as a camera calibration.

    Raises:
        CalibrationFileError: missing file, not YAML, a missing or malformed matrix, a
            distortion model other than plumb_bob or rational_polynomial, or bad values.
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        K = _ros_matrix(fs, path, "camera_matrix")
        dist = _ros_matrix(fs, path, "distortion_coefficients")
        if K.shape != (3, 3):
            raise CalibrationFileError(f"{path}: camera_matrix must be 3x3, got "
                                       f"{K.shape[0]}x{K.shape[1]}")
        model = fs.getNode("distortion_model").string() or "plumb_bob"
        if model not in _ROS_MODELS.values():
            raise CalibrationFileError(f"{path}: distortion_model {model!r} is not supported; "
                                       f"ballplate's camera model is OpenCV's plumb_bob or "
                                       f"rational_polynomial")
        size = (_int(fs, path, "image_width"), _int(fs, path, "image_height"))
    finally:
        fs.release()
    return _calibration(path, K, dist, size, 0.0)


def ros_camera_info_text(camera: CameraCalibration, camera_name: str = "ballplate_camera") -> str:
    """The ROS ``camera_info`` YAML text of a camera calibration.

    Raises:
        CalibrationFileError: the distortion has 12 or 14 coefficients (no ROS model).
    """
    d = list(camera.dist_coeffs)
    if len(d) == 4:
        d.append(0.0)  # plumb_bob has k3; a 4-coefficient fit has k3 = 0
    if len(d) not in _ROS_MODELS:
        raise CalibrationFileError(f"a camera with {len(d)} distortion coefficients has no ROS "
                                   f"distortion model (plumb_bob: 5, rational_polynomial: 8)")
    K = camera.camera_matrix
    P = np.hstack([K, np.zeros((3, 1))])

    def matrix(name: str, m: np.ndarray) -> str:
        data = ", ".join(repr(float(v)) for v in np.asarray(m, float).reshape(-1))
        rows, cols = (1, m.size) if m.ndim == 1 else m.shape
        return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"

    w, h = camera.image_size
    return (f"image_width: {w}\nimage_height: {h}\ncamera_name: {camera_name}\n"
            + matrix("camera_matrix", K)
            + f"distortion_model: {_ROS_MODELS[len(d)]}\n"
            + matrix("distortion_coefficients", np.array(d))
            + matrix("rectification_matrix", np.eye(3))
            + matrix("projection_matrix", P))


def write_ros_camera_info(camera: CameraCalibration, path: str | Path,
                          camera_name: str = "ballplate_camera") -> Path:
    """Write a ROS ``camera_info`` YAML file (atomically); returns its path."""
    path = Path(path)
    write_text_atomic(path, ros_camera_info_text(camera, camera_name))
    return path


def _first(fs: cv2.FileStorage, *keys: str) -> cv2.FileNode | None:
    for key in keys:
        node = fs.getNode(key)
        if not node.empty() and not node.isNone():
            return node
    return None


def _opencv_matrix(node: cv2.FileNode | None, path: Path, what: str) -> np.ndarray:
    if node is None:
        raise CalibrationFileError(f"{path}: no {what}; is this an OpenCV calibration file?")
    m = node.mat() if node.isMap() else None
    if m is None and node.isSeq():
        m = np.array(_numbers(node, path, what))
    if m is None:
        raise CalibrationFileError(f"{path}: {what} must be an opencv-matrix or a list")
    return np.asarray(m, dtype=float)


def read_opencv_storage(path: str | Path) -> CameraCalibration:
    """An OpenCV FileStorage calibration (YAML, XML or JSON) as a camera calibration.

    Raises:
        CalibrationFileError: missing file, not parseable, no camera matrix or distortion, no
            image size, or bad values.
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        K = _opencv_matrix(_first(fs, "camera_matrix", "cameraMatrix", "K"), path,
                           "camera_matrix")
        dist = _opencv_matrix(_first(fs, "distortion_coefficients", "dist_coeffs",
                                     "distCoeffs", "D"), path, "distortion_coefficients")
        if K.size == 9:
            K = K.reshape(3, 3)
        size_node = _first(fs, "image_size", "imageSize")
        if size_node is not None:
            size_values = _opencv_matrix(size_node, path, "image_size").reshape(-1)
            if size_values.size != 2:
                raise CalibrationFileError(f"{path}: image_size must be (width, height)")
            size = (int(size_values[0]), int(size_values[1]))
        else:
            size = (_int(fs, path, "image_width"), _int(fs, path, "image_height"))
        rms_node = _first(fs, "avg_reprojection_error", "rms", "rms_px")
        rms = float(rms_node.real()) if rms_node is not None and rms_node.isReal() else 0.0
    finally:
        fs.release()
    return _calibration(path, K, dist, size, rms)


def write_opencv_storage(camera: CameraCalibration, path: str | Path) -> Path:
    """Write an OpenCV FileStorage calibration (atomically); ``.yml``/``.yaml``, ``.xml`` or
    ``.json`` picks the syntax. Returns the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    formats = {".yml": cv2.FILE_STORAGE_FORMAT_YAML, ".yaml": cv2.FILE_STORAGE_FORMAT_YAML,
               ".xml": cv2.FILE_STORAGE_FORMAT_XML, ".json": cv2.FILE_STORAGE_FORMAT_JSON}
    if suffix not in formats:
        raise CalibrationFileError(f"{path}: an OpenCV FileStorage file ends in .yml, .yaml, "
                                   f".xml or .json")
    fs = cv2.FileStorage(suffix, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
                         | formats[suffix])
    w, h = camera.image_size
    fs.write("image_width", int(w))
    fs.write("image_height", int(h))
    fs.write("camera_matrix", camera.camera_matrix)
    fs.write("distortion_coefficients", camera.dist_coeffs.reshape(1, -1))
    fs.write("avg_reprojection_error", float(camera.rms_px))
    write_text_atomic(path, fs.releaseAndGetString())
    return path


def import_camera(path: str | Path) -> tuple[CameraCalibration, str]:
    """Read a camera calibration from a ROS or an OpenCV file, whichever it is; returns the
    calibration and the format's name (``"ros"`` or ``"opencv"``).

    Raises:
        CalibrationFileError: the file is neither, or holds bad values.
    """
    path = Path(path)
    fs = _open_storage(path)
    try:
        # ROS names its distortion model; its matrices are plain {rows, cols, data} maps,
        # where OpenCV's carry a "dt" (element type) as well.
        node = fs.getNode("camera_matrix")
        is_ros = not fs.getNode("distortion_model").empty() or (
            node.isMap() and node.getNode("dt").empty() and not node.getNode("data").empty())
    finally:
        fs.release()
    if is_ros:
        return read_ros_camera_info(path), "ros"
    return read_opencv_storage(path), "opencv"


def export_camera(camera: CameraCalibration, path: str | Path, fmt: str, **options: Any) -> Path:
    """Write ``camera`` as ``fmt`` (``"ros"`` or ``"opencv"``) to ``path``.

    Raises:
        CalibrationFileError: an unknown format, or one that cannot express this camera.
    """
    if fmt == "ros":
        return write_ros_camera_info(camera, path, **options)
    if fmt == "opencv":
        return write_opencv_storage(camera, path)
    raise CalibrationFileError(f"unknown camera format {fmt!r}; choose one of {FORMATS}")
