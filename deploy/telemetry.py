"""Per-cycle telemetry of the deploy loop: a CSV log, a summary and PNG plots.

Each cycle writes one row with per-stage durations (capture, track, estimate, infer, send,
telemetry), what was seen, what the policy asked for and what was actually sent. The log is
written to ``<name>.<random>.partial`` (created with ``O_EXCL``, so never through a planted
symlink) from the first row on and renamed into place when it is closed, so a complete file is
never confused with the remains of a crash (which stay readable as ``.partial``), and a run that
fails before its first cycle leaves no file behind. Rows reach the operating system at least
every :data:`FLUSH_INTERVAL_S`, so a crashed or killed process loses at most the last half
second of them.
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from ballplate.atomic import save_figure_atomic

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FLUSH_INTERVAL_S", "STAGES", "TELEMETRY_COLUMNS", "TelemetryLog", "load_telemetry",
           "plot_telemetry", "summarize", "summary_table"]

STAGES: tuple[str, ...] = ("capture", "track", "estimate", "infer", "send", "telemetry")
"""Stages of one cycle, in order; each has a ``<stage>_ms`` column."""

TELEMETRY_COLUMNS: tuple[str, ...] = (
    "cycle", "t_s", "lateness_ms", "frame_index", "frame_age_ms",
    *(f"{s}_ms" for s in STAGES),
    "compute_ms", "ball_found", "confidence", "u_m", "v_m",
    "obs_x", "obs_y", "obs_vx", "obs_vy",
    "action_x", "action_y", "tilt_x_rad", "tilt_y_rad", "servo1_deg", "servo2_deg",
    "mode", "link_ok", "device_state", "rtt_ms", "link_errors", "reconnects",
    "true_u_m", "true_v_m", "episode", "device_losses",
)
"""Columns of the telemetry CSV; ``compute_ms`` runs from frame in hand to set-point written."""

FLUSH_INTERVAL_S = 0.5
"""The log's buffer goes to the OS at least this often (with the row that finds it due): a
process that crashes or is killed loses at most this much of its telemetry (issue 21: a 64 KiB
buffer lost the first 4 s of a killed run). A flush is a ``write`` into the page cache, about
50 rows at 50 Hz; there is no ``fsync`` before :meth:`TelemetryLog.close`, so a power cut may
lose more."""

FRESH_DETECTION_S = 0.1
"""A detection counts for the control cycles up to this long after its frame arrived: a camera
of 10 fps or more that sees the ball sees it in every cycle of a faster loop, and a camera gone
blind (no frames: a dead device's stale scene, an unplugged camera) stops counting after this
long."""

LOST_SILENCE_S = 1.0
"""A device silent (no telemetry) for this long at the end of a run counts as lost."""


class TelemetryLog:
    """Streams telemetry rows to CSV; a context manager that finalises the file on exit."""

    def __init__(self, path: str | os.PathLike[str],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self._clock = clock
        self._flush_due = -math.inf
        self._file: IO[str] | None = None
        self._writer: csv.DictWriter | None = None
        self._partial: Path | None = None
        self._closed = False
        self.rows = 0

    def _open(self) -> csv.DictWriter:
        fd, name = tempfile.mkstemp(dir=self.path.parent, prefix=f"{self.path.name}.",
                                    suffix=".partial")
        self._partial = Path(name)
        self._file = os.fdopen(fd, "w", newline="", buffering=1 << 16)
        self._writer = csv.DictWriter(self._file, fieldnames=TELEMETRY_COLUMNS,
                                      extrasaction="raise")
        self._writer.writeheader()
        return self._writer

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one cycle; missing columns are left empty, unknown ones are an error."""
        if self._closed:
            raise ValueError(f"{self.path}: the telemetry log is closed")
        (self._writer or self._open()).writerow(row)
        self.rows += 1
        now = self._clock()
        if now >= self._flush_due:
            self._file.flush()
            self._flush_due = now + FLUSH_INTERVAL_S

    def close(self) -> Path:
        """Flush, close and move the file into place (a header-only file when no cycle ran);
        return its path."""
        if not self._closed:
            self._closed = True
            if self._writer is None:
                self._open()
            assert self._file is not None and self._partial is not None
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._partial, self.path)
        return self.path

    def discard(self) -> None:
        """Close and delete the partial file (a run that failed at start-up); idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._file is not None and self._partial is not None:
            self._file.close()
            self._partial.unlink(missing_ok=True)

    def __enter__(self) -> TelemetryLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def load_telemetry(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a telemetry CSV into one array per column (numbers as float, NaN where empty)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {c: np.zeros(0) for c in TELEMETRY_COLUMNS}
    out: dict[str, np.ndarray] = {}
    for col in rows[0]:
        values = [r[col] for r in rows]
        try:
            out[col] = np.array([float(v) if v not in ("", None) else math.nan for v in values])
        except ValueError:
            out[col] = np.array(values, dtype=object)
    return out


def _percentile(values: np.ndarray, q: float) -> float | None:
    values = values[np.isfinite(values)]
    return float(np.percentile(values, q)) if values.size else None


def _detected_fraction(columns: Mapping[str, np.ndarray]) -> float:
    """Share of control cycles with a fresh detection: the newest frame found the ball and came
    at most FRESH_DETECTION_S before the cycle. ``ball_found`` is empty in a cycle without a new
    frame; counting only the frames that came read a blind camera as a ball seen (issue 21)."""
    found = np.asarray(columns.get("ball_found", np.zeros(0)), dtype=float)
    t = np.asarray(columns.get("t_s", np.zeros(found.size)), dtype=float)
    if not found.size or t.size != found.size:
        return 0.0
    came = np.isfinite(found)
    newest = np.maximum.accumulate(np.where(came, np.arange(found.size), -1))
    have = newest >= 0
    last = np.where(have, newest, 0)
    seen = have & (found[last] == 1) & (t - t[last] <= FRESH_DETECTION_S)
    return float(seen.mean())


def summarize(columns: Mapping[str, np.ndarray], deadline_misses: int,
              extra: Mapping[str, Any] | None = None, period_s: float = 0.0) -> dict[str, Any]:
    """Summary of a run from its telemetry columns (latency percentiles, faults, modes).

    ``ball_detected_fraction`` is the share of control cycles with a fresh detection (see
    :data:`FRESH_DETECTION_S`), not of the frames that came. Faults: ``link_errors``,
    ``reconnects`` and ``device_losses`` (the newest counters), ``levelled_s`` (time the
    supervisor levelled the plate instead of obeying the policy), ``link_down_s`` (time the link
    was not ok), ``final_device_state`` and ``device_lost_at_end`` (the device was gone or
    silent at the last cycle)."""
    compute = np.asarray(columns.get("compute_ms", np.zeros(0)), dtype=float)
    cycles = int(compute.size)
    modes: dict[str, int] = {}
    for m in columns.get("mode", np.zeros(0, dtype=object)):
        modes[str(m)] = modes.get(str(m), 0) + 1
    summary: dict[str, Any] = {
        "cycles": cycles,
        "deadline_misses": int(deadline_misses),
        "deadline_miss_rate": (deadline_misses / cycles) if cycles else 0.0,
        "latency_ms_p50": _percentile(compute, 50),
        "latency_ms_p99": _percentile(compute, 99),
        "latency_ms_max": _percentile(compute, 100),
        "stage_ms_p50": {s: _percentile(np.asarray(columns.get(f"{s}_ms", []), float), 50)
                         for s in STAGES},
        "stage_ms_p99": {s: _percentile(np.asarray(columns.get(f"{s}_ms", []), float), 99)
                         for s in STAGES},
        "ball_detected_fraction": _detected_fraction(columns),
        "modes": modes,
    }
    errors = np.asarray(columns.get("link_errors", np.zeros(0)), dtype=float)
    summary["link_errors"] = int(np.nanmax(errors)) if errors.size and np.isfinite(
        errors).any() else 0
    reconnects = np.asarray(columns.get("reconnects", np.zeros(0)), dtype=float)
    summary["reconnects"] = int(np.nanmax(reconnects)) if reconnects.size and np.isfinite(
        reconnects).any() else 0
    losses = np.asarray(columns.get("device_losses", np.zeros(0)), dtype=float)
    summary["device_losses"] = int(np.nanmax(losses)) if losses.size and np.isfinite(
        losses).any() else 0
    t = np.asarray(columns.get("t_s", np.zeros(0)), dtype=float)
    dt = np.diff(t, append=t[-1] + period_s) if t.size else t
    mode_names = np.asarray(columns.get("mode", np.zeros(0, dtype=object))).astype(str)
    link_ok = np.asarray(columns.get("link_ok", np.zeros(0)), dtype=float)
    summary["levelled_s"] = float(dt[np.char.startswith(mode_names, "level")].sum()) \
        if dt.size else 0.0
    summary["link_down_s"] = float(dt[link_ok == 0].sum()) if dt.size and link_ok.size else 0.0
    states = np.asarray(columns.get("device_state", np.zeros(0, dtype=object))).astype(str)
    summary["final_device_state"] = str(states[-1]) if states.size else ""
    # Lost at the end: the port was gone at the last cycle, or the device had been silent (no
    # telemetry) for the last LOST_SILENCE_S; a telemetry late by a few frames is not a loss.
    gone = np.isin(states, ("lost", "silent"))
    trailing = int(np.argmin(gone[::-1])) if gone.size and not gone.all() else int(gone.size)
    silent_s = float(dt[dt.size - trailing:].sum()) if trailing else 0.0
    summary["device_lost_at_end"] = bool(states.size and (
        states[-1] == "lost" or silent_s >= LOST_SILENCE_S))
    if extra:
        summary.update(extra)
    return summary


def summary_table(summary: Mapping[str, Any], first: Sequence[tuple[str, str]] = ()) -> str:
    """The closing summary of a run for a person: one line per figure, name and value in two
    columns (``summary.json`` holds all of it for programs). ``first``: rows of the command's
    own to put on top (the demo's balls kept)."""
    cycles = int(summary.get("cycles") or 0)

    def ms(value: Any) -> str:
        return "-" if value is None else f"{value:.2f}"

    misses = int(summary.get("deadline_misses") or 0)
    losses = int(summary.get("device_losses") or 0)
    lost = " (lost at the end)" if summary.get("device_lost_at_end") else ""
    rows = [
        *first,
        ("ball seen", f"{100 * float(summary.get('ball_detected_fraction') or 0.0):.1f} % of "
                      f"{cycles} cycles"),
        ("latency p50 / p99", f"{ms(summary.get('latency_ms_p50'))} / "
                              f"{ms(summary.get('latency_ms_p99'))} ms"),
        ("deadline misses", f"{misses} of {cycles} cycles"),
        ("link errors", str(int(summary.get("link_errors") or 0))),
        ("reconnects", str(int(summary.get("reconnects") or 0))),
        ("device losses", f"{losses}{lost}"),
        ("plate levelled", f"{float(summary.get('levelled_s') or 0.0):.2f} s"),
    ]
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"  {name:<{width}}  {value}" for name, value in rows)


