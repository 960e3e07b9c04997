"""The device side of a rig: what the simulated device's servos and plate are when it is told
``--rig NAME|FILE`` (:class:`RigDevice`).

- The servo count is the rig's (2 or 3): the device announces it at the handshake.
- The protocol carries horn angles relative to the servo's centre; a rig's servo commands are in
  its own convention (``servos.range_deg``: ``rig`` ±80°, Moab's absolute 90..160°). The centre
  is the middle of the rig's range (:func:`ballplate.calibration.servo.rig_servo_centre_deg`,
  the host's side of the same convention), so a command on the wire is ``rig command − centre``.
- Each servo has the rig's top speed, deadband (the horn holds still until the command moves
  further than this from where it last settled) and resolution (commands rounded to multiples of
  it, in the rig's convention: Moab's whole degrees).
- The plate pose is the rig's forward kinematics (``rig_kinematics(rig).plate_pose``) of where
  the horns are; the scene is :class:`ballplate.sim.physics.PlatePhysics`, which takes a tilt
  (the pose's height and sideways shift are not simulated by it on this base).
- A round plate loses the ball once its centre is further than ``plate.ball_lost_beyond_m``
  from the plate centre; a square one once ``|x|`` or ``|y|`` is.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["RigDevice", "ServoModel"]


class ServoModel:
    """One hobby servo: top speed, deadband and command resolution (degrees, the rig's own
    convention)."""

    def __init__(self, speed_deg_per_s: float, deadband_deg: float, resolution_deg: float,
                 start_deg: float) -> None:
        self.speed_deg_per_s = speed_deg_per_s
        self.deadband_deg = deadband_deg
        self.resolution_deg = resolution_deg
        self.goal_deg = start_deg
        self.position_deg = start_deg

    def command(self, deg: float) -> None:
        """The pulse width the servo reads now, as an angle."""
        if self.resolution_deg > 0:
            deg = round(deg / self.resolution_deg) * self.resolution_deg
        if abs(deg - self.goal_deg) > self.deadband_deg:
            self.goal_deg = deg

    def advance(self, dt_s: float) -> float:
        """Move towards the goal for ``dt_s``; returns where the horn is."""
        step = self.speed_deg_per_s * max(dt_s, 0.0)
        d = self.goal_deg - self.position_deg
        self.position_deg += max(-step, min(step, d))
        return self.position_deg


class RigDevice:
    """The rig as the simulated device sees it: servo count, servo models, pose mapping, where
    the ball is lost.

    Raises:
        RigError: the rig name or file is not a valid rig (one line).
    """

    def __init__(self, name_or_path: str) -> None:
        from ballplate.calibration.servo import rig_servo_centre_deg
        from ballplate.rigs import load_rig, rig_kinematics

        self.rig = load_rig(name_or_path)
        self.kinematics = rig_kinematics(self.rig)
        self.servo_count = self.rig.servo_count
        self.centre_deg = rig_servo_centre_deg(self.rig)
        servos = self.rig.servos
        level = [float(v) for v in self.kinematics.level_servo_angles()]
        self.servos = [ServoModel(math.degrees(servos.speed_rad_per_s), servos.deadband_deg,
                                  servos.resolution_deg, v) for v in level]

    def level_wire_deg(self) -> tuple[float, ...]:
        """The level plate's servo angles as the protocol carries them (relative to centre)."""
        return tuple(s.position_deg - self.centre_deg for s in self.servos)

    def command(self, channel: int, wire_deg: float) -> None:
        """What the firmware writes to servo ``channel`` (degrees relative to centre)."""
        self.servos[channel].command(wire_deg + self.centre_deg)

    def advance(self, dt_s: float) -> tuple[float, ...]:
        """Move every horn on by ``dt_s``; returns where they are (the rig's degrees)."""
        return tuple(s.advance(dt_s) for s in self.servos)

    def tilt(self, servo_deg: tuple[float, ...]) -> tuple[float, float] | None:
        """The plate tilt ``(θx, θy)`` rad the horn angles (the rig's degrees) give, or None
        where no reachable pose gives them (the linkage stops there)."""
        from ballplate.rigs import OutOfReachError

        try:
            return self.kinematics.plate_pose(list(servo_deg)).tilt_rad
        except OutOfReachError:
            return None

    def physics_overrides(self) -> dict[str, Any]:
        """PhysicsParams fields of the rig's plate, ball and contact (the scene's plate is a
        square of half side ``plate.size_m``; a round one is cut at its rim by :meth:`lost`)."""
        rig = self.rig
        return {"plate_half_size_m": rig.plate.size_m, "plate_thickness_m": rig.plate.thickness_m,
                "plate_mass_kg": rig.plate.mass_kg, "ball_radius_m": rig.ball.radius_m,
                "ball_mass_kg": rig.ball.mass_kg, "ball_hollow": rig.ball.hollow,
                "lateral_friction": rig.contact.lateral_friction,
                "rolling_friction": rig.contact.rolling_friction_m,
                "spinning_friction": rig.contact.spinning_friction_m,
                "restitution": rig.contact.restitution}

    def lost(self, x_m: float, y_m: float) -> bool:
        """True when a ball centre at ``(x, y)`` (plate frame) is past where the rig loses it."""
        edge = self.rig.plate.ball_lost_beyond_m or self.rig.plate.size_m
        if self.rig.plate.shape == "round":
            return math.hypot(x_m, y_m) > edge
        return max(abs(x_m), abs(y_m)) > edge
