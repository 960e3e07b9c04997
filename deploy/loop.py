"""The fixed-rate deploy loop: frame → tracker → estimator → observation → policy → supervisor →
servo mapping → serial link, once per control period.

Every part is passed in, behind a small interface, so the same loop drives a real plate (OpenCV
camera, USB-serial link) and the simulated device (synthetic camera, pseudo-terminal). The loop
never imports torch, pybullet or ``training``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ballplate.deploy.link import LinkStatus
from ballplate.deploy.scheduler import DeadlineScheduler
from ballplate.deploy.supervisor import Mode, SafetySupervisor
from ballplate.deploy.telemetry import TelemetryLog
from ballplate.observation import ObservationBuilder
from ballplate.validation import require_range

if TYPE_CHECKING:
    from ballplate.calibration.tracker import BallMeasurement
    from ballplate.deploy.camera import Frame
    from ballplate.firmware_protocol.client import TelemetrySample

__all__ = ["Camera", "ControlLoop", "Controller", "CycleResult", "Link", "Locator", "LoopConfig"]


class Controller(Protocol):
    """A policy or classical controller: observation in, tilt increment out."""

    def reset(self) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...


class Camera(Protocol):
    """A frame source; ``read_latest`` returns the newest frame not returned before, or None
    (see :class:`ballplate.deploy.camera.Camera`)."""

    def read_latest(self) -> Frame | None: ...


class Locator(Protocol):
    """Finds the ball in a frame taken at a plate tilt; returns its plate-frame position."""

    def locate(self, image: np.ndarray, tilt_rad: tuple[float, float]) -> BallMeasurement: ...


class Link(Protocol):
    """The serial link to the servo controller (see
    :class:`ballplate.deploy.link.SupervisedLink`)."""

    def send(self, *servo_deg: float) -> tuple[float, ...] | None: ...

    def read(self) -> TelemetrySample | None: ...

    def status(self) -> LinkStatus: ...


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop."""

    period_s: float = 0.02
    """Control period (seconds); the policy's own period when it has one."""
    predict_ahead_s: float = 0.0
    """How far ahead of the cycle start the observation is predicted (known actuation delay)."""
    camera_latency_s: float = 0.0
    """Time from exposure to the frame's timestamp, subtracted to date the measurement."""

    def __post_init__(self) -> None:
        require_range("LoopConfig", "period_s", self.period_s, lo=0, lo_open=True)
        for name in ("predict_ahead_s", "camera_latency_s"):
            require_range("LoopConfig", name, getattr(self, name), lo=0)


@dataclass
class CycleResult:
    """What one cycle did (also written to the telemetry log)."""

    row: dict[str, Any]
    mode: Mode
    ball_found: bool


