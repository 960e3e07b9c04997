"""The guided servo calibration: levelling, mounting signs and gains, asking a person at the rig.

- :func:`guided_servo_procedure`: the interactive procedure itself, over two callables (move the
  servos, ask the person); pure logic, testable with a scripted person.
- :class:`_HeldSetpoint`: the keep-alive thread that resends the newest set-point while the
  person thinks, so the device's watchdog stays fed and its telemetry is drained.
- :func:`guided_servo_over_link`: the wiring to a device (real, or ``ballplate-device-sim``)
  over a pyserial URL: link limits from the calibration, armed, levelled on exit.
- :func:`guided_rig_servo_procedure` and :func:`guided_rig_servo_over_link`: the same for a rig
  file of any mechanism, three servos included (:class:`~ballplate.calibration.servo.RigServoMap`):
  each arm's direction, then the plate levelled **arm by arm** (the step Moab owners ask for
  most: a spirit level along each arm in turn), giving per-arm direction and offset. The rig is
  checked (``ballplate.rigs.check_rig``: reach of its tilt limit, arms that collide, markers off
  a round plate) before anything moves.

``ballplate-calibrate servo --guided [--port URL]`` runs it; the command does the printing.
Imports ``ballplate.firmware_protocol`` only when a link is opened.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.servo import RigServoMap, ServoCalibration, ServoMap

__all__ = ["arm_points", "guided_rig_servo_over_link", "guided_rig_servo_procedure",
           "guided_servo_over_link", "guided_servo_procedure"]

logger = logging.getLogger(__name__)


def guided_servo_procedure(calibration: ServoCalibration,
                           send: Callable[[float, float], None], ask: Callable[[str], str],
                           say: Callable[[str], None] = print, step_deg: float = 0.5,
                           test_tilt_rad: float = 0.1, max_nudges: int = 200
                           ) -> ServoCalibration:
    """Level, sign and gain calibration of the servos, asking a person at the rig.

    ``calibration`` is the starting :class:`~ballplate.calibration.servo.ServoCalibration`
    (mechanism and geometry), ``send(servo1_deg, servo2_deg)`` moves the servos,
    ``ask(prompt)`` returns the person's answer, ``say(text)`` tells the person something.
    Returns the calibrated ServoCalibration.

    Raises:
        CalibrationError: a servo was not levelled after ``max_nudges`` answers.
    """
    cal = calibration
    say("Levelling: put a spirit level on the plate. Answer + or - to nudge a servo by "
        f"{step_deg}°, a number to nudge by that many degrees, or nothing when level.")
    for axis, name in ((0, "servo 1 (θx: the +y/-y edges)"), (1, "servo 2 (θy: the +x/-x "
                                                                  "edges)")):
        for _ in range(max_nudges):
            send(*ServoMap(cal).tilt_to_servo(0.0, 0.0))
            answer = ask(f"{name}: zero at {cal.zero_offset_deg[axis]:+.2f}°; level? ").strip()
            if not answer:
                break
            if answer in ("+", "-"):
                delta = step_deg if answer == "+" else -step_deg
            else:
                try:
                    delta = float(answer)
                except ValueError:
                    say("answer +, -, a number of degrees, or nothing")
                    continue
            zero = list(cal.zero_offset_deg)
            zero[axis] += delta
            try:
                cal = replace(cal, zero_offset_deg=(zero[0], zero[1]))
            except CalibrationError as exc:
                say(f"not possible: {exc}")
        else:
            raise CalibrationError(f"{name} was not levelled after {max_nudges} nudges: check "
                                   f"that the servo moves, then start again")
    checks = ((0, (test_tilt_rad, 0.0), "Did the +y edge go UP?"),
              (1, (0.0, test_tilt_rad), "Did the +x edge go DOWN?"))
    for axis, tilt, question in checks:
        send(*ServoMap(cal).tilt_to_servo(*tilt))
        answer = ask(f"Commanded {math.degrees(test_tilt_rad):.1f}° about "
                     f"{'x' if axis == 0 else 'y'}. {question} [y/n] ").strip().lower()
        if answer.startswith("n"):
            sign = list(cal.sign)
            sign[axis] = -sign[axis]
            cal = replace(cal, sign=(sign[0], sign[1]))
            say(f"servo {axis + 1} sign flipped to {sign[axis]:+d}")
        send(*ServoMap(cal).tilt_to_servo(*tilt))
        answer = ask("Measured tilt in degrees (inclinometer or phone), nothing to skip: ")
        if answer.strip():
            try:
                measured = abs(float(answer))
            except ValueError:
                say("not a number; gain left unchanged")
                continue
            if measured > 0:
                gain = list(cal.gain)
                gain[axis] *= math.degrees(test_tilt_rad) / measured
                try:
                    cal = replace(cal, gain=(gain[0], gain[1]))
                    say(f"servo {axis + 1} gain now {gain[axis]:.3f}")
                except CalibrationError as exc:
                    say(f"gain not changed: {exc}")
    send(*ServoMap(cal).tilt_to_servo(0.0, 0.0))
    return cal


def arm_points(servo_map: RigServoMap) -> list[tuple[float, float]]:
    """Per servo, the point on the plate's rim (plate frame, metres) that the servo raises most:
    where a person puts the end of the spirit level for that arm (a three-servo rig: above the
    arm's ball joint; a two-servo rig: the edge its axis tilts)."""
    rig = servo_map.rig
    radius = float(rig.plate.size_m)
    azimuths = getattr(rig.mechanism, "arm_azimuths_rad", None)
    if azimuths is not None:  # three servos: above each arm's ball joint
        return [(radius * math.cos(a), radius * math.sin(a)) for a in azimuths()]
    kin = servo_map._kinematics
    level = [float(v) for v in kin.level_servo_angles()]
    t0 = kin.plate_pose(level).tilt_rad
    points = []
    for i in range(servo_map.servo_count):
        moved = list(level)
        moved[i] += 0.5
        tx, ty = kin.plate_pose(moved).tilt_rad
        dx, dy = tx - t0[0], ty - t0[1]
        # a plate point (x, y) rises by y·dθx − x·dθy: most at (x, y) ∝ (−dθy, dθx)
        norm = math.hypot(dx, dy)
        if norm == 0:
            raise CalibrationError(f"servo {i + 1} of rig {rig.name!r} does not tilt the plate")
        points.append((-dy / norm * radius, dx / norm * radius))
    return points


def _nudge_answer(answer: str, step_deg: float) -> float | None:
    """+ / - / a number of degrees as a nudge (None: not an answer of that kind)."""
    if answer in ("+", "-"):
        return step_deg if answer == "+" else -step_deg
    try:
        value = float(answer)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def guided_rig_servo_procedure(servo_map: RigServoMap, send: Callable[..., None],
                               ask: Callable[[str], str], say: Callable[[str], None] = print,
                               step_deg: float = 0.5, test_deg: float = 4.0,
                               max_passes: int = 6, max_nudges: int = 200) -> RigServoMap:
    """Per-arm direction and offset of a rig's servos (2 or 3), asking a person at the rig.

    1. Direction, arm by arm: from level, arm *i* alone moves by ``test_deg`` the way that
       should raise its side of the plate; "did it go up?" (no: the servo is mounted the other
       way round and its direction flips).
    2. Levelling, arm by arm (Moab owners' most asked-for step): a spirit level from the plate
       centre to arm *i*'s point (:func:`arm_points`); "+" raises that side by ``step_deg``,
       "-" lowers it, a number nudges by that many degrees, nothing when level. Raising one arm
       moves the others' sides a little, so the arms are gone through again until a whole pass
       needs no nudge (at most ``max_passes``).

    ``send(*servo_deg)`` moves the servos (wire angles, one per servo). Returns the calibrated
    :class:`RigServoMap`.

    Raises:
        CalibrationError: the plate was not level after ``max_passes`` passes, or an arm was
            not levelled after ``max_nudges`` answers.
    """
    cal = servo_map
    n = cal.servo_count
    points = arm_points(cal)
    kin = cal._kinematics
    level = [float(v) for v in kin.level_servo_angles()]
    # the device-angle change that raises arm i's point: the kinematics' own sign
    raise_sign = []
    for i, (x, y) in enumerate(points):
        moved = list(level)
        moved[i] += 0.5
        tx, ty = kin.plate_pose(moved).tilt_rad
        t0x, t0y = kin.plate_pose(level).tilt_rad
        raise_sign.append(1.0 if y * (tx - t0x) - x * (ty - t0y) > 0 else -1.0)

    def wire(device: list[float], m: RigServoMap) -> tuple[float, ...]:
        return tuple(d * (v - m.centre_deg) + o for v, d, o in
                     zip(device, m.direction, m.offset_deg, strict=True))

    def rebuilt(direction: list[int], offset: list[float]) -> RigServoMap:
        return RigServoMap(cal.rig, direction, offset)

    say(f"Rig {cal.rig.name!r}: {n} servos. First each arm's direction, then the plate "
        "levelled arm by arm.")
    for i in range(n):
        device = list(level)
        device[i] += raise_sign[i] * test_deg
        send(*wire(device, cal))
        answer = ask(f"Arm {i + 1} moved alone by {test_deg:.1f}°. Did its side of the plate "
                     "(towards the arm) go UP? [y/n] ").strip().lower()
        if answer.startswith("n"):
            direction = list(cal.direction)
            direction[i] = -direction[i]
            cal = rebuilt(direction, list(cal.offset_deg))
            say(f"servo {i + 1} direction flipped to {direction[i]:+d}")
    say("Levelling arm by arm: put a spirit level from the plate centre towards each arm in turn. "
        f"Answer + to raise that side by {step_deg}°, - to lower it, a number to move by that "
        "many degrees, or nothing when level.")
    for pass_no in range(max_passes):
        nudged = False
        for i, (x, y) in enumerate(points):
            for _ in range(max_nudges):
                send(*wire(level, cal))
                answer = ask(f"pass {pass_no + 1}, arm {i + 1} (towards {x:+.3f}, {y:+.3f} m): "
                             f"offset {cal.offset_deg[i]:+.2f}°; level? ").strip()
                if not answer:
                    break
                delta = _nudge_answer(answer, step_deg)
                if delta is None:
                    say("answer +, -, a number of degrees, or nothing")
                    continue
                offset = list(cal.offset_deg)
                # raising the side is a device-angle change of raise_sign, on the wire times
                # the servo's direction
                offset[i] += delta * raise_sign[i] * cal.direction[i]
                try:
                    cal = rebuilt(list(cal.direction), offset)
                    nudged = True
                except CalibrationError as exc:
                    say(f"not possible: {exc}")
            else:
                raise CalibrationError(f"arm {i + 1} was not levelled after {max_nudges} "
                                       "nudges: check that its servo moves, then start again")
        if not nudged:
            send(*wire(level, cal))
            say("level on every arm: offsets " +
                ", ".join(f"{v:+.2f}°" for v in cal.offset_deg))
            return cal
    raise CalibrationError(f"the plate was not level on every arm after {max_passes} passes: "
                           "check the linkage for play, then start again")


class _HeldSetpoint:
    """Resends the newest set-point at ``rate_hz`` while a person answers a question, so the
    device's watchdog stays fed and the telemetry is drained; call it to change the set-point."""

    def __init__(self, link: Any, rate_hz: float = 50.0) -> None:
        self.link = link
        self.period_s = 1.0 / rate_hz
        # the level pose until the first call: never the servo centres, which on a rig whose
        # level is off centre (Moab) would tilt the plate before anything was asked
        self._setpoint: tuple[float, ...] = tuple(getattr(link.config, "level_deg", (0.0, 0.0)))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="servo-hold", daemon=True)
        self.error: BaseException | None = None

    def __call__(self, *servo_deg: float) -> None:
        """Make ``servo_deg`` (one angle per servo) the set-point the thread sends.

        Raises:
            CalibrationError: the thread's link failed since the last call.
        """
        if self.error is not None:
            raise CalibrationError(f"the servo link failed: {self.error}") from self.error
        with self._lock:
            self._setpoint = tuple(float(v) for v in servo_deg)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                with self._lock:
                    setpoint = self._setpoint
                self.link.send(*setpoint)
                self.link.read()
                self._stop.wait(self.period_s)
        except Exception as exc:  # noqa: BLE001 - reported to the caller on the next call
            logger.debug("servo keep-alive stopped: %s", exc)
            self.error = exc

    def __enter__(self) -> _HeldSetpoint:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def guided_servo_over_link(calibration: ServoCalibration, port_url: str,
                           ask: Callable[[str], str], say: Callable[[str], None] = print,
                           baudrate: int | None = None) -> ServoCalibration:
    """Run :func:`guided_servo_procedure` driving the servos of a device over ``port_url``.

    The device (real, or ``ballplate-device-sim``) is armed with the servo limits and levelled
    on exit (the link disarms on close); a keep-alive thread resends the newest set-point
    while the person answers.

    Raises:
        CalibrationError: the link failed (opening, arming, or while the procedure ran), or
            the procedure itself refused (see :func:`guided_servo_procedure`).
    """
    from ballplate.firmware_protocol.client import LinkConfig, ServoLink
    from ballplate.firmware_protocol.errors import ProtocolError

    limit = min(calibration.limit_deg, 90.0)
    # Re-armed after a watchdog failsafe: a host descheduled for a watchdog period (a loaded
    # machine) would otherwise leave the plate level and every later nudge without effect.
    config = LinkConfig(servo_min_deg=(-limit, -limit), servo_max_deg=(limit, limit),
                        level_deg=calibration.zero_offset_deg, rearm_after_failsafe=True)
    try:
        with ServoLink(port_url, baudrate, config=config) as link:
            link.arm()
            logger.info("servo link %s armed, servo limits ±%.1f°", port_url, limit)
            with _HeldSetpoint(link) as send:
                return guided_servo_procedure(calibration, send, ask, say)
    except ProtocolError as exc:
        raise CalibrationError(f"servo link {port_url}: {exc}") from exc


