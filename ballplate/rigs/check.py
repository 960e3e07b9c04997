"""Whole-rig checks: what a rig file cannot say wrong in one key.

:func:`check_rig` refuses, with one line each, a mechanism that cannot reach its own tilt limit
(unless the device clips its servo commands, as the Moab does: then the reach is reported), arms
that come nearer each other than their width, markers that do not fit on the plate (a square
ArUco layout on a round plate) and a level plate that needs a servo command outside the servos'
range; and it measures what a summary shows: the servo commands at level and at full tilt, the
reach, the arms' clearance, the plate's top tilt speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.rigs.kinematics import (
    Kinematics,
    OutOfReachError,
    kinematics,
    tilt_rotation,
)
from ballplate.rigs.schema import (
    LinkageMechanism,
    Rig,
    RigError,
    Sensor,
    ThreeServoMechanism,
    TouchSensor,
)

__all__ = ["RigReport", "arm_segments", "check_rig", "reach_rad", "segment_distance"]


@dataclass(frozen=True)
class RigReport:
    """What :func:`check_rig` measured on a rig that passed."""

    level_servo_deg: tuple[float, ...]
    """Servo commands of the level plate (degrees)."""
    full_tilt_servo_deg: dict[str, tuple[float, ...]]
    """Servo commands at the tilt limit about one axis (``"+x"``, ``"-x"``, ``"+y"``, ``"-y"``);
    for a clipping device beyond its reach, the clipped commands."""
    reach_rad: float
    """Largest tilt the mechanism reaches in every direction, within the servo range (rad)."""
    min_arm_clearance_m: float | None
    """Smallest distance between two arms over the level and full-tilt poses (metres; None for
    a direct gimbal)."""
    plate_speed_rad_per_s: float
    """Top tilt speed of the plate at level, about its slowest axis: the servo speed over the
    largest horn-per-tilt ratio (rad/s)."""
    content_hash: str
    """The rig's :meth:`~ballplate.rigs.schema.Rig.content_hash`."""

    def summary(self, rig: Rig) -> str:
        """A few lines describing the rig and these figures, for a person."""
        p, b, m, s, c, sen = (rig.plate, rig.ball, rig.mechanism, rig.servos, rig.control,
                              rig.sensor)
        size = f"{2 * p.size_m * 1000:g} mm {'side' if p.shape == 'square' else 'diameter'}"
        lines = [
            f"rig {rig.name} (hash {self.content_hash}, schema 1)",
            f"  plate     {p.shape}, {size}, {p.thickness_m * 1000:g} mm thick, "
            f"{p.mass_kg:g} kg; ball lost beyond {p.ball_lost_beyond_m * 1000:g} mm"  # type: ignore[operator]
            + (f"; {len(p.markers)} markers" if p.markers else ""),
            f"  ball      {b.radius_m * 2000:g} mm, {b.mass_kg * 1000:g} g, "
            f"{'hollow' if b.hollow else 'solid'}",
            f"  mechanism {m.kind}, {m.servo_count} servos; level at "
            + ", ".join(f"{v:.2f}" for v in self.level_servo_deg) + " deg",
            f"  servos    {s.speed_rad_per_s:g} rad/s ({math.degrees(s.speed_rad_per_s):.0f} "
            f"deg/s), range [{s.range_deg[0]:g}, {s.range_deg[1]:g}] deg, deadband "
            f"{s.deadband_deg:g} deg, resolution "
            + (f"{s.resolution_deg:g} deg" if s.resolution_deg else "continuous"),
            f"  control   {c.rate_hz:g} Hz, tilt limit {c.tilt_limit_rad:g} rad "
            f"({math.degrees(c.tilt_limit_rad):.2f} deg) per axis",
            _sensor_line(sen),
            f"  reach     {math.degrees(self.reach_rad):.2f} deg in every direction; plate "
            f"speed up to {self.plate_speed_rad_per_s:.2f} rad/s",
        ]
        for axis, servo in self.full_tilt_servo_deg.items():
            lines.append(f"  full tilt {axis}: servos " + ", ".join(f"{v:.2f}" for v in servo)
                         + " deg")
        if self.min_arm_clearance_m is not None:
            lines.append(f"  arms      at least {self.min_arm_clearance_m * 1000:.1f} mm apart")
        if isinstance(m, ThreeServoMechanism) and m.servo_clip and (
                self.reach_rad < c.tilt_limit_rad):
            lines.append(f"  note      the tilt limit is beyond the reach; the device clips "
                         f"its servo commands to [{s.range_deg[0]:g}, {s.range_deg[1]:g}] deg")
        return "\n".join(lines)


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """Smallest distance between the segments ``p0-p1`` and ``q0-q1`` (3-D)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    if a < 1e-18 and e < 1e-18:
        return float(np.linalg.norm(r))
    if a < 1e-18:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = float(d1 @ r)
        if e < 1e-18:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-18 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    return float(np.linalg.norm(p0 + d1 * s - (q0 + d2 * t)))


def arm_segments(kin: Kinematics, theta_x: float, theta_y: float
                 ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None:
    """Per arm, its servo axis, horn-rod joint and plate joint (world frame, metres) at a tilt;
    None for a direct gimbal (no arms).

    Raises:
        OutOfReachError: the tilt is out of reach.
    """
    mech = kin.mechanism
    if isinstance(mech, ThreeServoMechanism):
        bases, elbows, joints = kin.elbows(theta_x, theta_y)  # type: ignore[attr-defined]
        return [(bases[i], elbows[i], joints[i]) for i in range(3)]
    if isinstance(mech, LinkageMechanism):
        model = np.radians((kin.servo_angles(theta_x, theta_y, check_range=False)
                            - np.array(mech.offset_deg)) / np.array(mech.direction))
        c = np.array([0.0, 0.0, mech.pivot_height_m])
        rot = tilt_rotation(theta_x, theta_y)
        out = []
        for arm, phi in zip(mech.arms, model, strict=True):
            e = np.array([math.cos(arm.horn_azimuth_rad), math.sin(arm.horn_azimuth_rad), 0.0])
            a = np.array(arm.attachment_m)
            base = a - arm.horn_length_m * e - np.array([0.0, 0.0, arm.rod_length_m])
            elbow = base + arm.horn_length_m * (math.cos(phi) * e
                                                + math.sin(phi) * np.array([0.0, 0.0, 1.0]))
            out.append((base, elbow, rot @ (a - c) + c))
        return out
    return None


def _reachable(kin: Kinematics, theta_x: float, theta_y: float) -> bool:
    try:
        kin.servo_angles(theta_x, theta_y)
    except OutOfReachError:
        return False
    return True


def reach_rad(kin: Kinematics, directions: int = 72, limit: float = math.pi / 3) -> float:
    """Largest tilt the mechanism reaches in every direction, within the servo range (rad), by
    bisection along ``directions`` directions."""
    worst = limit
    for k in range(directions):
        angle = 2 * math.pi * k / directions
        cx, cy = math.cos(angle), math.sin(angle)
        if _reachable(kin, worst * cx, worst * cy):
            continue
        lo, hi = 0.0, worst
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _reachable(kin, mid * cx, mid * cy):
                lo = mid
            else:
                hi = mid
        worst = lo
    return worst


def _boundary(limit: float, per_side: int = 9) -> list[tuple[float, float]]:
    ks = np.linspace(-1.0, 1.0, per_side)
    points = {(limit, limit * k) for k in ks} | {(-limit, limit * k) for k in ks}
    points |= {(limit * k, limit) for k in ks} | {(limit * k, -limit) for k in ks}
    return sorted((float(x), float(y)) for x, y in points)


def check_rig(rig: Rig) -> RigReport:
    """Check a rig as a whole and measure its summary figures.

    Raises:
        RigError: the mechanism cannot reach the rig's own tilt limit (and does not clip), the
            level plate needs a command outside the servo range, two arms collide, a marker
            lies off the plate, the linkage cannot tilt both axes, or a touch panel leaves a
            part of the plate where the ball is still in play uncovered.
    """
    plate = rig.plate
    for marker in plate.markers:
        if not all(plate.contains(x, y) for x, y in marker.corners_m()):
            hint = (": a square layout on a round plate? place the markers inside the circle"
                    if plate.shape == "round" else "")
            raise RigError(f"plate.markers id {marker.id} (centre {marker.center_m[0]:g}, "
                           f"{marker.center_m[1]:g} m, size {marker.size_m:g} m) does not lie "
                           f"on the {plate.shape} plate of plate.size_m = {plate.size_m:g} m"
                           + hint)
    _check_panel_covers(rig)
    kin = kinematics(rig.mechanism, rig.servos)
    mech = rig.mechanism
    clip = isinstance(mech, ThreeServoMechanism) and mech.servo_clip
    try:
        level = kin.level_servo_angles()
    except OutOfReachError as exc:
        raise RigError(f"the level plate is out of reach: {exc}") from None
    limit = rig.control.tilt_limit_rad
    poses = [(0.0, 0.0)]
    for tx, ty in _boundary(limit):
        try:
            kin.servo_angles(tx, ty)
            poses.append((tx, ty))
        except OutOfReachError as exc:
            if not clip:
                raise RigError(f"the mechanism cannot reach its own tilt limit "
                               f"control.tilt_limit_rad = {limit:g} ({math.degrees(limit):.2f}"
                               f"°): {exc}; lower the limit or change the geometry") from None
    from ballplate.rigs import device_servo_angles

    full = {}
    for axis, (tx, ty) in (("+x", (limit, 0.0)), ("-x", (-limit, 0.0)), ("+y", (0.0, limit)),
                           ("-y", (0.0, -limit))):
        full[axis] = tuple(float(v) for v in device_servo_angles(rig, tx, ty))
    clearance = _clearance(rig, kin, poses)
    jac = kin._jacobian(lambda v: kin._model(v[0], v[1], None)[0], np.zeros(2),  # noqa: SLF001
                        np.zeros(kin.servo_count))
    plate_speed = rig.servos.speed_rad_per_s / float(np.max(np.abs(jac)))
    return RigReport(tuple(float(v) for v in level), full, reach_rad(kin), clearance,
                     plate_speed, rig.content_hash())


def _clearance(rig: Rig, kin: Kinematics, poses: list[tuple[float, float]]) -> float | None:
    mech = rig.mechanism
    if not isinstance(mech, (ThreeServoMechanism, LinkageMechanism)):
        return None
    width = mech.arm_width_m if isinstance(mech, ThreeServoMechanism) else 0.0
    best = math.inf
    for tx, ty in poses:
        arms = arm_segments(kin, tx, ty)
        assert arms is not None
        for i in range(len(arms)):
            for j in range(i + 1, len(arms)):
                d = min(segment_distance(arms[i][a], arms[i][a + 1], arms[j][b], arms[j][b + 1])
                        for a in (0, 1) for b in (0, 1))
                if d < width or d < 1e-6:
                    raise RigError(f"servo {i + 1}'s and servo {j + 1}'s arms collide at tilt "
                                   f"({math.degrees(tx):.1f}, {math.degrees(ty):.1f})°: they "
                                   f"come within {d * 1000:.1f} mm, less than "
                                   f"mechanism.arm_width_m = {width * 1000:g} mm; move the "
                                   f"servos apart (base_radius_m) or shorten the arms")
                best = min(best, d)
    return best


def _sensor_line(sen: Sensor) -> str:
    if isinstance(sen, TouchSensor):
        return (f"  sensor    touch panel {sen.size_m[0] * 1000:g}x{sen.size_m[1] * 1000:g} mm, "
                f"{sen.rate_hz:g} readings/s, {sen.adc_bits}-bit ADC, noise "
                f"{sen.noise_counts:g} counts, presses from {sen.min_force_n:g} N")
    return (f"  sensor    {sen.kind} {sen.mount} the plate, {sen.rate_hz:g} Hz, "
            f"{sen.latency_s * 1000:g} ms latency, {sen.resolution_px[0]}x"
            f"{sen.resolution_px[1]} px")


def _check_panel_covers(rig: Rig) -> None:
    """A touch panel must reach as far as the ball stays in play (less its radius: the contact
    point is under the centre), or the loop goes blind before the ball is lost."""
    sen = rig.sensor
    if not isinstance(sen, TouchSensor):
        return
    reach = rig.plate.ball_lost_beyond_m
    assert reach is not None
    for i, axis in enumerate("xy"):
        lo = sen.center_m[i] - sen.size_m[i] / 2
        hi = sen.center_m[i] + sen.size_m[i] / 2
        if lo > -reach + 1e-9 or hi < reach - 1e-9:
            raise RigError(f"sensor.size_m / sensor.center_m: the panel spans {axis} = "
                           f"[{lo:g}, {hi:g}] m, but the ball is in play out to +-{reach:g} m "
                           f"(plate.ball_lost_beyond_m): the ball would be unseen near the edge")
