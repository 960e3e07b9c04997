"""Print the issue-16 fault table from the summaries ``benchmarks/fault_table.sh OUT`` wrote."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ballplate.cpu import describe

FAULTS = {"none": "none", "corrupt1": "1 % of bytes bit-flipped (`--corrupt-rate 0.01`)",
          "corrupt5": "5 % of bytes bit-flipped (`--corrupt-rate 0.05`)",
          "stall02": "device stall 0.2 s (`--stall-at 8 --stall-for 0.2`)",
          "stall1": "device stall 1.0 s (`--stall-at 8 --stall-for 1.0`)",
          "reset": "device reset (`--reset-at 8`)",
          "kill": "device process killed (`--kill-device-at 15`)"}


def main(out: Path) -> None:
    """Print one markdown row per fault."""
    print(describe())  # the CPU these figures come from
    codes = dict(line.split() for line in (out / "codes.txt").read_text().splitlines()
                 if not line.startswith(" "))
    print("| fault | balls run | balls kept | success | link errors | reconnects | device losses "
          "| levelled (s) | link down (s) | lost at end | deadline misses | exit |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key, label in FAULTS.items():
        path = out / f"{key}.json"
        if not path.exists():
            print(f"| {label} | no summary | | | | | | | | | | {codes.get(key)} |")
            continue
        s = json.loads(path.read_text())
        eps = s["episode_results"]
        print(f"| {label} | {len(eps)} of {s['config']['episodes']} "
              f"| {sum(not e['dropped'] for e in eps)} | {sum(e['success'] for e in eps)} "
              f"| {s['link_errors']} | {s['reconnects']} | {s['device_losses']} "
              f"| {s['levelled_s']:.2f} | {s['link_down_s']:.2f} | {s['device_lost_at_end']} "
              f"| {s['deadline_misses']} of {s['cycles']} | {codes.get(key)} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
