"""A host writing as fast as it can into the simulated device's pty for 3 s (issue 16): bytes
written, the device process's memory before and after, whether it still answers a PING.

    python benchmarks/fault_uart_flood.py
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from ballplate.firmware_protocol.client import LinkConfig, ServoLink
from ballplate.firmware_protocol.device_sim import start_device_sim
from ballplate.firmware_protocol.errors import ProtocolError


def rss_mib(pid: int) -> float:
    """Resident memory of a process (MiB)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(seconds: float = 3.0) -> None:
    """Flood the device, then print the figures."""
    with start_device_sim(115200, physics=False) as dev:
        before = rss_mib(dev.process.pid)
        fd = os.open(dev.device_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        junk, written, t_end = bytes(range(1, 256)) * 64, 0, time.monotonic() + seconds
        while time.monotonic() < t_end:
            try:
                written += os.write(fd, junk)
            except BlockingIOError:
                time.sleep(0.0005)
            try:
                while os.read(fd, 65536):
                    pass
            except BlockingIOError:
                pass
        os.close(fd)
        after = rss_mib(dev.process.pid)
        try:
            config = LinkConfig(disarm_wait_s=0, request_retries=10)
            with ServoLink(dev.device_path, 115200, config) as link:
                answer = f"PING answered in {link.ping() * 1e3:.1f} ms"
        except ProtocolError as exc:
            answer = f"no answer ({type(exc).__name__})"
        overrun = dev.status()["counters"].get("rx_overrun_bytes", "n/a")
    print(f"{written / 1e6:.1f} MB written in {seconds:g} s; device RSS {before:.0f} -> "
          f"{after:.0f} MiB; rx_overrun_bytes {overrun}; {answer}")


if __name__ == "__main__":
    main()