def plot_telemetry(columns: Mapping[str, np.ndarray], out_dir: str | os.PathLike[str],
                   plate_half_size_m: float | None = None) -> list[Path]:
    """Write trajectory, tilt and per-stage latency PNGs; return their paths."""
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(columns.get("t_s", np.zeros(0)), float)
    t = t - t[0] if t.size else t
    paths: list[Path] = []

    fig = Figure(figsize=(5.5, 5.5))
    ax = fig.subplots()
    u, v = np.asarray(columns["u_m"], float), np.asarray(columns["v_m"], float)
    ax.plot(u * 1000, v * 1000, ".", ms=2, label="measured (tracker)")
    tu, tv = (np.asarray(columns.get("true_u_m", []), float),
              np.asarray(columns.get("true_v_m", []), float))
    if tu.size and np.isfinite(tu).any():
        ax.plot(tu * 1000, tv * 1000, "-", lw=0.7, alpha=0.7, label="ground truth (sim)")
    if plate_half_size_m:
        h = plate_half_size_m * 1000
        ax.plot([-h, h, h, -h, -h], [-h, -h, h, h, -h], "k-", lw=1, label="plate edge")
    ax.set_xlabel("u (mm)")
    ax.set_ylabel("v (mm)")
    ax.set_aspect("equal")
    ax.set_title("Ball trajectory on the plate")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=8)
    paths.append(_save_tight(fig, out / "trajectory.png"))

    fig = Figure(figsize=(8, 5))
    axes = fig.subplots(2, 1, sharex=True)
    axes[0].plot(t, np.degrees(np.asarray(columns["tilt_x_rad"], float)), label="θx")
    axes[0].plot(t, np.degrees(np.asarray(columns["tilt_y_rad"], float)), label="θy")
    axes[0].set_ylabel("commanded tilt (°)")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, np.asarray(columns["u_m"], float) * 1000, label="u")
    axes[1].plot(t, np.asarray(columns["v_m"], float) * 1000, label="v")
    axes[1].set_ylabel("ball position (mm)")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=8)
    fig.suptitle("Tilt and ball position")
    paths.append(_save_tight(fig, out / "tilt.png"))

    fig = Figure(figsize=(8, 4.5))
    ax = fig.subplots()
    series = [(s, np.asarray(columns.get(f"{s}_ms", []), float)) for s in STAGES]
    series.append(("compute (frame→bytes)", np.asarray(columns.get("compute_ms", []), float)))
    finite = [vals[np.isfinite(vals)] for _, vals in series]
    top = max((np.percentile(f, 99.5) for f in finite if f.size), default=1.0)
    bins = np.linspace(0, max(top, 1e-3), 60)
    for (name, _), vals in zip(series, finite, strict=True):
        if vals.size:
            ax.hist(np.clip(vals, 0, bins[-1]), bins=bins, histtype="step", lw=1.2,
                    label=f"{name}: p50 {np.median(vals):.3f} p99 "
                          f"{np.percentile(vals, 99):.3f} ms")
    ax.set_yscale("log")
    ax.set_xlabel("milliseconds")
    ax.set_ylabel("cycles")
    ax.set_title("Per-stage latency of the deploy loop")
    ax.legend(fontsize=7)
    paths.append(_save_tight(fig, out / "latency_hist.png"))
    return paths


def _save_tight(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    return save_figure_atomic(fig, path)
