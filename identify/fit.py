"""``ballplate-identify``: the simulator's parameters of one plate, fitted to its telemetry.

Reads the run folder of an excitation (``ballplate-identify excite`` or ``ballplate-demo
--excite``: ``telemetry.csv``, ``excitation.csv``, ``excitation.json``) and fits a model of the
plate whose equations are those of the simulator (:mod:`ballplate.sim.physics`), in numpy, with
no PyBullet:

* **servo and joint**: the target ``J = G · c(t − D) + o`` (commanded tilt ``c`` as sent, gain
  ``G``, level offset ``o`` = mount offset + servo trim, delay ``D``); the plate follows it as
  PyBullet's position-controlled joint does, ``θ ← θ + clip(κ (J − θ), ±S/f)`` at the physics
  rate ``f`` (κ = the joint's position gain, ``S`` the servo speed);
* **ball**: ``ẍ = k g cos θx sin θy − k g c_rr σ(ẋ)``, ``ÿ = −k g sin θx − k g c_rr σ(ẏ)``
  (k the rolling factor, c_rr the rolling resistance), plus the plate's rotation felt by the
  ball (centrifugal, and the ball centre one radius above the joint axes) and the tracker's
  parallax at the commanded tilt, each a fitted coefficient.

Where the plate carries ArUco markers (the run logs their tilt in every frame), ``G``, ``o``,
``D`` and ``S`` are fitted to the measured tilt and the ball gives ``k`` and ``c_rr`` (so the
servo gain and the ball's rolling factor separate; the mount offset and the servo trim never
do: they enter the plate's tilt the same way). Without markers they come from the ball alone:
``k·G`` and ``o`` per axis, ``D`` and ``S`` by a search. The ball's path is fitted in segments of
about a second, each with its own start; every fifth segment is held out, and the score is how
well the fitted model, started from the first quarter-second of a held-out segment, predicts the
rest of it, against the ``rig`` preset's centre. Uncertainties are jackknife standard errors
over ten blocks of the run.

``fitted.json``: ``physics`` (the keys of an episode's ``info["params"]``, the identified values
in place of the preset's centre), ``ranges`` (randomisation ranges centred on the fit, widths
three standard errors, at least a floor per parameter; the rest the preset's), ``estimates``
(value, standard error and unit of each fitted quantity), ``fit`` (score, held-out RMS) and
``warnings``. ``identify.png``: measured against simulated ball paths on held-out segments.

Only numpy and matplotlib: the command runs on the board next to the rig. The simulator's keys
and preset are read from :mod:`ballplate.sim.randomization` and :mod:`ballplate.sim.presets`
when it is installed.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ballplate.atomic import save_figure_atomic
from ballplate.deploy.telemetry import load_telemetry
from ballplate.observation import GRAVITY_MPS2

__all__ = ["FIT_SCHEMA", "IdentificationError", "RunData", "fit_run", "fitted_document",
           "load_run", "plot_fit", "servo_response"]

log = logging.getLogger(__name__)

FIT_SCHEMA = "ballplate-fitted-plate"
FIT_VERSION = 1

PHYSICS_HZ = 240.0
"""The simulator's physics rate: the servo model steps at it."""
JOINT_GAIN = 0.3
"""PyBullet's position gain of the plate joints (``PhysicsParams.joint_position_gain``)."""
MIN_TRACKED_S = 10.0
"""Shortest stretch of tracked ball the fit accepts."""
MIN_TILT_STD_RAD = 0.01
"""Least spread of the commanded tilt per axis that counts as an excitation."""
SLIP_SLACK = 0.1
"""Relative difference of the measured rolling factor from the ball's own that counts as slip
(beyond three standard errors too)."""
MIN_SPEED_MPS = 0.03
"""A stretch of the ball's path is fitted when the ball reaches this speed in it."""

REQUIRED_TELEMETRY = ("cycle", "t_s", "capture_ms", "track_ms", "estimate_ms", "infer_ms",
                      "send_ms", "frame_index", "frame_age_ms", "ball_found", "u_m", "v_m",
                      "tilt_x_rad", "tilt_y_rad", "servo1_deg", "servo2_deg", "mode", "rtt_ms")
REQUIRED_EXCITATION = ("cycle", "phase", "probe", "marker_tilt_x_rad", "marker_tilt_y_rad",
                       "device_servo1_deg", "device_servo2_deg")


class IdentificationError(ValueError):
    """The run cannot be identified from (bad or unsuitable telemetry); says what to redo."""


# ----------------------------------------------------------------------------- loading
@dataclass
class RunData:
    """One excitation run, as the fit needs it (times on the loop's monotonic clock)."""

    cmd_t: np.ndarray
    """When each set-point was written (s)."""
    cmd: np.ndarray
    """Commanded tilt (θx, θy) of each set-point, shape (n, 2) (rad)."""
    frame_t: np.ndarray
    """Time stamp of each new frame (exposure or arrival, see ``frame_stamps``) (s)."""
    frame_age_s: np.ndarray
    """How old each frame was when the loop had it in hand (s)."""
    capture_s: np.ndarray
    """How long the loop's read of each frame took (s; a synthetic camera renders then)."""
    frame_index: np.ndarray
    """The camera's frame counter."""
    ball: np.ndarray
    """Measured ball position (u, v) per frame, NaN where not found (m)."""
    pose_tilt: np.ndarray
    """The tilt the tracker mapped each frame at (the previous command), shape (m, 2)."""
    marker_tilt: np.ndarray
    """Plate tilt measured from the markers per frame, NaN where not measured, (m, 2)."""
    rtt_s: np.ndarray
    """Round-trip times of the link (s)."""
    tilt_limit_rad: float
    """The tilt limit of the run (rad)."""
    sent_deg: np.ndarray
    device_deg: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def command_slew_radps(self, axis: int) -> float:
        """The known slew limit in front of the plate (firmware, device servos), in tilt units.

        The limit is in servo degrees per second; the servo map's slope (sent degrees per
        radian of command, fitted) turns it into tilt.
        """
        slew = self.meta.get("command_slew_deg_per_s")
        ok = np.all(np.isfinite(self.sent_deg), axis=1)
        if not slew or ok.sum() < 10:
            return math.inf
        A = np.column_stack([self.cmd[ok], np.ones(ok.sum())])
        coef, *_ = np.linalg.lstsq(A, self.sent_deg[ok], rcond=None)
        slope = float(np.max(np.abs(coef[axis, :])))
        return float(slew) / slope if slope > 0 else math.inf


def _csv_columns(path: Path, required: tuple[str, ...], what: str) -> dict[str, np.ndarray]:
    try:
        cols = load_telemetry(path)
    except OSError as exc:
        raise IdentificationError(f"cannot read {path} ({exc.strerror}): re-run the "
                                  f"excitation") from None
    except csv.Error as exc:  # a field beyond the csv module's limit (128 kB), a stray NUL
        raise IdentificationError(f"{path} is not a readable CSV ({exc}): the file is "
                                  f"damaged; re-run the excitation") from None
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        # TypeError: a row with more fields than the header (csv files them under None)
        raise IdentificationError(f"{path} is not a readable CSV ({exc}): re-run the "
                                  f"excitation") from None
    missing = [c for c in required if c not in cols]
    if missing:
        raise IdentificationError(f"{path.name} lacks the columns {missing}: it is not {what} "
                                  f"of this version; re-run the excitation")
    return cols


