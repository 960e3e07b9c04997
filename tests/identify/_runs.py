"""Run folders in the format the excitation writes, made of synthetic rows (no rig, no
simulator)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ballplate.deploy.telemetry import TELEMETRY_COLUMNS
from ballplate.identify.excite import EXCITATION_COLUMNS


def write_run(run: Path, cycles: int = 1500, excite: bool = True, completed: bool = True,
              drop_column: str | None = None, lost_at: int | None = None) -> Path:
    """A run folder in the format the excitation writes (synthetic rows)."""
    run.mkdir(parents=True, exist_ok=True)
    columns = [c for c in TELEMETRY_COLUMNS if c != drop_column]
    rng = np.random.default_rng(0)
    with open(run / "telemetry.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for i in range(cycles):
            tilt = 0.1 * math.sin(i / 7.0) if excite else 0.0
            w.writerow({"cycle": i, "t_s": 100 + 0.02 * i, "frame_index": i, "frame_age_ms": 40,
                        "capture_ms": 1, "track_ms": 1, "estimate_ms": 0.1, "infer_ms": 0.1,
                        "send_ms": 0.1, "ball_found": 1, "u_m": 0.01 * rng.normal(),
                        "v_m": 0.01 * rng.normal(), "tilt_x_rad": tilt, "tilt_y_rad": -tilt,
                        "servo1_deg": math.degrees(tilt), "servo2_deg": -math.degrees(tilt),
                        "mode": "level_ball_lost" if lost_at is not None and i >= lost_at
                        else "active", "rtt_ms": 5})
    with open(run / "excitation.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=EXCITATION_COLUMNS)
        w.writeheader()
        for i in range(cycles):
            w.writerow({"cycle": i, "phase": "doublet", "probe": "p"})
    (run / "excitation.json").write_text(json.dumps({
        "schema": "ballplate-excitation", "schema_version": 1, "completed": completed,
        "failure": None if completed else "the ball was lost 3.0 s into the excitation: put "
                                          "the ball back near the centre and re-run the "
                                          "excitation",
        "tilt_limit_rad": 0.25, "markers": False, "rolling_factor": 0.6,
        "frame_stamps": "arrival"}))
    return run