class ControlLoop:
    """Runs the cycles; owns the scheduler, the supervisor's state and the telemetry."""

    def __init__(self, *, camera: Camera, locator: Locator, builder: ObservationBuilder,
                 controller: Controller, supervisor: SafetySupervisor,
                 tilt_to_servo: Callable[[float, float], tuple[float, ...]],
                 link: Link, config: LoopConfig,
                 telemetry: TelemetryLog | None = None,
                 truth: Callable[[], tuple[float, float] | None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.camera = camera
        self.locator = locator
        self.builder = builder
        self.controller = controller
        self.supervisor = supervisor
        self.tilt_to_servo = tilt_to_servo
        self.link = link
        self.config = config
        self.telemetry = telemetry
        self.truth = truth
        self.clock = clock
        self.scheduler = DeadlineScheduler(config.period_s, clock=clock)
        self.cycle_index = 0
        self.episode = 0
        self._last_frame_index: int | None = None

    def reset_episode(self) -> None:
        """Forget the ball (a new one is about to be dropped); the tilt is kept."""
        self.builder.estimator.reset()
        self.controller.reset()
        self._last_frame_index = None
        self.episode += 1

    def cycle(self, t_start: float, stopping: bool = False) -> CycleResult:
        """One control cycle starting at ``t_start`` (scheduler clock)."""
        clock = self.clock
        row: dict[str, Any] = {"cycle": self.cycle_index, "t_s": t_start,
                               "episode": self.episode}
        self.cycle_index += 1

        frame = self.camera.read_latest()
        t_frame = clock()
        row["capture_ms"] = (t_frame - t_start) * 1e3
        found = False
        new_frame = frame is not None and frame.index != self._last_frame_index
        if new_frame:
            self._last_frame_index = frame.index
            row["frame_index"] = frame.index
            row["frame_age_ms"] = (t_frame - frame.t_s) * 1e3
            # A source faster than the loop (a touch panel) hands over the readings since the
            # previous cycle with the newest: each is fused at its own time.
            seen_earlier = False
            for t_e, image_e in getattr(frame, "earlier", ()):
                loc_e = self.locator.locate(image_e, self.supervisor.tilt_rad)
                seen_earlier = seen_earlier or bool(loc_e.found)
                self.builder.update(t_e - self.config.camera_latency_s,
                                    np.asarray(loc_e.position_m, float) if loc_e.found
                                    else None, self.supervisor.tilt_rad)
            loc = self.locator.locate(frame.image, self.supervisor.tilt_rad)
            t_track = clock()
            found = bool(loc.found) or seen_earlier
            row["ball_found"] = int(found)
            if found:
                row["u_m"], row["v_m"] = float(loc.position_m[0]), float(loc.position_m[1])
                row["confidence"] = float(loc.confidence)
            row["track_ms"] = (t_track - t_frame) * 1e3
            measured = np.asarray(loc.position_m, float) if found else None
            self.builder.update(frame.t_s - self.config.camera_latency_s, measured,
                                self.supervisor.tilt_rad)
        else:
            # No new frame this cycle: the estimator predicts; this is not a lost ball yet.
            t_track = clock()
            row["track_ms"] = 0.0
            row["ball_found"] = ""
            found = self.builder.estimator.initialized and not self.builder.estimator.state(
                t_track).lost
        est = self.builder.estimator.state(t_track)
        obs = self.builder.observation(t_start + self.config.predict_ahead_s,
                                       self.supervisor.tilt_rad)
        t_est = clock()
        row["estimate_ms"] = (t_est - t_track) * 1e3
        row["obs_x"], row["obs_y"], row["obs_vx"], row["obs_vy"] = (
            float(obs[0]), float(obs[1]), float(obs[3]), float(obs[4]))

        visible = found and not est.lost
        action = self.controller.act(obs) if visible and not stopping else None
        t_inf = clock()
        row["infer_ms"] = (t_inf - t_est) * 1e3
        if action is not None:
            row["action_x"], row["action_y"] = float(action[0]), float(action[1])

        link_ok = self.link.status().ok
        decision = self.supervisor.step(action, ball_visible=visible, link_ok=link_ok,
                                        stopping=stopping)
        # one angle per servo: 2 (the calibration's ServoMap) or 3 (a rig's RigServoMap)
        sent = self.link.send(*self.tilt_to_servo(*decision.tilt_rad))
        t_send = clock()
        row["send_ms"] = (t_send - t_inf) * 1e3
        row["compute_ms"] = (t_send - t_frame) * 1e3
        row["tilt_x_rad"], row["tilt_y_rad"] = decision.tilt_rad
        if sent is not None:
            for i, deg in enumerate(sent, start=1):
                row[f"servo{i}_deg"] = float(deg)
        row["mode"] = decision.mode.value

        self.link.read()
        status = self.link.status()
        row["link_ok"] = int(status.ok)
        row["device_state"] = status.device_state
        row["rtt_ms"] = status.rtt_ms
        row["link_errors"] = status.errors
        row["reconnects"] = status.reconnects
        row["device_losses"] = status.losses
        if self.truth is not None:
            truth = self.truth()
            if truth is not None:
                row["true_u_m"], row["true_v_m"] = truth
        row["telemetry_ms"] = (clock() - t_send) * 1e3
        if self.telemetry is not None:
            self.telemetry.write(row)
        return CycleResult(row, decision.mode, visible)

    def run(self, duration_s: float | None = None,
            should_stop: Callable[[], bool] | None = None,
            on_cycle: Callable[[CycleResult], None] | None = None) -> None:
        """Run cycles until ``duration_s`` has passed or ``should_stop()`` is true.

        The plate is then levelled under the supervisor's level rate before returning, also when
        the loop is interrupted (Ctrl-C) or a part raises.
        """
        t0 = self.scheduler.start()
        try:
            while True:
                t = self.scheduler.wait()
                if duration_s is not None and t - t0 >= duration_s:
                    break
                if should_stop is not None and should_stop():
                    break
                result = self.cycle(t)
                if on_cycle is not None:
                    on_cycle(result)
        finally:
            self.level_plate()

    def level_plate(self, timeout_s: float = 2.0) -> None:
        """Bring the commanded tilt to level at the supervisor's rate, then stop."""
        t_end = self.clock() + timeout_s
        while self.supervisor.tilt_rad != (0.0, 0.0) and self.clock() < t_end:
            t = self.scheduler.wait()
            try:
                self.cycle(t, stopping=True)
            except Exception:  # noqa: BLE001 - levelling must try every cycle it can
                break
