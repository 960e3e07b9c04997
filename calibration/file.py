"""The one versioned calibration file (JSON) holding every section, validated on load.

Layout::

    {"schema": "ballplate-calibration", "schema_version": 1,
     "camera": {...}, "plate": {...}, "color": {...}, "servo": {...}, "touch": {...}}

``touch`` (a resistive touch panel's raw-to-metres map, ``ballplate-calibrate touch``) is the one
optional section: a rig that senses the ball with a panel has it, a camera rig does not.

A missing section, another schema version or an impossible value raises
:class:`~ballplate.calibration.errors.CalibrationFileError` naming the file and what to re-run;
nothing is
ever filled in silently. Files are written atomically (temporary file + ``os.replace``), so a crash
never leaves half a calibration behind. :func:`default_calibration` is the calibration of the
simulated rig, so the hardware-in-the-loop demo runs without a calibration step.
"""

from __future__ import annotations

import json
import math
import os
import stat
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ballplate import atomic
from ballplate.calibration.camera import CameraCalibration
from ballplate.calibration.color import ColorCalibration
from ballplate.calibration.errors import CalibrationError, CalibrationFileError
from ballplate.calibration.plate import ArucoLayout, PlateCalibration, look_at_pose
from ballplate.calibration.servo import ServoCalibration, ServoMap
from ballplate.calibration.touch import TouchCalibration
from ballplate.validation import require_range

__all__ = ["OPTIONAL_SECTIONS", "SCHEMA", "SCHEMA_VERSION", "SECTIONS", "Calibration",
           "default_calibration", "load_calibration", "read_sections", "rig_calibration",
           "save_calibration", "update_calibration_file",
           "write_bytes_atomic", "write_image_atomic", "write_text_atomic"]

SCHEMA = "ballplate-calibration"
MAX_FILE_CHARS = 1 << 20
"""Largest calibration file read (a real one is a few kilobytes)."""
SCHEMA_VERSION = 1
SECTIONS = ("camera", "plate", "color", "servo")
OPTIONAL_SECTIONS = ("touch",)
"""Sections a complete file may have or not."""
_PARSERS = {"camera": CameraCalibration.from_dict, "plate": PlateCalibration.from_dict,
            "color": ColorCalibration.from_dict, "servo": ServoCalibration.from_dict,
            "touch": TouchCalibration.from_dict}


