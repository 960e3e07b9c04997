"""The mapping between plate tilt ``(θx, θy)`` and the two servo horn angles.

Servo angles are horn angles in degrees relative to the servo's centre, as the protocol's SETPOINT
carries them. Two mechanisms:

- ``direct``: a gimbal whose joints are the servo shafts (servo 1 turns θx, servo 2 turns θy),
  possibly through gears: ``servo_i = zero_i + sign_i · gain_i · degrees(θ_i)``.
- ``linkage``: each servo horn of length ``h`` pushes a rod of length ``L`` whose upper end is
  fixed to the plate (at an edge or a corner). At the level plate the horn is horizontal and the
  rod vertical. The horn angle for a tilt is solved exactly: with ``D`` the vector from the horn
  axis to the rod's plate end, ``|D - h(cos φ e + sin φ z)| = L`` reads
  ``A cos φ + B sin φ = C`` and has the closed form ``φ = atan2(B, A) - acos(C / hypot(A, B))``.
  The inverse (servo angles to tilt) is solved by Newton's method from the linearised map.
  ``servo_i = zero_i + sign_i · gain_i · degrees(φ_i)``.

``zero_offset_deg`` levels the plate, ``sign`` is the mounting direction and ``gain`` corrects a
servo that turns more or less than commanded; the guided procedure in
:mod:`ballplate.calibration.guided_servo` measures all three.

A rig file (:mod:`ballplate.rigs`) of any mechanism, three servos included, has its own map,
:class:`RigServoMap`: the rig's kinematics (its device's mapping, ``device_servo_angles``), and
per arm a direction and an offset (what the arm-by-arm levelling measures). Its servo angles
on the wire are relative to the middle of the rig's ``servos.range_deg``
(:func:`rig_servo_centre_deg`: 0 for ``rig``, 125° for Moab's absolute 90..160°).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ballplate.calibration.errors import CalibrationError, ServoRangeError
from ballplate.calibration.values import number, numbers
from ballplate.validation import require_range

__all__ = ["LinkageGeometry", "RigServoMap", "ServoCalibration", "ServoMap",
           "rig_servo_centre_deg"]

MECHANISMS = ("direct", "linkage")


@dataclass(frozen=True)
class LinkageGeometry:
    """One servo's horn and push rod."""

    attachment_m: tuple[float, float, float]
    """Rod's upper end on the plate, plate frame (metres, origin at the top-surface centre)."""
    horn_length_m: float
    """Distance from the servo shaft to the rod's lower end on the horn (metres)."""
    rod_length_m: float
    """Length of the push rod between its two ball joints (metres)."""
    horn_azimuth_rad: float
    """Direction the horn points at the level plate, in the horizontal plane (rad from world x)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "attachment_m", tuple(float(v) for v in self.attachment_m))
        if len(self.attachment_m) != 3 or not all(map(math.isfinite, self.attachment_m)):
            raise CalibrationError(f"servo.linkage attachment_m must be 3 finite numbers, "
                                   f"got {self.attachment_m!r}")
        for name in ("horn_length_m", "rod_length_m"):
            require_range("servo.linkage", name, getattr(self, name), lo=0, hi=2, lo_open=True,
                          hi_open=True, unit="m", error=CalibrationError)
        if not math.isfinite(self.horn_azimuth_rad):
            raise CalibrationError(f"servo.linkage horn_azimuth_rad must be finite, "
                                   f"got {self.horn_azimuth_rad!r}")

    def to_dict(self) -> dict[str, Any]:
        """The JSON form."""
        return {"attachment_m": list(self.attachment_m), "horn_length_m": self.horn_length_m,
                "rod_length_m": self.rod_length_m, "horn_azimuth_rad": self.horn_azimuth_rad}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LinkageGeometry:
        """From the JSON form."""
        try:
            return cls(numbers(data["attachment_m"], "servo.linkage attachment_m", 3),
                       number(data["horn_length_m"], "servo.linkage horn_length_m"),
                       number(data["rod_length_m"], "servo.linkage rod_length_m"),
                       number(data["horn_azimuth_rad"], "servo.linkage horn_azimuth_rad"))
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"servo.linkage entry must hold attachment_m, horn_length_m, "
                                   f"rod_length_m, horn_azimuth_rad; got {data!r}") from exc


@dataclass(frozen=True)
class ServoCalibration:
    """Mechanism, levelling offsets, signs and gains of the two servos."""

    mechanism: str = "direct"
    """"direct" (gimbal on the servo shafts) or "linkage" (horn and push rod)."""
    zero_offset_deg: tuple[float, float] = (0.0, 0.0)
    """Servo angles that level the plate (degrees from the servo centre)."""
    sign: tuple[int, int] = (1, 1)
    """+1 or -1 per servo: which way it is mounted."""
    gain: tuple[float, float] = (1.0, 1.0)
    """Servo degrees per degree of the model angle (gear ratio, or a servo's scale error)."""
    limit_deg: float = 80.0
    """Largest horn angle either side of the centre the servos may be sent (degrees)."""
    max_tilt_rad: float = 0.35
    """Tilt the mechanism must reach about each axis, both axes at once (checked on load)."""
    linkage: tuple[LinkageGeometry, LinkageGeometry] | None = None
    """Horn and rod geometry of servo 1 and servo 2 (mechanism "linkage" only)."""
    pivot_height_m: float = 0.0
    """Height of the tilt joints' crossing above the plate's top surface (metres)."""
    pulse_centre_us: tuple[float, float] = (1500.0, 1500.0)
    """Servo pulse width at the horn's centre, per servo (µs); the firmware's pulse mapping."""
    pulse_us_per_deg: tuple[float, float] = (1000.0 / 90.0, 1000.0 / 90.0)
    """Pulse width per horn degree, per servo (µs/°): a standard servo spans 1000-2000 µs over
    about 90°. Measure yours and rebuild the firmware (`make CALIBRATION=rig.json`)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "zero_offset_deg", tuple(float(v) for v in self.zero_offset_deg))
        object.__setattr__(self, "sign", tuple(int(v) for v in self.sign))
        object.__setattr__(self, "gain", tuple(float(v) for v in self.gain))
        object.__setattr__(self, "pulse_centre_us", tuple(float(v) for v in self.pulse_centre_us))
        object.__setattr__(self, "pulse_us_per_deg",
                           tuple(float(v) for v in self.pulse_us_per_deg))
        if len(self.pulse_centre_us) != 2 or not all(
                math.isfinite(v) and 1000 <= v <= 2000 for v in self.pulse_centre_us):
            raise CalibrationError(f"servo.pulse_centre_us must be 2 widths in [1000, 2000] µs, "
                                   f"got {self.pulse_centre_us!r}")
        if len(self.pulse_us_per_deg) != 2 or not all(
                math.isfinite(v) and 2 <= v <= 30 for v in self.pulse_us_per_deg):
            raise CalibrationError(f"servo.pulse_us_per_deg must be 2 numbers in [2, 30] µs/°, "
                                   f"got {self.pulse_us_per_deg!r}")
        if self.mechanism not in MECHANISMS:
            raise CalibrationError(f"servo.mechanism must be one of {MECHANISMS}, "
                                   f"got {self.mechanism!r}")
        require_range("servo", "limit_deg", self.limit_deg, lo=0, hi=180, lo_open=True,
                      error=CalibrationError)
        if len(self.zero_offset_deg) != 2 or not all(
                math.isfinite(v) and abs(v) < self.limit_deg for v in self.zero_offset_deg):
            raise CalibrationError(f"servo.zero_offset_deg must be 2 angles within "
                                   f"±limit_deg={self.limit_deg}, got {self.zero_offset_deg!r}")
        if len(self.sign) != 2 or any(s not in (-1, 1) for s in self.sign):
            raise CalibrationError(f"servo.sign must be two of +1/-1, got {self.sign!r}")
        if len(self.gain) != 2 or not all(math.isfinite(g) and 0.05 <= g <= 20
                                          for g in self.gain):
            raise CalibrationError(f"servo.gain must be 2 numbers in [0.05, 20], "
                                   f"got {self.gain!r}")
        if not (math.isfinite(self.max_tilt_rad) and 0 < self.max_tilt_rad < math.pi / 3):
            raise CalibrationError(f"servo.max_tilt_rad must be in (0, π/3), "
                                   f"got {self.max_tilt_rad!r}")
        require_range("servo", "pivot_height_m", self.pivot_height_m, lo=-1, hi=1, lo_open=True,
                      hi_open=True, unit="m", error=CalibrationError)
        if self.mechanism == "linkage":
            if self.linkage is None or len(self.linkage) != 2:
                raise CalibrationError("servo.mechanism 'linkage' needs servo.linkage: the horn "
                                       "and rod geometry of both servos")
        elif self.linkage is not None:
            raise CalibrationError("servo.linkage is given but servo.mechanism is 'direct'")
        # An impossible mechanism is an error now, not a surprise at the first large tilt.
        ServoMap(self).check_reach()

    def to_dict(self) -> dict[str, Any]:
        """The JSON form of this section."""
        return {"mechanism": self.mechanism, "zero_offset_deg": list(self.zero_offset_deg),
                "sign": list(self.sign), "gain": list(self.gain), "limit_deg": self.limit_deg,
                "max_tilt_rad": self.max_tilt_rad, "pivot_height_m": self.pivot_height_m,
                "pulse_centre_us": list(self.pulse_centre_us),
                "pulse_us_per_deg": list(self.pulse_us_per_deg),
                "linkage": None if self.linkage is None else [g.to_dict() for g in self.linkage]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ServoCalibration:
        """From the JSON form; raises CalibrationError on a missing or bad field."""
        if not isinstance(data, dict):
            raise CalibrationError("servo section must be a JSON object")
        missing = [k for k in ("mechanism", "zero_offset_deg", "sign", "gain") if k not in data]
        if missing:
            raise CalibrationError(f"servo section lacks {', '.join(missing)}: re-run "
                                   f"`ballplate-calibrate servo`")
        try:
            linkage = data.get("linkage")
            geometry = None if linkage is None else tuple(
                LinkageGeometry.from_dict(g) for g in linkage)
            sign = data["sign"]
            if not (isinstance(sign, list) and all(
                    not isinstance(v, bool) and v in (-1, 1) for v in sign)):
                raise CalibrationError(f"servo.sign must be two of +1/-1, found {sign!r}")
            return cls(str(data["mechanism"]), numbers(data["zero_offset_deg"],
                                                       "servo.zero_offset_deg", 2),
                       tuple(sign), numbers(data["gain"], "servo.gain", 2),
                       number(data.get("limit_deg", 80.0), "servo.limit_deg"),
                       number(data.get("max_tilt_rad", 0.35), "servo.max_tilt_rad"),
                       geometry, number(data.get("pivot_height_m", 0.0),
                                        "servo.pivot_height_m"),  # type: ignore[arg-type]
                       pulse_centre_us=numbers(data.get("pulse_centre_us", cls.pulse_centre_us),
                                               "servo.pulse_centre_us", 2),
                       pulse_us_per_deg=numbers(data.get("pulse_us_per_deg",
                                                         cls.pulse_us_per_deg),
                                                "servo.pulse_us_per_deg", 2))
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"servo section holds a value of the wrong type: {exc}") \
                from exc

    @classmethod
    def linkage_preset(cls, plate_half_size_m: float = 0.15, layout: str = "edges",
                       horn_length_m: float = 0.035, rod_length_m: float = 0.08,
                       attachment_fraction: float = 0.4, max_tilt_rad: float = 0.25,
                       **kwargs: Any) -> ServoCalibration:
        """A horn-and-rod rig: rods to points on the +y and +x axes ("edges"), or towards the
        corners (+x,+y) and (-x,+y) ("corners"), ``attachment_fraction`` of the half size out;
        horns pointing outwards from the plate centre."""
        a = attachment_fraction * plate_half_size_m
        if layout == "edges":
            points = [(0.0, a, 0.0), (a, 0.0, 0.0)]
        elif layout == "corners":
            points = [(a, a, 0.0), (-a, a, 0.0)]
        else:
            raise CalibrationError(f"linkage layout must be 'edges' or 'corners', got {layout!r}")
        geometry = tuple(LinkageGeometry(p, horn_length_m, rod_length_m, math.atan2(p[1], p[0]))
                         for p in points)
        return cls(mechanism="linkage", linkage=geometry, max_tilt_rad=max_tilt_rad,
                   **kwargs)  # type: ignore[arg-type]


def _rotate(theta_x: float, theta_y: float, p: Sequence[float]) -> tuple[float, float, float]:
    cx, sx = math.cos(theta_x), math.sin(theta_x)
    cy, sy = math.cos(theta_y), math.sin(theta_y)
    x, y, z = p
    return (cy * x + sy * z, sx * sy * x + cx * y - sx * cy * z,
            -cx * sy * x + sx * y + cx * cy * z)


class ServoMap:
    """``tilt_to_servo`` and ``servo_to_tilt`` for one :class:`ServoCalibration`."""

    def __init__(self, calibration: ServoCalibration) -> None:
        self.calibration = calibration
        self._model: Callable[[float, float], tuple[float, float]]
        if calibration.mechanism == "direct":
            self._model = lambda tx, ty: (tx, ty)
        else:
            assert calibration.linkage is not None
            self._bases = []
            for g in calibration.linkage:
                ex, ey = math.cos(g.horn_azimuth_rad), math.sin(g.horn_azimuth_rad)
                ax, ay, az = g.attachment_m
                # Level plate: horn horizontal, rod vertical below the attachment point.
                self._bases.append((ax - g.horn_length_m * ex, ay - g.horn_length_m * ey,
                                    az - g.rod_length_m))
            self._model = self._horn_angles
        self._jacobian0 = self._jacobian(0.0, 0.0)
        det = self._jacobian0[0][0] * self._jacobian0[1][1] - \
            self._jacobian0[0][1] * self._jacobian0[1][0]
        if abs(det) < 1e-6:
            raise CalibrationError("servo geometry cannot tilt both axes independently (the two "
                                   "rods act on the same tilt direction): move one attachment")

    def _horn_angles(self, theta_x: float, theta_y: float) -> tuple[float, float]:
        cal = self.calibration
        assert cal.linkage is not None
        c = cal.pivot_height_m
        out = []
        for i, g in enumerate(cal.linkage):
            ax, ay, az = g.attachment_m
            px, py, pz = _rotate(theta_x, theta_y, (ax, ay, az - c))
            bx, by, bz = self._bases[i]
            dx, dy, dz = px - bx, py - by, pz + c - bz
            h, L = g.horn_length_m, g.rod_length_m
            ex, ey = math.cos(g.horn_azimuth_rad), math.sin(g.horn_azimuth_rad)
            A = 2 * h * (dx * ex + dy * ey)
            B = 2 * h * dz
            C = dx * dx + dy * dy + dz * dz + h * h - L * L
            r = math.hypot(A, B)
            if r == 0 or abs(C) > r:
                raise ServoRangeError(f"tilt ({theta_x:.3f}, {theta_y:.3f}) rad is out of reach "
                                      f"of servo {i + 1}'s horn and rod")
            out.append(math.atan2(B, A) - math.acos(C / r))
        return out[0], out[1]

    def _jacobian(self, tx: float, ty: float) -> list[list[float]]:
        eps = 1e-6
        a1, a2 = self._model(tx + eps, ty)
        b1, b2 = self._model(tx - eps, ty)
        c1, c2 = self._model(tx, ty + eps)
        d1, d2 = self._model(tx, ty - eps)
        return [[(a1 - b1) / (2 * eps), (c1 - d1) / (2 * eps)],
                [(a2 - b2) / (2 * eps), (c2 - d2) / (2 * eps)]]

    def tilt_to_servo(self, theta_x: float, theta_y: float) -> tuple[float, float]:
        """Servo horn angles (degrees from centre) that put the plate at tilt (θx, θy) rad.

        Raises ServoRangeError when the tilt is out of the mechanism's reach or needs a horn
        angle beyond ``limit_deg``.
        """
        if not (math.isfinite(theta_x) and math.isfinite(theta_y)):
            raise ServoRangeError(f"tilt must be finite, got ({theta_x!r}, {theta_y!r})")
        cal = self.calibration
        m1, m2 = self._model(theta_x, theta_y)
        s1 = cal.zero_offset_deg[0] + cal.sign[0] * cal.gain[0] * math.degrees(m1)
        s2 = cal.zero_offset_deg[1] + cal.sign[1] * cal.gain[1] * math.degrees(m2)
        if abs(s1) > cal.limit_deg or abs(s2) > cal.limit_deg:
            raise ServoRangeError(f"tilt ({theta_x:.3f}, {theta_y:.3f}) rad needs servo angles "
                                  f"({s1:.1f}, {s2:.1f})° beyond ±{cal.limit_deg}°")
        return s1, s2

    def servo_to_tilt(self, servo1_deg: float, servo2_deg: float) -> tuple[float, float]:
        """Plate tilt (θx, θy) in radians that the servo horn angles (degrees) produce."""
        if not (math.isfinite(servo1_deg) and math.isfinite(servo2_deg)):
            raise ServoRangeError(f"servo angles must be finite, got "
                                  f"({servo1_deg!r}, {servo2_deg!r})")
        cal = self.calibration
        m1 = math.radians((servo1_deg - cal.zero_offset_deg[0]) / (cal.sign[0] * cal.gain[0]))
        m2 = math.radians((servo2_deg - cal.zero_offset_deg[1]) / (cal.sign[1] * cal.gain[1]))
        if cal.mechanism == "direct":
            return m1, m2
        (j00, j01), (j10, j11) = self._jacobian0
        det = j00 * j11 - j01 * j10
        tx, ty = (j11 * m1 - j01 * m2) / det, (-j10 * m1 + j00 * m2) / det
        f = self._model_or_none(tx, ty)
        while f is None and abs(tx) + abs(ty) > 1e-12:
            tx, ty = 0.5 * tx, 0.5 * ty  # the linear guess overshot out of reach
            f = self._model_or_none(tx, ty)
        for _ in range(40):
            assert f is not None
            r1, r2 = f[0] - m1, f[1] - m2
            if abs(r1) < 1e-12 and abs(r2) < 1e-12:
                return tx, ty
            (j00, j01), (j10, j11) = self._jacobian(tx, ty)
            det = j00 * j11 - j01 * j10
            dx, dy = (j11 * r1 - j01 * r2) / det, (-j10 * r1 + j00 * r2) / det
            step = 1.0
            while True:  # damped Newton: shorten steps that leave the reachable set
                candidate = self._model_or_none(tx - step * dx, ty - step * dy)
                if candidate is not None or step < 1e-6:
                    break
                step *= 0.5
            if candidate is None:
                break
            tx, ty, f = tx - step * dx, ty - step * dy, candidate
        if f is None or abs(f[0] - m1) > 1e-9 or abs(f[1] - m2) > 1e-9:
            raise ServoRangeError(f"servo angles ({servo1_deg:.2f}, {servo2_deg:.2f})° match no "
                                  f"reachable tilt of this linkage")
        return tx, ty

    def _model_or_none(self, tx: float, ty: float) -> tuple[float, float] | None:
        try:
            return self._model(tx, ty)
        except ServoRangeError:
            return None

    def check_reach(self) -> None:
        """Raise CalibrationError unless every tilt within ±max_tilt_rad on both axes is reachable
        within the servo limits."""
        t = self.calibration.max_tilt_rad
        for tx in (-t, 0.0, t):
            for ty in (-t, 0.0, t):
                try:
                    self.tilt_to_servo(tx, ty)
                except ServoRangeError as exc:
                    raise CalibrationError(f"servo mechanism cannot reach max_tilt_rad={t}: "
                                           f"{exc}. Lower max_tilt_rad or fix the geometry") \
                        from exc


def rig_servo_centre_deg(rig: Any) -> float:
    """The servo centre of a rig, in its own servo convention: the middle of
    ``servos.range_deg``. The protocol carries ``rig command − centre`` (its horn angles are
    relative to the servo's centre and within ±90°)."""
    lo, hi = rig.servos.range_deg
    return 0.5 * (float(lo) + float(hi))


class RigServoMap:
    """``tilt_to_servo`` and ``servo_to_tilt`` of a rig file's mechanism (2 or 3 servos), in the
    protocol's angles (degrees relative to :func:`rig_servo_centre_deg`).

    ``wire_i = direction_i · (device_i(θx, θy) − centre) + offset_deg_i``, with ``device_i`` the
    rig's own mapping (:func:`ballplate.rigs.device_servo_angles`: the exact inverse kinematics,
    or Moab's formula), ``direction_i`` ±1 (a servo mounted the other way round) and
    ``offset_deg_i`` the arm's levelling trim. The inverse runs the rig's forward kinematics.
    """

    def __init__(self, rig: Any, direction: Sequence[int] | None = None,
                 offset_deg: Sequence[float] | None = None) -> None:
        """Check the rig (``ballplate.rigs.check_rig``: reach of its own tilt limit, arms that
        collide, markers off a round plate) before anything is mapped.

        Raises:
            RigError: the rig fails its checks (one line).
            CalibrationError: a direction or offset of the wrong count or value.
        """
        from ballplate.rigs import check_rig, rig_kinematics

        check_rig(rig)
        self.rig = rig
        self.servo_count = int(rig.servo_count)
        n = self.servo_count
        self.direction = tuple(int(v) for v in (direction or (1,) * n))
        self.offset_deg = tuple(float(v) for v in (offset_deg or (0.0,) * n))
        if len(self.direction) != n or any(v not in (-1, 1) for v in self.direction):
            raise CalibrationError(f"servo direction must be {n} values of +1 or -1 (one per "
                                   f"arm of rig {rig.name!r}), got {direction!r}")
        if len(self.offset_deg) != n or not all(
                math.isfinite(v) and abs(v) < 30 for v in self.offset_deg):
            raise CalibrationError(f"servo offset_deg must be {n} angles within ±30° (one per "
                                   f"arm of rig {rig.name!r}), got {offset_deg!r}")
        self.centre_deg = rig_servo_centre_deg(rig)
        lo, hi = rig.servos.range_deg
        self.limit_deg = min(90.0, max(abs(lo - self.centre_deg), abs(hi - self.centre_deg))
                             + max(abs(v) for v in self.offset_deg))
        """Largest wire angle either side of the centre (what link_config_for keeps within)."""
        self._kinematics = rig_kinematics(rig)

    def tilt_to_servo(self, theta_x: float, theta_y: float) -> tuple[float, ...]:
        """Wire servo angles (degrees from centre, one per servo) for tilt (θx, θy) rad.

        Raises:
            ServoRangeError: the tilt is out of the mechanism's reach.
        """
        from ballplate.rigs import OutOfReachError, device_servo_angles

        if not (math.isfinite(theta_x) and math.isfinite(theta_y)):
            raise ServoRangeError(f"tilt must be finite, got ({theta_x!r}, {theta_y!r})")
        try:
            device = device_servo_angles(self.rig, theta_x, theta_y)
        except OutOfReachError as exc:
            raise ServoRangeError(str(exc)) from exc
        return tuple(d * (float(v) - self.centre_deg) + o for v, d, o in
                     zip(device, self.direction, self.offset_deg, strict=True))

    def servo_to_tilt(self, *servo_deg: float) -> tuple[float, float]:
        """Plate tilt (θx, θy) rad that the wire servo angles (degrees) give: the rig's forward
        kinematics.

        Raises:
            ServoRangeError: not one angle per servo, or angles no reachable pose gives.
        """
        from ballplate.rigs import OutOfReachError

        if len(servo_deg) != self.servo_count or not all(math.isfinite(v) for v in servo_deg):
            raise ServoRangeError(f"rig {self.rig.name!r} takes {self.servo_count} finite servo "
                                  f"angles, got {servo_deg!r}")
        device = [(w - o) / d + self.centre_deg for w, d, o in
                  zip(servo_deg, self.direction, self.offset_deg, strict=True)]
        try:
            return self._kinematics.plate_pose(device).tilt_rad
        except OutOfReachError as exc:
            raise ServoRangeError(str(exc)) from exc
