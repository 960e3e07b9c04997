"""How closely a demo run's loop tracked the ball, from its ``telemetry.csv`` and
``summary.json``: the figures of docs/RESULTS.md's touch panel section.

    python -m ballplate.simulated.demo.tracking runs/touch_py runs/cam_py

Per run: balls kept against the simulation's on the same starts, each cycle's newest reading
(``u_m``, ``v_m``) and the observation's position (``obs_x``, ``obs_y``) against the truth the
demo logged (``true_u_m``, ``true_v_m``), and the sample-to-set-point latency
(``frame_age_ms + compute_ms`` of the cycles that acted).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "tracking_figures"]


def _pct(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def tracking_figures(run: str | Path) -> dict[str, Any]:
    """The figures of one demo run's folder.

    Raises:
        FileNotFoundError: the folder lacks telemetry.csv or summary.json.
    """
    from ballplate.deploy.telemetry import load_telemetry

    run = Path(run)
    r = load_telemetry(run / "telemetry.csv")
    s = json.loads((run / "summary.json").read_text())
    tu, tv = r["true_u_m"], r["true_v_m"]
    have = np.isfinite(tu) & np.isfinite(tv)
    found = have & (r["ball_found"] == 1) & np.isfinite(r["u_m"])
    reading = np.hypot(r["u_m"] - tu, r["v_m"] - tv)[found] * 1e3
    acted = have & (r["mode"] == "active")
    estimate = np.hypot(r["obs_x"] - tu, r["obs_y"] - tv)[acted] * 1e3
    new = (np.isfinite(r["frame_age_ms"]) & np.isfinite(r["compute_ms"])
           & (r["mode"] == "active"))
    latency = (r["frame_age_ms"] + r["compute_ms"])[new]
    return {
        "run": str(run),
        "kept": [int(e["success"]) for e in s["episode_results"]],
        "sim_kept": [int(e["success"]) for e in s.get("sim_episode_results", [])],
        "reading_vs_truth_mm": (_pct(reading, 50), _pct(reading, 95)),
        "estimate_vs_truth_mm": (_pct(estimate, 50), _pct(estimate, 95)),
        "sample_to_setpoint_ms": (_pct(latency, 50), _pct(latency, 95)),
        "cycle_latency_ms": (s.get("latency_ms_p50"), s.get("latency_ms_p99")),
        "deadline_misses": s.get("deadline_misses"),
        **{k: v for k, v in s.items() if k.startswith("touch_")},
    }


def main(argv: list[str] | None = None) -> int:
    """Print the figures of each run folder given, one JSON object a line."""
    from ballplate.command import UsageError, run_command

    def run() -> int:
        folders = sys.argv[1:] if argv is None else argv
        if not folders:
            raise UsageError("give one or more demo output folders (ballplate-demo --out)")
        for folder in folders:
            try:
                print(json.dumps(tracking_figures(folder)))
            except FileNotFoundError as exc:
                raise UsageError(f"{folder}: not a demo run's folder ({exc.filename} is "
                                 f"missing)") from None
        return 0

    return run_command("python -m ballplate.simulated.demo.tracking", run)


if __name__ == "__main__":
    raise SystemExit(main())
