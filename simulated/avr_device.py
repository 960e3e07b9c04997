"""The avr backend of the simulated device: the firmware ELF on simavr behind the pty.

:class:`AvrBackend` is the :class:`~ballplate.simulated.device_sim.backend.DeviceBackend`
that :class:`~ballplate.simulated.device_sim.server.DeviceSim` runs when ``--backend avr``
is given. The bytes that reach the device's RX pin go to the simulated UART
(which paces them at the firmware's baud rate), what the firmware transmits goes back to the
line, and the servo commands are the pulse widths measured on Timer1's outputs (and Timer2's
OC2B for servo 3 of a three-servo rig: the firmware is built for ``config.rig``), turned into
horn angles with the calibration's pulse mapping. State, boot id and counters for ``status``
are read from what the firmware itself sends (its TELEMETRY and boot announcements), as a logic
analyser on the TX line would; the boot counter from the simulated EEPROM.

A stall (``fault stall_s``) cannot freeze the firmware without freezing its clock, so on this
backend it stalls the line: bytes from the host wait in the 64-byte UART buffer of the
simulated device, and what the firmware sends meanwhile is lost, while its clock and watchdog
run on. A reset holds the MCU in reset for ``boot_time_s`` and restarts it: the firmware boots
with a new boot id, the EEPROM (and so the boot counter) survives.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.codec import State
from ballplate.simulated.avr import AvrMcu, PulseMap, build_firmware

if TYPE_CHECKING:
    from ballplate.simulated.device_sim.config import DeviceSimConfig

__all__ = ["AvrBackend"]

logger = logging.getLogger(__name__)


def _pulse_map(calibration_path: str | None) -> PulseMap:
    try:
        from ballplate.calibration.file import default_calibration, load_calibration
    except ImportError:
        return PulseMap()
    calibration = load_calibration(calibration_path) if calibration_path else \
        default_calibration()
    return PulseMap.from_calibration(calibration.servo)


class AvrBackend:
    """The firmware on a simulated ATmega328P, in real time (a DeviceSim backend)."""

    models_wire_time = True

    def __init__(self, config: DeviceSimConfig, write: Callable[[bytes], None],
                 servo_write: Callable[[int, float], None], servo_count: int = 2,
                 touch_read: Callable[[int], tuple[int, int, int, int, int]] | None = None
                 ) -> None:
        """Build the firmware for ``config.baudrate`` and ``config.calibration_path`` (cached)
        and start it.

        Raises:
            AvrToolchainError: the toolchain or simavr is missing, or the build failed.
        """
        self.config = config
        self.servo_count = servo_count
        self._write = write
        self._servo_write = servo_write
        self.pulse_map = _pulse_map(config.calibration_path)
        self.build = build_firmware(config.baudrate, config.calibration_path, rig=config.rig,
                                    touch=touch_read is not None)
        if self.build.servo_count != servo_count:
            raise ValueError(f"the firmware was built for {self.build.servo_count} servos, the "
                             f"device simulates {servo_count}")
        self._touch_read = touch_read
        self.mcu = AvrMcu(self.build)
        self._decoder = codec.StreamDecoder()
        self._held = False
        self.boot_ids: list[int] = []
        self._telemetry: codec.Telemetry | None = None
        self._booting = True
        self.pulse_us: list[float | None] = [None] * servo_count
        self.boot_counter: int | None = None
        self.lost_tx_bytes = 0
        self.timing: dict[str, float] = {"sim_s": 0.0, "wall_s": 0.0, "busy_s": 0.0,
                                         "slip_s": 0.0, "worst_loop_us": 0.0,
                                         "worst_loop_end_s": 0.0}

    @property
    def up(self) -> bool:
        return not self._held

    @property
    def alive(self) -> bool:
        """The harness process runs."""
        return self.mcu.alive

    def boot(self, now_s: float) -> None:
        self._held = False  # the harness releases the reset by itself after the hold

    def power_off(self, now_s: float, down_s: float) -> None:
        self._held = True
        self._booting = True
        self._telemetry = None
        self.mcu.reset(down_s)

    def receive(self, data: bytes, now_s: float) -> None:
        if not self._held:
            self.mcu.send(data)

    def run(self, now_s: float, stalled: bool) -> None:
        if self._touch_read is not None and not self._held:
            # The panel under the simulated ball, as the ADC will find it (the firmware's own
            # drive and settling decide which of the four values a conversion gets).
            x, y, z1, z2, _ = self._touch_read(0)
            self.mcu.panel(x, y, z1, z2)
        for e in self.mcu.events():
            if e.kind == "U":
                self._tap(e.data)
                if stalled or self._held:
                    self.lost_tx_bytes += len(e.data)
                else:
                    self._write(e.data)
            elif e.kind == "P":
                self.pulse_us[e.channel] = e.width_us
                self._servo_write(e.channel, self.pulse_map.deg(e.channel, e.width_us))
            elif e.kind == "N":
                self.pulse_us[e.channel] = None  # no pulses: a hobby servo holds where it is
            elif e.kind == "E":
                self.boot_counter = e.counter
            elif e.kind == "T":
                t = self.timing
                t["sim_s"] = e.t_s
                t["wall_s"], t["busy_s"], t["slip_s"] = e.wall_s, e.busy_s, e.slip_s
                if e.worst_loop_us > t["worst_loop_us"]:
                    t["worst_loop_us"] = e.worst_loop_us
                    t["worst_loop_end_s"] = e.worst_loop_end_s
            elif e.kind == "X":
                logger.error("the simulated MCU stopped (simavr state %s)", e.data.hex())

    def _tap(self, data: bytes) -> None:
        """What the firmware says about itself (before any line fault touches it)."""
        for frame in self._decoder.feed(data):
            m = frame.message
            if isinstance(m, codec.HelloReply) and m.nonce == 0:
                self.boot_ids.append(m.boot_id)
                self._booting = False
            elif isinstance(m, codec.Telemetry):
                self._telemetry = m

    def status(self) -> dict[str, Any]:
        t = self._telemetry
        state = "down" if self._held else (State.NAMES[t.state] if t and not self._booting
                                           else "boot")
        timing = dict(self.timing)
        timing["busy_fraction"] = (timing["busy_s"] / timing["wall_s"]
                                   if timing["wall_s"] else None)
        return {"state": state,
                "boot_id": self.boot_ids[-1] if self.boot_ids and not self._held else None,
                "watchdog_trips": t.watchdog_trips if t else 0,
                "rx_bad_frames": t.rx_bad_frames if t else 0,
                "rejected_setpoints": t.rejected_setpoints if t else 0,
                "rx_frames_ok": t.rx_frames_ok if t else 0,
                "firmware_servo_deg": [v / 100.0 for v in t.servo_cdeg] if t else None,
                "servo_pulse_us": list(self.pulse_us),
                "eeprom_boot_counter": self.boot_counter,
                "lost_tx_bytes": self.lost_tx_bytes,
                "mcu": timing,
                "elf": str(self.build.elf)}

    def fileno(self) -> int | None:
        return self.mcu.fileno()

    def close(self) -> None:
        self.mcu.close()
