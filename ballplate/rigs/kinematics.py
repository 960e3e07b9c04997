"""Inverse and forward kinematics of each mechanism (pure numpy).

Frames and conventions (the toolkit's, :mod:`ballplate.sim.physics`): the world frame has its
origin at the centre of the level plate's top surface, z up; a tilt ``(θx, θy)`` is the plate
orientation ``R = Rx(θx) @ Ry(θy)``, so a plate-frame point ``p`` is at ``R @ p``. For the
three-servo mechanism the plate also has a height, and its orientation is
``Rx(θx) @ Ry(θy) @ Rz(γ)``: the same normal as the tilt, turned by the small ``γ`` about it that
the arms impose.

- :meth:`Kinematics.servo_angles`: a plate tilt (and for three servos a height) to the servo
  commands (degrees, in the mechanism's convention): exact, closed form per arm.
- :meth:`Kinematics.plate_pose`: servo commands to the plate's :class:`PlatePose`, by Newton's
  method on the inverse (to 1e-12 rad).
- :func:`moabian_servo_angles`: Project Moab's own mapping (``plate_angles_to_servo_positions``
  of microsoft/moabian ``sw/hardware.py``), an approximation of the exact geometry, for a rig
  whose ``device_mapping`` is "moabian".

A pose out of reach raises :class:`OutOfReachError` naming the pose and the servo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.rigs.schema import (
    DirectMechanism,
    LinkageMechanism,
    Mechanism,
    Servos,
    ThreeServoMechanism,
)

__all__ = ["Kinematics", "OutOfReachError", "PlatePose", "kinematics", "moabian_servo_angles",
           "moabian_to_tilt", "tilt_rotation", "tilt_to_moabian"]


class OutOfReachError(ValueError):
    """A plate pose the mechanism cannot take, or servo angles no pose gives."""


@dataclass(frozen=True)
class PlatePose:
    """Where the plate is: its tilt, height and the small motions the arms impose."""

    theta_x_rad: float
    """Tilt about the world x axis (rad)."""
    theta_y_rad: float
    """Tilt about the tilted y axis (rad)."""
    height_m: float = 0.0
    """Three servos: height of the rods' ball joints' plane centre above the servo axes
    (metres); two servos: 0 (the gimbal holds the plate's height)."""
    x_m: float = 0.0
    """Sideways shift of the plate centre along world x (metres; three servos only)."""
    y_m: float = 0.0
    """Sideways shift along world y (metres; three servos only)."""
    yaw_rad: float = 0.0
    """Turn about the plate's normal (rad; three servos only)."""

    @property
    def tilt_rad(self) -> tuple[float, float]:
        """``(θx, θy)``."""
        return self.theta_x_rad, self.theta_y_rad


def tilt_rotation(theta_x: float, theta_y: float, yaw: float = 0.0) -> np.ndarray:
    """``Rx(θx) @ Ry(θy) @ Rz(yaw)``: plate frame to world frame."""
    cx, sx = math.cos(theta_x), math.sin(theta_x)
    cy, sy = math.cos(theta_y), math.sin(theta_y)
    cz, sz = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rx @ ry @ rz


def _horn_angle(d_out: float, d_up: float, horn: float, rod: float, sign: float) -> float | None:
    """Horn angle (rad) in a plane where the rod's far end is at ``(d_out, d_up)`` from the
    horn's axis: ``|(d_out, d_up) - horn (cos φ, sin φ)| = rod`` has the closed form
    ``φ = atan2(B, A) + sign · acos(C / hypot(A, B))``; None when out of reach."""
    a = 2.0 * horn * d_out
    b = 2.0 * horn * d_up
    c = d_out * d_out + d_up * d_up + horn * horn - rod * rod
    r = math.hypot(a, b)
    if r == 0.0 or abs(c) > r:
        return None
    return math.atan2(b, a) + sign * math.acos(c / r)


class Kinematics:
    """Exact inverse and Newton forward kinematics of one mechanism and its servos' range.

    Build it with :func:`kinematics`.
    """

    servo_count: int

    def __init__(self, mechanism: Mechanism, servos: Servos) -> None:
        self.mechanism = mechanism
        self.servos = servos
        self.servo_count = mechanism.servo_count
        self._direction = np.array(mechanism.direction, dtype=float)
        self._offset = np.array(mechanism.offset_deg, dtype=float)

    # --------------------------------------------------------------- the model angles
    def _model(self, theta_x: float, theta_y: float, height_m: float | None
               ) -> tuple[np.ndarray | None, int]:
        """Model angles (rad) of every servo, or (None, index of the servo out of reach)."""
        raise NotImplementedError

    @property
    def nominal_height_m(self) -> float:
        """Pose height of the level plate (0 for two servos)."""
        return 0.0

    def _to_servo(self, model_rad: np.ndarray) -> np.ndarray:
        return self._offset + self._direction * np.degrees(model_rad)

    def _from_servo(self, servo_deg: np.ndarray) -> np.ndarray:
        return np.radians((servo_deg - self._offset) / self._direction)

    # --------------------------------------------------------------- public
    def servo_angles(self, theta_x: float, theta_y: float, height_m: float | None = None, *,
                     check_range: bool = True) -> np.ndarray:
        """Servo commands (degrees, one per servo) that put the plate at tilt ``(θx, θy)`` rad
        and, for three servos, at ``height_m`` (default: the nominal height).

        Raises:
            OutOfReachError: the pose is out of the mechanism's reach, or (``check_range``)
                needs a command outside ``servos.range_deg``; a height given to a two-servo
                mechanism.
        """
        if not all(math.isfinite(v) for v in (theta_x, theta_y)) or (
                height_m is not None and not math.isfinite(height_m)):
            raise OutOfReachError(f"the pose must be finite, got tilt ({theta_x!r}, "
                                  f"{theta_y!r}), height {height_m!r}")
        model, bad = self._model(theta_x, theta_y, height_m)
        pose = _pose_text(theta_x, theta_y, height_m)
        if model is None:
            raise OutOfReachError(f"{pose} is out of reach of servo {bad + 1}'s horn and rod")
        servo = self._to_servo(model)
        if check_range:
            lo, hi = self.servos.range_deg
            for i, s in enumerate(servo):
                if not lo - 1e-9 <= s <= hi + 1e-9:
                    raise OutOfReachError(f"{pose} needs servo {i + 1} at {s:.2f}°, beyond "
                                          f"servos.range_deg [{lo:g}, {hi:g}]")
        return servo

    def level_servo_angles(self) -> np.ndarray:
        """The servo commands of the level plate at its nominal height (degrees)."""
        return self.servo_angles(0.0, 0.0)

    def plate_pose(self, servo_deg: np.ndarray | list[float] | tuple[float, ...]) -> PlatePose:
        """The plate pose the servo commands (degrees) give: forward kinematics.

        Raises:
            OutOfReachError: a count of angles other than the servo count, non-finite angles,
                or angles that no reachable pose gives.
        """
        servo = np.asarray(servo_deg, dtype=float)
        if servo.shape != (self.servo_count,) or not np.all(np.isfinite(servo)):
            raise OutOfReachError(f"plate_pose needs {self.servo_count} finite servo angles, "
                                  f"got {servo_deg!r}")
        return self._forward(self._from_servo(servo), servo)

    def _forward(self, target: np.ndarray, servo: np.ndarray) -> PlatePose:
        three = self.servo_count == 3
        x = np.array([0.0, 0.0, self.nominal_height_m]) if three else np.zeros(2)

        def f(v: np.ndarray) -> np.ndarray | None:
            model, _ = self._model(v[0], v[1], v[2] if three else None)
            return None if model is None else model - target

        # Newton with a finite-difference Jacobian; steps that leave the reachable set are
        # halved (the level plate is always reachable, so the first step can be shortened).
        r = f(x)
        if r is None:
            raise OutOfReachError("the level plate at its nominal height is out of reach")
        for _ in range(60):
            if np.max(np.abs(r)) < 1e-12:
                return self._pose(x)
            try:
                step = np.linalg.solve(self._jacobian(f, x, r), r)
            except (np.linalg.LinAlgError, OutOfReachError):
                break
            scale = 1.0
            while scale > 1e-6:
                candidate = x - scale * step
                rc = f(candidate)
                if rc is not None and np.max(np.abs(rc)) < np.max(np.abs(r)) * (1 - 1e-4 * scale) \
                        + 1e-15:
                    x, r = candidate, rc
                    break
                scale *= 0.5
            else:
                break
        if np.max(np.abs(r)) < 1e-9:
            return self._pose(x)
        raise OutOfReachError(f"servo angles ({', '.join(f'{s:.2f}' for s in servo)})° match "
                              f"no reachable plate pose of this mechanism")

    @staticmethod
    def _jacobian(f, x: np.ndarray, r: np.ndarray) -> np.ndarray:  # noqa: ANN001
        eps = 1e-7
        cols = []
        for k in range(len(x)):
            dx = np.zeros_like(x)
            dx[k] = eps
            hi, lo = f(x + dx), f(x - dx)
            if hi is not None and lo is not None:
                cols.append((hi - lo) / (2 * eps))
            elif hi is not None:
                cols.append((hi - r) / eps)
            elif lo is not None:
                cols.append((r - lo) / eps)
            else:
                raise OutOfReachError("the mechanism is at the edge of its reach")
        return np.column_stack(cols)

    def _pose(self, x: np.ndarray) -> PlatePose:
        return PlatePose(float(x[0]), float(x[1]))


def _pose_text(theta_x: float, theta_y: float, height_m: float | None) -> str:
    text = (f"tilt ({theta_x:.4f}, {theta_y:.4f}) rad = ({math.degrees(theta_x):.2f}, "
            f"{math.degrees(theta_y):.2f})°")
    return text if height_m is None else f"{text} at height {height_m:.4f} m"


class _Direct(Kinematics):
    def _model(self, theta_x: float, theta_y: float, height_m: float | None
               ) -> tuple[np.ndarray | None, int]:
        if height_m is not None:
            raise OutOfReachError("a two-servo plate has no height to command")
        return np.array([theta_x, theta_y]), -1

    def _forward(self, target: np.ndarray, servo: np.ndarray) -> PlatePose:
        return PlatePose(float(target[0]), float(target[1]))


class _Linkage(Kinematics):
    mechanism: LinkageMechanism

    def __init__(self, mechanism: LinkageMechanism, servos: Servos) -> None:
        super().__init__(mechanism, servos)
        self._arms = []
        for arm in mechanism.arms:
            e = np.array([math.cos(arm.horn_azimuth_rad), math.sin(arm.horn_azimuth_rad), 0.0])
            a = np.array(arm.attachment_m)
            # Level plate: horn horizontal, rod vertical below the attachment point.
            base = a - arm.horn_length_m * e - np.array([0.0, 0.0, arm.rod_length_m])
            self._arms.append((a, base, e, arm.horn_length_m, arm.rod_length_m))
        jac = self._jacobian(lambda v: self._model(v[0], v[1], None)[0], np.zeros(2),
                             np.zeros(2))
        if abs(np.linalg.det(jac)) < 1e-6:
            from ballplate.rigs.schema import RigError

            raise RigError("mechanism.arms cannot tilt both axes independently (the two rods "
                           "act on the same tilt direction): move one attachment")

    def _model(self, theta_x: float, theta_y: float, height_m: float | None
               ) -> tuple[np.ndarray | None, int]:
        if height_m is not None:
            raise OutOfReachError("a two-servo plate has no height to command")
        c = np.array([0.0, 0.0, self.mechanism.pivot_height_m])
        rot = tilt_rotation(theta_x, theta_y)
        out = np.empty(2)
        for i, (a, base, e, horn, rod) in enumerate(self._arms):
            d = rot @ (a - c) + c - base
            # The horn turns in the vertical plane of e: its end is horn·(cos φ e + sin φ z);
            # the sideways part of d only adds to the rod's length budget.
            along = float(d @ e)
            side2 = float(d @ d) - along * along - d[2] * d[2]
            eff = rod * rod - side2
            if eff <= 0:
                return None, i
            phi = _horn_angle(along, float(d[2]), horn, math.sqrt(eff), -1.0)
            if phi is None:
                return None, i
            out[i] = phi
        return out, -1


class _ThreeServo(Kinematics):
    mechanism: ThreeServoMechanism

    def __init__(self, mechanism: ThreeServoMechanism, servos: Servos) -> None:
        super().__init__(mechanism, servos)
        az = mechanism.arm_azimuths_rad()
        self._u = np.array([[math.cos(a), math.sin(a), 0.0] for a in az])
        self._t = np.array([[-math.sin(a), math.cos(a), 0.0] for a in az])
        self._p = mechanism.attachment_radius_m * self._u
        self._sign = 1.0 if mechanism.elbow == "in" else -1.0

    @property
    def nominal_height_m(self) -> float:
        return self.mechanism.nominal_height_m

    def joints(self, theta_x: float, theta_y: float, height_m: float | None = None
               ) -> tuple[np.ndarray, float, float, float]:
        """The rods' ball joints in the world frame (3×3, metres, origin at the servo axes'
        plane centre) and the plate's shift ``(x, y)`` and turn ``γ`` the arms impose.

        Each joint must stay in its arm's vertical plane (``t_i · P_i = 0``, three equations
        in ``x, y, γ``), solved by Newton's method from ``(0, 0, 0)``.
        """
        h = self.nominal_height_m if height_m is None else height_m
        m = tilt_rotation(theta_x, theta_y)
        x = y = g = 0.0
        for _ in range(50):
            cz, sz = math.cos(g), math.sin(g)
            rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
            drz = np.array([[-sz, -cz, 0.0], [cz, -sz, 0.0], [0.0, 0.0, 0.0]])
            world = (m @ rz @ self._p.T).T
            resid = self._t[:, 0] * x + self._t[:, 1] * y + np.einsum("ij,ij->i", self._t, world)
            if np.max(np.abs(resid)) < 1e-15:
                break
            dg = np.einsum("ij,ij->i", self._t, (m @ drz @ self._p.T).T)
            jac = np.column_stack([self._t[:, 0], self._t[:, 1], dg])
            dx, dy, ddg = np.linalg.solve(jac, resid)
            x, y, g = x - dx, y - dy, g - ddg
        cz, sz = math.cos(g), math.sin(g)
        rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
        joints = (m @ rz @ self._p.T).T + np.array([x, y, h])
        return joints, x, y, g

    def elbows(self, theta_x: float, theta_y: float, height_m: float | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Servo axes, horn-rod joints and ball joints in the world frame (each 3×3, metres,
        origin at the servo axes' plane centre).

        Raises:
            OutOfReachError: the pose is out of reach.
        """
        model, bad = self._model(theta_x, theta_y, height_m)
        if model is None:
            raise OutOfReachError(f"{_pose_text(theta_x, theta_y, height_m)} is out of reach "
                                  f"of servo {bad + 1}'s horn and rod")
        joints, *_ = self.joints(theta_x, theta_y, height_m)
        mech = self.mechanism
        bases = mech.base_radius_m * self._u
        horn = mech.arm_length_m * (np.cos(model)[:, None] * self._u
                                    + np.sin(model)[:, None] * np.array([0.0, 0.0, 1.0]))
        return bases, bases + horn, joints

    def _model(self, theta_x: float, theta_y: float, height_m: float | None
               ) -> tuple[np.ndarray | None, int]:
        mech = self.mechanism
        joints, *_ = self.joints(theta_x, theta_y, height_m)
        out = np.empty(3)
        for i in range(3):
            d_out = float(joints[i] @ self._u[i]) - mech.base_radius_m
            phi = _horn_angle(d_out, float(joints[i][2]), mech.arm_length_m, mech.rod_length_m,
                              self._sign)
            if phi is None:
                return None, i
            out[i] = phi
        return out, -1

    def _pose(self, x: np.ndarray) -> PlatePose:
        _, px, py, g = self.joints(x[0], x[1], x[2])
        return PlatePose(float(x[0]), float(x[1]), float(x[2]), float(px), float(py), float(g))


def kinematics(mechanism: Mechanism, servos: Servos) -> Kinematics:
    """The :class:`Kinematics` of a mechanism driven by ``servos``.

    Raises:
        RigError: a linkage whose rods cannot tilt both axes independently.
    """
    if isinstance(mechanism, DirectMechanism):
        return _Direct(mechanism, servos)
    if isinstance(mechanism, LinkageMechanism):
        return _Linkage(mechanism, servos)
    return _ThreeServo(mechanism, servos)


# ------------------------------------------------------------------ Project Moab's mapping
def moabian_to_tilt(pitch_deg: float, roll_deg: float) -> tuple[float, float]:
    """Moab's ``(pitch, roll)`` in degrees as the toolkit's tilt ``(θx, θy)`` in radians.

    In moabian, a positive pitch raises servo 3 and lowers servo 2 (the side of +x in its ball
    coordinates goes up), a positive roll raises servo 1 (+y goes up). With servo 1's arm at
    +y (``first_arm_azimuth = 90°``) that is ``θx = roll`` and ``θy = -pitch``.
    """
    return math.radians(roll_deg), -math.radians(pitch_deg)


def tilt_to_moabian(theta_x: float, theta_y: float) -> tuple[float, float]:
    """The inverse of :func:`moabian_to_tilt`: ``(pitch, roll)`` in degrees."""
    return -math.degrees(theta_y), math.degrees(theta_x)


def moabian_servo_angles(mechanism: ThreeServoMechanism, servos: Servos, pitch_deg: float,
                         roll_deg: float) -> np.ndarray:
    """Project Moab's own servo angles for a plate pitch and roll (degrees in, degrees out).

    The mapping of microsoft/moabian ``sw/hardware.py`` ``plate_angles_to_servo_positions``
    (commit 4298a6b4, MIT licence), written from the rig's numbers: each ball joint is taken
    to move only vertically, ``z = height ± sin(angle) · lever`` for the joint's lever arm about
    each axis (the two axes added, without the product terms), and each arm as a horn and a rod
    of equal length standing on the servo axis straight below the joint, so that
    ``servo = 180° - asin(z / (2 · arm))``; heights above the fully stretched arm are capped
    and the result is clipped to ``servos.range_deg``. It needs the geometry it assumes: rod
    length equal to the horn length, base radius equal to the attachment radius, servo 1 at
    +y, elbow "in", offsets 0 and directions +1.

    Raises:
        OutOfReachError: non-finite angles, or a mechanism unlike the one the mapping assumes.
    """
    if not (math.isfinite(pitch_deg) and math.isfinite(roll_deg)):
        raise OutOfReachError(f"pitch and roll must be finite, got ({pitch_deg!r}, "
                              f"{roll_deg!r})")
    m = mechanism
    if not (math.isclose(m.rod_length_m, m.arm_length_m) and math.isclose(
            m.base_radius_m, m.attachment_radius_m) and m.elbow == "in"
            and math.isclose(m.first_arm_azimuth_rad, math.pi / 2)
            and m.direction == (1, 1, 1) and m.offset_deg == (0.0, 0.0, 0.0)):
        raise OutOfReachError("the moabian mapping assumes rod length = arm length, base "
                              "radius = attachment radius, servo 1 at 90°, elbow 'in', "
                              "offsets 0 and directions +1; this mechanism differs")
    arm = m.arm_length_m
    radius = m.attachment_radius_m            # side / sqrt(3) in moabian's terms
    half_side = radius * math.sqrt(3) / 2
    sr, sp = math.sin(math.radians(roll_deg)), math.sin(math.radians(-pitch_deg))
    h = m.nominal_height_m
    mid = h - sr * radius / 2
    z = np.array([h + sr * radius, mid + sp * half_side, mid - sp * half_side])
    z = np.minimum(z, 2 * arm)
    angles = 180.0 - np.degrees(np.arcsin(z / (2 * arm)))
    return np.clip(angles, *servos.range_deg)
