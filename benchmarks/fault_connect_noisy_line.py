"""15 connect+arm tries on a line that flips a bit in 5 % of the bytes, each direction (issue 16;
``--flip-rate 0.10`` for issue 21's 10 %).

    python benchmarks/fault_connect_noisy_line.py [--flip-rate 0.10] [--tries 15]
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time

from ballplate.cpu import describe
from ballplate.firmware_protocol.client import LinkConfig, ServoLink
from ballplate.firmware_protocol.errors import ProtocolError
from ballplate.simulated.device_sim import FaultConfig, start_device_sim


def main(tries: int = 15, flip_rate: float = 0.05) -> None:
    """Print how many of ``tries`` connect+arm attempts succeeded and how long they took."""
    print(describe())  # the CPU these figures come from
    ok, times = 0, []
    faults = FaultConfig(flip_rate=flip_rate, seed=11)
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
    print(f"{ok} of {tries} connect+arm succeeded at {flip_rate:.0%} bit flips; median "
          f"{times[len(times) // 2]:.2f} s, max {times[-1]:.2f} s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flip-rate", type=float, default=0.05)
    parser.add_argument("--tries", type=int, default=15)
    args = parser.parse_args()
    main(args.tries, args.flip_rate)
