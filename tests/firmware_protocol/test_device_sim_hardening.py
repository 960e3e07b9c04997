"""Issue 16: the simulated device's paths and buffers. It deletes nothing it did not make, its
incoming bytes are bounded like a real UART's, and no control client can freeze it."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time

import pytest

from ballplate.firmware_protocol.client import LinkConfig, ServoLink
from ballplate.simulated.device_sim import (
    CONTROL_LINE_BYTES,
    RX_BACKLOG_BYTES,
    DeviceSimConfig,
    main,
    start_device_sim,
)
from ballplate.simulated.device_sim.testing import flood_pty, rss_kib

pytestmark = pytest.mark.hil


@pytest.mark.parametrize("flag", ["--link", "--control"])
def test_an_existing_file_at_link_or_control_is_refused_not_deleted(tmp_path, capsys,
                                                                    flag) -> None:
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    assert main(["--no-physics", flag, str(victim)]) == 2
    err = capsys.readouterr().err
    assert "not deleted" in err and "Traceback" not in err
    assert victim.read_text() == "keep me"


def test_a_symlink_to_a_file_at_link_is_not_replaced(tmp_path, capsys) -> None:
    target = tmp_path / "target.txt"
    target.write_text("x")
    (tmp_path / "l").symlink_to(target)
    assert main(["--no-physics", "--link", str(tmp_path / "l")]) == 2
    assert os.readlink(tmp_path / "l") == str(target)


def test_bad_protocol_major_baud_and_calibration_are_one_line_errors(tmp_path) -> None:
    bad = tmp_path / "cal.json"
    bad.write_text("[" * 100000)
    for args in (["--no-physics", "--protocol-major", "300"], ["--no-physics", "--baud", "0"],
                 ["--calibration", str(bad)], ["--calibration", str(tmp_path / "missing.json")],
                 ["--no-physics", "--garbage-bytes", "100000000"]):
        r = subprocess.run([sys.executable, "-m", "ballplate.simulated.device_sim",
                            *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    with pytest.raises(ValueError, match="protocol_major"):
        DeviceSimConfig(protocol_major=300)


def test_a_host_writing_faster_than_the_line_overruns_the_uart_and_the_device_still_answers(
        ) -> None:
    with start_device_sim(115200, physics=False) as device:
        rss0 = rss_kib(device.process.pid)
        written = flood_pty(device.device_path, 3.0)  # no delimiter: one endless oversize frame
        assert written > 100 * RX_BACKLOG_BYTES
        st = device.status()
        assert st["counters"]["rx_overrun_bytes"] > 0
        assert rss_kib(device.process.pid) - rss0 < 50_000
        with ServoLink(device.device_path, 115200, LinkConfig(disarm_wait_s=0)) as link:
            assert link.ping() < 1.0


def test_a_control_client_that_never_reads_cannot_freeze_the_device(tmp_path) -> None:
    with start_device_sim(115200, physics=False) as device:
        hog = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        hog.connect(device.control_path)
        hog.setblocking(False)
        line = json.dumps({"cmd": "status"}).encode() + b"\n"
        sent = 0
        t_end = time.monotonic() + 20
        while sent < 4_000_000 and time.monotonic() < t_end:  # replies are ~1 KB each
            try:
                sent += hog.send(line * 100)
            except BlockingIOError:
                time.sleep(0.001)
            except OSError:
                break  # dropped by the device: that is the point
        # The device still serves the protocol and the other control clients.
        with ServoLink(device.device_path, 115200, LinkConfig(disarm_wait_s=0)) as link:
            assert link.ping() < 1.0
        assert device.status()["counters"]["control_clients_dropped"] >= 1
        hog.close()


def test_a_control_line_without_newline_is_bounded(tmp_path) -> None:
    with start_device_sim(115200, physics=False) as device:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(device.control_path)
        s.settimeout(10)
        with contextlib.suppress(OSError):
            s.sendall(b"x" * (CONTROL_LINE_BYTES + 10))
        reply = s.recv(4096)
        assert b"longer than" in reply
        assert s.recv(4096) == b""  # disconnected
        s.close()
        assert device.status()["ok"]
