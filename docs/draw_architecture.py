"""Draw docs/images/architecture.png: the rooms on their floors and the imports between them.

The floors are the layering test's (``tests/project/test_layering.py``: ``FLOORS``), the arrows
are counted from the code by the same import walk, so the picture cannot drift from either::

    python docs/draw_architecture.py            # writes docs/images/architecture.png
"""

from __future__ import annotations

import collections
import sys
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.project.test_layering import FLOORS, imports, modules, room_of  # noqa: E402

HOLDS = {
    "ground": "contract, estimator, validation,\ncontrollers, options, rigs, atomic",
    "firmware_protocol": "wire codec, host client,\nports, C firmware",
    "calibration": "camera, plate, servo, colour,\ntracker, one JSON file",
    "deploy": "real-time loop, camera, policy,\nsupervisor, link, telemetry, view",
    "sim": "PyBullet world, randomisation,\nscenarios, evaluation harness",
    "identify": "excitation run, fit,\nfitted plate",
    "training": "SAC, checkpoints, export,\nballplate-eval, sweeps, Ray",
    "simulated": "renderer, synthetic camera,\ndevice sim, AVR, demo",
}


def arrows() -> collections.Counter[tuple[str, str]]:
    """Import statements from one room into another, counted over the whole tree."""
    counts: collections.Counter[tuple[str, str]] = collections.Counter()
    for room in FLOORS:
        for module, path in modules(room):
            seen = set()
            for _, target in imports(path, module):
                other = room_of(target)
                if other is not None and other != room and (other, target) not in seen:
                    seen.add((other, target))
                    counts[(room, other)] += 1
    return counts


def draw(out: Path) -> Path:
    floors: dict[int, list[str]] = collections.defaultdict(list)
    for room, floor in FLOORS.items():
        floors[floor].append(room)
    fig = Figure(figsize=(10, 9), dpi=110)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.93))
    ax.set_xlim(0, 10)
    ax.set_ylim(-0.6, len(floors) * 1.3)
    ax.axis("off")
    fig.suptitle("ballplate: one floor per layer (an arrow points at what a room imports)",
                 fontsize=12)
    centre: dict[str, tuple[float, float]] = {}
    rig = {"ground", "firmware_protocol", "calibration", "deploy"}
    for floor, rooms in sorted(floors.items()):
        y = floor * 1.3
        ax.text(0.05, y + 0.35, f"floor {floor}", fontsize=9, color="0.4")
        width = 7.6 / len(rooms)
        for i, room in enumerate(rooms):
            x = 1.6 + i * width + 0.1
            colour = "#d8ecd8" if room in rig else ("#f4e2c8" if room == "simulated"
                                                   else "#dce6f4")
            ax.add_patch(FancyBboxPatch((x, y), width - 0.3, 0.85, boxstyle="round,pad=0.04",
                                        facecolor=colour, edgecolor="0.3"))
            name = "ballplate (ground)" if room == "ground" else room
            ax.text(x + 0.12, y + 0.62, name, fontsize=10, weight="bold")
            ax.text(x + 0.12, y + 0.1, HOLDS[room], fontsize=7.5, color="0.15")
            centre[room] = (x + (width - 0.3) / 2, y + 0.42)
    order = {room: i - (len(FLOORS) - 1) / 2 for i, room in enumerate(FLOORS)}
    against = 0
    for (src, dst), n in sorted(arrows().items()):
        (x0, y0), (x1, y1) = centre[src], centre[dst]
        up = FLOORS[dst] >= FLOORS[src]
        against += up
        # Spread the ends along the boxes: each arrow leaves by its target's slot and arrives
        # at its source's, so no two share a line.
        start = (x0 + 0.45 * order[dst], y0 + (0.42 if up else -0.42))
        end = (x1 + 0.45 * order[src], y1 + (-0.42 if up else 0.42))
        ax.add_patch(FancyArrowPatch(start, end,
                                     arrowstyle="-|>", mutation_scale=9, lw=0.5 + 0.08 * n,
                                     color="red" if up else "0.45", alpha=0.7,
                                     connectionstyle="arc3,rad=0.08"))
    ax.text(0.05, -0.45, "green: the rig path (numpy, OpenCV, onnxruntime, pyserial only);  "
            "orange: simulated hardware (top floor);  line width: import count;  "
            f"red: an arrow against the floors ({against})", fontsize=8, color="0.3")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


if __name__ == "__main__":
    print(draw(ROOT / "docs" / "images" / "architecture.png"))