def _number(cols: dict[str, np.ndarray], name: str) -> np.ndarray:
    values = cols[name]
    if values.dtype == object:
        raise IdentificationError(f"column {name!r} holds text where numbers belong: the file "
                                  f"is damaged; re-run the excitation")
    return values.astype(float)


META_NUMBERS = ("tilt_limit_rad", "rolling_factor", "command_slew_deg_per_s")
"""Numbers of ``excitation.json`` the fit reads (each may be absent; the slew also null)."""


def _read_meta(meta_path: Path) -> dict[str, Any]:
    """``excitation.json`` of a completed excitation, its numbers checked.

    Raises:
        IdentificationError: not readable JSON, not an excitation record, a number that is not
            one, or the run did not complete.
    """
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise IdentificationError(f"{meta_path} is not readable JSON ({exc}): re-run the "
                                  f"excitation") from None
    except RecursionError:
        raise IdentificationError(f"{meta_path} is nested too deeply to be an excitation "
                                  f"record: re-run the excitation") from None
    except ValueError:  # an integer of more digits than Python converts (4300)
        raise IdentificationError(f"{meta_path} holds a number too long to read: it is not an "
                                  f"excitation record; re-run the excitation") from None
    if not isinstance(meta, dict) or meta.get("schema") != "ballplate-excitation":
        raise IdentificationError(f"{meta_path} is not an excitation record: re-run the "
                                  f"excitation")
    for key in META_NUMBERS:
        value = meta.get(key)
        if value is None and (key not in meta or key == "command_slew_deg_per_s"):
            continue
        least_ok = 0.0 if key == "command_slew_deg_per_s" else math.nextafter(0.0, 1.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value >= least_ok):
            raise IdentificationError(f"{meta_path}: {key} must be a positive number, got "
                                      f"{str(value)[:40]!r}: the file is damaged; re-run the "
                                      f"excitation")
    if not meta.get("completed"):
        reason = meta.get("failure") or "it stopped early"
        raise IdentificationError(f"the excitation did not complete: {str(reason)[:300]}")
    return meta


def _run_files(run: Path) -> tuple[Path, Path, Path]:
    """``telemetry.csv``, ``excitation.csv`` and ``excitation.json`` of a run folder.

    Raises:
        IdentificationError: not a folder, or one of them is missing.
    """
    if not run.is_dir():
        raise IdentificationError(f"{run} is not a folder: give the --out folder of "
                                  f"ballplate-identify excite (or ballplate-demo --excite)")
    tel_path, exc_path, meta_path = (run / "telemetry.csv", run / "excitation.csv",
                                     run / "excitation.json")
    if not tel_path.exists():
        partial = " (only telemetry.csv.partial: the run crashed)" if (
            run / "telemetry.csv.partial").exists() else ""
        raise IdentificationError(f"{run} holds no telemetry.csv{partial}: run "
                                  f"ballplate-identify excite --out {run} first")
    if not meta_path.exists() or not exc_path.exists():
        raise IdentificationError(f"{run} holds no excitation (excitation.json and "
                                  f"excitation.csv missing): this is not an identification "
                                  f"run; record one with ballplate-identify excite")
    return tel_path, exc_path, meta_path


def load_run(run_dir: str | Path) -> RunData:
    """Read and check an excitation run folder.

    Raises:
        IdentificationError: files missing or damaged, wrong columns, the run aborted (ball
            lost), too short, or no excitation in the commands; the message says what to redo.
    """
    tel_path, exc_path, meta_path = _run_files(Path(run_dir))
    meta = _read_meta(meta_path)
    tel = _csv_columns(tel_path, REQUIRED_TELEMETRY, "the telemetry of ballplate-deploy")
    exc = _csv_columns(exc_path, REQUIRED_EXCITATION, "the log of an excitation")
    cycle = _number(tel, "cycle")
    if cycle.size < 10:
        raise IdentificationError(f"telemetry.csv holds {cycle.size} cycles: far too short; "
                                  f"re-run the excitation and let it finish")
    xcycle = _number(exc, "cycle")
    order = {int(c): i for i, c in enumerate(xcycle) if math.isfinite(c)}
    rows = np.array([order.get(int(c), -1) if math.isfinite(c) else -1 for c in cycle])
    if np.mean(rows >= 0) < 0.9:
        raise IdentificationError("telemetry.csv and excitation.csv do not belong to the same "
                                  "run (cycles do not match): re-run the excitation")
    modes = tel["mode"].astype(str)
    phase = np.where(rows >= 0, np.asarray(exc["phase"], dtype=str)[rows], "")
    lost = np.flatnonzero((modes == "level_ball_lost") & (phase != "wait"))
    if lost.size:
        raise IdentificationError(f"the ball was lost during the excitation (cycle "
                                  f"{int(cycle[lost[0]])}): put it back and re-run the "
                                  f"excitation")
    data = _run_data(tel, exc, rows, phase, meta)
    _check_excitation(data)
    return data


def _run_data(tel: dict[str, np.ndarray], exc: dict[str, np.ndarray], rows: np.ndarray,
              phase: np.ndarray, meta: dict[str, Any]) -> RunData:
    """The fit's view of a run: telemetry rows joined with the excitation log's (``rows``)."""
    n = rows.size
    t = _number(tel, "t_s")
    stage = sum(_number(tel, f"{s}_ms") for s in ("capture", "track", "estimate", "infer",
                                                 "send")) / 1000.0
    tilt = np.column_stack([_number(tel, "tilt_x_rad"), _number(tel, "tilt_y_rad")])
    sent = np.column_stack([_number(tel, "servo1_deg"), _number(tel, "servo2_deg")])
    use = np.all(np.isfinite(sent), axis=1) & np.all(np.isfinite(tilt), axis=1) & (
        phase != "wait")
    cmd_t, cmd = t[use] + stage[use], tilt[use]
    index = _number(tel, "frame_index")
    new = np.isfinite(index) & (phase != "wait")
    age = _number(tel, "frame_age_ms") / 1000.0
    frame_t = t + _number(tel, "capture_ms") / 1000.0 - age
    found = _number(tel, "ball_found") == 1
    ball = np.column_stack([_number(tel, "u_m"), _number(tel, "v_m")])
    ball[~found] = np.nan
    previous = np.vstack([tilt[:1], tilt[:-1]])
    marker = np.full((n, 2), np.nan)
    ok = rows >= 0
    marker[ok, 0] = _number(exc, "marker_tilt_x_rad")[rows[ok]]
    marker[ok, 1] = _number(exc, "marker_tilt_y_rad")[rows[ok]]
    device = np.full((n, 2), np.nan)
    device[ok, 0] = _number(exc, "device_servo1_deg")[rows[ok]]
    device[ok, 1] = _number(exc, "device_servo2_deg")[rows[ok]]
    capture = _number(tel, "capture_ms") / 1000.0
    rtt = _number(tel, "rtt_ms") / 1000.0
    return RunData(cmd_t, cmd, frame_t[new], age[new], capture[new], index[new], ball[new],
                   previous[new], marker[new], rtt[np.isfinite(rtt)],
                   float(meta.get("tilt_limit_rad", 0.25)), sent[use], device[use], meta)


