"""Rigs: one TOML file describes a plate once (shape, ball, mechanism, servos, control, sensor).

Ground floor: imports only the standard library and numpy (matplotlib for the figure, on
demand), so every room (the simulator, training, deploy on a small board, calibration, the
firmware tools) can use it. The API other rooms call::

    from ballplate.rigs import load_rig, check_rig

    rig = load_rig("moab")                      # a built-in name or a path to a TOML file
    rig.plate.shape, rig.plate.size_m, rig.control.tilt_limit_rad, rig.sensor.rate_hz, ...
    rig.content_hash()                          # 16 hex digits of what the rig physically is
    rig.to_dict()                               # plain data; rig_from_dict() reads it back
    kin = rig_kinematics(rig)                   # exact IK and Newton FK of its mechanism
    kin.servo_angles(theta_x, theta_y[, height_m])  # -> servo commands (degrees)
    kin.plate_pose(servo_deg)                   # -> PlatePose (tilt, height, shift, yaw)
    device_servo_angles(rig, theta_x, theta_y)  # what the device itself sends (moab: moabian)
    report = check_rig(rig)                     # reach, arm collisions, markers: RigError if bad

:mod:`ballplate.rigs.schema` holds the file format, :mod:`ballplate.rigs.kinematics` the
mechanisms' geometry, :mod:`ballplate.rigs.check` the whole-rig checks,
:mod:`ballplate.rigs.figure` the picture and :mod:`ballplate.rigs.cli` ``ballplate-rig``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ballplate.rigs.check import RigReport, check_rig
from ballplate.rigs.kinematics import (
    Kinematics,
    OutOfReachError,
    PlatePose,
    kinematics,
    moabian_servo_angles,
    moabian_to_tilt,
    tilt_rotation,
    tilt_to_moabian,
)
from ballplate.rigs.schema import (
    SCHEMA_VERSION,
    Ball,
    CameraSensor,
    Contact,
    Control,
    DirectMechanism,
    LinkageArm,
    LinkageMechanism,
    Marker,
    Mechanism,
    Plate,
    Rig,
    RigError,
    Servos,
    ThreeServoMechanism,
    TouchSensor,
    load_rig_file,
    parse_rig,
    rig_from_dict,
)

__all__ = ["BUILTIN_RIGS", "SCHEMA_VERSION", "Ball", "CameraSensor", "Contact", "Control",
           "DirectMechanism", "Kinematics", "LinkageArm", "LinkageMechanism", "Marker",
           "Mechanism", "OutOfReachError", "Plate", "PlatePose", "Rig", "RigError", "RigReport",
           "Servos", "ThreeServoMechanism", "TouchSensor", "builtin_rig_path", "check_rig",
           "device_servo_angles", "kinematics", "load_rig", "load_rig_file",
           "moabian_servo_angles", "moabian_to_tilt", "parse_rig", "rig_from_dict",
           "rig_kinematics", "tilt_rotation", "tilt_to_moabian"]

BUILTIN_RIGS = ("rig", "rig-linkage", "seed", "moab", "rig-touch")
"""The rigs that ship with the package, each a TOML file beside this module."""


def builtin_rig_path(name: str) -> Path:
    """The file of a built-in rig.

    Raises:
        RigError: no built-in rig has that name.
    """
    if name not in BUILTIN_RIGS:
        raise RigError(f"no built-in rig named {name!r}; built-ins: {', '.join(BUILTIN_RIGS)}")
    return Path(str(resources.files(__package__).joinpath(f"{name}.toml")))


def load_rig(name_or_path: str | Path) -> Rig:
    """A built-in rig by name, or a rig file by path (``.toml``, or any path that exists).

    Raises:
        RigError: an unknown name and no such file, or a file that is not a valid rig (one
            line naming the file, the key, the value and what is allowed).
    """
    text = str(name_or_path)
    if isinstance(name_or_path, str) and text in BUILTIN_RIGS:
        return load_rig_file(builtin_rig_path(text))
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists() or "/" in text or "\\" in text:
        return load_rig_file(path)
    raise RigError(f"{text!r} is neither a built-in rig ({', '.join(BUILTIN_RIGS)}) nor a rig "
                   f"file")


def rig_kinematics(rig: Rig) -> Kinematics:
    """The :class:`Kinematics` of the rig's mechanism and servos."""
    return kinematics(rig.mechanism, rig.servos)


def device_servo_angles(rig: Rig, theta_x: float, theta_y: float) -> np.ndarray:
    """The servo commands (degrees) the rig's device sends for a tilt ``(θx, θy)`` rad: the
    exact inverse kinematics, or for ``device_mapping = "moabian"`` Moab's own mapping; a
    device with ``servo_clip`` clips them to ``servos.range_deg``. (Rounding to
    ``servos.resolution_deg`` is the servo's own doing and left to whoever models it.)

    Raises:
        OutOfReachError: the tilt is out of the exact mechanism's reach, or needs a command
            beyond ``servos.range_deg`` on a device that does not clip (moabian's mapping
            never raises: it caps and clips).
    """
    mech = rig.mechanism
    clip = isinstance(mech, ThreeServoMechanism) and mech.servo_clip
    if isinstance(mech, ThreeServoMechanism) and mech.device_mapping == "moabian":
        pitch, roll = tilt_to_moabian(theta_x, theta_y)
        servo = moabian_servo_angles(mech, rig.servos, pitch, roll)
    else:
        kin = rig_kinematics(rig)
        servo = kin.servo_angles(theta_x, theta_y, check_range=not clip)
    if clip:
        servo = np.clip(servo, *rig.servos.range_deg)
    return servo
