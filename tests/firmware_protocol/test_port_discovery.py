"""Finding the device's serial port (``--port auto``, ``ballplate-ports``) and opening it
exclusively; pyserial's own ``ListPortInfo`` entries stand in for plugged-in boards."""

from __future__ import annotations

import os
import tty
from pathlib import Path

import pytest
import serial
from serial.tools import list_ports
from serial.tools.list_ports_common import ListPortInfo

from ballplate.firmware_protocol import ports
from ballplate.firmware_protocol.ports import (
    PortNotFoundError,
    find_ports,
    open_serial,
    resolve_port,
    set_low_latency,
)


def port(device: str, vid: int | None = None, pid: int | None = None,
         description: str = "n/a") -> ListPortInfo:
    info = ListPortInfo(device, skip_link_detection=True)
    info.vid, info.pid, info.description = vid, pid, description
    return info


UNO = port("/dev/ttyACM0", 0x2341, 0x0043, "Arduino Uno")
CH340 = port("/dev/ttyUSB0", 0x1A86, 0x7523, "USB2.0-Serial")
UART = port("/dev/ttyS0")


def test_known_boards_are_recognised_and_listed_first() -> None:
    found = find_ports([UART, CH340, UNO])
    assert [c.device for c in found] == ["/dev/ttyACM0", "/dev/ttyUSB0", "/dev/ttyS0"]
    assert found[0].board == "Arduino Uno R3" and found[0].usb_id == "2341:0043"
    assert found[1].board.startswith("CH340")
    assert found[2].board is None and found[2].usb_id == "-"
    # An Arduino product not in the table is still an Arduino board.
    assert find_ports([port("/dev/ttyACM1", 0x2341, 0x9999)])[0].board.startswith("Arduino")


def test_auto_picks_the_one_board_and_refuses_none_or_several() -> None:
    assert resolve_port("auto", [UART, UNO]) == "/dev/ttyACM0"
    assert resolve_port("/dev/ttyUSB3", []) == "/dev/ttyUSB3"  # anything else passes through
    with pytest.raises(PortNotFoundError, match=r"no Arduino board.*/dev/ttyS0.*ballplate-ports"):
        resolve_port("auto", [UART])
    with pytest.raises(PortNotFoundError, match=r"2 boards found: /dev/ttyACM0.*/dev/ttyUSB0"):
        resolve_port("auto", [UNO, CH340])


def test_ballplate_ports_lists_what_list_ports_reports(monkeypatch, capsys) -> None:
    monkeypatch.setattr(list_ports, "comports", lambda: [UART, UNO])
    assert ports.main([]) == 0
    captured = capsys.readouterr()
    assert "/dev/ttyACM0" in captured.out and "2341:0043" in captured.out
    assert "/dev/ttyS0" not in captured.out  # only with --all
    assert "--port auto: /dev/ttyACM0" in captured.err
    assert ports.main(["--all", "--json"]) == 0
    assert '"device": "/dev/ttyS0"' in capsys.readouterr().out
    monkeypatch.setattr(list_ports, "comports", lambda: [UART])
    assert ports.main([]) == 1
    assert "no Arduino board" in capsys.readouterr().err


def test_deploy_with_port_auto_and_no_board_is_bad_input(monkeypatch, capsys,
                                                         tmp_path: Path) -> None:
    from ballplate.deploy.cli import main

    monkeypatch.setattr(list_ports, "comports", lambda: [UART])
    assert main(["--port", "auto", "--calibration", "sim", "--camera", "sim",
                 "--world-state", str(tmp_path / "ws"),
                 "--duration", "1", "--out", str(tmp_path / "out")]) == 2
    assert "--port auto: no Arduino board" in capsys.readouterr().err


@pytest.fixture()
def pty_path():
    master, slave = os.openpty()
    tty.setraw(master)
    try:
        yield os.ttyname(slave)
    finally:
        os.close(slave)
        os.close(master)


def test_a_port_is_opened_exclusively(pty_path: str) -> None:
    first = open_serial(pty_path, baudrate=115200, timeout=0)
    try:
        with pytest.raises(serial.SerialException, match="exclusively lock"):
            open_serial(pty_path, baudrate=115200, timeout=0)
    finally:
        first.close()
    second = open_serial(pty_path, baudrate=115200, timeout=0)  # free again once closed
    second.close()


def test_servo_link_reports_a_port_held_by_another_program(pty_path: str) -> None:
    from ballplate.firmware_protocol.client import ServoLink
    from ballplate.firmware_protocol.errors import LinkLostError

    holder = open_serial(pty_path, timeout=0)
    try:
        with pytest.raises(LinkLostError, match="exclusively lock"):
            ServoLink(pty_path).connect()
    finally:
        holder.close()


def test_ftdi_latency_timer_is_lowered_where_sysfs_has_it(tmp_path: Path) -> None:
    # The ftdi_sio driver's sysfs layout: <root>/ttyUSB0/latency_timer holding "16".
    (tmp_path / "ttyUSB0").mkdir()
    timer = tmp_path / "ttyUSB0" / "latency_timer"
    timer.write_text("16\n")
    assert set_low_latency("/dev/ttyUSB0", sysfs_root=tmp_path) is True
    assert timer.read_text().strip() == "1"
    assert set_low_latency("/dev/ttyUSB0", sysfs_root=tmp_path) is True  # already low
    assert set_low_latency("/dev/ttyACM0", sysfs_root=tmp_path) is False  # CDC-ACM: no timer
