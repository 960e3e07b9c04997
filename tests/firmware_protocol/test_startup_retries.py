"""Issue 21, items 8 and 9: start-up (HELLO, then ARM) rides through a line as noisy as the running
loop rides through, within a bounded time, and the handshake error says how often HELLO went out."""

from __future__ import annotations

import contextlib
import os

import pytest

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.client import HELLO_INTERVAL_S, LinkConfig, ServoLink
from ballplate.firmware_protocol.errors import HandshakeError, ProtocolError
from ballplate.simulated.device_sim import FaultConfig, start_device_sim


def test_the_handshake_error_names_the_hello_interval_the_link_uses() -> None:
    master, slave = os.openpty()  # a port nobody answers on
    try:
        os.set_blocking(master, False)
        link = ServoLink(os.ttyname(slave), config=LinkConfig(handshake_timeout_s=0.5))
        with pytest.raises(HandshakeError) as info:
            link.connect()
        lo, hi = HELLO_INTERVAL_S
        assert f"every {lo:.2f}-{hi:.2f} s" in str(info.value)
        wire = b""
        with contextlib.suppress(BlockingIOError):
            while chunk := os.read(master, 65536):
                wire += chunk
        hellos = [f for f in codec.StreamDecoder().feed(wire)
                  if isinstance(f.message, codec.Hello)]
        # The pause between two HELLOs is never shorter than the interval's low end.
        assert 2 <= len(hellos) <= 0.5 / lo + 1
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.hil
def test_connect_and_arm_ride_through_ten_percent_bit_flips() -> None:
    ok = 0
    with start_device_sim(115200, physics=False,
                          faults=FaultConfig(flip_rate=0.10, seed=21)) as device:
        for _ in range(10):
            link = ServoLink(device.device_path, 115200, LinkConfig(disarm_wait_s=0))
            try:
                link.connect()
                link.arm()
                ok += 1
            except ProtocolError:
                pass
            finally:
                with contextlib.suppress(ProtocolError):
                    link.close()
    # Each try fails about once in 15-45 (handshake and ARM together, measured: 9, 10, 10, 9 and
    # once 7 of 10 here); before the retries, 4-8 in 10 failed. At least 7 of 10 keeps the old
    # client failing and the new one passing but for about one run in a hundred; the benchmark
    # (benchmarks/fault_connect_noisy_line.py, 15 tries) gives the figure.
    assert ok >= 7, f"{ok} of 10 connect+arm tries rode through 10 % bit flips"
