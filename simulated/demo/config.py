"""What ``ballplate-demo`` runs: :class:`DemoConfig`, the one declaration of its fields.

A field that the command takes as an option carries its spelling (:func:`ballplate.options
.option`); the option's help is the docstring under the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.options import ms_to_s, option
from ballplate.validation import require_range

__all__ = ["DIAGNOSTICS", "DemoConfig"]

DIAGNOSTICS = "diagnostics (for separating the sim-to-real gap; not for use)"
"""Help section of the options that are diagnostics."""


@dataclass
class DemoConfig:
    """What the demo runs."""

    controller: str = field(default="default", metadata=option("--policy", alias="--controller"))
    """'default' (shipped policy), PATH.onnx, 'pid' or 'lqr'."""
    rig: str = field(default="rig", metadata=option("--rig"))
    """The plate: a built-in rig's name (ballplate-rig list) or a rig file (docs/rigs.md); the
    simulated device, the camera, the starts and the pure-simulation run are that rig's."""
    episodes: int = field(default=8, metadata=option("--episodes", lo=1, hi=100_000))
    """Balls dropped."""
    episode_s: float = field(default=10.0, metadata=option("--episode-s", lo=2.0, hi=3600.0))
    """Seconds per ball (the simulator's episode length)."""
    scenarios: str = field(default="mixed", metadata=option("--scenarios"))
    """Scenario set of the starts: 'mixed' (nominal and edge alternating) or a sim set name."""
    seed: int = field(default=0, metadata=option("--seed", lo=0, hi=2**32 - 1))
    """Seed of the scenario set."""
    out_dir: str = field(default="runs/demo", metadata=option("--out"))
    """Telemetry, summary and plots go here."""
    baudrate: int = field(default=DEFAULT_BAUDRATE,
                          metadata=option("--baud", lo=50, hi=4_000_000))
    """Line speed of the simulated device (the firmware's default)."""
    device: str = field(default="python", metadata=option("--device", choices=("python", "avr")))
    """The simulated device: "python" (the Python port of the firmware's logic) or "avr" (the
    firmware ELF on a simulated ATmega328P, needs the AVR toolchain and simavr)."""
    corrupt_rate: float = field(default=0.0, metadata=option("--corrupt-rate", lo=0.0, hi=1.0))
    """Probability that a byte on the line is corrupted (bit flip), each direction."""
    stall_at_s: float | None = field(default=None, metadata=option("--stall-at", lo=0.0))
    """Device stall this long after the device starts (None: no stall)."""
    stall_for_s: float = field(default=0.2, metadata=option("--stall-for", lo=0.0, hi=60.0))
    """Length of the stall."""
    reset_at_s: float | None = field(default=None, metadata=option("--reset-at", lo=0.0))
    """Device reset this long after the device starts (None: no reset)."""
    camera_fps: float = 60.0
    """Frame rate of the synthetic camera."""
    camera_latency_s: float = 0.03
    """Delay from a frame's exposure to its delivery to the loop (seconds)."""
    watchdog_ms: int = 250
    """Device watchdog sent in ARM. Longer than a real rig's 100 ms default: this shared VM
    deschedules processes for 50-110 ms at a time (docs/RESULTS.md), which would trip a 100 ms
    watchdog with nothing wrong in the loop; a 200 ms injected stall still shows as an outage."""
    compare_sim: bool = field(default=True, metadata=option("--no-compare-sim", negate=True))
    """Also run the same starts in pure simulation and report both success rates."""
    settle_pause_s: float = 0.6
    """Time between balls for the plate to level."""
    period_s: float | None = field(default=None, metadata=option(
        "--period-ms", lo=1.0, hi=1000.0, unit="ms", from_flag=ms_to_s))
    """Control period for pid/lqr (a trained policy uses its own)."""
    faults_seed: int = 1
    """Seed of the injected line faults."""
    scenario_physics: bool = field(default=True, metadata=option(
        "--device-default-physics", negate=True, group=DIAGNOSTICS))
    """Each ball gets its scenario's physics on the device (ball, contact, servo speed, mount
    and linkage error), as in the pure-simulation run; False leaves the device's own defaults
    (a diagnostic: that is how the demo ran before the gap was separated)."""
    truth_measurements: bool = field(default=False, metadata=option(
        "--truth-measurements", group=DIAGNOSTICS))
    """Diagnostic only: feed the loop the true ball position of each rendered frame instead of
    the tracker's (separates the tracker from the rest of the loop; never the demo's default)."""
    start: str = field(default="dropped",
                       metadata=option("--start", choices=("held", "dropped")))
    """How a ball starts: 'dropped' (let go at once: the loop first sees it a camera latency and
    a frame later, as the simulator's honest episode start has it), or 'held' at its release
    point until the loop has seen it, then let go (the simulator's start before issue 10: one
    frame of the release point, acted on at once)."""
    hold_timeout_s: float = 1.0
    """A held ball is let go after this long even if the loop has not seen it."""
    line_latency_ms: float = field(default=0.0, metadata=option(
        "--line-latency-ms", lo=0.0, hi=1000.0, group=DIAGNOSTICS))
    """Extra one-way delay on the serial line, each direction (ms); a diagnostic knob for the
    command-to-servo delay."""
    servo_frame_ms: float = field(default=0.0, metadata=option(
        "--servo-frame-ms", lo=0.0, hi=1000.0, group=DIAGNOSTICS))
    """Diagnostic: the python device passes servo commands on only every this many ms (20: the
    50 Hz pulse frame the avr device has); 0: at once."""
    kill_device_at_s: float | None = field(default=None, metadata=option(
        "--kill-device-at", lo=0.0, group=DIAGNOSTICS))
    """Fault injection: kill the simulated device's process this long after it started (the
    run then ends with the device lost: exit 1, the summary says so)."""
    frames: str = field(default="realistic",
                        metadata=option("--frames", choices=("realistic", "plain")))
    """Camera frames: 'realistic' (``RenderConfig.realistic()``: shading, highlight, shadow,
    blur, noise, uneven light, MJPEG, a ball-coloured hand in 10 % of the frames) or 'plain'
    (the flat frames the demo rendered before issue 14)."""
    view_port: int | None = field(default=None, metadata=option(
        "--view", const=8765, metavar="PORT"))
    """Serve the live view (``ballplate.deploy.view``) on this loopback port; None for none."""
    sensor: str = field(default="camera", metadata=option("--sensor",
                                                          choices=("camera", "touch")))
    """What the loop measures the ball with: 'camera' (the synthetic camera) or 'touch': the
    device reads the simulated resistive panel of ``touch_rig`` and sends its readings over the
    link (on --device avr: the firmware built with the panel, simavr's ADC fed from it),
    calibrated from 25 simulated touches as `ballplate-calibrate
    touch` does."""
    touch_rig: str = "rig-touch"
    """With --sensor touch: the rig whose ``[sensor]`` panel the device has."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes copied into the summary."""

    def __post_init__(self) -> None:
        require_range("DemoConfig", "episodes", self.episodes, lo=1, integer=True)
        if not (math.isfinite(self.episode_s) and self.episode_s >= 2.0):
            raise ValueError(f"DemoConfig.episode_s must be >= 2 s (success is judged over the "
                             f"final second), got {self.episode_s!r}")
        require_range("DemoConfig", "corrupt_rate", self.corrupt_rate, lo=0, hi=1)
        if self.device not in ("python", "avr"):
            raise ValueError(f"DemoConfig.device must be 'python' or 'avr', got {self.device!r}")
        require_range("DemoConfig", "baudrate", self.baudrate, lo=0, lo_open=True, integer=True)
        if self.start not in ("held", "dropped"):
            raise ValueError(f"DemoConfig.start must be 'held' or 'dropped', got {self.start!r}")
        require_range("DemoConfig", "hold_timeout_s", self.hold_timeout_s, lo=0, lo_open=True)
        if self.frames not in ("realistic", "plain"):
            raise ValueError(f"DemoConfig.frames must be 'realistic' or 'plain', "
                             f"got {self.frames!r}")
        require_range("DemoConfig", "line_latency_ms", self.line_latency_ms, lo=0)
        if self.sensor not in ("camera", "touch"):
            raise ValueError(f"DemoConfig.sensor must be 'camera' or 'touch', "
                             f"got {self.sensor!r}")
        if self.sensor == "touch" and (self.truth_measurements or self.view_port is not None):
            raise ValueError("--sensor touch has no camera frames: leave out "
                             "--truth-measurements and --view")