def _check_excitation(data: RunData) -> None:
    """A run long enough, and excited enough, to fit.

    Raises:
        IdentificationError: too short, or no excitation in the commands.
    """
    tracked = np.all(np.isfinite(data.ball), axis=1)
    span = float(np.ptp(data.frame_t[tracked])) if tracked.sum() > 1 else 0.0
    if span < MIN_TRACKED_S or tracked.sum() < 20 * MIN_TRACKED_S:
        raise IdentificationError(f"too short: the ball was tracked in {int(tracked.sum())} "
                                  f"frames over {span:.1f} s, at least {MIN_TRACKED_S:.0f} s "
                                  f"are needed; re-run the excitation and let it finish")
    cmd = data.cmd
    spread = np.std(cmd, axis=0) if cmd.size else np.zeros(2)
    if cmd.shape[0] < 10 or np.min(spread) < MIN_TILT_STD_RAD:
        raise IdentificationError(f"no excitation: the commanded tilt varies by only "
                                  f"{np.min(spread):.4f} rad (std) on one axis, at least "
                                  f"{MIN_TILT_STD_RAD} rad is needed; re-run the excitation "
                                  f"(was a policy run given, or the probes cut short?)")


# ----------------------------------------------------------------------------- the model
def servo_response(grid_t: np.ndarray, cmd_t: np.ndarray, cmd: np.ndarray, gain: float,
                   offset: float, delay_s: float, speed_radps: float,
                   theta0: float | None = None, kappa: float = JOINT_GAIN,
                   command_slew_radps: float = math.inf) -> np.ndarray:
    """The plate's tilt on ``grid_t`` (uniform, one physics step apart) for one axis.

    The command ``c`` written at ``cmd_t`` is held (a change spread over one physics step, so
    the result is continuous in the delay), delayed by ``delay_s`` and slewed at
    ``command_slew_radps`` (the firmware's slew limit, known); the joint target is
    ``gain · c + offset`` and the joint moves by ``clip(kappa · error, ±speed · step)`` per
    step, as PyBullet's position-controlled joint with a velocity limit does.
    """
    h = float(grid_t[1] - grid_t[0])
    shifted = grid_t - delay_s
    idx = np.searchsorted(cmd_t, shifted, side="right")
    cur = cmd[np.clip(idx - 1, 0, cmd.size - 1)]
    prev = cmd[np.clip(idx - 2, 0, cmd.size - 1)]
    since = shifted - cmd_t[np.clip(idx - 1, 0, cmd.size - 1)]
    frac = np.clip(since / h, 0.0, 1.0)
    c = np.where(idx >= 2, prev + (cur - prev) * frac, cur)
    commands = c.tolist()
    step = speed_radps * h
    pre = command_slew_radps * h if math.isfinite(command_slew_radps) else math.inf
    held = commands[0]
    theta = gain * held + offset if theta0 is None else float(theta0)
    out = [0.0] * len(commands)
    for i, ci in enumerate(commands):
        dc = ci - held
        held += pre if dc > pre else (-pre if dc < -pre else dc)
        e = kappa * (gain * held + offset - theta)
        theta += step if e > step else (-step if e < -step else e)
        out[i] = theta
    return np.asarray(out)


