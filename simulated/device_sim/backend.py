"""What runs behind the simulated line: the :class:`DeviceBackend` interface, the python backend
(:class:`CoreBackend`, the line-by-line port of the C firmware in
:class:`~ballplate.simulated.device_core.DeviceCore`) and :func:`make_backend`, which picks
it or the avr backend (:class:`~ballplate.simulated.avr_device.AvrBackend`, the firmware
ELF on simavr) from the config.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any, Protocol

from ballplate.firmware_protocol.codec import Capability, State
from ballplate.simulated.device_core import DeviceCore, TouchRead
from ballplate.simulated.device_sim.config import DeviceSimConfig

__all__ = ["CoreBackend", "DeviceBackend", "make_backend"]

_U32 = 0xFFFFFFFF


class DeviceBackend(Protocol):
    """The device behind the simulated line.

    :class:`~ballplate.simulated.device_sim.server.DeviceSim` keeps the pty, the line and
    its faults, the servos' own motion, the plate and the control socket, and gives the backend
    the bytes that reached its RX pin; the backend sends bytes through ``write(data)`` and sets
    what it commands the servos through ``servo_write(channel, deg)`` (both given at
    construction)."""

    models_wire_time: bool
    """True: the backend paces bytes at the baud rate itself (DeviceSim adds no wire time)."""
    up: bool
    """The device runs (False while a reset holds it)."""
    boot_ids: list[int]
    """Boot id of every boot so far."""

    def boot(self, now_s: float) -> None:
        """Power-up, or the end of a reset (``now_s``: seconds since the sim started)."""

    def power_off(self, now_s: float, down_s: float) -> None:
        """A reset starts; :meth:`boot` follows after ``down_s``."""

    def receive(self, data: bytes, now_s: float) -> None:
        """Bytes that arrived at the device's RX pin."""

    def run(self, now_s: float, stalled: bool) -> None:
        """Let the device run up to ``now_s``; ``stalled``: it neither listens nor talks."""

    def status(self) -> dict[str, Any]:
        """State, boot id and the device's own counters (keys as in DeviceSim.status)."""

    def fileno(self) -> int | None:
        """Something to wait on for the device's output, or None."""

    def close(self) -> None:
        """Release the device."""



class CoreBackend:
    """DeviceCore, the line-by-line Python port of the firmware's logic, ticked by the loop."""

    models_wire_time = False

    def __init__(self, config: DeviceSimConfig, rng: random.Random,
                 write: Callable[[bytes], None],
                 servo_write: Callable[[int, float], None], servo_count: int = 2,
                 touch_read: TouchRead | None = None, touch_full_scale: int = 1023) -> None:
        """``touch_read``: the panel's ADC values at a device time (the device has a panel)."""
        self.config = config
        self.servo_count = servo_count
        self._touch_read = touch_read
        self._touch_full_scale = touch_full_scale
        self._rng = rng
        self._write = write
        self._servo_write = servo_write
        self.device: DeviceCore | None = None
        self.boot_ids: list[int] = []
        self._boot_s = 0.0

    @property
    def up(self) -> bool:
        return self.device is not None

    def _now_us(self, now_s: float) -> int:
        # The device clock (micros()) starts again at every boot.
        return int((now_s - self._boot_s) * 1e6) & _U32

    def boot(self, now_s: float) -> None:
        boot_id = self._rng.getrandbits(32)
        while boot_id in self.boot_ids or boot_id == 0:
            boot_id = self._rng.getrandbits(32)
        self.boot_ids.append(boot_id)
        self._boot_s = now_s
        self.device = DeviceCore(boot_id, self._write,
                                 lambda ch, cdeg: self._servo_write(ch, cdeg / 100.0),
                                 Capability.SIMULATED | Capability.TELEMETRY_ON_SETPOINT,
                                 protocol_major=self.config.protocol_major,
                                 servo_count=self.servo_count,
                                 touch_read=self._touch_read,
                                 touch_full_scale=self._touch_full_scale)
        # A leading delimiter ends whatever half frame the host saw before the reset.
        self._write(b"\x00")
        self.device.tick(self._now_us(now_s))

    def power_off(self, now_s: float, down_s: float) -> None:
        self.device = None

    def receive(self, data: bytes, now_s: float) -> None:
        if self.device is not None:
            self.device.rx_bytes(data, self._now_us(now_s))

    def run(self, now_s: float, stalled: bool) -> None:
        if self.device is not None and not stalled:
            self.device.tick(self._now_us(now_s))

    def status(self) -> dict[str, Any]:
        d = self.device
        return {"state": State.NAMES[d.state] if d else "down",
                "boot_id": d.boot_id if d else None,
                "watchdog_trips": d.watchdog_trips if d else 0,
                "rx_bad_frames": d.rx_bad_frames if d else 0,
                "rejected_setpoints": d.rejected_setpoints if d else 0,
                "rx_frames_ok": d.rx_frames_ok if d else 0,
                "servo_min_cdeg": list(d.min_cdeg) if d else None,
                "servo_max_cdeg": list(d.max_cdeg) if d else None,
                "level_cdeg": list(d.level_cdeg) if d else None}

    def fileno(self) -> int | None:
        return None

    def close(self) -> None:
        self.device = None


def make_backend(config: DeviceSimConfig, rng: random.Random, write: Callable[[bytes], None],
                 servo_write: Callable[[int, float], None],
                 servo_count: int = 2, touch_read: TouchRead | None = None,
                 touch_full_scale: int = 1023) -> DeviceBackend:
    """The backend ``config.backend`` names, wired to ``write`` and ``servo_write``, driving
    ``servo_count`` servos (the rig's); ``touch_read``: the panel's ADC values (a panel).

    Raises:
        AvrToolchainError: the avr backend's toolchain or simavr is missing, or its build failed.
    """
    if config.backend == "avr":
        from ballplate.simulated.avr_device import AvrBackend

        return AvrBackend(config, write, servo_write, servo_count, touch_read)
    return CoreBackend(config, rng, write, servo_write, servo_count, touch_read,
                       touch_full_scale)
