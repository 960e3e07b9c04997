"""``ballplate-demo``: the whole toolkit in the loop, without hardware.

It starts the simulated device (``ballplate-device-sim``) as a separate process on a
pseudo-terminal, points the synthetic camera at the world state it publishes, and runs the real
deploy loop (:class:`ballplate.deploy.cli.DeploySession`: tracker, estimator, policy, supervisor,
servo
mapping, serial protocol) with the shipped default policy. Balls are dropped at the starts of a
seeded scenario set (ordinary and edge starts alternating by default), each episode is scored
from the simulator's ground truth with the same success and settle definitions as
``ballplate-eval``, and the same starts are also run in pure simulation, so the sim-to-"real" gap
is measured in the same run.

The demo imports the simulator (it runs the device and the pure-simulation comparison) but the
loop it drives is the deploy path, which does not.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ballplate.deploy.atomic import prepare_output_dir, write_json_atomic
from ballplate.deploy.observation import plate_rotation
from ballplate.deploy.view import ViewError
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE

from ballplate.command import (
    EXIT_FAILURE,
    UsageError,
    bounded_float,
    bounded_int,
    run_command,
)

logger = logging.getLogger(__name__)

__all__ = ["DemoConfig", "TruthLocator", "demo_starts", "device_episode", "main",
           "paired_outcomes", "run_demo", "score_ball", "sim_episodes"]


@dataclass
class DemoConfig:
    """What the demo runs."""

    controller: str = "default"
    """'default' (shipped policy), PATH.onnx, 'pid' or 'lqr'."""
    episodes: int = 8
    """Balls dropped."""
    episode_s: float = 10.0
    """Seconds per ball (the simulator's episode length)."""
    scenarios: str = "mixed"
    """Scenario set of the starts: 'mixed' (nominal and edge alternating) or a sim set name."""
    seed: int = 0
    """Seed of the scenario set."""
    out_dir: str = "runs/demo"
    """Telemetry, summary and plots go here."""
    baudrate: int = DEFAULT_BAUDRATE
    """Line speed of the simulated device (the firmware's default)."""
    device: str = "python"
    """The simulated device: "python" (the Python port of the firmware's logic) or "avr" (the
    firmware ELF on a simulated ATmega328P, needs the AVR toolchain and simavr)."""
    corrupt_rate: float = 0.0
    """Probability that a byte on the line is corrupted (bit flip), each direction."""
    stall_at_s: float | None = None
    """Device stall this long after the device starts (None: no stall)."""
    stall_for_s: float = 0.2
    """Length of the stall."""
    reset_at_s: float | None = None
    """Device reset this long after the device starts (None: no reset)."""
    camera_fps: float = 60.0
    """Frame rate of the synthetic camera."""
    camera_latency_s: float = 0.03
    """Delay from a frame's exposure to its delivery to the loop (seconds)."""
    watchdog_ms: int = 250
    """Device watchdog sent in ARM. Longer than a real rig's 100 ms default: this shared VM
    deschedules processes for 50-110 ms at a time (docs/RESULTS.md), which would trip a 100 ms
    watchdog with nothing wrong in the loop; a 200 ms injected stall still shows as an outage."""
    compare_sim: bool = True
    """Also run the same starts in pure simulation and report both success rates."""
    settle_pause_s: float = 0.6
    """Time between balls for the plate to level."""
    period_s: float | None = None
    """Control period for pid/lqr (a trained policy uses its own)."""
    faults_seed: int = 1
    """Seed of the injected line faults."""
    scenario_physics: bool = True
    """Each ball gets its scenario's physics on the device (ball, contact, servo speed, mount
    and linkage error), as in the pure-simulation run; False leaves the device's own defaults
    (a diagnostic: that is how the demo ran before the gap was separated)."""
    truth_measurements: bool = False
    """Diagnostic only: feed the loop the true ball position of each rendered frame instead of
    the tracker's (separates the tracker from the rest of the loop; never the demo's default)."""
    start: str = "dropped"
    """How a ball starts: 'dropped' (let go at once: the loop first sees it a camera latency and
    a frame later, as the simulator's honest episode start has it), or 'held' at its release
    point until the loop has seen it, then let go (the simulator's start before issue 10: one
    frame of the release point, acted on at once)."""
    hold_timeout_s: float = 1.0
    """A held ball is let go after this long even if the loop has not seen it."""
    line_latency_ms: float = 0.0
    """Extra one-way delay on the serial line, each direction (ms); a diagnostic knob for the
    command-to-servo delay."""
    servo_frame_ms: float = 0.0
    """Diagnostic: the python device passes servo commands on only every this many ms (20: the
    50 Hz pulse frame the avr device has); 0: at once."""
    kill_device_at_s: float | None = None
    """Fault injection: kill the simulated device's process this long after it started (the
    run then ends with the device lost: exit 1, the summary says so)."""
    frames: str = "realistic"
    """Camera frames: 'realistic' (``RenderConfig.realistic()``: shading, highlight, shadow,
    blur, noise, uneven light, MJPEG, a ball-coloured hand in 10 % of the frames) or 'plain'
    (the flat frames the demo rendered before issue 14)."""
    view_port: int | None = None
    """Serve the live view (``ballplate.deploy.view``) on this loopback port; None for none."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes copied into the summary."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"DemoConfig.episodes must be >= 1, got {self.episodes!r}")
        if not (math.isfinite(self.episode_s) and self.episode_s >= 2.0):
            raise ValueError(f"DemoConfig.episode_s must be >= 2 s (success is judged over the "
                             f"final second), got {self.episode_s!r}")
        if not 0.0 <= self.corrupt_rate <= 1.0:
            raise ValueError(f"DemoConfig.corrupt_rate must lie in [0, 1], "
                             f"got {self.corrupt_rate!r}")
        if self.device not in ("python", "avr"):
            raise ValueError(f"DemoConfig.device must be 'python' or 'avr', got {self.device!r}")
        if self.baudrate <= 0:
            raise ValueError(f"DemoConfig.baudrate must be > 0, got {self.baudrate!r}")
        if self.start not in ("held", "dropped"):
            raise ValueError(f"DemoConfig.start must be 'held' or 'dropped', got {self.start!r}")
        if not (math.isfinite(self.hold_timeout_s) and self.hold_timeout_s > 0):
            raise ValueError(f"DemoConfig.hold_timeout_s must be positive, "
                             f"got {self.hold_timeout_s!r}")
        if self.frames not in ("realistic", "plain"):
            raise ValueError(f"DemoConfig.frames must be 'realistic' or 'plain', "
                             f"got {self.frames!r}")
        if not (math.isfinite(self.line_latency_ms) and self.line_latency_ms >= 0):
            raise ValueError(f"DemoConfig.line_latency_ms must be >= 0, "
                             f"got {self.line_latency_ms!r}")


def demo_starts(cfg: DemoConfig) -> Any:
    """The scenario set whose starts the demo drops balls at (a sim.scenarios.ScenarioSet)."""
    from dataclasses import replace

    from ballplate.sim.scenarios import make_scenarios

    if cfg.scenarios != "mixed":
        return make_scenarios(cfg.scenarios, cfg.episodes, cfg.seed)
    half = (cfg.episodes + 1) // 2
    nominal = make_scenarios("nominal", half, cfg.seed)
    edge = make_scenarios("edge", half, cfg.seed)
    mixed = [s for pair in zip(nominal.scenarios, edge.scenarios, strict=True) for s in pair]
    return replace(nominal, name="mixed", scenarios=tuple(mixed[:cfg.episodes]))


def device_episode(starts: Any, scenario: Any) -> dict[str, Any]:
    """The ``drop_ball`` keywords that give the device a scenario's physics: the simulator's
    episode parameters (ball, contact, servo speed, mount offset, linkage gain and trim)."""
    from ballplate.sim.config import EpisodeParams

    params = EpisodeParams(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in scenario.options["params"].items()})
    return {"physics": params.physics(starts.config.physics).to_dict(),
            "servo_gain": params.servo_gain, "servo_offset_rad": params.servo_offset_rad}


class TruthLocator:
    """Diagnostic locator: the true ball position behind each rendered frame (no tracker).

    It reads the ground truth the synthetic camera kept for the frame it returned last, so the
    frame's timing (rate, latency) is the camera's and only the image processing is skipped.
    """

    def __init__(self, camera: Any) -> None:
        self.camera = camera

    def locate(self, image: np.ndarray, tilt_rad: Any = None) -> Any:
        from ballplate.deploy.tracker import BallMeasurement, Detection

        truth = self.camera.last_truth
        found = truth is not None and bool(truth.ball_visible)
        position = (np.asarray(truth.ball_plate_m, float)[:2] if found
                    else np.full(2, np.nan))
        return BallMeasurement(found, position, 1.0 if found else 0.0, Detection.not_found())


def score_ball(t_s: np.ndarray, distance_m: np.ndarray, t0_s: float, period_s: float,
               episode_s: float, dropped: bool) -> dict[str, Any]:
    """Score one ball from the true distances sampled at cycle times ``t_s``, with the
    definitions of ``ballplate-eval``, on the simulator's control grid: the distance is
    interpolated at ``t0_s + k · period_s`` (k = 1 … episode_s / period_s), so late or missing
    cycles neither shorten nor lengthen the episode. It counts as complete only when a sample
    reaches the episode's end."""
    from ballplate.sim.evaluate import FINE_RADIUS_M, SUCCESS_RADIUS_M, settle_time

    t, dist = np.asarray(t_s, float), np.asarray(distance_m, float)
    grid = t0_s + period_s * np.arange(1, int(round(episode_s / period_s)) + 1)
    d = np.interp(grid[grid <= t[-1] + 1e-9], t, dist) if t.size else np.zeros(0)
    complete = bool(t.size and d.size == grid.size)
    last_second = d[-max(1, int(round(1.0 / period_s))):]
    success = bool(not dropped and complete and np.all(last_second < SUCCESS_RADIUS_M))
    return {"dropped": bool(dropped), "success": success,
            "settle_2cm_s": None if dropped else settle_time(d, SUCCESS_RADIUS_M, period_s),
            "settle_5mm_s": None if dropped else settle_time(d, FINE_RADIUS_M, period_s),
            "final_distance_m": float(d[-1]) if d.size else None}


def _run_ball(cfg: DemoConfig, session: Any, device: Any, scenario: Any, starts: Any,
              latest: dict[str, Any], truth: Any) -> dict[str, Any]:
    """Drop one ball of the scenario set, run the loop on it and score it from the truth."""
    period = session.policy.period_s
    device.remove_ball()
    session.run(cfg.settle_pause_s)
    session.loop.reset_episode()
    opts = scenario.options
    (x, y), (vx, vy) = opts["ball_xy_m"], opts["ball_velocity_mps"]
    height = float(opts.get("params", {}).get("drop_height_m", 0.01))
    held = cfg.start == "held"
    episode = device.drop_ball(x, y, vx, vy, height, hold=held, **(
        device_episode(starts, scenario) if cfg.scenario_physics else {}))
    t_drop = time.monotonic()
    # The episode's clock starts when the ball is let go: at once, or (held) right after the
    # first cycle that saw it, as the simulator's episode starts with one frame of the release
    # point that the policy acts on at once.
    ball: dict[str, Any] = {"t0": None if held else t_drop, "first_seen_s": None,
                            "levelled_cycles": 0, "failsafe_cycles": 0}
    samples: list[tuple[float, float]] = []
    misses_before = session.loop.scheduler.stats.deadline_misses

    def on_cycle(result: Any) -> None:
        row = result.row
        if row.get("ball_found") == 1 and ball["first_seen_s"] is None:
            ball["first_seen_s"] = row["t_s"] - t_drop
        if ball["t0"] is None and (ball["first_seen_s"] is not None
                                   or time.monotonic() - t_drop > cfg.hold_timeout_s):
            device.release_ball()
            ball["t0"] = time.monotonic()
            return
        if ball["t0"] is None:
            return
        xy = truth()
        if xy is not None:
            samples.append((row["t_s"], math.hypot(*xy)))
        ball["levelled_cycles"] += result.mode.value.startswith("level")
        ball["failsafe_cycles"] += row.get("device_state") == "failsafe"

    def should_stop() -> bool:
        s = latest["state"]
        if s is not None and s.episode == episode and s.off_plate:
            return True
        # Over once a cycle has sampled the ball at or past the episode's end: stopping by the
        # clock instead would end an episode short whenever a stall spans its last cycles.
        return bool(ball["t0"] is not None and samples
                    and samples[-1][0] >= ball["t0"] + cfg.episode_s)

    session.run(cfg.episode_s + cfg.hold_timeout_s + 1.0, should_stop, on_cycle)
    s = latest["state"]
    dropped = bool(s is not None and s.episode == episode and s.off_plate)
    t0 = ball["t0"] if ball["t0"] is not None else t_drop
    t, dist = (np.asarray(v) for v in zip(*samples, strict=True)) if samples else (
        np.zeros(0), np.zeros(0))
    return {
        "index": scenario.index, "edge": bool(scenario.edge),
        "start_xy_m": [x, y], "start_velocity_mps": [vx, vy],
        **score_ball(t, dist, t0, period, cfg.episode_s, dropped),
        "first_seen_s": ball["first_seen_s"],
        "released_after_s": t0 - t_drop,
        "late_cycles": session.loop.scheduler.stats.deadline_misses - misses_before,
        "levelled_cycles": ball["levelled_cycles"],
        "failsafe_cycles": ball["failsafe_cycles"]}


def _true_plate_xy(state: Any) -> tuple[float, float] | None:
    if state is None or not state.ball_visible:
        return None
    p = plate_rotation(*state.tilt_rad).T @ np.asarray(state.ball_position_world_m, float)
    return float(p[0]), float(p[1])


def run_demo(cfg: DemoConfig, progress: bool = True) -> dict[str, Any]:
    """Run the demo; returns the summary (also written to ``out_dir/summary.json``)."""
    from ballplate.calibration.file import default_calibration
    from ballplate.deploy.camera import SyntheticCamera
    from ballplate.deploy.cli import DeploySession, live_states
    from ballplate.deploy.link import SupervisedLink
    from ballplate.deploy.runtime import load_policy
    from ballplate.firmware_protocol.client import LinkConfig
    from ballplate.firmware_protocol.device_sim import (
        DeviceSimError,
        FaultConfig,
        start_device_sim,
    )
    from ballplate.firmware_protocol.world_state import WorldStateReader
    from tqdm import tqdm

    if cfg.device == "avr":
        from ballplate.firmware_protocol.avr import missing_tools

        reason = missing_tools()
        if reason:
            raise ValueError(f"--device avr: {reason}")
    out = prepare_output_dir(cfg.out_dir)
    policy = load_policy(cfg.controller, cfg.period_s)
    calibration = default_calibration()
    starts = demo_starts(cfg)
    # The pure-simulation run first: it takes seconds, and it loads the simulator now, together
    # with the device process, so a long run never mixes two versions of the simulator's code.
    sim = sim_episodes(policy, starts) if cfg.compare_sim else None
    faults = FaultConfig(flip_rate=cfg.corrupt_rate, stall_at_s=cfg.stall_at_s,
                         stall_for_s=cfg.stall_for_s, reset_at_s=cfg.reset_at_s,
                         latency_ms=cfg.line_latency_ms, seed=cfg.faults_seed)
    tmp = tempfile.TemporaryDirectory(prefix="ballplate-demo-")
    world_path = str(Path(tmp.name) / "world.bin")
    episodes: list[dict[str, Any]] = []
    device_error: str | None = None
    t_wall = time.monotonic()
    device = start_device_sim(cfg.baudrate, world_state_path=world_path, faults=faults,
                              backend=cfg.device,
                              extra_args=["--servo-frame-ms", str(cfg.servo_frame_ms)]
                              if cfg.servo_frame_ms else None)
    killer = None
    if cfg.kill_device_at_s is not None:
        import threading

        killer = threading.Timer(cfg.kill_device_at_s, device.process.kill)
        killer.daemon = True
        killer.start()
    try:
        reader = WorldStateReader(world_path)
        latest: dict[str, Any] = {"state": None}

        def read_state() -> Any:
            latest["state"] = reader.read()
            return latest["state"]

        def truth() -> tuple[float, float] | None:
            return _true_plate_xy(latest["state"])

        # A USB camera of a hobby rig: 60 fps, frames reaching the host 30 ms after exposure
        # (inside the 20-60 ms the policy was trained with).
        from ballplate.deploy.render import RenderConfig

        camera = SyntheticCamera(calibration, live_states(read_state), fps=cfg.camera_fps,
                                 latency_s=cfg.camera_latency_s,
                                 render_config=RenderConfig.realistic(seed=cfg.seed)
                                 if cfg.frames == "realistic" else None,
                                 # A realistic frame takes ~4 ms to draw: drawn in the loop's
                                 # thread it would delay the cycle as no real camera does.
                                 threaded=cfg.frames == "realistic")
        # Never reopen the pty of a dead device process: the system may have handed its path
        # to another program (seen on a shared machine: another user's simulated device).
        link = SupervisedLink(device.device_path, cfg.baudrate,
                              LinkConfig(watchdog_ms=cfg.watchdog_ms, rearm_after_failsafe=True),
                              can_reopen=lambda: device.process.poll() is None)
        view = None
        if cfg.view_port is not None:
            from ballplate.deploy.view import LiveView

            view = LiveView(cfg.view_port, plate_half_size_m=calibration.plate.plate_half_size_m)
            # Logged at warning level so that it shows without any logging set-up: the user must
            # see where to point the browser.
            logger.warning("ballplate-demo: live view at %s", view.url)
        session = DeploySession(policy, calibration, camera, link, out, truth=truth,
                                locator=TruthLocator(camera) if cfg.truth_measurements
                                else None, view=view)
        device_status: dict[str, Any] = {}
        with session:
            bar = tqdm(starts.scenarios, desc="demo", unit="ball", disable=not progress)
            try:
                for scenario in bar:
                    episodes.append(_run_ball(cfg, session, device, scenario, starts, latest,
                                              truth))
                    bar.set_postfix(success=f"{sum(e['success'] for e in episodes)}/"
                                            f"{len(episodes)}")
                device_status = device.status()
            except DeviceSimError as exc:
                # The device process died: the run ends here, and its summary says so.
                device_error = str(exc)
    finally:
        if killer is not None:
            killer.cancel()
        device.stop()
        tmp.cleanup()

    settle = [e["settle_2cm_s"] for e in episodes if e["settle_2cm_s"] is not None]
    summary = dict(session.summary or {})
    summary.update({
        "controller": cfg.controller,
        "episodes": len(episodes),
        "episodes_planned": cfg.episodes,
        "device_error": device_error,
        "success_rate": sum(e["success"] for e in episodes) / max(1, len(episodes)),
        "drop_rate": sum(e["dropped"] for e in episodes) / max(1, len(episodes)),
        "settle_time_s_median": statistics.median(settle) if settle else None,
        "wall_s": time.monotonic() - t_wall,
        "episode_results": episodes,
        "config": {k: v for k, v in asdict(cfg).items() if k != "extra"},
        "device": {k: device_status.get(k) for k in ("backend", "counters", "state", "boot_id",
                                                     "watchdog_trips", "mcu",
                                                     "eeprom_boot_counter")
                   if k in device_status},
        **cfg.extra,
    })
    if sim is not None and episodes:
        sim = sim[:len(episodes)]  # a run cut short by a dead device pairs what it ran
        summary["sim_success_rate"] = sum(e["success"] for e in sim) / len(sim)
        summary["sim_episode_results"] = sim
        summary["paired"] = paired_outcomes(episodes, sim)
    write_json_atomic(out / "summary.json", summary)
    return summary


def sim_episodes(policy: Any, starts: Any) -> list[dict[str, Any]]:
    """The same controller on the same starts in pure simulation: one result per ball, in the
    demo's order (``index``, ``edge``, ``dropped``, ``success``, ``settle_2cm_s``)."""
    from dataclasses import replace

    from ballplate.sim.evaluate import evaluate

    # The same starts at the controller's own rate (a pid/lqr run at --period-ms 10 is 100 Hz).
    config = replace(starts.config, control_hz=1.0 / policy.period_s)
    result = evaluate(policy.controller, replace(starts, config=config), progress=False,
                      check_feasibility=False)
    return [{"index": e.index, "edge": bool(e.edge), "dropped": bool(e.dropped),
             "success": bool(e.success), "settle_2cm_s": e.settle_2cm_s}
            for e in result.episode_results]


def paired_outcomes(loop: list[dict[str, Any]], sim: list[dict[str, Any]]) -> dict[str, int]:
    """Success in the loop against success in simulation, ball by ball (same starts)."""
    if len(loop) != len(sim):
        raise ValueError(f"paired outcomes need one simulation result per ball: "
                         f"{len(loop)} balls, {len(sim)} simulated")
    pairs = [(a["success"], b["success"]) for a, b in zip(loop, sim, strict=True)]
    return {"both": sum(a and b for a, b in pairs),
            "loop_only": sum(a and not b for a, b in pairs),
            "sim_only": sum(b and not a for a, b in pairs),
            "neither": sum(not (a or b) for a, b in pairs)}


def _parser() -> argparse.ArgumentParser:
    from ballplate.deploy.fielddoc import field_help

    def doc(name: str) -> str:
        return field_help(DemoConfig, name)

    p = argparse.ArgumentParser(prog="ballplate-demo", description=__doc__.splitlines()[0])
    d = DemoConfig()
    p.add_argument("--policy", default=d.controller,
                   help="'default' (shipped SAC policy), PATH.onnx, 'pid' or 'lqr'")
    # The old spelling, kept working but not advertised: one word, --policy, across commands.
    p.add_argument("--controller", dest="policy", default=argparse.SUPPRESS,
                   help=argparse.SUPPRESS)
    p.add_argument("--episodes", type=bounded_int(1, 100_000), default=d.episodes,
                   help=doc("episodes") + " (1..100000)")
    p.add_argument("--episode-s", type=bounded_float(2.0, 3600.0), default=d.episode_s,
                   help=doc("episode_s") + " (2..3600)")
    p.add_argument("--scenarios", default=d.scenarios, help=doc("scenarios"))
    p.add_argument("--seed", type=bounded_int(0, 2**32 - 1), default=d.seed, help=doc("seed"))
    p.add_argument("--out", default=d.out_dir, help=doc("out_dir"))
    p.add_argument("--json", help="also write the summary JSON here")
    p.add_argument("--device", choices=("python", "avr"), default=d.device,
                   help=doc("device"))
    p.add_argument("--baud", type=bounded_int(50, 4_000_000), default=d.baudrate,
                   help=doc("baudrate"))
    p.add_argument("--corrupt-rate", type=bounded_float(0.0, 1.0), default=0.0,
                   help=doc("corrupt_rate"))
    p.add_argument("--stall-at", type=bounded_float(0.0), help=doc("stall_at_s"))
    p.add_argument("--stall-for", type=bounded_float(0.0, 60.0), default=0.2,
                   help=doc("stall_for_s"))
    p.add_argument("--reset-at", type=bounded_float(0.0), help=doc("reset_at_s"))
    p.add_argument("--period-ms", type=bounded_float(1.0, 1000.0),
                   help="control period for pid/lqr (1..1000 ms)")
    p.add_argument("--no-compare-sim", action="store_true",
                   help="skip the pure-simulation run of the same starts")
    p.add_argument("--start", choices=("held", "dropped"), default=d.start,
                   help="'dropped' (default): let go at once, seen after the camera's "
                        "latency (the simulator's start); 'held': each ball waits at its "
                        "release point until the loop has seen it")
    p.add_argument("--frames", choices=("realistic", "plain"), default=d.frames,
                   help=doc("frames"))
    p.add_argument("--view", nargs="?", type=int, const=8765, default=None,
                   metavar="PORT", help=doc("view_port") + " (default port 8765)")
    x = p.add_argument_group("identification (docs/identify.md)")
    x.add_argument("--excite", action="store_true",
                   help="run the identification excitation on the simulated device instead of "
                        "dropping balls; then ballplate-identify OUT -o fitted.json")
    x.add_argument("--device-physics", metavar="JSON",
                   help="with --excite: the device's physics (any keys of an episode's "
                        "info['params']; the rest from the rig preset's centre)")
    x.add_argument("--excite-quick", action="store_true",
                   help="with --excite: the short schedule (about 35 s instead of 70 s)")
    g = p.add_argument_group("diagnostics (for separating the sim-to-real gap; not for use)")
    g.add_argument("--device-default-physics", action="store_true",
                   help="leave the device's own physics instead of each scenario's")
    g.add_argument("--truth-measurements", action="store_true",
                   help=doc("truth_measurements"))
    g.add_argument("--kill-device-at", type=bounded_float(0.0),
                   help="kill the simulated device's process after this many seconds")
    g.add_argument("--line-latency-ms", type=bounded_float(0.0, 1000.0), default=0.0,
                   help=doc("line_latency_ms"))
    g.add_argument("--servo-frame-ms", type=bounded_float(0.0, 1000.0), default=0.0,
                   help=doc("servo_frame_ms"))
    return p


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:  # the simulated device's plate is the simulator's: a deploy-only install lacks it
        import gymnasium  # noqa: F401
        import pybullet  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"ballplate-demo simulates the plate, which needs the 'train' extra "
                         f"({exc.name} is not installed): pip install 'ballplate[train]'") from exc
    if args.excite or args.device_physics:
        from ballplate.deploy.excite import demo_main

        return demo_main(args)
    cfg = DemoConfig(controller=args.policy, episodes=args.episodes,
                     episode_s=args.episode_s, scenarios=args.scenarios, seed=args.seed,
                     out_dir=args.out, corrupt_rate=args.corrupt_rate,
                     stall_at_s=args.stall_at, stall_for_s=args.stall_for,
                     reset_at_s=args.reset_at, compare_sim=not args.no_compare_sim,
                     scenario_physics=not args.device_default_physics,
                     truth_measurements=args.truth_measurements, start=args.start,
                     line_latency_ms=args.line_latency_ms,
                     device=args.device, baudrate=args.baud,
                     servo_frame_ms=args.servo_frame_ms,
                     kill_device_at_s=args.kill_device_at,
                     view_port=args.view, frames=args.frames,
                     period_s=None if args.period_ms is None else args.period_ms / 1000)
    if args.json:
        prepare_output_dir(Path(args.json).parent or ".", "--json's folder")
    summary = run_demo(cfg)
    if args.json:
        write_json_atomic(args.json, summary)
    keys = ("episodes", "success_rate", "sim_success_rate", "paired", "settle_time_s_median",
            "latency_ms_p50", "latency_ms_p99", "deadline_misses", "link_errors", "reconnects",
            "device_losses", "levelled_s", "device_error")
    print(json.dumps({k: summary.get(k) for k in keys}, indent=2))
    print(f"telemetry, summary.json and plots in {cfg.out_dir}")
    if summary.get("device_error") or summary.get("device_lost_at_end"):
        print(f"ballplate-demo: the simulated device was lost and not recovered "
              f"({summary.get('device_error') or summary.get('final_device_state')}); "
              f"{summary['episodes']} of {cfg.episodes} balls ran", file=sys.stderr)
        return EXIT_FAILURE
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ballplate-demo`` (exit codes: 0 ok, 1 the device was lost or never
    answered, 2 bad input, 130 interrupted)."""
    from ballplate.calibration.errors import CalibrationError
    from ballplate.deploy.camera import CameraError
    from ballplate.deploy.policy import PolicyError
    from ballplate.firmware_protocol.device_sim import DeviceSimError
    from ballplate.firmware_protocol.errors import ProtocolError

    return run_command("ballplate-demo", lambda: _run(argv),
                       usage_errors=(PolicyError, CalibrationError, ViewError),
                       failures=(ProtocolError, DeviceSimError, CameraError))


if __name__ == "__main__":
    sys.exit(main())
