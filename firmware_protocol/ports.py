"""Finding and opening the serial port of a ballplate device.

``--port auto`` and ``ballplate-ports`` look at pyserial's :func:`serial.tools.list_ports.comports`
and pick the USB devices whose vendor and product ids are those of common Arduino boards and of the
USB-serial chips on their clones and adapters (:data:`KNOWN_USB_IDS`). A port is opened
exclusively where the platform allows it (:func:`open_serial`: pyserial's ``exclusive=True``, an
advisory ``flock`` on POSIX; Windows ports are exclusive anyway), so a second program, or a second
``ballplate-deploy``, cannot interleave its bytes with ours. On Linux, FTDI adapters buffer
received bytes for 16 ms by default; :func:`set_low_latency` lowers their ``latency_timer`` to
1 ms through sysfs where the driver exposes it and the file is writable.

Only the standard library and pyserial (imported lazily) are used: the deploy path imports this.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ballplate.firmware_protocol.errors import ProtocolError

__all__ = ["KNOWN_USB_IDS", "KNOWN_USB_VENDORS", "PortCandidate", "PortNotFoundError",
           "find_ports", "main", "open_serial", "pick_board", "resolve_port", "set_low_latency"]

log = logging.getLogger(__name__)

AUTO = "auto"
"""The ``--port`` value that asks for the one plugged-in board."""

KNOWN_USB_IDS: dict[tuple[int, int], str] = {
    (0x2341, 0x0043): "Arduino Uno R3",
    (0x2341, 0x0001): "Arduino Uno",
    (0x2341, 0x0243): "Arduino Uno (CDC)",
    (0x2341, 0x1002): "Arduino Uno R4 Minima",
    (0x2341, 0x1072): "Arduino Uno R4 WiFi",
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2341, 0x8036): "Arduino Leonardo",
    (0x2341, 0x8037): "Arduino Micro",
    (0x2341, 0x0058): "Arduino Nano Every",
    (0x2341, 0x805A): "Arduino Nano 33 BLE",
    (0x2A03, 0x0043): "Arduino Uno (arduino.org)",
    (0x2A03, 0x0042): "Arduino Mega 2560 (arduino.org)",
    (0x0403, 0x6001): "FTDI FT232R USB-serial (Nano, Duemilanove, adapters)",
    (0x0403, 0x6015): "FTDI FT231X USB-serial",
    (0x0403, 0x6014): "FTDI FT232H USB-serial",
    (0x0403, 0x6010): "FTDI FT2232 USB-serial",
    (0x1A86, 0x7523): "CH340 USB-serial (Uno and Nano clones)",
    (0x1A86, 0x5523): "CH341 USB-serial",
    (0x1A86, 0x55D4): "CH9102 USB-serial",
    (0x10C4, 0xEA60): "Silicon Labs CP210x USB-serial",
    (0x067B, 0x2303): "Prolific PL2303 USB-serial",
    (0x16C0, 0x0483): "Teensy (USB serial)",
    (0x2E8A, 0x000A): "Raspberry Pi Pico (USB serial)",
}
"""USB (vendor id, product id) of common Arduino boards and USB-serial chips."""

KNOWN_USB_VENDORS: dict[int, str] = {
    0x2341: "Arduino", 0x2A03: "Arduino (arduino.org)", 0x239A: "Adafruit",
    0x1B4F: "SparkFun",
}
"""Vendors whose every product is taken for a board (models not listed above)."""

FTDI_VENDOR = 0x0403
SYSFS_USB_SERIAL = Path("/sys/bus/usb-serial/devices")


class PortNotFoundError(ProtocolError, ValueError):
    """``--port auto`` found no board, or more than one (the message lists them)."""


@dataclass(frozen=True)
class PortCandidate:
    """One serial port, and what it is when its USB ids are known."""

    device: str
    """Path to open (``/dev/ttyACM0``, ``COM3``)."""
    board: str | None
    """Known board or chip (:data:`KNOWN_USB_IDS`), None for an unknown device."""
    vid: int | None
    """USB vendor id (None: not a USB device)."""
    pid: int | None
    """USB product id."""
    description: str
    """pyserial's description of the port."""
    serial_number: str | None = None
    """USB serial number, where the device has one."""

    @property
    def usb_id(self) -> str:
        """``VID:PID`` in hex, or ``-``."""
        return "-" if self.vid is None or self.pid is None else f"{self.vid:04X}:{self.pid:04X}"


def _board(vid: int | None, pid: int | None) -> str | None:
    if vid is None:
        return None
    if pid is not None and (vid, pid) in KNOWN_USB_IDS:
        return KNOWN_USB_IDS[(vid, pid)]
    vendor = KNOWN_USB_VENDORS.get(vid)
    return None if vendor is None else f"{vendor} board (product {pid or 0:04X})"


