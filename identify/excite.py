"""The identification run: a short, safe excitation of the plate with the ball on it.

``ballplate-identify excite`` (a rig: :func:`rig_session`) and ``ballplate-demo --excite`` (the
simulated device: :mod:`ballplate.simulated.excite`) run :func:`run_excitation`: the ordinary
deploy loop (camera, tracker, estimator, supervisor, servo mapping, link) with
:class:`ExcitationController` in the policy's place. It

1. waits for the ball, then runs the LQR alone for ``level_check_s`` (the **plate-level
   check**): the LQR's integral action finds the tilt that holds the ball still; a plate further
   off level than ``max_level_offset_rad`` aborts the run (re-level the servos first);
2. plays **tilt doublets** on each axis (``+a`` for ``T``, ``-a`` for ``T``, back to the level
   tilt: the ball ends nearly at rest a few centimetres away) of several amplitudes and widths,
   open loop, with the LQR bringing the ball back to the centre between them. The large, fast
   ones outrun the servos, so their speed shows; the small ones show the delay and the gain;
3. plays a **chirp** on each axis (a sine sweep added to the LQR's command, amplitude limited so
   the ball moves about ``chirp_displacement_m``).

A probe stops early when the ball leaves ``safe_radius_m``; the supervisor's limits stay in
force (tilt limit, slew per cycle); a ball lost for the supervisor's ``ball_lost_cycles`` aborts
the run with :class:`ExcitationError` ("put the ball back and re-run").

Everything the fit needs goes into the run folder: the loop's ``telemetry.csv`` (commanded tilt,
servo angles sent, frame times and ages, detections, device state, round trip), and
``excitation.csv`` beside it, one row per cycle: the probe phase, the probe and LQR parts of the
command, the device's reported servo outputs, and, where the plate carries ArUco markers, the
plate tilt measured from them in that frame. ``excitation.json`` holds the settings, the ball,
the camera's time stamps (``exposure`` or ``arrival``), the level check and how the run ended.
``ballplate-identify fit RUN_DIR`` reads them (:mod:`ballplate.identify.fit`).
"""

from __future__ import annotations

import csv
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ballplate.atomic import write_json_atomic
from ballplate.calibration.file import Calibration, default_calibration, load_calibration
from ballplate.calibration.plate import detect_plate_pose_aruco
from ballplate.calibration.tracker import BallLocator, BallMeasurement
from ballplate.controllers import plate_state
from ballplate.deploy.camera import Camera, open_camera
from ballplate.deploy.cli import RigConnectionConfig
from ballplate.deploy.link import SupervisedLink
from ballplate.deploy.loop import Controller, CycleResult, Locator
from ballplate.deploy.runtime import PolicySpec, load_policy
from ballplate.deploy.session import DeploySession
from ballplate.firmware_protocol.ports import resolve_port
from ballplate.observation import GRAVITY_MPS2, plate_rotation
from ballplate.options import ms_to_s, option

__all__ = ["EXCITATION_COLUMNS", "ExcitationConfig", "ExcitationController", "ExcitationError",
           "MarkerTiltLocator", "RigExcitationConfig", "excitation_policy", "excitation_session",
           "rig_session", "run_excitation", "tilt_from_pose"]

log = logging.getLogger(__name__)

EXCITATION_SCHEMA = "ballplate-excitation"
EXCITATION_VERSION = 1

EXCITATION_COLUMNS: tuple[str, ...] = (
    "cycle", "phase", "probe", "probe_x_rad", "probe_y_rad", "base_x_rad", "base_y_rad",
    "device_servo1_deg", "device_servo2_deg", "device_received_s", "marker_tilt_x_rad",
    "marker_tilt_y_rad", "marker_reprojection_px",
)
"""Columns of ``excitation.csv`` (joined with ``telemetry.csv`` on ``cycle``)."""


class ExcitationError(RuntimeError):
    """The excitation stopped before its end (ball lost, plate far off level, no ball)."""


