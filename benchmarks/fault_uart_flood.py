"""A host writing as fast as it can into the simulated device's pty for 3 s (issue 16): bytes
written, the device process's memory before and after, whether it still answers a PING.

    python benchmarks/fault_uart_flood.py
"""

from __future__ import annotations

from ballplate.cpu import describe
from ballplate.firmware_protocol.client import LinkConfig, ServoLink
from ballplate.firmware_protocol.errors import ProtocolError
from ballplate.simulated.device_sim import start_device_sim
from ballplate.simulated.device_sim.testing import flood_pty, rss_kib


def rss_mib(pid: int) -> float:
    """Resident memory of a process (MiB; NaN once it has exited)."""
    try:
        return rss_kib(pid) / 1024
    except (OSError, LookupError):
        return float("nan")


def main(seconds: float = 3.0) -> None:
    """Flood the device, then print the figures."""
    print(describe())  # the CPU these figures come from
    with start_device_sim(115200, physics=False) as dev:
        before = rss_mib(dev.process.pid)
        written = flood_pty(dev.device_path, seconds)
        after = rss_mib(dev.process.pid)
        try:
            config = LinkConfig(disarm_wait_s=0, request_timeout_s=0.1, request_retries=10)
            with ServoLink(dev.device_path, 115200, config) as link:
                answer = f"PING answered in {link.ping() * 1e3:.1f} ms"
        except ProtocolError as exc:
            answer = f"no answer ({type(exc).__name__})"
        overrun = dev.status()["counters"].get("rx_overrun_bytes", "n/a")
    print(f"{written / 1e6:.1f} MB written in {seconds:g} s; device RSS {before:.0f} -> "
          f"{after:.0f} MiB; rx_overrun_bytes {overrun}; {answer}")


if __name__ == "__main__":
    main()
