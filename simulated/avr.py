"""The reference firmware on an AVR: build it with the Debian AVR toolchain and run the ELF on a
simulated ATmega328P (simavr).

:func:`build_firmware` runs ``make`` in ``firmware_protocol/firmware`` into a cache folder (one
per source version, baud rate and servo pulse mapping), building ``ballplate.elf`` and
``bp_simavr``, the small C harness linked against libsimavr. :class:`AvrMcu` runs that harness
as a child process: it executes the firmware in real time, takes the host's bytes for the
simulated UART and reports what the firmware sends and the servo pulse widths it measures on
Timer1's outputs (pins 9 and 10) and, on a three-servo build (``rig``: a rig of three servos),
Timer2's OC2B (pin 3). :class:`PulseMap` turns a pulse width back into a horn angle
with the calibration's servo section, exactly as the firmware maps angles to pulses.

``ballplate-device-sim --backend avr`` (:mod:`ballplate.simulated.device_sim`, through
:class:`~ballplate.simulated.avr_device.AvrBackend`) puts the line, the plate, the
camera's world state and the control socket around it. ``python -m
ballplate.simulated.avr servo-header [rig.json] [--rig NAME|FILE] -o FILE`` writes the servo
count of a rig and the pulse mapping of a calibration as the C header the Makefile compiles in
(``make CALIBRATION=rig.json RIG=moab``).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes.util
import fcntl
import hashlib
import logging
import os
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ballplate import firmware_protocol
from ballplate.atomic import write_text_atomic
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE

__all__ = ["AvrBuild", "AvrEvent", "AvrMcu", "AvrToolchainError", "MCU_HZ", "PULSE_TICK_US",
           "PulseMap", "build_firmware", "cache_dir", "main", "missing_tools", "servo_header"]

logger = logging.getLogger(__name__)

FIRMWARE_DIR = Path(firmware_protocol.__file__).resolve().parent / "firmware"
MCU = "atmega328p"
MCU_HZ = 16_000_000
"""The Arduino Uno/Nano clock: one CPU cycle is 1/16 µs."""
PULSE_TICK_US = 0.5
"""Timer1 tick (clk/8): the resolution of the servo pulses."""
APT_PACKAGES = ("make", "gcc", "gcc-avr", "avr-libc", "binutils-avr", "libsimavr-dev")
"""What Debian needs for the avr backend (libsimavr-dev pulls in libsimavr2)."""
_SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")


class AvrToolchainError(RuntimeError):
    """The AVR toolchain or simavr is missing, or the firmware or the harness did not build."""


def missing_tools() -> str | None:
    """Why the avr backend cannot run here (a sentence naming what to install), or None."""
    missing = [t for t in ("make", "avr-gcc", "avr-objcopy", "avr-size") if not shutil.which(t)]
    if not (shutil.which("cc") or shutil.which("gcc")):
        missing.append("cc")
    if not _SIMAVR_HEADER.exists() or ctypes.util.find_library("simavr") is None:
        missing.append("libsimavr (headers and library)")
    if not missing:
        return None
    return (f"the avr backend needs {', '.join(missing)}: "
            f"apt-get install {' '.join(APT_PACKAGES)}")


def cache_dir() -> Path:
    """Where builds go: ``$BALLPLATE_CACHE/avr``, else ``$XDG_CACHE_HOME/ballplate/avr``, else
    ``~/.cache/ballplate/avr``."""
    if os.environ.get("BALLPLATE_CACHE"):
        return Path(os.environ["BALLPLATE_CACHE"]) / "avr"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ballplate" / "avr"


@dataclass(frozen=True)
class AvrBuild:
    """A built firmware and the harness that runs it."""

    build_dir: Path
    """The folder make built into."""
    baudrate: int
    """The line speed compiled into the firmware."""
    calibration_path: str | None
    """The calibration whose servo pulse mapping is compiled in (None: the standard servo)."""
    servo_count: int = 2
    """BP_SERVO_COUNT compiled in (the rig's)."""

    @property
    def elf(self) -> Path:
        """The firmware ELF (``ballplate.elf``)."""
        return self.build_dir / "ballplate.elf"

    @property
    def hex(self) -> Path:
        """The Intel HEX file avrdude flashes."""
        return self.build_dir / "ballplate.hex"

    @property
    def harness(self) -> Path:
        """The simavr harness program."""
        return self.build_dir / "bp_simavr"


def _source_key(baudrate: int, calibration_text: str, touch: bool = False) -> str:
    h = hashlib.sha256()
    for path in sorted(FIRMWARE_DIR.rglob("*")):
        if path.is_file() and "build" not in path.relative_to(FIRMWARE_DIR).parts and \
                path.suffix in (".c", ".h", "") and path.name != ".gitignore":
            h.update(str(path.relative_to(FIRMWARE_DIR)).encode())
            h.update(path.read_bytes())
    h.update(f"baud={baudrate}".encode())
    h.update(calibration_text.encode())
    if touch:
        h.update(b"touch")
    return h.hexdigest()[:16]


def build_firmware(baudrate: int = DEFAULT_BAUDRATE, calibration_path: str | None = None,
                   build_dir: str | os.PathLike | None = None,
                   rig: str | None = None, touch: bool = False) -> AvrBuild:
    """Build the firmware ELF and the simavr harness with ``make`` (cached; fast when built);
    ``rig`` (a built-in name or a rig file) sets the servo count (``make RIG=...``); ``touch``:
    with the 4-wire panel (``make TOUCH=1``, two-servo builds only).

    Raises:
        AvrToolchainError: a tool is missing (the message names the Debian packages), or make
            failed (the message ends with its output).
        ValueError: the baud rate is not positive, the rig is not valid (RigError), or a touch
            build was asked for three servos.
    """
    if baudrate <= 0:
        raise ValueError(f"baudrate must be > 0, got {baudrate!r}")
    reason = missing_tools()
    if reason:
        raise AvrToolchainError(reason)
    header = ""
    servo_count = 2
    servo = None
    if calibration_path:
        from ballplate.calibration.file import load_calibration

        servo = load_calibration(calibration_path).servo
    if rig:
        from ballplate.rigs import load_rig

        servo_count = load_rig(rig).servo_count
    if touch and servo_count == 3:
        raise ValueError("the touch panel firmware (make TOUCH=1) needs a two-servo rig: with "
                         "three servos Timer0 is the ms clock and Timer2 drives servo 3 "
                         "(docs/hardware.md, timer budget)")
    if calibration_path or rig:
        header = servo_header(servo, servo_count)
    out = Path(build_dir) if build_dir else cache_dir() / _source_key(baudrate, header, touch)
    out.mkdir(parents=True, exist_ok=True)
    cmd = ["make", "--no-print-directory", "-C", str(FIRMWARE_DIR), f"BUILD={out}",
           f"BAUD={baudrate}", f"PYTHON={sys.executable}", "firmware", "harness"]
    if calibration_path:
        cmd.append(f"CALIBRATION={os.path.abspath(calibration_path)}")
    if rig:
        cmd.append(f"RIG={os.path.abspath(rig) if os.path.exists(rig) else rig}")
    if touch:
        cmd.append("TOUCH=1")
    # One build at a time per folder: tests start several devices at once.
    with open(out / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise AvrToolchainError(f"building the firmware failed: {' '.join(cmd)}\n"
                                f"{result.stdout}{result.stderr}")
    logger.debug("firmware build: %s", result.stdout.strip())
    return AvrBuild(out, baudrate, calibration_path, servo_count)


# ------------------------------------------------------------------------------ pulse mapping
@dataclass(frozen=True)
class PulseMap:
    """Horn angle <-> servo pulse width, per servo, from the calibration's servo section."""

    centre_us: tuple[float, ...] = (1500.0, 1500.0, 1500.0)
    """Pulse width at the horn's centre (µs), per servo (up to 3)."""
    us_per_deg: tuple[float, ...] = (1000.0 / 90.0,) * 3
    """Pulse width per horn degree (µs/°)."""

    @classmethod
    def from_calibration(cls, servo: Any) -> PulseMap:
        """From a :class:`ballplate.calibration.servo.ServoCalibration` (its two servos; a
        third servo gets the standard mapping, as the generated header gives it)."""
        return cls(tuple(_per_servo(servo.pulse_centre_us, 1500.0)),
                   tuple(_per_servo(servo.pulse_us_per_deg, 1000.0 / 90.0)))

    def deg(self, channel: int, width_us: float) -> float:
        """The horn angle a servo turns to for this pulse width (degrees)."""
        return (width_us - self.centre_us[channel]) / self.us_per_deg[channel]

    def resolution_deg(self, channel: int) -> float:
        """The angle of one Timer1 tick (0.5 µs) on this servo."""
        return PULSE_TICK_US / self.us_per_deg[channel]


def _per_servo(values: Any, standard: float) -> list[float]:
    """Three values from a calibration's two (the third servo's is the standard one)."""
    out = [float(v) for v in values][:3]
    return out + [standard] * (3 - len(out))


def servo_header(servo: Any = None, servo_count: int = 2) -> str:
    """The C header (``bp_servo_config.h``) with the servo count (``BP_SERVO_COUNT``, a rig's)
    and a servo section's pulse mapping (None: the standard servo), in the units
    ``bp_servo_pulse.c`` computes with: centre in 0.5 µs ticks, ticks per 0.01° in Q16.

    Raises:
        ValueError: ``servo_count`` is not 2 or 3.
    """
    if servo_count not in (2, 3):
        raise ValueError(f"servo_count must be 2 or 3, got {servo_count!r}")
    centres = _per_servo(servo.pulse_centre_us if servo else (), 1500.0)
    slopes = _per_servo(servo.pulse_us_per_deg if servo else (), 1000.0 / 90.0)
    lines = ["/* generated by `python -m ballplate.simulated.avr servo-header`: the",
             " * servo count of a rig and the servo pulse mapping of a calibration */",
             "#ifndef BP_SERVO_CONFIG_H", "#define BP_SERVO_CONFIG_H",
             f"#define BP_SERVO_COUNT {servo_count}"]
    for i in range(servo_count):
        centre = round(centres[i] / PULSE_TICK_US)
        q16 = round(slopes[i] / PULSE_TICK_US / 100.0 * 65536)
        lines += [f"#define BP_SERVO{i + 1}_CENTRE_TICKS {centre}",
                  f"#define BP_SERVO{i + 1}_TICKS_PER_CDEG_Q16 {q16}"]
    return "\n".join(lines + ["#endif", ""])


# ------------------------------------------------------------------------------ the harness
@dataclass(frozen=True)
class AvrEvent:
    """One record from the harness (see ``harness/bp_simavr.c``).

    ``kind``: 'U' UART bytes (``data``); 'P' a pulse of ``width_us`` on ``channel``; 'N' no
    pulses on ``channel``; 'E' the EEPROM boot ``counter``; 'B' the reset was released; 'T'
    timing (``wall_s``, ``busy_s``, ``slip_s``, and ``worst_loop_us``, ``worst_loop_end_s``,
    ``loop_passes`` since the previous T, ``loop_busy_s``: MCU time the main loop worked, in
    all, the rest it slept); 'D' a
    delimiter's stop bit ended; 'O' Timer1's ``ocr`` of ``channel`` changed; 'X' the CPU
    stopped. ``cycle`` is the MCU cycle count where the record has one.
    """

    kind: str
    cycle: int = 0
    channel: int = 0
    width_us: float = 0.0
    data: bytes = b""
    counter: int = 0
    ocr: int = 0
    wall_s: float = 0.0
    busy_s: float = 0.0
    slip_s: float = 0.0
    worst_loop_us: float = 0.0
    loop_passes: int = 0
    worst_loop_end_s: float = 0.0
    loop_busy_s: float = 0.0

    @property
    def t_s(self) -> float:
        """The record's MCU time (s since the harness started)."""
        return self.cycle / MCU_HZ


def _parse(kind: str, p: bytes) -> AvrEvent:
    if kind == "U":
        return AvrEvent("U", data=p)
    if kind == "P":
        ch, width, cycle = struct.unpack("<BIQ", p)
        return AvrEvent("P", cycle, ch, width_us=width * 1e6 / MCU_HZ)
    if kind == "N":
        ch, cycle = struct.unpack("<BQ", p)
        return AvrEvent("N", cycle, ch)
    if kind == "E":
        return AvrEvent("E", counter=struct.unpack("<I", p)[0])
    if kind in ("B", "D"):
        return AvrEvent(kind, struct.unpack("<Q", p)[0])
    if kind == "O":
        ch, ocr, cycle = struct.unpack("<BHQ", p)
        return AvrEvent("O", cycle, ch, ocr=ocr)
    if kind == "T":
        cycle, wall, busy, slip, worst, passes, worst_at, loop_busy = struct.unpack(
            "<QQQQIIQQ", p)
        return AvrEvent("T", cycle, wall_s=wall / 1e9, busy_s=busy / 1e9, slip_s=slip / 1e9,
                        worst_loop_us=worst * 1e6 / MCU_HZ, loop_passes=passes,
                        worst_loop_end_s=worst_at / MCU_HZ, loop_busy_s=loop_busy / MCU_HZ)
    return AvrEvent(kind, data=p)


class AvrMcu:
    """The firmware running on simavr in a child process (``bp_simavr``), in real time.

    ``send()`` puts bytes on the MCU's RX line, ``reset()`` holds it in reset and restarts it,
    ``events()`` returns what the harness reported since the last call (non-blocking);
    ``fileno()`` can be waited on with ``select``. A context manager.
    """

    def __init__(self, build: AvrBuild, measure: bool = False,
                 eeprom_path: str | None = None) -> None:
        """Start the harness on ``build``'s ELF; ``measure`` adds the D and O records.

        Raises:
            AvrToolchainError: the harness could not start.
        """
        cmd = [str(build.harness), "-m", MCU, "-f", str(MCU_HZ), "-n", str(build.servo_count)]
        if measure:
            cmd.append("-x")
        if eeprom_path:
            cmd += ["-e", eeprom_path]
        cmd.append(str(build.elf))
        try:
            self.process = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                            stderr=subprocess.DEVNULL)
        except OSError as exc:
            raise AvrToolchainError(f"cannot start the simavr harness {cmd[0]}: {exc}") from exc
        assert self.process.stdout is not None and self.process.stdin is not None
        self._out = self.process.stdout.fileno()
        self._in = self.process.stdin.fileno()
        os.set_blocking(self._out, False)
        self._buf = bytearray()
        self.build = build

    def fileno(self) -> int:
        """The harness's output pipe (readable when it reported something)."""
        return self._out

    def _write(self, record: bytes) -> None:
        try:
            os.write(self._in, record)
        except (BrokenPipeError, OSError) as exc:
            raise AvrToolchainError(f"the simavr harness exited "
                                    f"(code {self.process.poll()})") from exc

    def send(self, data: bytes) -> None:
        """Bytes for the MCU's receiver, delivered at the firmware's baud rate."""
        for i in range(0, len(data), 255):
            chunk = data[i:i + 255]
            self._write(bytes((ord("U"), len(chunk))) + chunk)

    def panel(self, x: int, y: int, z1: int, z2: int) -> None:
        """What the touch panel on A2..A5 reads from now on (ADC counts; ``make TOUCH=1``)."""
        self._write(b"A\x08" + struct.pack("<HHHH", x, y, z1, z2))

    def reset(self, hold_s: float = 0.0) -> None:
        """Hold the MCU in reset for ``hold_s``, then restart the firmware (EEPROM kept)."""
        self._write(b"R\x04" + struct.pack("<I", max(0, round(hold_s * 1e6))))

    def events(self) -> list[AvrEvent]:
        """What the harness reported since the last call; [] when nothing."""
        while True:
            try:
                chunk = os.read(self._out, 65536)
            except BlockingIOError:
                break
            if not chunk:
                break
            self._buf += chunk
            if len(chunk) < 65536:
                break
        out = []
        pos = 0
        buf = self._buf
        while len(buf) - pos >= 2 and len(buf) - pos >= 2 + buf[pos + 1]:
            kind, n = chr(buf[pos]), buf[pos + 1]
            out.append(_parse(kind, bytes(buf[pos + 2:pos + 2 + n])))
            pos += 2 + n
        del buf[:pos]
        return out

    @property
    def alive(self) -> bool:
        """The harness process is running."""
        return self.process.poll() is None

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the harness (quit record, then SIGTERM, then SIGKILL)."""
        if self.process.poll() is None:
            with contextlib.suppress(AvrToolchainError):
                self._write(b"Q\x00")
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.terminate()
                try:
                    self.process.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    self.process.kill()
                    self.process.wait()
        for f in (self.process.stdin, self.process.stdout):
            with contextlib.suppress(OSError):
                if f is not None:
                    f.close()

    def __enter__(self) -> AvrMcu:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------ CLI
_PROG = "python -m ballplate.simulated.avr"


def main(argv: list[str] | None = None) -> int:
    """``python -m ballplate.simulated.avr``: ``build`` or ``servo-header`` (exit codes: 0 done,
    2 bad input or no toolchain, 130 interrupted; :mod:`ballplate.command`)."""
    from ballplate.calibration.errors import CalibrationError
    from ballplate.command import run_command
    from ballplate.rigs import RigError

    return run_command(_PROG, lambda: _run(argv),
                       usage_errors=(AvrToolchainError, CalibrationError, RigError, OSError))


def _run(argv: list[str] | None) -> int:
    p = argparse.ArgumentParser(prog=_PROG,
                                description="Build the ballplate firmware for an AVR, or write "
                                            "a calibration's servo pulse mapping as C.")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="build the firmware ELF/HEX and the simavr harness")
    b.add_argument("--baud", type=int, default=DEFAULT_BAUDRATE, help="line speed")
    b.add_argument("--calibration", help="calibration file (servo pulse mapping)")
    b.add_argument("--rig", help="built-in rig name or rig file (the servo count)")
    b.add_argument("--out", help="build folder (default: the cache folder)")
    h = sub.add_parser("servo-header", help="a rig's servo count and the pulse mapping of a "
                                            "calibration as a C header")
    h.add_argument("calibration", nargs="?",
                   help="calibration file (default: the standard servo pulse mapping)")
    h.add_argument("--rig", help="built-in rig name or rig file: its servo count (default 2)")
    h.add_argument("-o", "--output", help="write here (atomically) instead of stdout")
    a = p.parse_args(argv)
    if a.cmd == "build":
        built = build_firmware(a.baud, a.calibration, a.out, a.rig)
        print(f"{built.elf}\n{built.hex}\n{built.harness}")
        return 0
    from ballplate.calibration.file import load_calibration

    servo_count = 2
    if a.rig:
        from ballplate.rigs import load_rig

        servo_count = load_rig(a.rig).servo_count
    text = servo_header(load_calibration(a.calibration).servo if a.calibration else None,
                        servo_count)
    if a.output:
        write_text_atomic(a.output, text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