@dataclass(frozen=True)
class ExcitationConfig:
    """What the excitation plays (defaults: about 70 s on a 0.30 m plate)."""

    wait_for_ball_s: float = 10.0
    """Give up when the ball has not been seen for this long at the start."""
    level_check_s: float = 4.0
    """LQR alone at the start: the plate-level check."""
    max_level_offset_rad: float = 0.05
    """Abort when holding the ball still needs more tilt than this (the plate is off level)."""
    doublet_amplitudes_rad: tuple[float, ...] = (0.04, 0.08, 0.14, 0.2)
    """Tilt amplitudes of the doublets, each played with both signs on both axes."""
    doublet_half_s: tuple[float, ...] = (0.1, 0.16)
    """Duration of each half of a doublet (seconds)."""
    fast_above_rad: float = 0.12
    """Doublets of larger amplitude change at the supervisor's full rate (they show the servos'
    speed); smaller ones ramp at ``ramp_radps`` (a ball jolted by a plate that starts and stops
    at full servo speed can slip, and a slipping ball says little about the gain)."""
    ramp_radps: float = 1.5
    """Ramp rate of the small doublets' edges (rad/s)."""
    chirp_s: float = 6.0
    """Length of each axis's chirp (0: no chirps)."""
    chirp_hz: tuple[float, float] = (0.5, 3.0)
    """Start and end frequency of the chirps (Hz)."""
    chirp_amplitude_rad: float = 0.12
    """Largest chirp amplitude (the low frequencies get less, see chirp_displacement_m)."""
    chirp_displacement_m: float = 0.015
    """Chirp amplitude is limited so an open-loop ball would move about this far."""
    recover_radius_m: float = 0.02
    """Between probes the LQR brings the ball within this radius of the centre ..."""
    recover_speed_mps: float = 0.04
    """... and below this speed ..."""
    recover_min_s: float = 0.6
    """... for at least this long after a probe ..."""
    recover_timeout_s: float = 4.0
    """... or this long at most, whichever comes first."""
    safe_radius_m: float = 0.09
    """A probe is cut short when the ball gets this far from the centre."""
    repeats: int = 1
    """How many times the doublet schedule is played."""
    rolling_factor: float = 0.6
    """k in ẍ = k g θ of the ball (3/5 ping-pong, 5/7 solid); sizes the chirp amplitudes."""

    def __post_init__(self) -> None:
        for name in ("wait_for_ball_s", "level_check_s", "max_level_offset_rad", "ramp_radps",
                     "fast_above_rad",
                     "chirp_amplitude_rad", "chirp_displacement_m", "recover_radius_m",
                     "recover_speed_mps", "recover_timeout_s", "safe_radius_m",
                     "rolling_factor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"ExcitationConfig.{name} must be a positive number, "
                                 f"got {value!r}")
        for name in ("chirp_s", "recover_min_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"ExcitationConfig.{name} must be >= 0, got {value!r}")
        amps = tuple(float(a) for a in self.doublet_amplitudes_rad)
        halves = tuple(float(h) for h in self.doublet_half_s)
        if not amps or not all(0 < a <= 0.25 for a in amps):
            raise ValueError(f"ExcitationConfig.doublet_amplitudes_rad must be amplitudes in "
                             f"(0, 0.25] rad, got {self.doublet_amplitudes_rad!r}")
        if not halves or not all(0.02 <= h <= 0.5 for h in halves):
            raise ValueError(f"ExcitationConfig.doublet_half_s must be durations in "
                             f"[0.02, 0.5] s, got {self.doublet_half_s!r}")
        f0, f1 = (float(f) for f in self.chirp_hz)
        if not 0 < f0 <= f1 <= 20:
            raise ValueError(f"ExcitationConfig.chirp_hz must be (start, end) with "
                             f"0 < start <= end <= 20 Hz, got {self.chirp_hz!r}")
        if not (isinstance(self.repeats, int) and self.repeats >= 1):
            raise ValueError(f"ExcitationConfig.repeats must be an integer >= 1, "
                             f"got {self.repeats!r}")
        object.__setattr__(self, "doublet_amplitudes_rad", amps)
        object.__setattr__(self, "doublet_half_s", halves)
        object.__setattr__(self, "chirp_hz", (f0, f1))

    @classmethod
    def quick(cls) -> ExcitationConfig:
        """A shorter schedule (about 35 s) for tests and a first try."""
        return cls(level_check_s=3.0, doublet_amplitudes_rad=(0.06, 0.2),
                   doublet_half_s=(0.12,), chirp_s=4.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class _Probe:
    kind: str           # "doublet" or "chirp"
    axis: int           # tilt index: 0 = θx, 1 = θy
    amplitude_rad: float
    half_s: float       # doublet half width; chirp length
    name: str


def _schedule(cfg: ExcitationConfig) -> list[_Probe]:
    probes: list[_Probe] = []
    for _ in range(cfg.repeats):
        for half in cfg.doublet_half_s:
            for amp in cfg.doublet_amplitudes_rad:
                for axis in (0, 1):
                    for sign in (1.0, -1.0):
                        probes.append(_Probe("doublet", axis, sign * amp, half,
                                             f"doublet_{'xy'[axis]}_{sign * amp:+.2f}_"
                                             f"{half:.2f}"))
    if cfg.chirp_s > 0:
        for axis in (0, 1):
            probes.append(_Probe("chirp", axis, cfg.chirp_amplitude_rad, cfg.chirp_s,
                                 f"chirp_{'xy'[axis]}"))
    return probes


class ExcitationController:
    """The LQR with probe signals on top; the controller protocol (``reset``, ``act``).

    The command is ``base + probe``: the LQR acts on an observation re-expressed at its own
    (base) tilt, so it never sees the probe as its own doing; during a doublet the base is
    frozen (open loop), during a chirp the LQR keeps acting. ``phase`` and ``probe_name`` say
    what the last action was for; ``failure`` is set when the run must stop.
    """

    def __init__(self, lqr: Controller, config: ExcitationConfig, period_s: float,
                 action_bound_rad: float, tilt_limit_rad: float,
                 clock: Callable[[], float] | None = None) -> None:
        self.clock = clock or time.monotonic
        self.lqr = lqr
        self.config = config
        self.period_s = float(period_s)
        self.action_bound_rad = float(action_bound_rad)
        self.tilt_limit_rad = float(tilt_limit_rad)
        self.probes = _schedule(config)
        self.reset()

    def reset(self) -> None:
        """Start again with the level check."""
        self.lqr.reset()
        self.phase = "level_check"
        self.probe_name = ""
        self.failure: str | None = None
        self.finished = False
        self._t = 0.0
        self._phase_t = 0.0
        self._last_clock: float | None = None
        self._base = np.zeros(2)
        self._probe = np.zeros(2)
        self._next = 0
        self._level_samples: list[np.ndarray] = []
        self._calm_s = 0.0
        self.level_offset_rad: tuple[float, float] | None = None
        self.probes_done: list[str] = []
        self.probes_cut: list[str] = []

    @property
    def base_rad(self) -> tuple[float, float]:
        """The LQR's part of the command."""
        return float(self._base[0]), float(self._base[1])

    @property
    def probe_rad(self) -> tuple[float, float]:
        """The probe's part of the command."""
        return float(self._probe[0]), float(self._probe[1])

    def _lqr_step(self, obs: np.ndarray) -> None:
        current = np.asarray(obs[6:8], float)
        rebased = np.asarray(obs, float).copy()
        R = plate_rotation(float(self._base[0]), float(self._base[1])) @ plate_rotation(
            float(current[0]), float(current[1])).T
        rebased[0:3] = R @ rebased[0:3]
        rebased[3:6] = R @ rebased[3:6]
        rebased[6:8] = self._base
        self._base = np.clip(self._base + np.asarray(self.lqr.act(rebased), float),
                             -self.tilt_limit_rad, self.tilt_limit_rad)

    def _start_next(self) -> None:
        if self._next >= len(self.probes):
            self.phase, self.probe_name, self.finished = "done", "", True
            return
        probe = self.probes[self._next]
        self._next += 1
        self.phase, self.probe_name, self._phase_t = probe.kind, probe.name, 0.0
        self._current: _Probe = probe

    def _probe_value(self, probe: _Probe, t: float) -> float | None:
        """The probe's tilt at ``t`` into it, or None once it is over."""
        if probe.kind == "doublet":
            if t < probe.half_s:
                return probe.amplitude_rad
            if t < 2 * probe.half_s:
                return -probe.amplitude_rad
            return None
        f0, f1 = self.config.chirp_hz
        if t >= probe.half_s:
            return None
        f = f0 + (f1 - f0) * t / probe.half_s
        phase = 2 * math.pi * (f0 * t + 0.5 * (f1 - f0) * t * t / probe.half_s)
        k_g = self.config.rolling_factor * GRAVITY_MPS2
        amp = min(probe.amplitude_rad,
                  self.config.chirp_displacement_m * (2 * math.pi * f) ** 2 / k_g)
        # Fade in and out over a quarter second: no step at either end.
        fade = min(1.0, t / 0.25, (probe.half_s - t) / 0.25)
        return amp * fade * math.sin(phase)

    def interrupt(self, reason: str) -> None:
        """Cut the probe in progress short (a late cycle, the supervisor levelling)."""
        if self.phase in ("doublet", "chirp"):
            log.info("probe %s cut short: %s", self.probe_name, reason)
            self.probes_cut.append(self.probe_name)
            self._probe[:] = 0.0
            self.phase, self.probe_name, self._phase_t, self._calm_s = "recover", "", 0.0, 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One cycle's action ``[Δθx, Δθy]``: the change from the current command."""
        # Probe timing follows the clock: a late cycle must not stretch a doublet's half.
        now = self.clock()
        dt = self.period_s if self._last_clock is None else min(now - self._last_clock, 0.5)
        self._last_clock = now
        self._t += dt
        self._phase_t += dt
        x, y, vx, vy, _, _ = plate_state(obs)
        r, speed = math.hypot(x, y), math.hypot(vx, vy)
        current = np.asarray(obs[6:8], float)
        if self.phase == "level_check":
            self._lqr_step(obs)
            self._level_check()
        elif self.phase == "recover":
            self._lqr_step(obs)
            self._recover(dt, r, speed)
        elif self.phase in ("doublet", "chirp"):
            if self.phase == "chirp":
                self._lqr_step(obs)
            self._play(dt, r)
        else:  # done: hold the ball until the loop stops
            self._lqr_step(obs)
        target = np.clip(self._base + self._probe, -self.tilt_limit_rad, self.tilt_limit_rad)
        return (target - current).astype(np.float32)

    def _level_check(self) -> None:
        """The plate-level check: the LQR's mean tilt over its second half, then recover."""
        cfg = self.config
        if self._phase_t >= cfg.level_check_s / 2:
            self._level_samples.append(self._base.copy())
        if self._phase_t >= cfg.level_check_s:
            level = np.mean(self._level_samples, axis=0)
            self.level_offset_rad = (float(level[0]), float(level[1]))
            worst = float(np.max(np.abs(level)))
            if worst > cfg.max_level_offset_rad:
                self.failure = (f"the plate-level check failed: holding the ball still "
                                f"needs {worst:.3f} rad of tilt, more than "
                                f"{cfg.max_level_offset_rad} rad; level the plate "
                                f"(ballplate-calibrate servo --guided) and re-run the "
                                f"excitation")
            else:
                self.phase, self._phase_t = "recover", cfg.recover_min_s

    def _recover(self, dt: float, r: float, speed: float) -> None:
        """Between probes: the next one starts once the ball is calm (or after the timeout)."""
        cfg = self.config
        calm = r < cfg.recover_radius_m and speed < cfg.recover_speed_mps
        self._calm_s = self._calm_s + dt if calm else 0.0
        if (self._phase_t >= cfg.recover_min_s and self._calm_s >= 0.2) or \
                self._phase_t >= cfg.recover_timeout_s:
            self._start_next()

    def _play(self, dt: float, r: float) -> None:
        """The probe's part of the command this cycle; back to recover once it is over."""
        cfg = self.config
        probe = self._current
        value = self._probe_value(probe, self._phase_t)
        if value is not None and r > cfg.safe_radius_m:
            self.probes_cut.append(probe.name)
            log.info("probe %s cut short: ball %.3f m from the centre", probe.name, r)
            value = None
        if value is None:
            self._probe[:] = 0.0
            if probe.name not in self.probes_cut:
                self.probes_done.append(probe.name)
            self.phase, self.probe_name, self._phase_t = "recover", "", 0.0
            self._calm_s = 0.0
            return
        previous = float(self._probe[probe.axis])
        if probe.kind == "doublet" and abs(probe.amplitude_rad) <= cfg.fast_above_rad:
            step = cfg.ramp_radps * dt
            value = previous + min(max(value - previous, -step), step)
        self._probe[:] = 0.0
        self._probe[probe.axis] = value


def tilt_from_pose(level_rotation: np.ndarray, measured_rotation: np.ndarray
                   ) -> tuple[float, float]:
    """The plate tilt ``(θx, θy)`` from its measured pose and the level plate's pose.

    Both are rotations plate -> camera; ``R_level.T @ R_measured`` is ``Rx(θx) @ Ry(θy)``
    (:func:`ballplate.observation.plate_rotation`).
    """
    R = np.asarray(level_rotation, float).T @ np.asarray(measured_rotation, float)
    return float(math.atan2(R[2, 1], R[1, 1])), float(math.atan2(R[0, 2], R[0, 0]))


class MarkerTiltLocator:
    """The ball locator, plus the plate's tilt measured from its ArUco markers in each frame.

    The ball is located exactly as by the wrapped locator; ``last_tilt`` is the tilt of the
    plate in the last frame (None when fewer than two markers were seen), for the excitation
    log: the servos' speed, delay, gain and level then show directly, not only through the ball.
    """

    def __init__(self, locator: Locator, calibration: Calibration) -> None:
        self.locator = locator
        self.camera = calibration.camera
        layout = calibration.plate.aruco
        if layout is None:
            raise ValueError("MarkerTiltLocator needs a calibration whose plate has ArUco "
                             "markers (plate.aruco)")
        self.layout = layout
        self.level = calibration.plate.level_pose().rotation
        self.last_tilt: tuple[float, float] | None = None
        self.last_error_px = math.nan

    def locate(self, image: np.ndarray, tilt_rad: Sequence[float] | None = None
               ) -> BallMeasurement:
        """The wrapped locator's measurement; ``last_tilt`` is set from the markers."""
        found = detect_plate_pose_aruco(image, self.camera, self.layout, min_markers=2)
        if found is None:
            self.last_tilt, self.last_error_px = None, math.nan
        else:
            self.last_tilt = tilt_from_pose(self.level, found[0].rotation)
            self.last_error_px = float(found[1])
        return self.locator.locate(image, tilt_rad)

    def __getattr__(self, name: str) -> object:
        return getattr(self.locator, name)


def excitation_policy(period_s: float = 0.02, action_bound_rad: float = 0.25,
                      tilt_limit_rad: float = 0.25) -> PolicySpec:
    """The policy spec of the excitation: the LQR's contract, a larger action bound.

    The bound is what the supervisor lets through per cycle; 0.25 rad per 20 ms (12.5 rad/s)
    outruns hobby servos (3-7 rad/s at the plate), so their speed limit shows in the data.
    """
    spec = load_policy("lqr", period_s)
    return replace(spec, name="excite", action_bound_rad=action_bound_rad,
                   tilt_limit_rad=min(tilt_limit_rad, spec.tilt_limit_rad))


class _ExcitationLog:
    """``excitation.csv``: one row per cycle, written as ``.partial`` until closed."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._partial = path.with_name(path.name + ".partial")
        self._file = open(self._partial, "w", newline="")  # noqa: SIM115
        self._writer = csv.DictWriter(self._file, fieldnames=EXCITATION_COLUMNS)
        self._writer.writeheader()

    def write(self, row: Mapping[str, object]) -> None:
        self._writer.writerow(row)

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()
            Path(self._partial).replace(self.path)


@dataclass
class _RunState:
    """What :func:`run_excitation` follows from cycle to cycle."""

    seen: bool = False
    t0: float | None = None
    t_seen: float = 0.0
    t_prev: float | None = None
    failure: str | None = None
    cycles: int = 0


class _ExcitationRun:
    """The per-cycle side of :func:`run_excitation`: log the row, cut probes, spot failures."""

    def __init__(self, session: DeploySession, config: ExcitationConfig,
                 controller: ExcitationController, xlog: _ExcitationLog,
                 on_start: Callable[[], None] | None) -> None:
        self.session = session
        self.config = config
        self.controller = controller
        self.xlog = xlog
        self.on_start = on_start
        locator = session.loop.locator
        self.markers = locator if isinstance(locator, MarkerTiltLocator) else None
        self.period_s = session.policy.period_s
        self.lost_after = session.loop.supervisor.config.ball_lost_cycles
        self.state = _RunState()

    def on_cycle(self, result: CycleResult) -> None:
        """After each cycle of the loop."""
        row = result.row
        state, controller = self.state, self.controller
        state.cycles += 1
        if state.t0 is None:
            state.t0 = row["t_s"]
        self._log(row)
        previous = state.t_prev
        state.t_prev = row["t_s"]
        if row.get("mode") != "active":
            controller.interrupt(f"supervisor mode {row.get('mode')}")
        elif previous is not None and row["t_s"] - previous > 2.5 * self.period_s:
            controller.interrupt(f"a late cycle ({1000 * (row['t_s'] - previous):.0f} ms)")
        if not state.seen:
            self._wait_for_ball(row, state.t0)
            return
        if controller.failure:
            state.failure = controller.failure
        elif row.get("mode") == "level_ball_lost":
            state.failure = (f"the ball was lost {row['t_s'] - state.t_seen:.1f} s into the "
                             f"excitation (unseen for {self.lost_after} cycles, during "
                             f"{controller.phase} {controller.probe_name}): put the ball back "
                             f"near the centre and re-run the excitation")

    def _wait_for_ball(self, row: Mapping[str, Any], t0: float) -> None:
        state = self.state
        if row.get("ball_found") == 1:
            state.seen, state.t_seen = True, row["t_s"]
            if self.on_start is not None:
                self.on_start()
        elif row["t_s"] - t0 > self.config.wait_for_ball_s:
            state.failure = (f"no ball seen within {self.config.wait_for_ball_s:.0f} s: put "
                             f"the ball near the centre of the plate (check the camera and the "
                             f"colour calibration) and re-run the excitation")

    def _log(self, row: Mapping[str, Any]) -> None:
        """One row of ``excitation.csv``."""
        controller = self.controller
        sample = self.session.link.read()
        markers = self.markers
        tilt = (markers.last_tilt if markers is not None
                and row.get("frame_index") not in (None, "") else None)
        probe = controller.probe_rad
        base = controller.base_rad
        self.xlog.write({
            "cycle": row["cycle"], "phase": controller.phase if self.state.seen else "wait",
            "probe": controller.probe_name, "probe_x_rad": probe[0], "probe_y_rad": probe[1],
            "base_x_rad": base[0], "base_y_rad": base[1],
            "device_servo1_deg": sample.servo_deg[0] if sample is not None else "",
            "device_servo2_deg": sample.servo_deg[1] if sample is not None else "",
            "device_received_s": sample.received_s if sample is not None else "",
            "marker_tilt_x_rad": tilt[0] if tilt is not None else "",
            "marker_tilt_y_rad": tilt[1] if tilt is not None else "",
            "marker_reprojection_px": markers.last_error_px
            if tilt is not None and markers is not None else ""})

    def should_stop(self) -> bool:
        """The loop's stop condition: a failure, or every probe played."""
        return self.state.failure is not None or self.controller.finished


def run_excitation(session: DeploySession, config: ExcitationConfig,
                   controller: ExcitationController,
                   on_start: Callable[[], None] | None = None,
                   extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run the excitation on an open :class:`ballplate.deploy.session.DeploySession`.

    ``session.loop.controller`` must be ``controller``. ``on_start`` is called once the
    ball has first been seen (the demo lets a held ball go then). Writes ``excitation.csv`` and
    ``excitation.json`` into the session's folder and returns the latter's content.

    Raises:
        ExcitationError: the ball was lost, never seen, or the plate-level check failed;
            the files are still written (``"completed": false`` and the reason).
    """
    out = Path(session.out_dir)
    xlog = _ExcitationLog(out / "excitation.csv")
    run = _ExcitationRun(session, config, controller, xlog, on_start)
    session.loop.reset_episode()
    try:
        session.run(None, run.should_stop, run.on_cycle)
    finally:
        xlog.close()
    meta = _record(session, config, controller, run, extra)
    write_json_atomic(out / "excitation.json", meta)
    if run.state.failure is not None:
        raise ExcitationError(run.state.failure)
    return meta


def _record(session: DeploySession, config: ExcitationConfig, controller: ExcitationController,
            run: _ExcitationRun, extra: Mapping[str, Any] | None) -> dict[str, Any]:
    """The content of ``excitation.json``."""
    plate = session.calibration.plate
    state = run.state
    # A synthetic frame carries its exposure time; a real camera's the time it arrived.
    stamps = "exposure" if session.camera.stamps_exposure else "arrival"
    return {
        "schema": EXCITATION_SCHEMA, "schema_version": EXCITATION_VERSION,
        "completed": state.failure is None and controller.finished,
        "failure": state.failure,
        "config": config.to_dict(),
        "period_s": run.period_s,
        "action_bound_rad": controller.action_bound_rad,
        "tilt_limit_rad": controller.tilt_limit_rad,
        "ball_radius_m": plate.ball_radius_m,
        "plate_half_size_m": plate.plate_half_size_m,
        "rolling_factor": session.policy.rolling_factor,
        "frame_stamps": stamps,
        "markers": run.markers is not None,
        "command_slew_deg_per_s": session.link.config.slew_limit_deg_per_s,
        "level_offset_rad": (list(controller.level_offset_rad)
                             if controller.level_offset_rad is not None else None),
        "probes_done": controller.probes_done,
        "probes_cut": controller.probes_cut,
        "cycles": state.cycles,
        **dict(extra or {}),
    }


# ------------------------------------------------------------------------ sessions
def excitation_session(calibration: Calibration, camera: Camera, link: SupervisedLink,
                       out_dir: str | Path, period_s: float, config: ExcitationConfig,
                       tilt_limit_rad: float | None = None,
                       truth: Callable[[], tuple[float, float] | None] | None = None
                       ) -> tuple[DeploySession, ExcitationController]:
    """A deploy session whose controller is the excitation (markers measured where present).

    Raises:
        OutputPathError: ``out_dir`` cannot be written.
    """
    policy = excitation_policy(period_s, tilt_limit_rad=tilt_limit_rad or 0.25)
    controller = ExcitationController(policy.controller, replace(
        config, rolling_factor=policy.rolling_factor), policy.period_s,
        policy.action_bound_rad, policy.tilt_limit_rad)
    policy = replace(policy, controller=controller)
    locator: Locator = BallLocator(calibration)
    aruco = calibration.plate.aruco
    if aruco is not None and len(aruco.markers) >= 2:
        locator = MarkerTiltLocator(locator, calibration)
    session = DeploySession(policy, calibration, camera, link, out_dir, truth=truth,
                            tilt_limit_rad=policy.tilt_limit_rad, locator=locator)
    return session, controller


@dataclass(frozen=True)
class RigExcitationConfig(RigConnectionConfig):
    """What ``ballplate-identify excite`` runs on a rig: the one declaration of its options (the
    rig connection's, and the excitation's own below)."""

    period_s: float | None = field(default=None, metadata=option(
        "--period-ms", lo=1.0, hi=1000.0, unit="ms", from_flag=ms_to_s))
    """Control period (unset: 20 ms)."""
    tilt_limit_rad: float | None = field(default=None, metadata=option(
        "--tilt-limit-deg", lo=0.0, hi=45.0, lo_open=True, unit="degrees",
        from_flag=math.radians))
    """A tilt limit tighter than the excitation's 0.25 rad (smaller probes)."""
    out_dir: str = field(default="runs/excite", metadata=option("--out"))
    """Run folder: telemetry.csv, excitation.csv, excitation.json (then: ballplate-identify fit
    OUT)."""


def rig_session(cfg: RigExcitationConfig, config: ExcitationConfig
                ) -> tuple[DeploySession, ExcitationController]:
    """The excitation's session on a rig: its calibration, camera, port and run folder.

    Raises:
        CalibrationError: the calibration file is missing or invalid.
        PortNotFoundError: ``--port auto`` found no board (or several).
        CameraError: a plugged-in camera source cannot be loaded.
        OutputPathError: the run folder cannot be written.
        ValueError: an option the parts refuse.
    """
    calibration = (default_calibration() if cfg.calibration == "sim"
                   else load_calibration(cfg.calibration))
    period = 0.02 if cfg.period_s is None else cfg.period_s
    camera = open_camera(cfg.camera, calibration, {"world_state": cfg.world_state})
    link = SupervisedLink(resolve_port(cfg.port), cfg.baudrate)
    return excitation_session(calibration, camera, link, cfg.out_dir, period, config,
                              tilt_limit_rad=cfg.tilt_limit_rad)
