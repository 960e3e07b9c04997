"""The guided servo calibration: levelling, mounting signs and gains, asking a person at the rig.

- :func:`guided_servo_procedure`: the interactive procedure itself, over two callables (move the
  servos, ask the person); pure logic, testable with a scripted person.
- :class:`_HeldSetpoint`: the keep-alive thread that resends the newest set-point while the
  person thinks, so the device's watchdog stays fed and its telemetry is drained.
- :func:`guided_servo_over_link`: the wiring to a device (real, or ``ballplate-device-sim``)
  over a pyserial URL: link limits from the calibration, armed, levelled on exit.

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
from ballplate.calibration.servo import ServoCalibration, ServoMap

__all__ = ["guided_servo_over_link", "guided_servo_procedure"]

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


class _HeldSetpoint:
    """Resends the newest set-point at ``rate_hz`` while a person answers a question, so the
    device's watchdog stays fed and the telemetry is drained; call it to change the set-point."""

    def __init__(self, link: Any, rate_hz: float = 50.0) -> None:
        self.link = link
        self.period_s = 1.0 / rate_hz
        self._setpoint = (0.0, 0.0)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="servo-hold", daemon=True)
        self.error: BaseException | None = None

    def __call__(self, servo1_deg: float, servo2_deg: float) -> None:
        """Make ``(servo1_deg, servo2_deg)`` the set-point the thread sends.

        Raises:
            CalibrationError: the thread's link failed since the last call.
        """
        if self.error is not None:
            raise CalibrationError(f"the servo link failed: {self.error}") from self.error
        with self._lock:
            self._setpoint = (float(servo1_deg), float(servo2_deg))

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