@dataclass(frozen=True)
class Calibration:
    """A complete calibration: every section a rig needs."""

    camera: CameraCalibration
    """Intrinsics and distortion."""
    plate: PlateCalibration
    """Camera pose relative to the level plate, plate size, ball radius, markers."""
    color: ColorCalibration
    """The ball's HSV range."""
    servo: ServoCalibration
    """Tilt <-> servo angle mapping."""
    touch: TouchCalibration | None = None
    """A touch panel's raw-to-metres map (None: the rig has no panel calibrated)."""

    def __post_init__(self) -> None:
        for name, kind in (("camera", CameraCalibration), ("plate", PlateCalibration),
                           ("color", ColorCalibration), ("servo", ServoCalibration)):
            if not isinstance(getattr(self, name), kind):
                raise CalibrationError(f"Calibration.{name} must be a {kind.__name__}, "
                                       f"got {type(getattr(self, name)).__name__}")
        if self.touch is not None and not isinstance(self.touch, TouchCalibration):
            raise CalibrationError(f"Calibration.touch must be a TouchCalibration or None, "
                                   f"got {type(self.touch).__name__}")

    def servo_map(self) -> ServoMap:
        """The :class:`~ballplate.calibration.servo.ServoMap` of the servo section."""
        return ServoMap(self.servo)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form of the whole file."""
        data = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
                **{name: getattr(self, name).to_dict() for name in SECTIONS}}
        if self.touch is not None:
            data["touch"] = self.touch.to_dict()
        return data

    def with_section(self, **sections: Any) -> Calibration:
        """A copy with some sections replaced."""
        return replace(self, **sections)


def _parse(raw: Any, path: str) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise CalibrationFileError(f"{path}: expected a JSON object, found "
                                   f"{type(raw).__name__}")
    if raw.get("schema") != SCHEMA:
        raise CalibrationFileError(f"{path}: not a ballplate calibration file (schema "
                                   f"{raw.get('schema')!r}, expected {SCHEMA!r})")
    version = raw.get("schema_version")
    if version != SCHEMA_VERSION:
        raise CalibrationFileError(f"{path}: schema_version {version!r}, this ballplate reads "
                                   f"version {SCHEMA_VERSION}: re-run the calibration or use a "
                                   f"matching ballplate version")
    unknown = sorted(set(raw) - {"schema", "schema_version", *SECTIONS, *OPTIONAL_SECTIONS})
    if unknown:
        raise CalibrationFileError(f"{path}: unknown sections {unknown}; known: "
                                   f"{SECTIONS + OPTIONAL_SECTIONS}")
    sections = {}
    for name in SECTIONS + OPTIONAL_SECTIONS:
        if raw.get(name) is None:
            continue
        try:
            sections[name] = _PARSERS[name](raw[name])
        except CalibrationError as exc:
            raise CalibrationFileError(f"{path}: {exc}") from exc
    return sections


def _check_regular(path: Path) -> None:
    """Refuse anything but a regular file before it is opened (a FIFO would block the read
    forever, a device would stream).

    Raises:
        CalibrationFileError: ``path`` is a folder, FIFO, socket or device.
        FileNotFoundError: nothing is there.
    """
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise CalibrationFileError(f"calibration file {path} is {kind}; give the JSON file "
                                   f"ballplate-calibrate wrote")


def _read_json(path: Path) -> Any:
    try:
        _check_regular(path)
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise CalibrationFileError(f"calibration file {path} does not exist: run "
                                   f"`ballplate-calibrate` or `ballplate-calibrate default -o "
                                   f"{path}` for the simulated rig") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationFileError(f"cannot read calibration file {path}: {exc}") from exc

    def _no_constants(name: str) -> float:
        raise CalibrationFileError(f"{path}: {name} is not a valid number in a calibration")

    if len(text) > MAX_FILE_CHARS:
        raise CalibrationFileError(f"{path} holds {len(text)} characters, far more than a "
                                   f"calibration ({MAX_FILE_CHARS} at most): wrong file?")
    try:
        return json.loads(text, parse_constant=_no_constants)
    except json.JSONDecodeError as exc:
        raise CalibrationFileError(f"{path} is not valid JSON ({exc}): the file is damaged; "
                                   f"restore it or re-run the calibration") from exc
    except RecursionError as exc:
        raise CalibrationFileError(f"{path} is nested far too deeply to be a calibration "
                                   f"file: wrong file?") from exc
    except ValueError as exc:  # e.g. an integer literal of more than 4300 digits
        raise CalibrationFileError(f"{path} holds a number no calibration has ({exc})") \
            from exc


def read_sections(path: str | Path) -> dict[str, Any]:
    """The sections present in a calibration file (validated), possibly not all of them."""
    path = Path(path)
    if not path.exists():
        return {}
    return _parse(_read_json(path), str(path))


def load_calibration(path: str | Path) -> Calibration:
    """Load and validate a complete calibration file; CalibrationFileError on any problem."""
    path = Path(path)
    sections = _parse(_read_json(path), str(path))
    missing = [name for name in SECTIONS if name not in sections]
    if missing:
        raise CalibrationFileError(
            f"{path} lacks the section(s) {', '.join(missing)}: run "
            + " and ".join(f"`ballplate-calibrate {m} ... -c {path}`" for m in missing))
    return Calibration(**sections)


def _write_atomic(path: Path, data: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder + ``os.replace``.

    Raises:
        CalibrationFileError: the folder cannot be created, or belongs to another user.
    """
    write_bytes_atomic(path, text.encode("utf-8"))


