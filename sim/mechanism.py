"""The three-servo mechanism in the simulator: each servo's own dynamics, and the plate pose
that their angles give (the rig's forward kinematics) at every physics step.

A two-servo rig keeps the environment's per-axis servo model (:meth:`BallPlateEnv._servo_tilt`
and PyBullet's speed-limited joints). A three-servo rig (``mechanism.kind = "three-servo"``)
goes through :class:`ServoDrive` instead:

1. the commanded tilt becomes servo commands the way the rig's device computes them
   (:func:`ballplate.rigs.device_servo_angles`: the exact inverse kinematics, or Moab's own
   ``plate_angles_to_servo_positions``), clipped to ``servos.range_deg``;
2. each command is rounded to the servo's resolution (``resolution_deg``: whole degrees on the
   Moab) and held inside its deadband (``deadband_deg``): a servo moves only when the new
   command differs from the one it holds by at least that much;
3. each servo turns towards its command at its top speed (``speed_rad_per_s`` at the horn);
4. the servo angles give the plate's tilt and height by forward kinematics
   (:class:`FastThreeServo`, the same geometry as :func:`ballplate.rigs.rig_kinematics` solved in
   plain floats, warm-started from the last pose) and the physics moves the plate there
   (:meth:`ballplate.sim.physics.PlatePhysics.drive_pose`).

The plate's small sideways shift and turn about its normal that the arms impose are computed
(:meth:`ServoDrive.state`) but not applied to the PyBullet plate: on the Moab they reach 3.3 mm
and 2.0° at ±15° about both axes at once (the turn about the normal does not move a ball; the
shift moves the plate under it by a few millimetres), while the height changes by up to 6 mm
over the ±22° square under moabian's mapping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.rigs import (
    OutOfReachError,
    PlatePose,
    Rig,
    ThreeServoMechanism,
    device_servo_angles,
)

__all__ = ["FastThreeServo", "ServoDrive", "ServoState"]

_TWO_PI_3 = 2.0 * math.pi / 3.0
_BIND_BISECTIONS = 8
"""Bisections of a step that leaves the reach (the servos stop within 1/256 of it)."""


class FastThreeServo:
    """Inverse and forward kinematics of a three-servo mechanism in plain floats.

    The geometry is :class:`ballplate.rigs.kinematics` ``_ThreeServo``'s (each ball joint kept
    in its arm's vertical plane by a sideways shift and a turn of the plate, the horn angle in
    closed form); the forward kinematics is Newton's method warm-started from the previous pose,
    which at a physics step's servo motion converges in one or two iterations.
    """

    def __init__(self, mechanism: ThreeServoMechanism) -> None:
        m = mechanism
        self.mechanism = m
        az = m.arm_azimuths_rad()
        self._cos = [math.cos(a) for a in az]
        self._sin = [math.sin(a) for a in az]
        self._r = m.attachment_radius_m
        self._base = m.base_radius_m
        self._horn = m.arm_length_m
        self._rod = m.rod_length_m
        self._sign = 1.0 if m.elbow == "in" else -1.0
        self._dir = [float(d) for d in m.direction]
        self._off = [float(o) for o in m.offset_deg]
        self.nominal_height_m = m.nominal_height_m
        self._last = [0.0, 0.0, m.nominal_height_m]
        self._prev = list(self._last)
        self._shift = (0.0, 0.0, 0.0)
        self._jac_inv: list[list[float]] | None = None

    # ------------------------------------------------------------------ inverse
    def model_angles(self, theta_x: float, theta_y: float, height_m: float
                     ) -> list[float] | None:
        """Horn angles (rad) of the three arms for a pose, or None out of reach; also keeps the
        plate's shift and turn of that pose (:attr:`shift`)."""
        cx, sx, cy, sy = math.cos(theta_x), math.sin(theta_x), math.cos(theta_y), math.sin(theta_y)
        # R = Rx(θx) Ry(θy): the columns used are R e_x and R e_y.
        m00, m01 = cy, 0.0
        m10, m11 = sx * sy, cx
        m20, m21 = -cx * sy, sx
        r = self._r
        ca, sa = self._cos, self._sin
        # Warm start from the last pose's shift and turn (a fraction of a millimetre and degree
        # away at a physics step): one or two Newton steps instead of four.
        x, y, g = self._shift
        for _ in range(20):
            res = []
            jac = []
            cg, sg = math.cos(g), math.sin(g)
            for i in range(3):
                # The arm's attachment direction turned by γ: (cos(a_i + γ), sin(a_i + γ)).
                ang_c = ca[i] * cg - sa[i] * sg
                ang_s = sa[i] * cg + ca[i] * sg
                wx = r * (m00 * ang_c + m01 * ang_s)
                wy = r * (m10 * ang_c + m11 * ang_s)
                # t_i = (-sin a_i, cos a_i, 0)
                res.append(-sa[i] * (x + wx) + ca[i] * (y + wy))
                dwx = r * (-m00 * ang_s + m01 * ang_c)
                dwy = r * (-m10 * ang_s + m11 * ang_c)
                jac.append((-sa[i], ca[i], -sa[i] * dwx + ca[i] * dwy))
            if max(abs(v) for v in res) < 1e-14:
                break
            if _ == 19:
                return None
            dx, dy, dg = _solve3(jac, res)
            x, y, g = x - dx, y - dy, g - dg
        self._shift = (x, y, g)
        out = []
        horn, rod, base, sign = self._horn, self._rod, self._base, self._sign
        cg, sg = math.cos(g), math.sin(g)
        for i in range(3):
            ang_c = ca[i] * cg - sa[i] * sg
            ang_s = sa[i] * cg + ca[i] * sg
            jx = x + r * (m00 * ang_c + m01 * ang_s)
            jy = y + r * (m10 * ang_c + m11 * ang_s)
            jz = height_m + r * (m20 * ang_c + m21 * ang_s)
            d_out = jx * ca[i] + jy * sa[i] - base
            a = 2.0 * horn * d_out
            b = 2.0 * horn * jz
            cc = d_out * d_out + jz * jz + horn * horn - rod * rod
            rr = math.hypot(a, b)
            if rr == 0.0 or abs(cc) > rr:
                return None
            out.append(math.atan2(b, a) + sign * math.acos(cc / rr))
        return out

    def servo_angles(self, theta_x: float, theta_y: float, height_m: float | None = None
                     ) -> list[float] | None:
        """Servo commands (degrees) of a pose (the rig's convention), None out of reach."""
        h = self.nominal_height_m if height_m is None else height_m
        model = self.model_angles(theta_x, theta_y, h)
        if model is None:
            return None
        return [o + d * math.degrees(a) for o, d, a in zip(self._off, self._dir, model,
                                                          strict=True)]

    # ------------------------------------------------------------------ forward
    def pose(self, servo_deg: list[float] | tuple[float, ...], tol_rad: float = 1e-10,
             extrapolate: bool = False) -> tuple[float, float, float]:
        """``(θx, θy, height)`` of the servo angles (degrees), warm-started from the last call
        (``extrapolate``: from the last pose plus the last change, for servos that keep moving
        at a steady speed).

        Raises:
            OutOfReachError: no reachable pose gives these angles.
        """
        target = [math.radians((s - o) / d) for s, o, d in zip(servo_deg, self._off, self._dir,
                                                                strict=True)]
        last = self._last
        if extrapolate:
            x = [2.0 * a - b for a, b in zip(last, self._prev, strict=True)]
        else:
            x = list(last)
        for start in (x, [0.0, 0.0, self.nominal_height_m]):
            x = self._newton(list(start), target, tol_rad)
            if x is not None:
                self._prev, self._last = self._last, x
                return x[0], x[1], x[2]
            self._jac_inv = None
        raise OutOfReachError(f"servo angles ({', '.join(f'{s:.2f}' for s in servo_deg)})° "
                              f"match no reachable plate pose of this mechanism")

    def _newton(self, x: list[float], target: list[float], tol_rad: float
                ) -> list[float] | None:
        """Chord-Newton from ``x``: the Jacobian is kept between calls and renewed where it
        stops converging fast; halved steps where a full one leaves the reach. None: failed."""
        err_before = math.inf
        base: list[float] | None = None  # the last point that was in reach, and its step
        step = (0.0, 0.0, 0.0)
        scale = 1.0
        for _ in range(60):
            model = self.model_angles(x[0], x[1], x[2])
            if model is None:
                if base is None or scale < 1e-3:
                    return None
                scale *= 0.5  # the full step left the reach: half of it
                x = [base[k] - scale * step[k] for k in range(3)]
                continue
            r0, r1, r2 = (m - t for m, t in zip(model, target, strict=True))
            err = max(abs(r0), abs(r1), abs(r2))
            if err < tol_rad:
                return x
            if err > 0.3 * err_before:
                self._jac_inv = None
            if self._jac_inv is None:
                self._jac_inv = self._jacobian_inverse(x, model)
            err_before = err
            (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._jac_inv
            step = (j00 * r0 + j01 * r1 + j02 * r2, j10 * r0 + j11 * r1 + j12 * r2,
                    j20 * r0 + j21 * r1 + j22 * r2)
            base, scale = x, 1.0
            x = [x[k] - step[k] for k in range(3)]
        return None

    def refresh_jacobian(self) -> None:
        """Recompute the Newton Jacobian at the next :meth:`pose` (after a large move)."""
        self._jac_inv = None

    def _jacobian_inverse(self, x: list[float], model: list[float]) -> list[list[float]]:
        eps = 1e-7
        cols = []
        for k in range(3):
            hi = list(x)
            hi[k] += eps
            mh = self.model_angles(*hi)
            lo = list(x)
            lo[k] -= eps
            ml = self.model_angles(*lo)
            if mh is not None and ml is not None:
                cols.append([(a - b) / (2 * eps) for a, b in zip(mh, ml, strict=True)])
            elif mh is not None:
                cols.append([(a - b) / eps for a, b in zip(mh, model, strict=True)])
            elif ml is not None:
                cols.append([(b - a) / eps for a, b in zip(ml, model, strict=True)])
            else:
                raise OutOfReachError("the mechanism is at the edge of its reach")
        return np.linalg.inv(np.array(cols).T).tolist()

    def set_start(self, pose: tuple[float, float, float]) -> None:
        """Warm-start the next :meth:`pose` from this pose, forgetting everything else (an
        episode's poses depend on that episode only)."""
        self._last = list(pose)
        self._prev = list(pose)
        self._jac_inv = None
        self._shift = (0.0, 0.0, 0.0)

    @property
    def shift(self) -> tuple[float, float, float]:
        """The plate's sideways shift ``(x, y)`` (metres) and turn ``γ`` (rad) of the last pose
        solved."""
        return self._shift


def _solve3(a: list[tuple[float, float, float]], b: list[float]) -> tuple[float, float, float]:
    """Solve the 3×3 system ``a x = b`` by Cramer's rule (rows of ``a``)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    det = (a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20)
           + a02 * (a10 * a21 - a11 * a20))
    b0, b1, b2 = b
    d0 = (b0 * (a11 * a22 - a12 * a21) - a01 * (b1 * a22 - a12 * b2)
          + a02 * (b1 * a21 - a11 * b2))
    d1 = (a00 * (b1 * a22 - a12 * b2) - b0 * (a10 * a22 - a12 * a20)
          + a02 * (a10 * b2 - b1 * a20))
    d2 = (a00 * (a11 * b2 - b1 * a21) - a01 * (a10 * b2 - b1 * a20)
          + b0 * (a10 * a21 - a11 * a20))
    return d0 / det, d1 / det, d2 / det


@dataclass
class ServoState:
    """One instant of the three servos, what :meth:`ServoDrive.state` reports."""

    commanded_deg: tuple[float, float, float]
    """What the device sent (before the servo's rounding and deadband)."""
    held_deg: tuple[float, float, float]
    """The command each servo is turning to (rounded, inside its deadband)."""
    position_deg: tuple[float, float, float]
    """Where each servo is."""
    pose: PlatePose
    """The plate pose those positions give (tilt, height; shift and turn as computed)."""


class ServoDrive:
    """Three servos with their own speed, deadband, resolution and range, and the plate pose
    they give.

    ``command(θx, θy)`` is what the host sends; ``advance(dt)`` moves the servos for one physics
    step and returns the plate's ``(θx, θy, lift)``, ``lift`` being the height of the tilt axes
    above their level height (metres).
    """

    def __init__(self, rig: Rig) -> None:
        if not isinstance(rig.mechanism, ThreeServoMechanism):
            raise ValueError(f"ServoDrive needs a three-servo rig, got {rig.mechanism.kind!r} "
                             f"({rig.name})")
        self.rig = rig
        self.kin = FastThreeServo(rig.mechanism)
        self._lo, self._hi = rig.servos.range_deg
        self.speed_deg_per_s = math.degrees(rig.servos.speed_rad_per_s)
        self.deadband_deg = rig.servos.deadband_deg
        self.resolution_deg = rig.servos.resolution_deg
        level = device_servo_angles(rig, 0.0, 0.0)
        self._level = tuple(float(v) for v in level)
        self._commanded = list(self._level)
        self._held = list(self._level)
        self._position = list(self._level)
        self._pose = (0.0, 0.0, 0.0)
        self._moving = False

    def configure(self, speed_rad_per_s: float, deadband_rad: float, resolution_rad: float
                  ) -> None:
        """This episode's servo speed (rad/s at the horn), deadband and resolution (radians at
        the servo; 0: none, continuous)."""
        self.speed_deg_per_s = math.degrees(speed_rad_per_s)
        self.deadband_deg = math.degrees(deadband_rad)
        # Whole degrees stay whole degrees: radians(1) turned back is 1.0 to 1e-12.
        self.resolution_deg = round(math.degrees(resolution_rad), 9)

    def device_command(self, theta_x: float, theta_y: float) -> list[float] | None:
        """The servo commands the rig's device sends for a tilt (degrees), clipped to the
        servos' range; None when the exact mechanism cannot reach it."""
        try:
            servo = device_servo_angles(self.rig, theta_x, theta_y)
        except OutOfReachError:
            servo = self.kin.servo_angles(theta_x, theta_y)
            if servo is None:
                return None
        return [min(max(float(v), self._lo), self._hi) for v in servo]

    def command(self, theta_x: float, theta_y: float, force: bool = False) -> None:
        """The host commands a tilt: each servo takes the command rounded to its resolution,
        and moves to it only when it differs from its held command by at least its deadband
        (``force``: regardless, at reset). A tilt out of reach keeps the last command."""
        servo = self.device_command(theta_x, theta_y)
        if servo is None:
            return
        q, db = self.resolution_deg, self.deadband_deg
        for i, s in enumerate(servo):
            if q > 0.0:
                s = min(max(round(s / q) * q, self._lo), self._hi)
            self._commanded[i] = servo[i]
            if force or abs(s - self._held[i]) >= db:
                self._held[i] = s

    def reset(self, theta_x: float, theta_y: float) -> tuple[float, float, float]:
        """Put the servos at the command of a tilt, settled; returns the pose."""
        self.command(theta_x, theta_y, force=True)
        self._position = list(self._held)
        self._moving = False
        self.kin.set_start((0.0, 0.0, self.kin.nominal_height_m))
        self._pose = self._solve()
        return self._pose

    def advance(self, dt_s: float) -> tuple[float, float, float]:
        """Move each servo towards its held command for ``dt_s`` at its top speed; the plate's
        ``(θx, θy, lift)`` at the end."""
        reach = self.speed_deg_per_s * dt_s
        was_moving = self._moving
        moved = False
        pos, held = self._position, self._held
        before = list(pos)
        for i in range(3):
            d = held[i] - pos[i]
            if d != 0.0:
                pos[i] = held[i] if abs(d) <= reach else pos[i] + math.copysign(reach, d)
                moved = True
        if moved:
            # While the servos move a pose to 1e-6 rad of horn angle is plenty (a physics step
            # moves them by up to 3e-2 rad); once they stop, it is solved to 1e-11.
            settled = pos[0] == held[0] and pos[1] == held[1] and pos[2] == held[2]
            try:
                self._pose = self._solve(1e-11 if settled else 1e-6, was_moving and not settled)
            except OutOfReachError:
                # Commands clipped one by one (the Moab's) can ask for angles no pose has. The
                # servos still push towards them: each turns as far as the rods let it, and the
                # plate goes where they stop (at the edge of the reach), not where it was.
                self._pose = self._bind(before, list(pos))
                return self._pose
            self._moving = not settled
        return self._pose

    def _bind(self, before: list[float], goal: list[float]) -> tuple[float, float, float]:
        """The servos moved from ``before`` (a reachable set of angles) towards ``goal`` (out
        of reach) as far as the mechanism allows: first all together (the largest reachable
        fraction of the step, by bisection), then each servo on its own towards its share, so
        the plate slides along the edge of its reach towards the command. Returns the pose."""
        kin = self.kin
        start = self._last_pose_abs()

        def reachable(angles: list[float]) -> tuple[float, float, float] | None:
            kin.set_start(start)
            try:
                return kin.pose(angles, 1e-9)
            except OutOfReachError:
                return None

        best, best_pose = list(before), start
        lo, hi = 0.0, 1.0
        for _ in range(_BIND_BISECTIONS):
            mid = 0.5 * (lo + hi)
            trial = [b + mid * (g - b) for b, g in zip(before, goal, strict=True)]
            found = reachable(trial)
            if found is None:
                hi = mid
            else:
                lo, best, best_pose = mid, trial, found
        for i in range(3):
            if goal[i] == best[i]:
                continue
            lo, hi = 0.0, 1.0
            base = best[i]
            for _ in range(_BIND_BISECTIONS // 2):
                mid = 0.5 * (lo + hi)
                trial = list(best)
                trial[i] = base + mid * (goal[i] - base)
                found = reachable(trial)
                if found is None:
                    hi = mid
                else:
                    lo, best, best_pose = mid, trial, found
        self._position = best
        kin.set_start(best_pose)
        self._moving = False
        tx, ty, h = best_pose
        return tx, ty, h - kin.nominal_height_m

    def _last_pose_abs(self) -> tuple[float, float, float]:
        tx, ty, lift = self._pose
        return tx, ty, lift + self.kin.nominal_height_m

    def _solve(self, tol_rad: float = 1e-11, extrapolate: bool = False
               ) -> tuple[float, float, float]:
        tx, ty, h = self.kin.pose(self._position, tol_rad, extrapolate)
        return tx, ty, h - self.kin.nominal_height_m

    @property
    def positions_deg(self) -> tuple[float, float, float]:
        """Where the servos are (degrees)."""
        return tuple(self._position)  # type: ignore[return-value]

    @property
    def held_deg(self) -> tuple[float, float, float]:
        """The commands the servos turn to (rounded, inside their deadband; degrees)."""
        return tuple(self._held)  # type: ignore[return-value]

    def state(self) -> ServoState:
        """The servos and the plate pose now."""
        tx, ty, lift = self._pose
        x, y, g = self.kin.shift
        pose = PlatePose(tx, ty, lift + self.kin.nominal_height_m, x, y, g)
        return ServoState(tuple(self._commanded), tuple(self._held),  # type: ignore[arg-type]
                          tuple(self._position), pose)  # type: ignore[arg-type]
