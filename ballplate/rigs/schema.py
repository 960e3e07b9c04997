"""The rig file: a TOML description of one plate, loaded into frozen dataclasses.

Schema version 1 (``schema = 1`` at the top of the file)::

    schema = 1
    name = "myplate"                       # optional: defaults to the file's stem
    description = "..."                    # optional, free text

    [plate]      shape, size_m, thickness_m, mass_kg, ball_lost_beyond_m, [[plate.markers]]
    [ball]       radius_m, mass_kg, hollow
    [contact]    lateral_friction, rolling_friction_m, spinning_friction_m, restitution
    [mechanism]  kind = "two-servo-direct" | "two-servo-linkage" | "three-servo", and its geometry
    [servos]     speed_rad_per_s, deadband_deg, resolution_deg, range_deg
    [control]    rate_hz, tilt_limit_rad
    [sensor]     kind = "camera": rate_hz, latency_s, resolution_px, mount, position_m, focal_px
                 kind = "touch": rate_hz, size_m, center_m, gain, offset, edge_nonlinearity,
                 noise_counts, settle_s, xy_offset_s, min_force_n, adc_bits, latency_s
    [randomization]   optional (min, max) ranges for the simulator's domain randomisation

Units are SI and in the key's name (``_m``, ``_kg``, ``_s``, ``_hz``, ``_rad``); servo angles are
degrees (``_deg``), as the protocol's SETPOINT carries them. Any key ending in ``_rad`` (or
``_rad_per_s``) may be written in degrees instead, with ``_deg`` (``_deg_per_s``) in its place:
``tilt_limit_deg = 22``. Every field below documents its meaning, unit and default; a key that is
not in the schema, a value of the wrong type or out of range is a :class:`RigError` of one line
that names the key, the value and what is allowed.

Everything here is plain Python and numpy-free, so the rig path on a small board (deploy on a
Raspberry Pi) reads rigs with the standard library only (``tomllib``; ``tomli`` before 3.11).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["MECHANISM_KINDS", "RANDOMIZATION_KEYS", "SCHEMA_VERSION", "SENSOR_KINDS", "Ball",
           "CameraSensor", "Contact", "Control", "DirectMechanism", "LinkageArm",
           "LinkageMechanism", "Marker", "Mechanism", "Plate", "Rig", "RigError", "Servos",
           "ThreeServoMechanism", "TouchSensor", "load_rig_file", "parse_rig", "rig_from_dict"]

SCHEMA_VERSION = 1
"""The rig file schema this code reads and writes."""

STANDARD_GRAVITY_MPS2 = 9.80665
"""g, for the ball's weight on a touch panel."""

MAX_FILE_BYTES = 1 << 20
"""Largest rig file read (a real one is about a kilobyte)."""


class RigError(ValueError):
    """A rig file or rig value that is not valid (a user's mistake: commands exit 2)."""


# ------------------------------------------------------------------------- checking helpers
def _show(value: Any) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool, unit: str) -> str:
    text = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    return f"{text} {unit}".rstrip()


def _number(where: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
            hi_open: bool = False, unit: str = "") -> float:
    """``value`` as a float, or a RigError naming ``where``, the value and the range."""
    allowed = _interval(lo, hi, lo_open, hi_open, unit)
    if not _is_number(value):
        kind = "a string" if isinstance(value, str) else type(value).__name__
        raise RigError(f"{where} = {_show(value)} is {kind}, not a number: must be a number in "
                       f"{allowed}")
    value = float(value)
    if not (math.isfinite(value) and (value > lo if lo_open else value >= lo)
            and (value < hi if hi_open else value <= hi)):
        raise RigError(f"{where} = {_show(value)} is out of range: must be in {allowed}")
    return value


def _numbers(where: str, value: Any, count: int, lo: float, hi: float, *,
             lo_open: bool = False, hi_open: bool = False, unit: str = "") -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != count:
        raise RigError(f"{where} = {_show(value)} must be a list of {count} numbers in "
                       f"{_interval(lo, hi, lo_open, hi_open, unit)}")
    return tuple(_number(f"{where}[{i}]", v, lo, hi, lo_open=lo_open, hi_open=hi_open,
                         unit=unit) for i, v in enumerate(value))


def _choice(where: str, value: Any, options: tuple[str, ...]) -> str:
    if value not in options or not isinstance(value, str):
        raise RigError(f"{where} = {_show(value)} is not one of "
                       f"{', '.join(repr(o) for o in options)}")
    return value