def write_image_atomic(path: str | Path, image: Any) -> None:
    """Encode ``image`` (a numpy array) in the format its suffix names (``.png``, ``.jpg``, ...)
    and write it atomically.

    Raises:
        CalibrationFileError: a suffix OpenCV cannot write, or the file cannot be written.
    """
    import cv2

    path = Path(path)
    suffix = path.suffix.lower() or "(none)"
    try:
        ok, data = cv2.imencode(path.suffix, image)
    except cv2.error:
        ok = False
    if not ok:
        raise CalibrationFileError(f"{path}: cannot write an image with the suffix {suffix}; "
                                   f"use .png (or .jpg, .bmp, .tif)")
    write_bytes_atomic(path, data.tobytes())


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` with :func:`ballplate.atomic.write_bytes_atomic`, in a folder
    of this user's (never through a symlink at ``path``: the link itself is replaced).

    Raises:
        CalibrationFileError: the folder cannot be created or written, is a file, or belongs
            to another user.
        OSError: the file cannot be written (the old one is left as it was).
    """
    path = Path(path)
    try:
        # Another user's folder: that user could swap the file for a link between our write
        # and a rig's read.
        atomic.prepare_output_dir(path.parent, what="calibration folder")
    except atomic.OutputPathError as exc:
        raise CalibrationFileError(str(exc)) from None
    atomic.write_bytes_atomic(path, data)


def _check_overwritable(path: Path) -> None:
    """Refuse to replace anything at ``path`` but a ballplate calibration file (the user's
    notes, a policy, a FIFO given as ``-o`` by mistake stay as they are).

    Raises:
        CalibrationFileError: something else is there, named; nothing is written.
    """
    if not os.path.lexists(path):
        return
    try:
        raw = _read_json(path)
    except CalibrationFileError as exc:
        raise CalibrationFileError(f"{path} exists and is not a ballplate calibration file "
                                   f"({exc}); it is not overwritten: remove it yourself or "
                                   f"choose another path") from None
    if not (isinstance(raw, dict) and raw.get("schema") == SCHEMA):
        raise CalibrationFileError(f"{path} exists and is not a ballplate calibration file "
                                   f"(no \"schema\": \"{SCHEMA}\"); it is not overwritten: "
                                   f"remove it yourself or choose another path")


def save_calibration(calibration: Calibration, path: str | Path) -> None:
    """Write a complete calibration atomically; an existing calibration file at ``path`` is
    replaced, anything else there is refused.

    Raises:
        CalibrationFileError: ``path`` holds something that is not a calibration file, or its
            folder cannot be written.
    """
    path = Path(path)
    _check_overwritable(path)
    _write_atomic(path, calibration.to_dict())


def update_calibration_file(path: str | Path, **sections: Any) -> dict[str, Any]:
    """Replace some sections of a (possibly partial or new) calibration file, atomically.

    Keyword names are section names, values the section objects. Returns all sections now held.
    """
    unknown = sorted(set(sections) - set(SECTIONS + OPTIONAL_SECTIONS))
    if unknown:
        raise CalibrationError(f"unknown calibration sections {unknown}; known: "
                               f"{SECTIONS + OPTIONAL_SECTIONS}")
    path = Path(path)
    merged = read_sections(path)
    merged.update(sections)
    data: dict[str, Any] = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION}
    data.update({name: merged[name].to_dict() for name in SECTIONS + OPTIONAL_SECTIONS
                 if name in merged})
    _write_atomic(path, data)
    return merged


# The simulated rig: a 640x480 camera 0.55 m above a 0.30 m plate, a little behind it (towards
# -y) and looking at the plate centre, with mild barrel distortion; an orange 40 mm ping-pong ball.
SIM_IMAGE_SIZE = (640, 480)
SIM_CAMERA_POSITION_M = (0.0, -0.06, 0.55)
SIM_FOCAL_PX = 600.0
SIM_DIST_COEFFS = (-0.06, 0.012, 0.0, 0.0, 0.0)
SIM_PLATE_HALF_SIZE_M = 0.15
SIM_BALL_RADIUS_M = 0.02
SIM_BALL_BGR = (20, 120, 250)
SIM_HSV_LOWER = (3, 110, 60)
SIM_HSV_UPPER = (24, 255, 255)


def default_calibration(plate_half_size_m: float = SIM_PLATE_HALF_SIZE_M,
                        ball_radius_m: float = SIM_BALL_RADIUS_M, rig: Any = None) -> Calibration:
    """The calibration of the simulated rig (what :class:`ballplate.deploy.camera.SyntheticCamera`
    renders).

    Camera 0.55 m above the plate centre, 640x480, f = 600 px, mild barrel distortion; plate
    with ArUco markers (DICT_4X4_50, ids 0-3) in its corners; an orange ping-pong ball; a
    direct-drive gimbal (servo angle = tilt in degrees).

    ``rig`` (a :class:`ballplate.rigs.Rig`): the simulated calibration of that rig instead
    (:func:`rig_calibration`); the ``rig`` rig's is exactly the one above.
    """
    if rig is not None:
        return rig_calibration(rig)
    w, h = SIM_IMAGE_SIZE
    K = np.array([[SIM_FOCAL_PX, 0.0, w / 2], [0.0, SIM_FOCAL_PX, h / 2], [0.0, 0.0, 1.0]])
    camera = CameraCalibration(K, np.array(SIM_DIST_COEFFS), SIM_IMAGE_SIZE, 0.0)
    pose = look_at_pose(SIM_CAMERA_POSITION_M)
    require_range("", "plate_half_size_m", plate_half_size_m, lo=0, lo_open=True,
                  error=CalibrationError)
    plate = PlateCalibration(pose.rvec, pose.translation_m, plate_half_size_m, ball_radius_m,
                             0.0, "synthetic",
                             ArucoLayout.corners_of_plate(plate_half_size_m), False, 0.0,
                             {"rig": "simulated"})
    color = ColorCalibration(SIM_HSV_LOWER, SIM_HSV_UPPER)
    return Calibration(camera, plate, color, ServoCalibration())


def rig_calibration(rig: Any) -> Calibration:
    """The simulated calibration of a rig file (:class:`ballplate.rigs.Rig`): what the synthetic
    camera renders and the tracker reads for it.

    The ``rig`` rig (same content hash) gets :func:`default_calibration`'s exactly. Any other: its
    plate (a round plate is drawn round: ``plate.extra["shape"]``), ball, markers (none unless
    the rig lists them), and its camera: ``sensor.resolution_px``, at ``sensor.position_m``
    (default: on the axis, above or below as ``sensor.mount`` says, far enough to see the whole
    plate), looking at the plate centre with world +y up in the image. A camera below looks up
    through the plate: seen from below, world x runs to the *left* of the image (a mirror of
    the view from above), which the camera's pose says and the tracker inverts. No lens
    distortion; ``sensor.focal_px`` or a focal length that fits the plate into 90 % of the
    image's shorter side.

    Raises:
        CalibrationError: the rig's camera cannot see the plate (position on the plate plane).
    """
    from ballplate.rigs import load_rig

    if rig.content_hash() == load_rig("rig").content_hash():
        return default_calibration()
    sensor, plate_rig = rig.sensor, rig.plate
    size = plate_rig.size_m
    w, h = (int(v) for v in sensor.resolution_px)
    below = getattr(sensor, "mount", "above") == "below"
    position = getattr(sensor, "position_m", None)
    if position is None:
        position = (0.0, 0.0, -2.0 * size if below else 3.0 * size)
    position = tuple(float(v) for v in position)
    if abs(position[2]) < 1e-3:
        raise CalibrationError(f"rig {rig.name!r}: sensor.position_m = {position} lies on the "
                               f"plate's plane; the camera must be above or below it")
    focal = getattr(sensor, "focal_px", None)
    if focal is None:
        # the plate's rim (a square's corner) within 90 % of the half of the shorter side
        reach = size * (math.sqrt(2) if plate_rig.shape == "square" else 1.0)
        distance = math.hypot(abs(position[2]), math.hypot(position[0], position[1]))
        focal = 0.9 * (min(w, h) / 2) * abs(position[2]) / (reach + math.hypot(
            position[0], position[1])) * (distance / abs(position[2]))
    K = np.array([[focal, 0.0, w / 2], [0.0, focal, h / 2], [0.0, 0.0, 1.0]])
    camera = CameraCalibration(K, np.zeros(5), (w, h), 0.0)
    pose = look_at_pose(position)
    markers = getattr(plate_rig, "markers", None) or ()
    layout = None
    if markers:
        from ballplate.calibration.plate import ArucoMarker

        layout = ArucoLayout(markers=tuple(
            ArucoMarker(int(m.id), tuple(m.center_m), float(m.size_m)) for m in markers))
    plate = PlateCalibration(pose.rvec, pose.translation_m, size, rig.ball.radius_m, 0.0,
                             "synthetic", layout, False, 0.0,
                             {"rig": rig.name, "shape": plate_rig.shape,
                              "camera_mount": "below" if below else "above"})
    color = ColorCalibration(SIM_HSV_LOWER, SIM_HSV_UPPER)
    return Calibration(camera, plate, color, ServoCalibration())
