"""The simulated serial line on its own (no pty, no clock): wire time, latency, overrun of the RX
backlog, the UART buffer of a stalled device, and the byte faults."""

from __future__ import annotations

import random

import pytest

from ballplate.simulated.device_sim import RX_BACKLOG_BYTES, FaultConfig
from ballplate.simulated.device_sim.line import Line

COUNTERS = ("uart_overflow_bytes", "dropped_bytes", "flipped_bytes", "garbage_bytes",
            "rx_overrun_bytes", "tx_overflow_bytes")


def _line(faults: FaultConfig | None = None, byte_time_s: float = 10 / 115200,
          uart: int = 64) -> Line:
    return Line(faults or FaultConfig(), random.Random(1), byte_time_s, uart,
                dict.fromkeys(COUNTERS, 0))


def test_bytes_arrive_one_wire_time_apart_after_the_latency() -> None:
    line = _line(FaultConfig(latency_ms=2.0), byte_time_s=0.001)
    line.receive_from_host(b"abc", 0.0)
    assert line.deliver(0.0025) == b""
    assert line.wait_s(0.0, 1.0, stalled=False) == pytest.approx(0.003)
    assert line.deliver(0.0031) == b"a"
    assert line.deliver(0.0051) == b"bc"
    line.send_to_host(b"xy", 1.0)
    assert list(line.due_to_host(1.0039)) == []
    assert list(line.due_to_host(1.0041)) == [b"xy"]


def test_a_host_faster_than_the_line_overruns_the_backlog() -> None:
    line = _line()
    line.receive_from_host(bytes(RX_BACKLOG_BYTES + 100), 0.0)
    assert line.counters["rx_overrun_bytes"] == 100
    line.receive_from_host(b"12", 0.0)
    assert line.counters["rx_overrun_bytes"] == 102


def test_a_stalled_device_keeps_only_its_uart_buffer() -> None:
    line = _line(byte_time_s=0.0, uart=64)
    line.receive_from_host(bytes(range(100)), 0.0)
    line.hold(0.0)
    assert line.counters["uart_overflow_bytes"] == 36
    assert line.wait_s(0.0, 0.5, stalled=True) == 0.5
    line.receive_from_host(b"\xff", 0.1)
    assert line.deliver(0.1) == bytes(range(64)) + b"\xff"
    line.receive_from_host(b"lost", 0.2)
    line.reset()
    assert line.deliver(1.0) == b""


def test_faults_drop_flip_and_add_garbage_and_are_counted() -> None:
    line = _line(FaultConfig(drop_rate=0.5), byte_time_s=0.0)
    line.receive_from_host(bytes(1000), 0.0)
    got = line.deliver(0.0)
    assert len(got) + line.counters["dropped_bytes"] == 1000
    assert 400 < line.counters["dropped_bytes"] < 600
    flips = _line(FaultConfig(flip_rate=1.0), byte_time_s=0.0)
    flips.send_to_host(bytes(50), 0.0)
    (sent,) = flips.due_to_host(0.0)
    assert all(bin(b).count("1") == 1 for b in sent)
    assert flips.counters["flipped_bytes"] == 50
    flips.garbage(16, 0.0)
    assert len(flips.deliver(0.0)) == 16 and flips.counters["garbage_bytes"] == 32
    with pytest.raises(ValueError, match="garbage_bytes"):
        flips.garbage(-1, 0.0)