def _boolean(where: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise RigError(f"{where} = {_show(value)} must be true or false")
    return value


def _signs(where: str, value: Any, count: int) -> tuple[int, ...]:
    if (not isinstance(value, (list, tuple)) or len(value) != count
            or any(isinstance(v, bool) or v not in (-1, 1) for v in value)):
        raise RigError(f"{where} = {_show(value)} must be a list of {count} signs, each 1 or -1")
    return tuple(int(v) for v in value)


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


# ------------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class Marker:
    """One fiducial marker (ArUco) printed on the plate's top surface."""

    id: int
    """Marker id in its dictionary (0-999)."""
    center_m: tuple[float, float]
    """Centre in the plate frame (metres from the plate centre)."""
    size_m: float
    """Side of the square marker, black border included (metres)."""

    def __post_init__(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, int) or not 0 <= self.id < 1000:
            raise RigError(f"plate.markers.id = {_show(self.id)} must be an integer in 0..999")
        _set(self, "center_m", _numbers("plate.markers.center_m", self.center_m, 2, -5, 5,
                                        unit="m"))
        _set(self, "size_m", _number("plate.markers.size_m", self.size_m, 0, 1, lo_open=True,
                                     unit="m"))

    def corners_m(self) -> tuple[tuple[float, float], ...]:
        """The marker's four corners in the plate frame (metres)."""
        x, y = self.center_m
        s = self.size_m / 2
        return ((x - s, y - s), (x + s, y - s), (x + s, y + s), (x - s, y + s))


PLATE_SHAPES = ("square", "round")


@dataclass(frozen=True)
class Plate:
    """The plate: its outline, mass and where a ball counts as lost."""

    section: ClassVar[str] = "plate"
    shape: str
    """Outline: "square" or "round"."""
    size_m: float
    """Half the side of a square plate, the radius of a round one (metres)."""
    thickness_m: float = 0.005
    """Plate thickness (metres)."""
    mass_kg: float = 0.3
    """Plate mass (kg)."""
    ball_lost_beyond_m: float | None = None
    """The ball is lost once its centre is further out than this: a square of this half side on
    a square plate, a circle of this radius on a round one (metres; default: ``size_m``)."""
    markers: tuple[Marker, ...] = ()
    """Fiducial markers on the top surface (optional; ``[[plate.markers]]`` tables)."""

    def __post_init__(self) -> None:
        _choice("plate.shape", self.shape, PLATE_SHAPES)
        _set(self, "size_m", _number("plate.size_m", self.size_m, 0, 5, lo_open=True, unit="m"))
        _set(self, "thickness_m", _number("plate.thickness_m", self.thickness_m, 0, 0.2,
                                          lo_open=True, unit="m"))
        _set(self, "mass_kg", _number("plate.mass_kg", self.mass_kg, 0, 100, lo_open=True,
                                      unit="kg"))
        lost = self.size_m if self.ball_lost_beyond_m is None else self.ball_lost_beyond_m
        _set(self, "ball_lost_beyond_m", _number("plate.ball_lost_beyond_m", lost, 0,
                                                 2 * self.size_m, lo_open=True, unit="m"))
        _set(self, "markers", tuple(self.markers))
        ids = [m.id for m in self.markers]
        if len(set(ids)) != len(ids):
            raise RigError(f"plate.markers repeat an id: {ids}")

    def contains(self, x_m: float, y_m: float) -> bool:
        """True when the plate-frame point lies on the plate's top surface."""
        if self.shape == "round":
            return math.hypot(x_m, y_m) <= self.size_m
        return max(abs(x_m), abs(y_m)) <= self.size_m

    def ball_lost(self, x_m: float, y_m: float) -> bool:
        """True when a ball centred at the plate-frame point counts as lost."""
        r = self.ball_lost_beyond_m
        assert r is not None
        if self.shape == "round":
            return math.hypot(x_m, y_m) > r
        return max(abs(x_m), abs(y_m)) > r


@dataclass(frozen=True)
class Ball:
    """The ball."""

    section: ClassVar[str] = "ball"
    radius_m: float
    """Ball radius (metres; 0.02 for a 40 mm ping-pong ball)."""
    mass_kg: float
    """Ball mass (kg; 0.0027 for a ping-pong ball)."""
    hollow: bool = True
    """True for a thin shell (ping-pong, I = 2/3 m r²), false for a solid sphere (2/5 m r²)."""

    def __post_init__(self) -> None:
        _set(self, "radius_m", _number("ball.radius_m", self.radius_m, 0, 0.5, lo_open=True,
                                       unit="m"))
        _set(self, "mass_kg", _number("ball.mass_kg", self.mass_kg, 0, 10, lo_open=True,
                                      unit="kg"))
        _boolean("ball.hollow", self.hollow)


@dataclass(frozen=True)
class Contact:
    """Ball-on-plate contact (the simulator's values; defaults: ping-pong ball on acrylic)."""

    section: ClassVar[str] = "contact"
    lateral_friction: float = 0.5
    """Coulomb friction coefficient between ball and plate."""
    rolling_friction_m: float = 5e-5
    """Rolling friction (metres: torque = this × normal force; c_rr × ball radius)."""
    spinning_friction_m: float = 1e-4
    """Spinning friction about the contact normal (metres)."""
    restitution: float = 0.8
    """Coefficient of restitution (0: no bounce, 1: elastic)."""

    def __post_init__(self) -> None:
        _set(self, "lateral_friction", _number("contact.lateral_friction",
                                               self.lateral_friction, 0, 10))
        _set(self, "rolling_friction_m", _number("contact.rolling_friction_m",
                                                 self.rolling_friction_m, 0, 0.01, unit="m"))
        _set(self, "spinning_friction_m", _number("contact.spinning_friction_m",
                                                  self.spinning_friction_m, 0, 0.01, unit="m"))
        _set(self, "restitution", _number("contact.restitution", self.restitution, 0, 1))


@dataclass(frozen=True)
class DirectMechanism:
    """Two servos whose shafts are the tilt axes of a gimbal (servo 1 turns θx, servo 2 θy).

    ``servo_i = offset_deg[i] + direction[i] · degrees(θ_i)``.
    """

    kind: ClassVar[str] = "two-servo-direct"
    servo_count: ClassVar[int] = 2
    pivot_height_m: float = 0.0
    """Height of the tilt axes' crossing above the plate's top surface (metres)."""
    direction: tuple[int, int] = (1, 1)
    """+1 or -1 per servo: which way it is mounted."""
    offset_deg: tuple[float, float] = (0.0, 0.0)
    """Servo command that levels the plate, per servo (degrees)."""

    def __post_init__(self) -> None:
        _set(self, "pivot_height_m", _number("mechanism.pivot_height_m", self.pivot_height_m,
                                             -1, 1, unit="m"))
        _set(self, "direction", _signs("mechanism.direction", self.direction, 2))
        _set(self, "offset_deg", _numbers("mechanism.offset_deg", self.offset_deg, 2, -360, 360,
                                          unit="deg"))


@dataclass(frozen=True)
class LinkageArm:
    """One servo horn and its push rod (two-servo linkage). At the level plate the horn is
    horizontal and the rod vertical below its attachment point."""

    attachment_m: tuple[float, float, float]
    """The rod's upper end in the plate frame (metres; origin at the top-surface centre)."""
    horn_length_m: float
    """Servo shaft to the rod's lower ball joint (metres)."""
    rod_length_m: float
    """Push rod between its two ball joints (metres)."""
    horn_azimuth_rad: float
    """Direction the horn points at the level plate, in the horizontal plane (rad from +x)."""

    def __post_init__(self) -> None:
        w = "mechanism.arms"
        _set(self, "attachment_m", _numbers(f"{w}.attachment_m", self.attachment_m, 3, -5, 5,
                                            unit="m"))
        _set(self, "horn_length_m", _number(f"{w}.horn_length_m", self.horn_length_m, 0, 2,
                                            lo_open=True, hi_open=True, unit="m"))
        _set(self, "rod_length_m", _number(f"{w}.rod_length_m", self.rod_length_m, 0, 2,
                                           lo_open=True, hi_open=True, unit="m"))
        _set(self, "horn_azimuth_rad", _number(f"{w}.horn_azimuth_rad", self.horn_azimuth_rad,
                                               -2 * math.pi, 2 * math.pi, unit="rad"))


@dataclass(frozen=True)
class LinkageMechanism:
    """Two servos, each pushing the plate through a horn and a rod; the plate turns on a gimbal.

    The horn angle ``φ`` (from horizontal, up positive) for a tilt is exact: with ``D`` the
    vector from the horn axis to the rod's plate end, ``|D - h(cos φ e + sin φ z)| = L`` reads
    ``A cos φ + B sin φ = C``, ``φ = atan2(B, A) - acos(C / hypot(A, B))``, as
    :mod:`ballplate.calibration.servo` solves it. ``servo_i = offset_deg[i] + direction[i] · φ_i``
    (degrees).
    """

    kind: ClassVar[str] = "two-servo-linkage"
    servo_count: ClassVar[int] = 2
    arms: tuple[LinkageArm, LinkageArm]
    """Servo 1's and servo 2's horn and rod (``[[mechanism.arms]]`` tables)."""
    pivot_height_m: float = 0.0
    """Height of the gimbal's axes' crossing above the plate's top surface (metres)."""
    direction: tuple[int, int] = (1, 1)
    """+1 or -1 per servo: which way it is mounted."""
    offset_deg: tuple[float, float] = (0.0, 0.0)
    """Servo command that levels the plate (horn horizontal), per servo (degrees)."""

    def __post_init__(self) -> None:
        if len(self.arms) != 2 or not all(isinstance(a, LinkageArm) for a in self.arms):
            raise RigError(f"mechanism.arms must hold 2 arms (one [[mechanism.arms]] table per "
                           f"servo), found {len(self.arms)}")
        _set(self, "arms", tuple(self.arms))
        _set(self, "pivot_height_m", _number("mechanism.pivot_height_m", self.pivot_height_m,
                                             -1, 1, unit="m"))
        _set(self, "direction", _signs("mechanism.direction", self.direction, 2))
        _set(self, "offset_deg", _numbers("mechanism.offset_deg", self.offset_deg, 2, -360, 360,
                                          unit="deg"))


ELBOWS = ("in", "out")
DEVICE_MAPPINGS = ("exact", "moabian")


@dataclass(frozen=True)
class ThreeServoMechanism:
    """Three servos at 120°, each lifting the plate through a horn and a rod (3-RRS).

    Arm ``i`` works in the vertical plane through the plate's axis at azimuth
    ``first_arm_azimuth_rad + i·120°``: the servo axis lies ``base_radius_m`` out, horizontal and
    square to that plane; the horn (``arm_length_m``) turns in the plane, the rod
    (``rod_length_m``) hinges on the horn's end and holds the plate, with a ball joint,
    ``attachment_radius_m`` out from the plate centre. The arms alone hold the plate: its tilt
    and height are commanded, its small sideways shift and turn about the vertical follow from
    the rods staying in their planes (:mod:`ballplate.rigs.kinematics`).

    The horn angle ``φ`` is measured in the arm's plane from the horizontal pointing away from
    the plate's axis, towards the vertical (90°: horn straight up; above 90°: pointing inwards).
    ``servo_i = offset_deg[i] + direction[i] · φ_i`` (degrees).
    """

    kind: ClassVar[str] = "three-servo"
    servo_count: ClassVar[int] = 3
    arm_length_m: float
    """Servo horn: servo axis to the rod's lower joint (metres)."""
    rod_length_m: float
    """Rod: lower joint to the ball joint under the plate (metres)."""
    base_radius_m: float
    """Horizontal distance of each servo axis from the plate's vertical axis (metres)."""
    attachment_radius_m: float
    """Distance of each rod's ball joint from the plate centre, in the plate (metres)."""
    nominal_height_m: float
    """Height of the ball joints' plane above the servo axes' plane at the level plate (metres);
    the pose height that a tilt without a height keeps."""
    first_arm_azimuth_rad: float = math.pi / 2
    """Azimuth of servo 1's arm from the plate's +x axis (rad; servo 2 is 120° further
    anticlockwise seen from above, servo 3 240°)."""
    elbow: str = "in"
    """Where the horn-rod joint lies at the level plate: "in" (nearer the plate's axis than the
    line from the servo axis to the ball joint) or "out"."""
    surface_above_joints_m: float = 0.0
    """Height of the plate's top surface above the ball joints' plane (metres)."""
    direction: tuple[int, int, int] = (1, 1, 1)
    """+1 or -1 per servo: which way it is mounted."""
    offset_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Servo command at horn angle 0, per servo (degrees)."""
    arm_width_m: float = 0.01
    """Width of a horn or rod: two arms nearer than this collide (metres)."""
    servo_clip: bool = False
    """True when the device clips servo commands to ``servos.range_deg`` instead of refusing
    them (the Moab does): a tilt limit beyond the mechanism's reach is then allowed, and the
    reach is reported."""
    device_mapping: str = "exact"
    """How the device turns a tilt into servo angles: "exact" (the inverse kinematics here) or
    "moabian" (Project Moab's ``plate_angles_to_servo_positions``, an approximation; pitch and
    roll in its own conventions)."""

    def __post_init__(self) -> None:
        w = "mechanism"
        for name, hi in (("arm_length_m", 1), ("rod_length_m", 2), ("base_radius_m", 2),
                         ("attachment_radius_m", 2), ("nominal_height_m", 2)):
            _set(self, name, _number(f"{w}.{name}", getattr(self, name), 0, hi, lo_open=True,
                                     unit="m"))
        _set(self, "first_arm_azimuth_rad", _number(f"{w}.first_arm_azimuth_rad",
                                                    self.first_arm_azimuth_rad, -2 * math.pi,
                                                    2 * math.pi, unit="rad"))
        _choice(f"{w}.elbow", self.elbow, ELBOWS)
        _set(self, "surface_above_joints_m", _number(f"{w}.surface_above_joints_m",
                                                     self.surface_above_joints_m, -0.2, 0.2,
                                                     unit="m"))
        _set(self, "direction", _signs(f"{w}.direction", self.direction, 3))
        _set(self, "offset_deg", _numbers(f"{w}.offset_deg", self.offset_deg, 3, -360, 360,
                                          unit="deg"))
        _set(self, "arm_width_m", _number(f"{w}.arm_width_m", self.arm_width_m, 0, 0.2,
                                          unit="m"))
        _boolean(f"{w}.servo_clip", self.servo_clip)
        _choice(f"{w}.device_mapping", self.device_mapping, DEVICE_MAPPINGS)

    def arm_azimuths_rad(self) -> tuple[float, float, float]:
        """Azimuth of each arm's plane (rad from +x)."""
        a = self.first_arm_azimuth_rad
        return (a, a + 2 * math.pi / 3, a + 4 * math.pi / 3)


Mechanism = DirectMechanism | LinkageMechanism | ThreeServoMechanism
"""Any of the mechanisms."""

MECHANISM_KINDS: dict[str, type] = {m.kind: m for m in (DirectMechanism, LinkageMechanism,
                                                         ThreeServoMechanism)}
"""The mechanism classes by their ``kind``."""


@dataclass(frozen=True)
class Servos:
    """The servos (all alike): how fast and how finely they move, and their command range."""

    section: ClassVar[str] = "servos"
    speed_rad_per_s: float
    """Largest horn speed (rad/s at the servo shaft; for a direct gimbal, at the plate)."""
    range_deg: tuple[float, float]
    """Smallest and largest servo command (degrees, in the mechanism's servo convention)."""
    deadband_deg: float = 0.0
    """A servo holds still until its command differs from its position by this much (degrees;
    hobby servos: 4-10 µs of pulse width)."""
    resolution_deg: float = 0.0
    """Commands are rounded to multiples of this (degrees; 1 for whole degrees, 0: continuous)."""

    def __post_init__(self) -> None:
        _set(self, "speed_rad_per_s", _number("servos.speed_rad_per_s", self.speed_rad_per_s,
                                              0, 1000, lo_open=True, unit="rad/s"))
        lo, hi = _numbers("servos.range_deg", self.range_deg, 2, -360, 360, unit="deg")
        if lo >= hi:
            raise RigError(f"servos.range_deg = {_show([lo, hi])} must be [min, max] with "
                           f"min < max")
        _set(self, "range_deg", (lo, hi))
        _set(self, "deadband_deg", _number("servos.deadband_deg", self.deadband_deg, 0, 10,
                                           unit="deg"))
        _set(self, "resolution_deg", _number("servos.resolution_deg", self.resolution_deg, 0,
                                             10, unit="deg"))


@dataclass(frozen=True)
class Control:
    """The control loop."""

    section: ClassVar[str] = "control"
    rate_hz: float
    """Control steps per second."""
    tilt_limit_rad: float
    """Largest tilt commanded about each axis, both at once (rad)."""

    def __post_init__(self) -> None:
        _set(self, "rate_hz", _number("control.rate_hz", self.rate_hz, 0, 1000, lo_open=True,
                                      unit="Hz"))
        _set(self, "tilt_limit_rad", _number("control.tilt_limit_rad", self.tilt_limit_rad, 0,
                                             math.pi / 3, lo_open=True, hi_open=True,
                                             unit="rad"))


CAMERA_MOUNTS = ("above", "below")


@dataclass(frozen=True)
class CameraSensor:
    """A camera that sees the ball (``[sensor]`` with ``kind = "camera"``)."""

    kind: ClassVar[str] = "camera"
    rate_hz: float
    """Frames per second."""
    latency_s: float
    """Time from exposure to the measurement reaching the controller (seconds)."""
    resolution_px: tuple[int, int]
    """Image width and height (pixels)."""
    mount: str = "above"
    """"above" the plate looking down, or "below" it looking up through it."""
    position_m: tuple[float, float, float] | None = None
    """Lens centre in the world frame (metres; origin at the level plate's top-surface centre);
    optional."""
    focal_px: float | None = None
    """Focal length (pixels); optional."""

    def __post_init__(self) -> None:
        _set(self, "rate_hz", _number("sensor.rate_hz", self.rate_hz, 0, 1000, lo_open=True,
                                      unit="Hz"))
        _set(self, "latency_s", _number("sensor.latency_s", self.latency_s, 0, 1, hi_open=True,
                                        unit="s"))
        res = self.resolution_px
        if (not isinstance(res, (list, tuple)) or len(res) != 2 or any(
                isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 20000
                for v in res)):
            raise RigError(f"sensor.resolution_px = {_show(res)} must be [width, height], "
                           f"integers in [1, 20000]")
        _set(self, "resolution_px", (int(res[0]), int(res[1])))
        _choice("sensor.mount", self.mount, CAMERA_MOUNTS)
        if self.position_m is not None:
            pos = _numbers("sensor.position_m", self.position_m, 3, -10, 10, unit="m")
            if (pos[2] > 0) != (self.mount == "above"):
                raise RigError(f"sensor.position_m = {_show(pos)} puts the camera "
                               f"{'above' if pos[2] > 0 else 'below'} the plate but "
                               f"sensor.mount = {self.mount!r}: the height (z) must be "
                               f"{'> 0' if self.mount == 'above' else '< 0'}")
            _set(self, "position_m", pos)
        if self.focal_px is not None:
            _set(self, "focal_px", _number("sensor.focal_px", self.focal_px, 0, 1e5,
                                           lo_open=True, unit="px"))


@dataclass(frozen=True)
class TouchSensor:
    """A 4-wire resistive touch panel under the ball (``[sensor]`` with ``kind = "touch"``).

    One reading drives the X layer, waits ``settle_s``, samples X; drives the Y layer, waits
    ``settle_s``, samples Y (``xy_offset_s`` after X); then measures the pressure (Z1/Z2) to tell
    a touch from none. A panel of one unit reads, along each axis with ``s`` the position as a
    fraction of the active side (0 at the -x/-y edge, 1 at the +x/+y edge),
    ``raw = full_scale · (offset + gain · s)`` plus edge non-linearity and noise
    (:mod:`ballplate.simulated.touch` models it; ``ballplate-calibrate touch`` measures it).
    """

    kind: ClassVar[str] = "touch"
    rate_hz: float = 200.0
    """Readings per second (the firmware's TOUCH_RATE_HZ; 4-wire panels: 100-200)."""
    size_m: tuple[float, float] = (0.30, 0.30)
    """Active area, width along x and height along y (metres)."""
    center_m: tuple[float, float] = (0.0, 0.0)
    """Centre of the active area in the plate frame (metres): how far the panel sits off."""
    gain: tuple[float, float] = (0.86, 0.84)
    """Share of the ADC's full scale the active side spans, per axis (the bus bars and the
    wiring eat the rest)."""
    offset: tuple[float, float] = (0.07, 0.08)
    """Reading at the -x (-y) edge as a share of the full scale, per axis."""
    edge_nonlinearity: float = 0.01
    """Largest deviation from the straight line, reached at the edges, as a share of the side
    (a 4-wire panel: 1-2 %)."""
    noise_counts: float = 2.0
    """Standard deviation of one raw sample (ADC counts)."""
    settle_s: float = 0.0003
    """Settling time after a layer is driven, before it is sampled (seconds)."""
    xy_offset_s: float = 0.0008
    """Time from the X sample to the Y sample of one reading (seconds; at least the settling)."""
    min_force_n: float = 0.015
    """Smallest contact force the panel registers as a touch (newtons; 4-wire panels: 0.01-1,
    the ball's weight must exceed it)."""
    adc_bits: int = 10
    """ADC resolution (the ATmega328P's: 10)."""
    latency_s: float = 0.003
    """From the reading to the host having it (the frame's wire time and the device tick)."""

    def __post_init__(self) -> None:
        _set(self, "rate_hz", _number("sensor.rate_hz", self.rate_hz, 0, 1000, lo_open=True,
                                      unit="Hz"))
        _set(self, "size_m", _numbers("sensor.size_m", self.size_m, 2, 0, 5, lo_open=True,
                                      unit="m"))
        _set(self, "center_m", _numbers("sensor.center_m", self.center_m, 2, -5, 5, unit="m"))
        _set(self, "gain", _numbers("sensor.gain", self.gain, 2, 0.1, 1.0))
        _set(self, "offset", _numbers("sensor.offset", self.offset, 2, 0.0, 0.9))
        for i, axis in enumerate("xy"):
            if self.offset[i] + self.gain[i] > 1.0:
                raise RigError(f"sensor.offset[{i}] + sensor.gain[{i}] = "
                               f"{self.offset[i] + self.gain[i]:g} puts the +{axis} edge beyond "
                               f"the ADC's full scale: must be <= 1")
        _set(self, "edge_nonlinearity", _number("sensor.edge_nonlinearity",
                                                self.edge_nonlinearity, 0, 0.2))
        _set(self, "noise_counts", _number("sensor.noise_counts", self.noise_counts, 0, 1000,
                                           unit="counts"))
        _set(self, "settle_s", _number("sensor.settle_s", self.settle_s, 0, 0.01, unit="s"))
        _set(self, "xy_offset_s", _number("sensor.xy_offset_s", self.xy_offset_s, 0, 0.02,
                                          unit="s"))
        if self.xy_offset_s < self.settle_s:
            raise RigError(f"sensor.xy_offset_s = {self.xy_offset_s:g} is shorter than "
                           f"sensor.settle_s = {self.settle_s:g}: the Y layer must settle "
                           f"before it is sampled")
        _set(self, "min_force_n", _number("sensor.min_force_n", self.min_force_n, 0, 100,
                                          unit="N"))
        bits = self.adc_bits
        if isinstance(bits, bool) or not isinstance(bits, int) or not 8 <= bits <= 16:
            raise RigError(f"sensor.adc_bits = {_show(bits)} must be an integer in 8..16")
        _set(self, "latency_s", _number("sensor.latency_s", self.latency_s, 0, 1, hi_open=True,
                                        unit="s"))
        # A whole reading (X, Y, pressure: three settled conversions) must fit in one period.
        reading_s = self.xy_offset_s + 2 * self.settle_s
        if reading_s * self.rate_hz > 1.0:
            raise RigError(f"sensor.rate_hz = {self.rate_hz:g} leaves {1e3 / self.rate_hz:g} ms "
                           f"per reading, less than one reading takes (xy_offset_s + 2 "
                           f"settle_s = {reading_s * 1e3:g} ms)")

    @property
    def full_scale(self) -> int:
        """Largest raw value (``2**adc_bits - 1``)."""
        return (1 << self.adc_bits) - 1


Sensor = CameraSensor | TouchSensor
"""Any sensor: a camera or a resistive touch panel."""

SENSOR_KINDS: dict[str, type] = {"camera": CameraSensor, "touch": TouchSensor}
"""The sensor classes by their ``kind``."""

RANDOMIZATION_KEYS: dict[str, tuple[float, float]] = {
    "ball_radius_scale": (0.1, 10.0), "ball_mass_scale": (1e-3, 1e3),
    "lateral_friction": (0.0, 10.0), "rolling_resistance": (0.0, 0.2),
    "spinning_friction_m": (0.0, 0.01), "restitution": (0.0, 1.0),
    "mount_offset_rad": (-0.2, 0.2), "servo_speed_radps": (1e-3, 1e3),
    "servo_gain": (0.1, 10.0), "servo_offset_rad": (-0.2, 0.2),
    "action_delay_s": (0.0, 1.0), "observation_latency_s": (0.0, 1.0),
    "observation_noise_m": (0.0, 0.1), "camera_hz": (1.0, 1000.0),
    "dropout_probability": (0.0, 1.0), "control_jitter_s": (0.0, 0.1),
    "drop_height_m": (0.0, 5.0), "start_speed_mps": (0.0, 10.0),
    "servo_deadband_rad": (0.0, 0.1), "servo_quantum_rad": (0.0, 0.1),
    "edge_band_fraction": (0.0, 1.0), "edge_start_speed_mps": (0.0, 10.0),
    "start_fraction": (0.0, 1.0), "edge_start_probability": (0.0, 1.0),
}
"""The keys of ``[randomization]`` and the bounds of their values: the simulator's
``RandomizationConfig`` fields (same names, units and meaning). ``start_fraction`` and
``edge_start_probability`` are single numbers, every other key a ``[min, max]`` pair."""

_SCALAR_RANDOMIZATION = ("start_fraction", "edge_start_probability")


def _check_randomization(data: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key not in RANDOMIZATION_KEYS:
            raise RigError(f"randomization.{key} is not a known key; known: "
                           f"{', '.join(sorted(RANDOMIZATION_KEYS))}")
        lo, hi = RANDOMIZATION_KEYS[key]
        where = f"randomization.{key}"
        if key in _SCALAR_RANDOMIZATION:
            out[key] = _number(where, value, lo, hi)
            continue
        pair = _numbers(where, value, 2, lo, hi)
        if pair[0] > pair[1]:
            raise RigError(f"{where} = {_show(list(pair))} has min > max: give it as "
                           f"[min, max]")
        out[key] = pair
    return out


# ------------------------------------------------------------------------------- the rig
@dataclass(frozen=True)
class Rig:
    """One plate, described once: what every room of the toolkit needs to know about it.

    Build one with :func:`ballplate.rigs.load_rig` (a built-in name or a TOML file) or directly;
    every section checks its values on construction and raises :class:`RigError`.
    """

    name: str
    """Short name (a built-in rig's name, or the file's stem)."""
    plate: Plate
    """The plate."""
    ball: Ball
    """The ball."""
    mechanism: Mechanism
    """How the servos tilt the plate."""
    servos: Servos
    """The servos."""
    control: Control
    """The control loop."""
    sensor: Sensor
    """What measures the ball."""
    contact: Contact = field(default_factory=Contact)
    """Ball-on-plate contact."""
    randomization: Mapping[str, Any] = field(default_factory=dict)
    """Ranges for the simulator's domain randomisation (see :data:`RANDOMIZATION_KEYS`); keys
    left out come from the rig's own sections where it has them (camera rate and latency, a
    three-servo rig's servo speed, deadband and resolution) and the simulator's defaults
    otherwise (:func:`ballplate.sim.presets.config_for_rig`)."""
    description: str = ""
    """Free text: what the rig is and where its numbers come from."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise RigError(f"name = {_show(self.name)} must be a non-empty string")
        if not isinstance(self.description, str):
            raise RigError(f"description = {_show(self.description)} must be a string")
        for name, kind in (("plate", Plate), ("ball", Ball), ("servos", Servos),
                           ("control", Control), ("contact", Contact)):
            if not isinstance(getattr(self, name), kind):
                raise RigError(f"Rig.{name} must be a {kind.__name__}, got "
                               f"{type(getattr(self, name)).__name__}")
        if not isinstance(self.mechanism, tuple(MECHANISM_KINDS.values())):
            raise RigError(f"Rig.mechanism must be one of {sorted(MECHANISM_KINDS)}")
        if not isinstance(self.sensor, tuple(SENSOR_KINDS.values())):
            raise RigError(f"Rig.sensor must be one of {sorted(SENSOR_KINDS)}")
        _set(self, "randomization", _check_randomization(dict(self.randomization)))
        if isinstance(self.sensor, TouchSensor) and (
                self.ball.mass_kg * STANDARD_GRAVITY_MPS2 <= self.sensor.min_force_n):
            raise RigError(f"ball.mass_kg = {self.ball.mass_kg:g} weighs "
                           f"{self.ball.mass_kg * STANDARD_GRAVITY_MPS2:.4g} N, not more than "
                           f"the panel's sensor.min_force_n = {self.sensor.min_force_n:g} N: "
                           f"the ball cannot press the panel (take a heavier ball)")
        if self.ball.radius_m >= self.plate.size_m:
            raise RigError(f"ball.radius_m = {self.ball.radius_m:g} must be smaller than "
                           f"plate.size_m = {self.plate.size_m:g}")

    @property
    def servo_count(self) -> int:
        """How many servos tilt the plate (2 or 3)."""
        return self.mechanism.servo_count

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON- and TOML-ready) with every default filled in: what
        :func:`rig_from_dict` reads back into an equal rig."""
        def section(obj: Any) -> dict[str, Any]:
            out: dict[str, Any] = {}
            for f in fields(obj):
                value = getattr(obj, f.name)
                if value is None:
                    continue
                if f.name == "markers":
                    value = [section(m) for m in value]
                elif f.name == "arms":
                    value = [section(a) for a in value]
                elif isinstance(value, tuple):
                    value = list(value)
                out[f.name] = value
            return out

        mechanism = {"kind": self.mechanism.kind, **section(self.mechanism)}
        sensor = {"kind": self.sensor.kind, **section(self.sensor)}
        return {"schema": SCHEMA_VERSION, "name": self.name, "description": self.description,
                "plate": section(self.plate), "ball": section(self.ball),
                "contact": section(self.contact), "mechanism": mechanism,
                "servos": section(self.servos), "control": section(self.control),
                "sensor": sensor,
                "randomization": {k: list(v) if isinstance(v, tuple) else v
                                  for k, v in sorted(self.randomization.items())}}

    def content_hash(self) -> str:
        """A stable 16-hex-digit SHA-256 digest of what the rig is physically: every section,
        not its name or description (a renamed copy has the same hash; any changed number a
        different one). Floats are written by ``repr`` (shortest round trip), so the same
        values give the same hash on every machine."""
        data = self.to_dict()
        del data["name"], data["description"]
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------- parsing
_RAD_SUFFIXES = (("_deg_per_s", "_rad_per_s"), ("_deg", "_rad"))


def _table(data: Any, where: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise RigError(f"{where} must be a table ([{where}]), found {_show(data)}")
    return data


def _kwargs(cls: type, data: Mapping[str, Any], where: str,
            skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """The keyword arguments of ``cls`` from a TOML table: unknown keys refused, ``_deg``
    spellings of ``_rad`` fields converted, required keys demanded."""
    names = {f.name for f in fields(cls)} - set(skip)
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = key
        if key not in names:
            for deg, rad in _RAD_SUFFIXES:
                if key.endswith(deg) and key[: -len(deg)] + rad in names:
                    name = key[: -len(deg)] + rad
                    if not _is_number(value):
                        _number(f"{where}.{key}", value, -math.inf, math.inf)
                    value = math.radians(value)
                    break
            else:
                raise RigError(f"{where}.{key} is not a known key; known: "
                               f"{', '.join(sorted(names))}")
        if name in out:
            raise RigError(f"{where}.{key}: {name} is given twice (once in degrees)")
        out[name] = value
    missing = [f.name for f in fields(cls) if f.name in names and f.name not in out
               and f.default is MISSING and f.default_factory is MISSING]
    if missing:
        raise RigError(f"{where} lacks {', '.join(missing)}")
    return out


_TOP_KEYS = ("schema", "name", "description", "plate", "ball", "contact", "mechanism",
             "servos", "control", "sensor", "randomization")


def rig_from_dict(data: Mapping[str, Any], default_name: str = "rig") -> Rig:
    """A :class:`Rig` from plain data (a parsed TOML file, or :meth:`Rig.to_dict`).

    Raises:
        RigError: another schema version, an unknown or missing key, a wrong type or a value
            out of range (one line naming the key, the value and what is allowed).
    """
    data = _table(data, "the rig")
    version = data.get("schema")
    if version != SCHEMA_VERSION or isinstance(version, bool):
        raise RigError(f"schema = {_show(version)}: this ballplate reads rig files of schema "
                       f"{SCHEMA_VERSION}; write `schema = {SCHEMA_VERSION}` at the top")
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise RigError(f"{unknown[0]} is not a known section or key; known: "
                       f"{', '.join(_TOP_KEYS)}")
    for name in ("plate", "ball", "mechanism", "servos", "control", "sensor"):
        if name not in data:
            raise RigError(f"the rig lacks its [{name}] section")

    plate_data = _table(data["plate"], "plate")
    plate_data = dict(plate_data)
    markers_data = plate_data.pop("markers", [])
    if not isinstance(markers_data, list):
        raise RigError("plate.markers must be a list of tables ([[plate.markers]])")
    markers = tuple(Marker(**_kwargs(Marker, _table(m, "plate.markers"), "plate.markers"))
                    for m in markers_data)
    plate = Plate(**_kwargs(Plate, plate_data, "plate", skip=("markers",)), markers=markers)

    mech_data = dict(_table(data["mechanism"], "mechanism"))
    kind = _choice("mechanism.kind", mech_data.pop("kind", None), tuple(MECHANISM_KINDS))
    mech_cls = MECHANISM_KINDS[kind]
    if mech_cls is LinkageMechanism:
        arms_data = mech_data.pop("arms", None)
        if not isinstance(arms_data, list):
            raise RigError("mechanism.arms must be two [[mechanism.arms]] tables (servo 1's "
                           "and servo 2's horn and rod)")
        arms = []
        for i, arm in enumerate(arms_data):
            try:
                arms.append(LinkageArm(**_kwargs(LinkageArm, _table(arm, "mechanism.arms"),
                                                 "mechanism.arms")))
            except RigError as exc:
                raise RigError(str(exc).replace("mechanism.arms", f"mechanism.arms[{i}]", 1)) \
                    from None
        mechanism: Mechanism = LinkageMechanism(
            arms=tuple(arms),  # type: ignore[arg-type]
            **_kwargs(LinkageMechanism, mech_data, "mechanism", skip=("arms",)))
    else:
        mechanism = mech_cls(**_kwargs(mech_cls, mech_data, "mechanism"))

    sensor_data = dict(_table(data["sensor"], "sensor"))
    sensor_kind = _choice("sensor.kind", sensor_data.pop("kind", None), tuple(SENSOR_KINDS))
    sensor_cls = SENSOR_KINDS[sensor_kind]
    sensor = sensor_cls(**_kwargs(sensor_cls, sensor_data, "sensor"))

    name = data.get("name", default_name)
    return Rig(
        name=name, description=data.get("description", ""), plate=plate,
        ball=Ball(**_kwargs(Ball, _table(data["ball"], "ball"), "ball")),
        contact=Contact(**_kwargs(Contact, _table(data.get("contact", {}), "contact"),
                                  "contact")),
        mechanism=mechanism,
        servos=Servos(**_kwargs(Servos, _table(data["servos"], "servos"), "servos")),
        control=Control(**_kwargs(Control, _table(data["control"], "control"), "control")),
        sensor=sensor,
        randomization=_table(data.get("randomization", {}), "randomization"))


def parse_rig(text: str, default_name: str = "rig") -> Rig:
    """A :class:`Rig` from the text of a rig file.

    Raises:
        RigError: the text is not TOML, or :func:`rig_from_dict` refuses it.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigError(f"not valid TOML: {exc}") from None
    return rig_from_dict(data, default_name)


def load_rig_file(path: str | os.PathLike[str]) -> Rig:
    """Load and check a rig file; its name defaults to the file's stem.

    Raises:
        RigError: the file does not exist, cannot be read, is not TOML or not a valid rig; the
            message starts with the path.
    """
    path = Path(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise RigError(f"{path}: {path.stat().st_size} bytes is far more than a rig file "
                           f"({MAX_FILE_BYTES} at most): wrong file?")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RigError(f"{path}: no such rig file (built-in rigs: `ballplate-rig list`)") \
            from None
    except IsADirectoryError:
        raise RigError(f"{path} is a folder, not a rig file") from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise RigError(f"{path}: cannot read the rig file ({reason})") from None
    try:
        return parse_rig(text, default_name=path.stem)
    except RigError as exc:
        raise RigError(f"{path}: {exc}") from None
