"""15 connect+arm tries on a line that flips a bit in 5 % of the bytes, each direction (issue 16).

    python benchmarks/fault_connect_noisy_line.py
"""

from __future__ import annotations

import contextlib
import sys
import time

from ballplate.firmware_protocol.client import LinkConfig, ServoLink
from ballplate.firmware_protocol.device_sim import FaultConfig, start_device_sim
from ballplate.firmware_protocol.errors import ProtocolError

from ballplate.cpu import describe


def main(tries: int = 15) -> None:
    """Print how many of ``tries`` connect+arm attempts succeeded and how long they took."""
    print(describe())  # the CPU these figures come from
    ok, times = 0, []
    faults = FaultConfig(flip_rate=0.05, seed=11)
    with start_device_sim(115200, physics=False, faults=faults) as dev:
        for _ in range(tries):
            t = time.monotonic()
            link = ServoLink(dev.device_path, 115200, LinkConfig(disarm_wait_s=0))
            try:
                link.connect()
                link.arm()
                ok += 1
            except ProtocolError as exc:
                print("  fail:", type(exc).__name__, file=sys.stderr)
            finally:
                times.append(time.monotonic() - t)
                with contextlib.suppress(ProtocolError):
                    link.close()
    times.sort()
    print(f"{ok} of {tries} connect+arm succeeded; median {times[len(times) // 2]:.2f} s, "
          f"max {times[-1]:.2f} s")


if __name__ == "__main__":
    main()