def guided_rig_servo_over_link(servo_map: RigServoMap, port_url: str,
                               ask: Callable[[str], str], say: Callable[[str], None] = print,
                               baudrate: int | None = None) -> RigServoMap:
    """Run :func:`guided_rig_servo_procedure` driving a rig's servos over ``port_url`` (a device
    of the rig's servo count, real or ``ballplate-device-sim --rig``).

    The device is armed with the servo box of the rig's range and levelled on exit; a device
    that drives another number of servos is refused at the handshake, before anything moves.

    Raises:
        CalibrationError: the link failed (opening, a servo-count mismatch, arming, or while
            the procedure ran), or the procedure itself refused.
    """
    from ballplate.firmware_protocol.client import LinkConfig, ServoLink
    from ballplate.firmware_protocol.errors import ProtocolError

    n = servo_map.servo_count
    limit = servo_map.limit_deg
    level = servo_map.tilt_to_servo(0.0, 0.0)
    config = LinkConfig(servo_min_deg=(-limit,) * n, servo_max_deg=(limit,) * n,
                        level_deg=level, rearm_after_failsafe=True)
    try:
        with ServoLink(port_url, baudrate, config=config) as link:
            link.arm()
            logger.info("servo link %s armed (%d servos), limits ±%.1f°", port_url, n, limit)
            with _HeldSetpoint(link) as send:
                send(*level)
                return guided_rig_servo_procedure(servo_map, send, ask, say)
    except ProtocolError as exc:
        raise CalibrationError(f"servo link {port_url}: {exc}") from exc