def find_ports(ports: Sequence[Any] | None = None) -> list[PortCandidate]:
    """Every serial port, known boards first (then by device name).

    ``ports`` are pyserial ``ListPortInfo`` entries; None asks
    :func:`serial.tools.list_ports.comports`.
    """
    if ports is None:
        from serial.tools import list_ports

        ports = list_ports.comports()
    found = [PortCandidate(device=p.device, board=_board(p.vid, p.pid), vid=p.vid, pid=p.pid,
                           description=p.description or "", serial_number=p.serial_number)
             for p in ports]
    return sorted(found, key=lambda c: (c.board is None, c.device))


def resolve_port(port: str, ports: Sequence[Any] | None = None) -> str:
    """``port`` itself, or for ``"auto"`` the device of the one known board plugged in.

    Raises:
        PortNotFoundError: ``auto`` and no known board, or several (all named in the message).
    """
    return port if port != AUTO else pick_board(find_ports(ports))


def pick_board(every: Sequence[PortCandidate]) -> str:
    """The device of the one known board among ``every`` (what ``--port auto`` opens).

    Raises:
        PortNotFoundError: no known board, or several (all named in the message).
    """
    boards = [c for c in every if c.board is not None]
    if len(boards) == 1:
        log.info("--port auto: %s (%s, %s)", boards[0].device, boards[0].board, boards[0].usb_id)
        return boards[0].device
    if not boards:
        others = ", ".join(c.device for c in every) or "none"
        raise PortNotFoundError(f"--port auto: no Arduino board or USB-serial adapter found "
                                f"(serial ports: {others}); plug the board in, or give the "
                                f"port, e.g. --port /dev/ttyUSB0 (list them with ballplate-ports)")
    listed = ", ".join(f"{c.device} ({c.board})" for c in boards)
    raise PortNotFoundError(f"--port auto: {len(boards)} boards found: {listed}; give one "
                            f"with --port")


def set_low_latency(device: str, sysfs_root: Path = SYSFS_USB_SERIAL,
                    latency_ms: int = 1) -> bool:
    """Lower a Linux FTDI adapter's latency timer (16 ms by default) to ``latency_ms``.

    Works through ``<sysfs_root>/<ttyUSBn>/latency_timer`` (the ``ftdi_sio`` driver), which is
    writable by root or through a udev rule. Returns True when the timer is at ``latency_ms``
    afterwards; False (logged) where the driver has no such file or it cannot be written.
    """
    name = Path(os.path.realpath(device)).name
    timer = sysfs_root / name / "latency_timer"
    try:
        current = int(timer.read_text().strip())
    except (OSError, ValueError):
        return False
    if current <= latency_ms:
        return True
    try:
        timer.write_text(f"{latency_ms}\n")
    except OSError as exc:
        log.warning("%s: latency timer stays at %d ms (cannot write %s: %s); a udev rule can "
                    "set it to %d ms", device, current, timer, exc, latency_ms)
        return False
    log.info("%s: latency timer %d ms -> %d ms", device, current, latency_ms)
    return True


def open_serial(url: str, **kwargs: Any) -> Any:
    """``serial.serial_for_url(url, **kwargs)`` opened exclusively, ``auto`` resolved, and an
    FTDI adapter's latency timer lowered (:func:`set_low_latency`).

    ``exclusive=True`` locks a POSIX device with ``flock`` (a second exclusive open fails with
    ``SerialException``); URL handlers without a device (``socket://``, ``loop://``) ignore it.

    Raises:
        PortNotFoundError: ``auto`` found no board or several.
        serial.SerialException: the port cannot be opened (or is held by another program).
    """
    import serial

    url = resolve_port(url)
    kwargs.setdefault("exclusive", True)
    ser = serial.serial_for_url(url, **kwargs)
    if "://" not in url:
        set_low_latency(url)
    return ser


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ballplate-ports",
        description="List the serial ports; known boards (Arduino, FTDI, CH340, CP210x, ...) "
                    "first, and the one --port auto would pick.")
    p.add_argument("--all", action="store_true",
                   help="also list ports that are no known board (e.g. built-in UARTs)")
    p.add_argument("--json", action="store_true", help="print the ports as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ballplate-ports``: 0 with at least one known board, 1 without (2 bad
    input, 130 interrupted; :mod:`ballplate.command`)."""
    from ballplate.command import run_command

    return run_command("ballplate-ports", lambda: _run(argv))


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    ports = find_ports()
    shown = ports if args.all else [c for c in ports if c.board is not None]
    if args.json:
        print(json.dumps([{**asdict(c), "usb_id": c.usb_id} for c in shown], indent=2))
    else:
        for c in shown:
            print(f"{c.device:<22} {c.usb_id:<10} {c.board or '-':<48} {c.description}")
        try:
            print(f"--port auto: {pick_board(ports)}", file=sys.stderr)
        except PortNotFoundError as exc:
            print(str(exc), file=sys.stderr)
    return 0 if any(c.board is not None for c in ports) else 1


if __name__ == "__main__":
    sys.exit(main())