def _lm(residual: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, lo: np.ndarray,
        hi: np.ndarray, steps: np.ndarray, iterations: int = 40) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt with forward differences and box bounds (few parameters)."""
    x = np.clip(np.asarray(x0, float), lo, hi)
    r = residual(x)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(iterations):
        J = np.empty((r.size, x.size))
        for i in range(x.size):
            dx = np.zeros_like(x)
            dx[i] = steps[i] if x[i] + steps[i] <= hi[i] else -steps[i]
            J[:, i] = (residual(x + dx) - r) / dx[i]
        A, g = J.T @ J, J.T @ r
        improved = False
        for _ in range(8):
            try:
                delta = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            x_new = np.clip(x + delta, lo, hi)
            r_new = residual(x_new)
            c_new = float(r_new @ r_new)
            if c_new < cost:
                improved = cost - c_new > 1e-9 * cost
                x, r, cost, lam = x_new, r_new, c_new, max(lam / 3, 1e-7)
                break
            lam *= 4
        if not improved:
            break
    return x, cost


@dataclass
class _Axis:
    """One tilt axis and the ball coordinate it drives."""

    tilt: int       # 0: θx, 1: θy
    ball: int       # ball coordinate it drives: θy → u (0), θx → v (1)
    sign: float     # ẍ = +k g sin θy; ÿ = −k g sin θx


AXES = (_Axis(0, 1, -1.0), _Axis(1, 0, +1.0))


def _segments(t: np.ndarray, ok: np.ndarray, length_s: float = 1.0, gap_s: float = 0.1,
              min_frames: int = 12) -> list[np.ndarray]:
    """Index arrays of contiguous tracked stretches, at most ``length_s`` long."""
    idx = np.flatnonzero(ok)
    out: list[np.ndarray] = []
    if idx.size == 0:
        return out
    breaks = np.flatnonzero(np.diff(t[idx]) > gap_s) + 1
    for run in np.split(idx, breaks):
        start = 0
        while start < run.size:
            stop = start + 1
            while stop < run.size and t[run[stop]] - t[run[start]] < length_s:
                stop += 1
            if stop - start >= min_frames:
                out.append(run[start:stop])
            start = stop
    return out


def _double_integral(grid_t: np.ndarray, accel: np.ndarray) -> np.ndarray:
    h = grid_t[1] - grid_t[0]
    vel = np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1]) * h)])
    return np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * h)])


def _smooth_velocity(t: np.ndarray, p: np.ndarray, half_window_s: float = 0.06) -> np.ndarray:
    """Velocity from a local straight-line fit to the positions within ± the window."""
    v = np.full(t.size, np.nan)
    ok = np.isfinite(p)
    tt, pp = t[ok], p[ok]
    lo = np.searchsorted(tt, tt - half_window_s)
    hi = np.searchsorted(tt, tt + half_window_s)
    out = np.full(tt.size, np.nan)
    for i in range(tt.size):
        a, b = lo[i], hi[i]
        if b - a >= 3:
            x = tt[a:b] - tt[i]
            y = pp[a:b]
            sx = x - x.mean()
            denom = float(sx @ sx)
            if denom > 0:
                out[i] = float(sx @ (y - y.mean())) / denom
    v[ok] = out
    return v


@dataclass
class _BallFit:
    coef: np.ndarray
    names: list[str]
    rss: float
    n: int
    features: np.ndarray


def _ball_features(grid_t: np.ndarray, theta: np.ndarray, axis: _Axis, frame_t: np.ndarray,
                   pos_smooth: np.ndarray, vel_smooth: np.ndarray, pose_tilt: np.ndarray,
                   ball_only: bool) -> tuple[np.ndarray, list[str]]:
    """Position features at the frame times (columns), whose coefficients the fit finds."""
    g = GRAVITY_MPS2
    tx, ty = theta[:, 0], theta[:, 1]
    drive = g * np.cos(tx) * np.sin(ty) if axis.ball == 0 else -g * np.sin(tx)
    h = grid_t[1] - grid_t[0]
    rate = np.gradient(theta[:, axis.tilt], h)
    p_grid = np.interp(grid_t, frame_t, pos_smooth)
    v_grid = np.interp(grid_t, frame_t, vel_smooth)
    roll = -g * np.tanh(v_grid / 0.01)
    cent = p_grid * rate**2
    # The plate's rotation flings the ball outwards (x θ̇², ball-and-beam), with the same
    # rolling factor as gravity's share: one coefficient, k.
    feats = [_double_integral(grid_t, drive + cent), _double_integral(grid_t, roll),
             axis.sign * theta[:, axis.tilt],
             _double_integral(grid_t, np.full(grid_t.size, axis.sign * g))]
    names = ["k" if not ball_only else "kG", "k_crr", "plate_angle",
             "level" if not ball_only else "k_offset"]
    cols = [np.interp(frame_t, grid_t, f) for f in feats]
    cols.append(axis.sign * pose_tilt[:, axis.tilt])
    names.append("pose_angle")
    return np.column_stack(cols), names


def _fit_ball(features: np.ndarray, names: list[str], t: np.ndarray, p: np.ndarray,
              segments: list[np.ndarray]) -> _BallFit:
    """Linear least squares: per segment a start and a speed, plus the global coefficients."""
    rows = np.concatenate(segments)
    n_seg = len(segments)
    A = np.zeros((rows.size, 2 * n_seg + features.shape[1]))
    r0 = 0
    for j, seg in enumerate(segments):
        m = seg.size
        A[r0:r0 + m, 2 * j] = 1.0
        A[r0:r0 + m, 2 * j + 1] = t[seg] - t[seg[0]]
        r0 += m
    A[:, 2 * n_seg:] = features[rows]
    y = p[rows]
    w = np.ones(rows.size)
    coef = np.zeros(A.shape[1])
    for _ in range(3):  # Huber reweighting: a tracker glitch or a stall must not steer it
        sol, *_ = np.linalg.lstsq(A * w[:, None], y * w, rcond=None)
        coef = sol
        res = y - A @ coef
        s = 1.4826 * np.median(np.abs(res)) + 1e-9
        w = np.sqrt(np.minimum(1.0, 2.0 * s / np.maximum(np.abs(res), 1e-12)))
    res = y - A @ coef
    return _BallFit(coef[2 * n_seg:], names, float(np.sum((w * res) ** 2)), rows.size,
                    features)


def _predict_segment(fit: _BallFit, t: np.ndarray, p: np.ndarray, seg: np.ndarray,
                     head_s: float = 0.25) -> tuple[np.ndarray, np.ndarray] | None:
    """Predict a segment from its first ``head_s``: start state from the head, then the model."""
    model = fit.features[seg] @ fit.coef
    rel = t[seg] - t[seg[0]]
    head = rel <= head_s
    if head.sum() < 4 or (~head).sum() < 4:
        return None
    A = np.column_stack([np.ones(head.sum()), rel[head]])
    start, *_ = np.linalg.lstsq(A, p[seg][head] - model[head], rcond=None)
    pred = start[0] + start[1] * rel + model
    return pred, head


# ----------------------------------------------------------------------------- the fit
@dataclass
class _Setup:
    data: RunData
    grid_t: np.ndarray
    segments: list[np.ndarray]
    train: list[np.ndarray]
    held: list[np.ndarray]
    pos_smooth: np.ndarray
    vel_smooth: np.ndarray


def _setup(data: RunData) -> _Setup:
    t0 = min(data.cmd_t[0], data.frame_t[0]) - 0.2
    t1 = max(data.cmd_t[-1], data.frame_t[-1]) + 0.05
    grid_t = np.arange(t0, t1, 1.0 / PHYSICS_HZ)
    ok = np.all(np.isfinite(data.ball), axis=1)
    pos = np.column_stack([np.interp(data.frame_t, data.frame_t[ok], data.ball[ok, i])
                           for i in (0, 1)])
    vel = np.column_stack([_smooth_velocity(data.frame_t, pos[:, i]) for i in (0, 1)])
    vel = np.nan_to_num(vel)
    # A ball resting on a plate tilted less than its rolling resistance stays put (static
    # friction), which the rolling model cannot follow; stretches where it barely moves
    # carry nothing about the gain either, so only moving stretches are fitted.
    speed = np.hypot(vel[:, 0], vel[:, 1])
    segments = [s for s in _segments(data.frame_t, ok) if np.max(speed[s]) > MIN_SPEED_MPS]
    held = [s for i, s in enumerate(segments) if i % 5 == 2]
    train = [s for i, s in enumerate(segments) if i % 5 != 2]
    return _Setup(data, grid_t, segments, train, held, pos, vel)


def _tilt_fit(data: RunData, grid_t: np.ndarray, axis: int, keep: np.ndarray,
              x0: np.ndarray, shift: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """Fit (G, o, D, S) of one axis to the markers' tilt on the frames ``keep``.

    The command-to-plate delay of a real loop varies from probe to probe (a descheduled
    process, a USB frame, the servo's PWM period), and a single delay would make the ramps look
    steeper than they are; so each probe gets its own delay shift (``shift``, one per command,
    searched when not given) and the speed comes from the ramps' shape.
    """
    meas = data.marker_tilt[:, axis]
    use = keep & np.isfinite(meas)
    ft, y = data.frame_t[use], meas[use]
    cmd = data.cmd[:, axis]
    pre = data.command_slew_radps(axis)
    lo = np.array([0.3, -0.2, 0.0, 0.5])
    hi = np.array([3.0, 0.2, 0.3, 30.0])
    steps = np.array([1e-3, 1e-4, 5e-4, 0.05])

    def fit(x_start: np.ndarray, cmd_t: np.ndarray) -> np.ndarray:
        def residual(x: np.ndarray) -> np.ndarray:
            theta = servo_response(grid_t, cmd_t, cmd, x[0], x[1], x[2], x[3],
                                   command_slew_radps=pre)
            r = np.interp(ft, grid_t, theta) - y
            s = 1.4826 * np.median(np.abs(r)) + 1e-6  # Huber-like: detector misreads
            return np.where(np.abs(r) > 3 * s,
                            np.sign(r) * (3 * s + 0.1 * (np.abs(r) - 3 * s)), r)

        return _lm(residual, x_start, lo, hi, steps)[0]

    if shift is None:
        x = fit(x0, data.cmd_t)
        shift = _probe_shifts(data, grid_t, axis, x, pre, keep)
    x = fit(x0, data.cmd_t + shift)
    slopes = _ramp_slopes(data, grid_t, axis, x, pre, keep, shift)
    if slopes.size >= 5:
        # The speed from the ramps themselves: frame pairs the model puts wholly inside a
        # speed-limited ramp. Less sensitive to how the ramps' ends are modelled than the fit.
        x[3] = float(np.median(slopes))
        x = fit(x, data.cmd_t + shift)
        again = _ramp_slopes(data, grid_t, axis, x, pre, keep, shift)
        x[3] = float(np.median(again if again.size >= 5 else slopes))
    return x, shift


def _ramp_slopes(data: RunData, grid_t: np.ndarray, axis: int, x: np.ndarray, pre: float,
                 keep: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """|Δθ/Δt| of consecutive marker frames during which the model's joint is at full speed."""
    theta = servo_response(grid_t, data.cmd_t + shift, data.cmd[:, axis], *x,
                           command_slew_radps=pre)
    rate = np.abs(np.gradient(theta, grid_t[1] - grid_t[0]))
    fast = rate >= 0.9 * x[3]
    meas = data.marker_tilt[:, axis]
    idx = np.flatnonzero(keep & np.isfinite(meas))
    t = data.frame_t[idx]
    out = []
    for i in range(idx.size - 1):
        dt = t[i + 1] - t[i]
        if not 0.005 < dt < 0.06:
            continue
        a, b = np.searchsorted(grid_t, [t[i], t[i + 1]])
        if b > a and np.all(fast[a:b + 1]):
            out.append(abs(meas[idx[i + 1]] - meas[idx[i]]) / dt)
    return np.asarray(out)


def _probe_shifts(data: RunData, grid_t: np.ndarray, axis: int, x: np.ndarray, pre: float,
                  keep: np.ndarray, search_s: float = 0.03) -> np.ndarray:
    """Per-probe delay shifts: each burst of large command changes is re-timed on its own."""
    cmd_t, cmd = data.cmd_t, data.cmd[:, axis]
    shift = np.zeros(cmd_t.size)
    jumps = np.flatnonzero(np.abs(np.diff(cmd)) >= 0.04) + 1
    if jumps.size == 0:
        return shift
    groups = np.split(jumps, np.flatnonzero(np.diff(cmd_t[jumps]) > 0.4) + 1)
    theta = servo_response(grid_t, cmd_t, cmd, *x, command_slew_radps=pre)
    meas = data.marker_tilt[:, axis]
    h = grid_t[1] - grid_t[0]
    for group in groups:
        t_a, t_b = cmd_t[group[0]] - 0.025, cmd_t[group[-1]] + 0.2
        inside = (cmd_t >= t_a) & (cmd_t < t_b)
        frames = keep & np.isfinite(meas) & (data.frame_t >= t_a + x[2]) & (
            data.frame_t < t_b + x[2])
        if frames.sum() < 4:
            continue
        sub = grid_t[(grid_t >= t_a) & (grid_t < t_b + x[2] + 0.05)]
        if sub.size < 10:
            continue
        theta0 = float(np.interp(sub[0], grid_t, theta))
        best = (math.inf, 0.0)
        for delta in np.arange(-search_s, search_s + 1e-9, 0.002):
            shifted = np.where(inside, cmd_t + delta, cmd_t)
            shifted = np.maximum.accumulate(shifted)
            local = servo_response(sub, shifted, cmd, *x, theta0=theta0,
                                   command_slew_radps=pre)
            r = np.interp(data.frame_t[frames], sub, local) - meas[frames]
            cost = float(np.sum(np.minimum(r**2, (5 * h * x[3]) ** 2)))
            best = min(best, (cost, float(delta)))
        shift[inside] = best[1]
    return shift


def _theta_grid(setup: _Setup, servo: np.ndarray,
                shifts: np.ndarray | None = None) -> np.ndarray:
    d = setup.data
    return np.column_stack([servo_response(
        setup.grid_t, d.cmd_t + (shifts[a] if shifts is not None else 0.0), d.cmd[:, a],
        *servo[a], command_slew_radps=d.command_slew_radps(a)) for a in (0, 1)])


def _ball_axis(setup: _Setup, theta: np.ndarray, axis: _Axis, segments: list[np.ndarray],
               ball_only: bool) -> _BallFit:
    d = setup.data
    feats, names = _ball_features(setup.grid_t, theta, axis, d.frame_t,
                                  setup.pos_smooth[:, axis.ball], setup.vel_smooth[:, axis.ball],
                                  d.pose_tilt, ball_only)
    return _fit_ball(feats, names, d.frame_t, d.ball[:, axis.ball], segments)


SEARCH_DELAY_STEP_S = 0.002
"""Resolution of the ball-only search for the delay (its finer pass)."""
SEARCH_SPEED_STEP = 0.08
"""Relative resolution of the ball-only search for the servo speed (its finer pass)."""


def _ball_only_servo(setup: _Setup, segments: list[np.ndarray],
                     progress: bool = False) -> np.ndarray:
    """Delay and speed by a search on the ball's fit (no markers): gain 1, offset 0."""
    from tqdm import tqdm

    scores: list[list[tuple[float, float, float]]] = [[], []]
    for delay in tqdm(np.arange(0.0, 0.1001, 0.005), desc="delay and speed",
                      disable=not progress, leave=False):
        for speed in (2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0, 8.0):
            servo = np.array([[1.0, 0.0, delay, speed]] * 2)
            theta = _theta_grid(setup, servo)
            for i, axis in enumerate(AXES):
                scores[i].append((_ball_axis(setup, theta, axis, segments, True).rss, delay,
                                  speed))
    best = [min(axis_scores) for axis_scores in scores]
    delay = float(np.mean([b[1] for b in best]))
    speed = float(np.mean([b[2] for b in best]))
    # Refine on a finer grid around the best point, both axes together.
    fine: list[tuple[float, float, float]] = []
    step = SEARCH_DELAY_STEP_S
    for dd in np.arange(delay - 3 * step, delay + 3.01 * step, step):
        for ss in speed * (1 + SEARCH_SPEED_STEP * np.arange(-2, 3)):
            servo = np.array([[1.0, 0.0, max(dd, 0.0), ss]] * 2)
            theta = _theta_grid(setup, servo)
            rss = sum(_ball_axis(setup, theta, a, segments, True).rss for a in AXES)
            fine.append((rss, max(dd, 0.0), ss))
    _, delay, speed = min(fine)
    return np.array([[1.0, 0.0, delay, speed]] * 2)


@dataclass
class _Estimate:
    servo: np.ndarray            # (2, 4): G, o, D, S per tilt axis
    ball: list[_BallFit]         # per AXES entry
    ball_only: bool
    shifts: np.ndarray | None = None  # (2, n commands): per-probe delay shifts

    def values(self, k_nominal: float) -> Quantities:
        """The derived quantities, per tilt axis where they are per axis."""
        eff_gain, eff_off, k, crr = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
        for axis, fit in zip(AXES, self.ball, strict=True):
            c = dict(zip(fit.names, fit.coef, strict=True))
            a = axis.tilt
            if self.ball_only:
                eff_gain[a] = float(c["kG"])
                eff_off[a] = float(c["k_offset"]) / k_nominal
                k[a] = math.nan
                crr[a] = float(c["k_crr"]) / k_nominal
            else:
                k[a] = float(c["k"])
                eff_gain[a] = k[a] * float(self.servo[a, 0])
                eff_off[a] = float(self.servo[a, 1]) + float(c["level"]) / max(k[a], 1e-3)
                crr[a] = float(c["k_crr"]) / max(k[a], 1e-3)
        return {"effective_gain": eff_gain, "effective_offset_rad": eff_off,
                "rolling_factor": k, "rolling_resistance": float(np.mean(crr)),
                "rolling_resistance_axes": crr,
                "servo_gain_seen": [float(self.servo[a, 0]) for a in (0, 1)],
                "level_offset_seen": [float(self.servo[a, 1]) for a in (0, 1)],
                "delay_s": [float(self.servo[a, 2]) for a in (0, 1)],
                "servo_speed_radps": [float(self.servo[a, 3]) for a in (0, 1)]}


def _estimate(setup: _Setup, keep_frames: np.ndarray, segments: list[np.ndarray],
              markers: bool, x0: np.ndarray | None = None,
              shifts: np.ndarray | None = None, progress: bool = False) -> _Estimate:
    d = setup.data
    if markers:
        servo = np.zeros((2, 4))
        found = np.zeros((2, d.cmd_t.size))
        for a in (0, 1):
            start = x0[a] if x0 is not None else np.array([1.0, 0.0, 0.02, 4.0])
            servo[a], found[a] = _tilt_fit(d, setup.grid_t, a, keep_frames, start,
                                           None if shifts is None else shifts[a])
        theta = _theta_grid(setup, servo, found)
        gentle = _gentle(setup, theta, segments)
        return _Estimate(servo, [_ball_axis(setup, theta, ax, gentle, False) for ax in AXES],
                         False, found)
    servo = x0 if x0 is not None else _ball_only_servo(setup, segments, progress)
    theta = _theta_grid(setup, servo)
    return _Estimate(servo, [_ball_axis(setup, theta, ax, segments, True) for ax in AXES],
                     True)


def _gentle(setup: _Setup, theta: np.ndarray, segments: list[np.ndarray],
            fast_radps: float = 3.0, after_s: float = 0.3, min_segments: int = 8
            ) -> list[np.ndarray]:
    """The stretches of the ball's path away from fast plate motion.

    A plate that starts and stops at full servo speed jolts the ball, which can slip (on a
    slick plate it does): its path then says little about the rolling gain. Frames within
    ``after_s`` of the plate moving faster than ``fast_radps`` are left out of the ball's fit
    when enough stretches remain (the servo's speed comes from the markers).
    """
    d = setup.data
    h = setup.grid_t[1] - setup.grid_t[0]
    rate = np.max(np.abs(np.gradient(theta, h, axis=0)), axis=1)
    fast_t = setup.grid_t[rate > fast_radps]
    if fast_t.size == 0:
        return segments
    i = np.searchsorted(fast_t, d.frame_t, side="right") - 1
    since = np.where(i >= 0, d.frame_t - fast_t[np.clip(i, 0, None)], np.inf)
    calm = since > after_s
    out = []
    for seg in segments:
        keep = seg[calm[seg]]
        if keep.size < 12:
            continue
        for run in np.split(keep, np.flatnonzero(np.diff(keep) > 1) + 1):
            if run.size >= 12:
                out.append(run)
    return out if len(out) >= min_segments else segments


def _jackknife(values: list[Quantities]) -> Quantities:
    """Jackknife standard errors of every (possibly per-axis) value."""
    n = len(values)
    out: Quantities = {}
    for key in values[0]:
        arr = np.array([np.asarray(v[key], float) for v in values])
        out[key] = (np.sqrt((n - 1) / n * np.sum((arr - arr.mean(axis=0)) ** 2, axis=0))
                    ).tolist()
    return out


Quantities = dict[str, Any]
"""Fitted quantities by name, each a number or a per-axis list (JSON-ready, as in
``fitted.json``'s ``estimates``)."""


@dataclass
class FitResult:
    """What :func:`fit_run` found: the input of :func:`fitted_document` and :func:`plot_fit`."""

    values: Quantities
    """The estimates (per tilt axis where they are per axis)."""
    errors: Quantities
    """Their jackknife standard errors (same keys)."""
    markers: bool
    """Whether the plate's tilt came from its ArUco markers (else from the ball alone)."""
    score: dict[str, float | int | None]
    """The held-out fit: score, RMS of the fit and of the preset's centre (mm), counts."""
    camera: dict[str, float | str]
    """Frame rate and latency of the camera, and how the latency was found."""
    warnings: list[str]
    """What the user should know about the run (saturation, slip, too little excitation)."""
    estimate: _Estimate
    """The fitted model itself (for the figure)."""
    setup: _Setup
    """The run as the fit cut it (grid, segments, smoothed paths)."""
    k_nominal: float
    """The rolling factor of the calibrated ball."""


def fit_run(data: RunData, blocks: int = 10, progress: bool = False) -> FitResult:
    """Fit the plate to one run: the estimates, their errors, the score and warnings.

    Raises:
        IdentificationError: too few stretches of moving, tracked ball to fit.
    """
    setup = _setup(data)
    if len(setup.train) < 8:
        raise IdentificationError(f"too short: only {len(setup.segments)} stretches of tracked "
                                  f"ball of about a second; re-run the excitation and let it "
                                  f"finish")
    markers_frac = float(np.mean(np.all(np.isfinite(data.marker_tilt), axis=1)))
    markers = bool(data.meta.get("markers")) and markers_frac > 0.3
    k_nominal = float(data.meta.get("rolling_factor", 0.6))
    all_frames = np.ones(data.frame_t.size, bool)
    full = _estimate(setup, all_frames, setup.train, markers, progress=progress)
    values = full.values(k_nominal)
    # Jackknife: leave one block of the run out (frames and segments), refit.
    edges = np.quantile(data.frame_t, np.linspace(0, 1, blocks + 1))
    jk = []
    from tqdm import tqdm

    for b in tqdm(range(blocks), desc="uncertainty", disable=not progress, leave=False):
        lo, hi = edges[b], edges[b + 1]
        keep = (data.frame_t < lo) | (data.frame_t > hi)
        segs = [s for s in setup.train if not (lo <= data.frame_t[s[0]] <= hi)]
        est = _estimate(setup, keep, segs, markers, full.servo, full.shifts)
        jk.append(est.values(k_nominal))
    errors = _jackknife(jk)
    if not markers:
        # The jackknife keeps the searched delay and speed; their error is the search's step.
        errors["delay_s"] = [SEARCH_DELAY_STEP_S] * 2
        errors["servo_speed_radps"] = [SEARCH_SPEED_STEP * v for v in values["servo_speed_radps"]]
    if markers:
        _rolling_prior(values, errors, k_nominal)
    score = _score(setup, full, k_nominal)
    camera = _camera(data, values)
    warnings = _warnings(data, values, errors, markers, k_nominal)
    return FitResult(values, errors, markers, score, camera, warnings, full, setup, k_nominal)


def _rolling_prior(values: Quantities, errors: Quantities, k_nominal: float,
                   slack: float = SLIP_SLACK) -> None:
    """With markers, the ball's rolling factor is a test of the physics, not a free number.

    A ball rolling without slipping has the rolling factor of its build (3/5 for a thin shell);
    where the measured one agrees with it (within three standard errors, or within ``slack``:
    the fitting model's own bias), the effective gain is that factor times the gain the markers
    saw, which they measure to about 1 %. Where it does not, the ball slips: the measured
    factor is kept (the plate then really pushes the ball less) and a warning says so.
    """
    used = []
    for a in (0, 1):
        k, sk = values["rolling_factor"][a], errors["rolling_factor"][a]
        if abs(k - k_nominal) <= max(3 * sk, slack * k_nominal):
            g, sg = values["servo_gain_seen"][a], errors["servo_gain_seen"][a]
            offset_ball = values["effective_offset_rad"][a] - values["level_offset_seen"][a]
            values["effective_gain"][a] = k_nominal * g
            errors["effective_gain"][a] = k_nominal * sg
            values["effective_offset_rad"][a] = (values["level_offset_seen"][a]
                                                 + offset_ball * k / k_nominal)
            used.append(k_nominal)
        else:
            used.append(k)
    values["rolling_factor_used"] = used


def _preset_estimate(setup: _Setup, k_nominal: float) -> _Estimate:
    """The rig preset's centre as a model: gain 1, level, 15 ms, 4.5 rad/s, k nominal."""
    servo = np.array([[1.0, 0.0, 0.015, 4.5]] * 2)
    theta = _theta_grid(setup, servo)
    fits = []
    for axis in AXES:
        feats, names = _ball_features(setup.grid_t, theta, axis, setup.data.frame_t,
                                      setup.pos_smooth[:, axis.ball],
                                      setup.vel_smooth[:, axis.ball], setup.data.pose_tilt,
                                      False)
        coef = np.zeros(len(names))
        coef[names.index("k")] = k_nominal
        coef[names.index("k_crr")] = k_nominal * 0.0045
        fits.append(_BallFit(coef, names, 0.0, 0, feats))
    return _Estimate(servo, fits, False)


def _score(setup: _Setup, est: _Estimate, k_nominal: float) -> dict[str, float | int | None]:
    d = setup.data
    preset = _preset_estimate(setup, k_nominal)
    sse = {"fit": 0.0, "preset": 0.0}
    sst, count = 0.0, 0
    for seg in setup.held:
        for axis, fit, pfit in zip(AXES, est.ball, preset.ball, strict=True):
            p = d.ball[:, axis.ball]
            a = _predict_segment(fit, d.frame_t, p, seg)
            b = _predict_segment(pfit, d.frame_t, p, seg)
            if a is None or b is None:
                continue
            tail = ~a[1]
            y = p[seg][tail]
            sse["fit"] += float(np.sum((a[0][tail] - y) ** 2))
            sse["preset"] += float(np.sum((b[0][tail] - y) ** 2))
            sst += float(np.sum((y - y.mean()) ** 2))
            count += int(tail.sum())
    if count == 0:
        return {"score": None, "heldout_rms_mm": None, "preset_rms_mm": None,
                "heldout_segments": 0}
    return {"score": 1.0 - sse["fit"] / max(sst, 1e-12),
            "preset_score": 1.0 - sse["preset"] / max(sst, 1e-12),
            "heldout_rms_mm": 1000 * math.sqrt(sse["fit"] / count),
            "preset_rms_mm": 1000 * math.sqrt(sse["preset"] / count),
            "heldout_segments": len(setup.held), "heldout_frames": count}


def _camera(data: RunData, values: Quantities) -> dict[str, float | str]:
    """Frame rate from the frame counter, latency from the stamps (see the module doc)."""
    t, idx = data.frame_t, data.frame_index
    halves = np.array_split(np.arange(t.size), 2)
    rates = [(idx[h[-1]] - idx[h[0]]) / max(t[h[-1]] - t[h[0]], 1e-9) for h in halves
             if h.size > 2]
    rate = (idx[-1] - idx[0]) / max(t[-1] - t[0], 1e-9)
    delay = float(np.mean(values["delay_s"]))
    rtt = float(np.median(data.rtt_s)) if data.rtt_s.size else math.nan
    if data.meta.get("frame_stamps") == "exposure":
        # From exposure to the loop asking for the frame (its read, where a synthetic camera
        # renders, is the loop's capture stage).
        age = data.frame_age_s - data.capture_s
        age = age[np.isfinite(age)]
        latency = float(np.median(age))
        latency_err = float(1.2533 * np.std(age) / math.sqrt(max(age.size, 1)))
        action_delay = delay
        how = "frame age when the loop asked for it (frames stamped at exposure)"
    else:
        # Arrival stamps: the fitted delay is command-to-plate plus the camera's latency; the
        # command's share is taken as half the link's round trip.
        action_delay = rtt / 2 if math.isfinite(rtt) else 0.0
        latency = max(delay - action_delay, 0.0)
        latency_err = math.nan
        how = "fitted delay minus half the link's round trip (frames stamped on arrival)"
    return {"frame_rate_hz": float(rate),
            "frame_rate_std_hz": float(np.std(rates)) if len(rates) > 1 else math.nan,
            "latency_s": latency, "latency_std_s": latency_err, "latency_method": how,
            "action_delay_s": action_delay, "rtt_s": rtt}


def _warnings(data: RunData, values: Quantities, errors: Quantities, markers: bool,
              k_nominal: float) -> list[str]:
    out: list[str] = []
    at_limit = np.mean(np.abs(data.cmd) >= data.tilt_limit_rad - 1e-6, axis=0)
    if np.max(at_limit) > 0.05:
        out.append(f"saturated servos: the command sat at the tilt limit in "
                   f"{100 * np.max(at_limit):.0f} % of the cycles; the fit near the limit is "
                   f"unreliable: re-run with a smaller --tilt-limit-deg or re-level the plate")
    dev = data.device_deg
    okd = np.all(np.isfinite(dev), axis=1)
    if okd.sum() > 10:
        clamped = np.mean(np.abs(dev[okd] - data.sent_deg[okd]) > 2.0, axis=0)
        if np.max(clamped) > 0.2:
            out.append(f"saturated servos: the device's servo outputs differ from the set-points "
                       f"by more than 2 deg in {100 * np.max(clamped):.0f} % of the cycles "
                       f"(clamped at the servo limit or slewing): check the servo limits and "
                       f"--tilt-limit-deg")
    if markers:
        k = np.asarray(values["rolling_factor"], float)
        if any(u != k_nominal for u in values.get("rolling_factor_used", [k_nominal] * 2)):
            out.append(f"slipping ball: the ball's rolling factor comes out {k.round(3).tolist()}"
                       f" where a ball rolling without slipping has {k_nominal:.3f}: clean the "
                       f"plate and the ball, or use a plate with more grip, and re-run the "
                       f"excitation")
    rel_speed = np.asarray(errors["servo_speed_radps"]) / np.maximum(
        np.asarray(values["servo_speed_radps"]), 1e-9)
    if np.max(rel_speed) > 0.3:
        out.append("too little excitation: the servo speed is uncertain (the servos were "
                   "rarely slew-limited); it keeps the preset's range: run the full excitation "
                   "schedule")
    rel_gain = np.asarray(errors["effective_gain"]) / np.maximum(
        np.abs(values["effective_gain"]), 1e-9)
    if np.max(rel_gain) > 0.05:
        out.append(f"too little excitation: the effective gain is uncertain by "
                   f"{100 * np.max(rel_gain):.0f} %: run the full excitation schedule")
    return out


# ----------------------------------------------------------------------------- outputs
_FLOORS = {"servo_gain": 0.01, "servo_offset_rad": 0.001, "servo_speed_radps": 0.05,
           "action_delay_s": 0.003, "observation_latency_s": 0.003, "camera_hz": 2.0,
           "rolling_resistance": 0.001}
"""Least half-width of a fitted range (servo speed: relative)."""


def fitted_document(result: FitResult, run_dir: str | Path) -> dict[str, Any]:
    """The content of ``fitted.json`` (see the module docstring).

    Raises:
        IdentificationError: the simulator's parameter names are not installed (no ``train``
            extra).
    """
    v, e, cam = result.values, result.errors, result.camera
    k_nom = result.k_nominal
    gain = [g / k_nom for g in v["effective_gain"]]
    gain_err = [s / k_nom for s in e["effective_gain"]]
    speed = float(np.mean(v["servo_speed_radps"]))
    speed_err = float(np.sqrt(np.mean(np.square(e["servo_speed_radps"]))) / math.sqrt(2))
    speed_ok = speed_err / speed < 0.3
    crr = max(float(v["rolling_resistance"]), 0.0)
    crr_err = float(e["rolling_resistance"])
    estimates = {
        "effective_gain": {"value": v["effective_gain"], "std": e["effective_gain"],
                           "unit": "1", "meaning": "rolling factor x servo gain, per axis "
                                                   "(θx, θy)"},
        "effective_offset_rad": {"value": v["effective_offset_rad"],
                                 "std": e["effective_offset_rad"], "unit": "rad",
                                 "meaning": "mount offset + servo trim, per axis"},
        "servo_speed_radps": {"value": speed, "std": speed_err, "unit": "rad/s",
                              "per_axis": v["servo_speed_radps"]},
        "command_delay_s": {"value": float(np.mean(v["delay_s"])),
                            "std": float(np.sqrt(np.mean(np.square(e["delay_s"])))
                                         / math.sqrt(2)), "unit": "s",
                            "per_axis": v["delay_s"],
                            "meaning": "set-point written to plate moving, in the frames' "
                                       "time base"},
        "camera_latency_s": {"value": cam["latency_s"], "std": cam["latency_std_s"],
                             "unit": "s", "method": cam["latency_method"]},
        "camera_frame_rate_hz": {"value": cam["frame_rate_hz"],
                                 "std": cam["frame_rate_std_hz"], "unit": "Hz",
                                 "note": "frames delivered to the loop (at most its rate)"},
        "rolling_resistance": {"value": crr, "std": crr_err, "unit": "1"},
    }
    if result.markers:
        estimates["rolling_factor"] = {"value": v["rolling_factor"],
                                       "std": e["rolling_factor"], "unit": "1",
                                       "nominal": k_nom, "used": v["rolling_factor_used"],
                                       "meaning": "measured from the ball; where it agrees with "
                                                  "the ball's own (no slip) the effective gain "
                                                  "is the ball's own times the markers' gain"}
        estimates["servo_gain_seen"] = {"value": v["servo_gain_seen"],
                                        "std": e["servo_gain_seen"], "unit": "1",
                                        "meaning": "plate tilt / command, from the markers"}
    physics, ranges, not_identified = _physics_and_ranges(
        gain, gain_err, v["effective_offset_rad"], e["effective_offset_rad"], speed, speed_err,
        speed_ok, cam, crr, crr_err)
    return {"schema": FIT_SCHEMA, "schema_version": FIT_VERSION, "run": str(run_dir),
            "physics": physics, "ranges": ranges, "estimates": estimates,
            "identified_from": "markers and ball" if result.markers else "ball",
            "not_identified": not_identified,
            "fit": result.score, "warnings": result.warnings}


def _physics_and_ranges(gain: list[float], gain_err: list[float], off: list[float],
                        off_err: list[float], speed: float, speed_err: float, speed_ok: bool,
                        cam: dict[str, float | str], crr: float, crr_err: float
                        ) -> tuple[dict[str, Any], dict[str, Any], dict[str, str]]:
    try:
        from ballplate.sim.presets import make_config
        from ballplate.sim.randomization import RandomizationConfig, sample_episode_params
    except ImportError as exc:  # pragma: no cover - a deploy-only install
        raise IdentificationError("writing fitted.json needs the simulator's parameter "
                                  "names: install ballplate with the 'train' extra") from exc
    config = make_config("rig")
    centre = sample_episode_params(np.random.default_rng(0), config.randomization.fixed(),
                                   config.physics)
    physics = centre.to_dict()
    start = set(RandomizationConfig._START_FIELDS)
    ranges = {k: v for k, v in RandomizationConfig().to_dict().items() if k not in start}
    not_identified: dict[str, str] = {}

    def span(values: list[float], errs: list[float], floor: float) -> list[float]:
        lo = min(x - max(3 * s, floor) for x, s in zip(values, errs, strict=True))
        hi = max(x + max(3 * s, floor) for x, s in zip(values, errs, strict=True))
        return [lo, hi]

    physics["servo_gain"] = list(gain)
    ranges["servo_gain"] = span(gain, gain_err, _FLOORS["servo_gain"])
    physics["servo_offset_rad"] = list(off)
    physics["mount_offset_rad"] = [0.0, 0.0]
    ranges["servo_offset_rad"] = span(off, off_err, _FLOORS["servo_offset_rad"])
    ranges["mount_offset_rad"] = [0.0, 0.0]
    not_identified["mount_offset_rad"] = ("only mount offset + servo trim shows; the sum is in "
                                          "servo_offset_rad")
    if speed_ok:
        physics["servo_speed_radps"] = speed
        w = max(3 * speed_err, _FLOORS["servo_speed_radps"] * speed)
        ranges["servo_speed_radps"] = [max(speed - w, 0.1), speed + w]
    else:
        not_identified["servo_speed_radps"] = "too little excitation: preset range kept"
    delay = float(cam["action_delay_s"])
    physics["action_delay_s"] = max(delay, 0.0)
    ranges["action_delay_s"] = [max(delay - _FLOORS["action_delay_s"], 0.0),
                                delay + _FLOORS["action_delay_s"]]
    lat = float(cam["latency_s"])
    lat_err = cam["latency_std_s"] if math.isfinite(cam["latency_std_s"]) else 0.0
    physics["observation_latency_s"] = lat
    w = max(3 * lat_err, _FLOORS["observation_latency_s"])
    ranges["observation_latency_s"] = [max(lat - w, 0.0), lat + w]
    hz = float(cam["frame_rate_hz"])
    physics["camera_hz"] = hz
    physics["camera_phase_s"] = min(physics["camera_phase_s"], 0.5 / hz)
    ranges["camera_hz"] = [max(hz - _FLOORS["camera_hz"], 1.0), hz + _FLOORS["camera_hz"]]
    physics["rolling_resistance"] = crr
    w = max(3 * crr_err, _FLOORS["rolling_resistance"])
    ranges["rolling_resistance"] = [max(crr - w, 0.0), crr + w]
    for name in ("ball_radius_m", "ball_mass_kg", "lateral_friction", "spinning_friction_m",
                 "restitution", "observation_noise_m", "dropout_probability",
                 "control_jitter_s", "drop_height_m"):
        not_identified[name] = "not identified from this run: preset centre and range"
    return physics, ranges, not_identified


def plot_fit(result: FitResult, path: str | Path, segments: int = 6) -> Path:
    """Measured vs simulated ball paths on held-out segments (fitted and preset models)."""
    from matplotlib.figure import Figure

    setup = result.setup
    est = result.estimate
    preset = _preset_estimate(setup, result.k_nominal)
    d = setup.data
    held = sorted(setup.held, key=lambda s: -float(np.ptp(d.ball[s, 0]) + np.ptp(d.ball[s, 1])))
    held = held[:segments]
    fig = Figure(figsize=(11, 2.6 * max(len(held), 1)))
    for row, seg in enumerate(held):
        for col, (axis, fit, pfit) in enumerate(zip(AXES, est.ball, preset.ball, strict=True)):
            ax = fig.add_subplot(max(len(held), 1), 2, 2 * row + col + 1)
            p = d.ball[:, axis.ball]
            t = d.frame_t[seg] - d.frame_t[seg[0]]
            ax.plot(t, 1000 * p[seg], "k.", ms=3, label="measured")
            a = _predict_segment(fit, d.frame_t, p, seg)
            b = _predict_segment(pfit, d.frame_t, p, seg)
            if a is not None:
                ax.plot(t, 1000 * a[0], "C0-", label="fitted model")
                ax.axvspan(0, float(t[a[1]][-1]), color="0.9", label="start fitted here")
            if b is not None:
                ax.plot(t, 1000 * b[0], "C3--", lw=1, label="rig preset")
            ax.set_ylabel(f"{'uv'[axis.ball]} (mm)")
            if row == len(held) - 1:
                ax.set_xlabel("time in held-out segment (s)")
            if row == 0 and col == 0:
                ax.legend(fontsize=7, loc="best")
    s = result.score
    if s.get("score") is not None:
        fig.suptitle(f"Held-out segments: fitted RMS {s['heldout_rms_mm']:.2f} mm, rig preset "
                     f"{s['preset_rms_mm']:.2f} mm; score {s['score']:.3f}")
    fig.tight_layout()
    return save_figure_atomic(fig, path)
