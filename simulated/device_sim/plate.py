"""The plate scene the simulated device drives: :class:`ballplate.sim.physics.PlatePhysics`
stepped in real time, tilted by the servo angles mapped back through the calibration's
:meth:`ballplate.calibration.servo.ServoMap.servo_to_tilt`, and the ball episodes (a drop that
replays a simulator episode's parameters, a held ball, its release and removal).

The simulator is imported when a :class:`Plate` is made, never at import time (the device runs
without pybullet when ``physics`` is off).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import fields, replace
from typing import Any

__all__ = ["Plate", "direct_servo_to_tilt", "load_servo_to_tilt"]

ServoToTilt = Callable[..., tuple[float, float]]
"""(servo1_deg, servo2_deg[, servo3_deg]) -> (tilt_x_rad, tilt_y_rad)."""


def direct_servo_to_tilt(servo1_deg: float, servo2_deg: float) -> tuple[float, float]:
    """Fallback mapping when the calibration package is unavailable: a direct-drive gimbal."""
    return math.radians(servo1_deg), math.radians(servo2_deg)


def load_servo_to_tilt(path: str | None) -> ServoToTilt:
    """The servo map of the calibration file ``path`` (None: the simulated rig's).

    Raises:
        ImportError: the calibration package is not installed.
        CalibrationError: the file is missing or invalid.
    """
    from ballplate.calibration.file import default_calibration, load_calibration

    calibration = load_calibration(path) if path else default_calibration()
    return calibration.servo_map().servo_to_tilt


try:
    from ballplate.calibration.errors import CalibrationError as _CalibrationError

    _RANGE_ERRORS: tuple[type[BaseException], ...] = (ValueError, ArithmeticError,
                                                      _CalibrationError)
except ImportError:
    _RANGE_ERRORS = (ValueError, ArithmeticError)


class Plate:
    """The physics scene, stepped in real time, and the ball episodes."""

    def __init__(self, servo_to_tilt: ServoToTilt, physics: dict[str, Any] | None = None,
                 lost: Callable[[float, float], bool] | None = None) -> None:
        """``physics``: PhysicsParams fields of the plate (a rig's); ``lost(x, y)``: where the
        ball is lost (plate frame, metres) when that is not the square plate's edge (a round
        plate's rim)."""
        from ballplate.sim.physics import PhysicsParams, PlatePhysics

        self.params = PhysicsParams(**(physics or {}))
        self._lost = lost
        self.physics = PlatePhysics(self.params)
        self.servo_to_tilt = servo_to_tilt
        self.dt_s = self.physics.dt_s
        self.sim_time_s = 0.0
        self.episode = 0
        self.ball_present = False
        self.off_plate = False
        self.tilt_cmd = (0.0, 0.0)
        self.servo_gain: tuple[float, float] = (1.0, 1.0)
        self.servo_offset_rad: tuple[float, float] = (0.0, 0.0)
        self.held = False
        self._servo_deg: tuple[float, ...] | None = None
        self.physics.reset((0.0, 0.0), 0.0)

    def drop(self, x_m: float, y_m: float, vx_mps: float, vy_mps: float, height_m: float,
             physics: dict[str, Any] | None = None,
             servo_gain: tuple[float, float] = (1.0, 1.0),
             servo_offset_rad: tuple[float, float] = (0.0, 0.0), hold: bool = False) -> int:
        """Release a ball; ``physics`` changes PhysicsParams fields from here on (the ball,
        its contact, the servo speed at the plate), ``servo_gain``/``servo_offset_rad`` are
        the linkage's scale and trim error (achieved tilt = gain × commanded + offset), as in
        the simulator's episode parameters. ``hold``: the scene stands still, the ball at its
        release point, until :meth:`release` (a hand letting go once the camera has it).

        Raises:
            ValueError: an unknown physics parameter, a bad linkage error, or a drop point off
                the plate.
        """
        from ballplate.sim.physics import PhysicsParams

        tilt = self.physics.tilt()
        offset = self.params.mount_offset_rad
        params = self.params
        if physics:
            known = {f.name for f in fields(PhysicsParams)}
            unknown = sorted(set(physics) - known)
            if unknown:
                raise ValueError(f"unknown physics parameter(s) {unknown}; known: {sorted(known)}")
            params = replace(self.params, **{k: tuple(v) if isinstance(v, list) else v
                                             for k, v in physics.items()})
        gain = tuple(float(v) for v in servo_gain)
        trim = tuple(float(v) for v in servo_offset_rad)
        if len(gain) != 2 or len(trim) != 2 or not all(
                math.isfinite(v) for v in gain + trim) or not all(v > 0 for v in gain):
            raise ValueError(f"servo_gain must be two positive numbers and servo_offset_rad two "
                             f"finite angles, got {servo_gain!r}, {servo_offset_rad!r}")
        half = params.plate_half_size_m
        if not all(math.isfinite(v) for v in (x_m, y_m, vx_mps, vy_mps, height_m)):
            raise ValueError(f"the drop point, velocity and height must be finite, got "
                             f"({x_m}, {y_m}), ({vx_mps}, {vy_mps}), {height_m}")
        if not (abs(x_m) < half and abs(y_m) < half and height_m >= 0):
            raise ValueError(f"drop point ({x_m}, {y_m}) must lie on the plate (|x|,|y| < {half}) "
                             f"and height_m ({height_m}) must be >= 0")
        if params != self.params:
            self.physics.configure(params)
            self.params = params
            self.dt_s = self.physics.dt_s
        self.servo_gain, self.servo_offset_rad = gain, trim
        self._servo_deg = None  # re-map the held servo angles through the new linkage error
        self.physics.reset((x_m, y_m), height_m, (vx_mps, vy_mps),
                           (tilt[0] - offset[0], tilt[1] - offset[1]))
        self.physics.set_tilt(*self.tilt_cmd)
        self.episode += 1
        self.ball_present = True
        self.off_plate = False
        self.held = bool(hold)
        return self.episode

    def release(self) -> bool:
        """Let a held ball go (its start velocity from now); False when none was held."""
        was_held, self.held = self.held, False
        return was_held

    def remove(self) -> None:
        """Take the ball out of the scene (the camera sees none)."""
        self.ball_present = False
        self.held = False

    def set_servos(self, servo_deg: tuple[float, ...]) -> None:
        """Where the servo horns are (deg); the plate follows through the linkage, and stops
        where the mechanism cannot reach."""
        if servo_deg == self._servo_deg:
            return
        self._servo_deg = servo_deg
        try:
            tx, ty = self.servo_to_tilt(*servo_deg)
        except _RANGE_ERRORS:
            return  # out of the mechanism's reach (ServoRangeError): the linkage stops there
        (gx, gy), (ox, oy) = self.servo_gain, self.servo_offset_rad
        self.tilt_cmd = (gx * tx + ox, gy * ty + oy)
        self.physics.set_tilt(*self.tilt_cmd)

    def advance_to(self, t_s: float) -> bool:
        """Step the scene up to ``t_s`` (seconds since start); True when it moved on a step."""
        n = int((t_s - self.sim_time_s) / self.dt_s)
        if n <= 0:
            return False
        if self.held:  # the scene waits for release; its state is published as it is
            self.sim_time_s += n * self.dt_s
            return True
        if n > 48:  # more than 0.2 s behind (the process was descheduled): do not catch up
            self.sim_time_s = t_s - 48 * self.dt_s
            n = 48
        self.physics.step(n)
        self.sim_time_s += n * self.dt_s
        if self.ball_present and not self.off_plate:
            ball = self.physics.ball_state()
            if ball.off_plate or (self._lost is not None
                                  and self._lost(*ball.position_plate_m[:2])):
                self.off_plate = True
        return True

    def snapshot(self) -> dict[str, Any]:
        """The ball and the tilt, for the status reply."""
        b = self.physics.ball_state()
        return {"position_world_m": [float(v) for v in b.position_world_m],
                "velocity_world_mps": [float(v) for v in b.velocity_world_mps],
                "position_plate_m": [float(v) for v in b.position_plate_m],
                "velocity_plate_mps": [float(v) for v in b.velocity_plate_mps],
                "tilt_rad": list(self.physics.tilt())}

    def close(self) -> None:
        """Release the physics scene."""
        self.physics.close()

