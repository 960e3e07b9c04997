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


# ---------------------------------------------------------------------------- issue 21, items 3-5
def test_a_file_at_world_state_is_refused_and_left_as_it_was(tmp_path, capsys) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("keep me")
    link = tmp_path / "dev"
    assert main(["--no-physics", "--world-state", str(notes), "--link", str(link)]) == 2
    err = capsys.readouterr().err
    assert "not a world-state file" in err and len(err.strip().splitlines()) == 1, err
    assert notes.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]  # no link, no temp


@pytest.mark.parametrize("kind", ["symlink", "fifo", "folder"])
def test_a_symlink_fifo_or_folder_at_world_state_is_refused(tmp_path, capsys, kind) -> None:
    target = tmp_path / "target.txt"
    target.write_text("keep me")
    path = tmp_path / "world.bin"
    if kind == "symlink":
        path.symlink_to(target)
    elif kind == "fifo":
        os.mkfifo(path)
    else:
        path.mkdir()
    assert main(["--no-physics", "--world-state", str(path)]) == 2
    err = capsys.readouterr().err
    assert "world-state path" in err and "Traceback" not in err, err
    assert target.read_text() == "keep me" and (path.is_symlink() or path.exists())


def test_a_previous_runs_world_state_is_replaced_a_live_ones_refused(tmp_path) -> None:
    from ballplate.simulated.world_state import (
        WorldStatePathError,
        WorldStateReader,
        WorldStateWriter,
    )

    path = tmp_path / "world.bin"
    with WorldStateWriter(path), pytest.raises(WorldStatePathError, match="live file"):
        WorldStateWriter(path)
    with WorldStateWriter(path) as again:  # the first one closed: its file is replaced
        assert WorldStateReader(path).read() is None
        assert again.path == str(path)


def test_a_running_device_sims_link_is_not_taken_over(tmp_path) -> None:
    link = tmp_path / "ttyPLATE"
    with start_device_sim(115200, physics=False, link_path=str(link)) as first:
        r = subprocess.run([sys.executable, "-m", "ballplate.simulated.device_sim",
                            "--no-physics", "--link", str(link)], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "running device sim" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert os.readlink(link) == first.device_path
        with ServoLink(str(link), 115200, LinkConfig(disarm_wait_s=0)) as host:
            assert host.ping() < 1.0
    assert not link.exists() and not link.is_symlink()  # removed by the one that made it


@pytest.mark.parametrize("pty_reused", [False, True])
def test_a_stale_link_of_a_dead_run_is_replaced(tmp_path, pty_reused) -> None:
    if pty_reused and not sys.platform.startswith("linux"):
        pytest.skip("a reused pty number is told from a live link on Linux only")
    link = tmp_path / "ttyPLATE"
    master, slave = os.openpty()  # the dead run's pty number, handed to another program
    try:
        link.symlink_to(os.ttyname(slave) if pty_reused else "/dev/pts/999999")
        with start_device_sim(115200, physics=False, link_path=str(link)) as device:
            assert os.readlink(link) == device.device_path
    finally:
        os.close(master)
        os.close(slave)


def test_a_control_path_longer_than_a_unix_socket_holds_is_one_line(tmp_path, capsys) -> None:
    deep = tmp_path / ("d" * 60) / ("e" * 60)
    deep.mkdir(parents=True)
    assert main(["--no-physics", "--control", str(deep / "control.sock")]) == 2
    err = capsys.readouterr().err
    assert "longer than a Unix socket" in err and len(err.strip().splitlines()) == 1, err
    assert list(deep.iterdir()) == []


@pytest.fixture
def device():
    from ballplate.simulated.device_sim import DeviceSim

    sim = DeviceSim(DeviceSimConfig(physics=False))
    yield sim
    sim.close()


@pytest.mark.parametrize("line", [
    b'{"cmd": "fault", "garbage_bytes": 1e999}',
    b'{"cmd": "fault", "garbage_bytes": 1.5}',
    b'{"cmd": "fault", "stall_s": 1e999}',
    b'{"cmd": "fault", "stall_s": true}',
    b'{"cmd": "fault", "reset": "yes"}',
    b'{"cmd": "fault", "flip_rat": 0.1}',
    b'{"cmd": "fault", "garbage_bytes": ' + b"9" * 5000 + b"}",
    b"[" * 100_000,
    b'{"cmd": ' + b'{"a": ' * 50_000 + b"1" + b"}" * 50_000 + b"}",
    b'"status"',
    b"\xff\xfe",
])
def test_a_bad_control_line_is_answered_not_fatal(device, line) -> None:
    reply = device.command(line)
    assert reply["ok"] is False and reply["error"], reply
    assert device.command(b'{"cmd": "status"}')["ok"]


@pytest.mark.parametrize("change", [
    {"drop_rate": 5}, {"latency_ms": float("inf")}, {"flip_rate": "0.1"}, {"drop_rate": True},
    {"flip_rate": 0.2, "latency_ms": -1}, {"drop_rate": 0.1, "stall_s": -1},
    {"drop_rate": 0.1, "garbage_bytes": 10**9}, {"drop_rate": 0.1, "reset": 1},
])
def test_a_fault_change_answered_not_ok_changes_nothing(device, change) -> None:
    before = device.status()
    reply = device.command({"cmd": "fault", **change})
    assert reply["ok"] is False, reply
    after = device.status()
    assert after["faults"] == before["faults"]
    assert after["counters"] == before["counters"] and not after["stalled"]


def test_a_valid_fault_change_takes_effect_on_the_line(device) -> None:
    assert device.command({"cmd": "fault", "drop_rate": 0.25, "latency_ms": 3})["ok"]
    assert device.line.faults.drop_rate == 0.25 and device.line.faults.latency_ms == 3.0


def test_garbage_bursts_queue_no_more_than_the_line_holds(device) -> None:
    from ballplate.simulated.device_sim import MAX_GARBAGE_BYTES

    for _ in range(60):
        assert device.command({"cmd": "fault", "garbage_bytes": MAX_GARBAGE_BYTES})["ok"]
    assert len(device.line._rx) <= RX_BACKLOG_BYTES
    assert device.line._tx_garbage_bytes() <= MAX_GARBAGE_BYTES
    counters = device.status()["counters"]
    assert counters["garbage_bytes"] == 2 * 60 * MAX_GARBAGE_BYTES
    assert counters["rx_overrun_bytes"] >= 60 * MAX_GARBAGE_BYTES - RX_BACKLOG_BYTES


def test_sixty_maximum_garbage_bursts_keep_memory_bounded_and_the_device_answering() -> None:
    from ballplate.simulated.device_sim import MAX_GARBAGE_BYTES

    with start_device_sim(115200, physics=False) as device:
        rss0 = rss_kib(device.process.pid)
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(device.control_path)
        s.settimeout(60)
        burst = json.dumps({"cmd": "fault", "garbage_bytes": MAX_GARBAGE_BYTES}).encode()
        s.sendall(b"\n".join([burst] * 60) + b"\n")  # all queued before the device steps
        replies = b""
        while replies.count(b"\n") < 60:
            replies += s.recv(65536)
        s.close()
        assert all(json.loads(r)["ok"] for r in replies.splitlines())
        assert rss_kib(device.process.pid) - rss0 < 50_000
        with ServoLink(device.device_path, 115200, LinkConfig(disarm_wait_s=0)) as link:
            assert link.ping() < 1.0
        assert device.status()["ok"]
