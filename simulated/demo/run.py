"""The demo's run: the simulated device, the deploy loop on it, one ball after another.

:func:`run_demo` starts the simulated device (``ballplate-device-sim``) as a separate process on a
pseudo-terminal, points the synthetic camera at the world state it publishes, and runs the real
deploy loop (:class:`ballplate.deploy.session.DeploySession`: tracker, estimator, policy,
supervisor, servo mapping, serial protocol) with the chosen policy. Balls are dropped at the
starts of a seeded scenario set (:mod:`ballplate.simulated.demo.starts`), each is scored from the
simulator's ground truth with the evaluation's definitions and the same starts are run in pure
simulation (:mod:`ballplate.simulated.demo.compare`), so the sim-to-"real" gap is measured in the
same run.
"""

from __future__ import annotations

import logging
import math
import os
import stat
import statistics
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ballplate.atomic import prepare_output_dir, write_json_atomic
from ballplate.simulated.demo.compare import paired_outcomes, score_ball, sim_episodes
from ballplate.simulated.demo.config import DemoConfig
from ballplate.simulated.demo.starts import demo_starts, device_episode, is_default_rig
from ballplate.simulated.demo.truth import TruthLocator, WorldTruth

if TYPE_CHECKING:
    from ballplate.calibration.file import Calibration
    from ballplate.deploy.loop import CycleResult
    from ballplate.deploy.runtime import PolicySpec
    from ballplate.deploy.session import DeploySession
    from ballplate.sim.scenarios import Scenario, ScenarioSet
    from ballplate.simulated.device_sim import DeviceSimHandle

logger = logging.getLogger(__name__)

__all__ = ["check_json_path", "run_demo"]


@dataclass
class _Ball:
    """What one ball's cycles have seen so far."""

    t0: float | None
    """When the ball was let go (``time.monotonic()``); None while it is held."""
    first_seen_s: float | None = None
    """When the loop first found it, after the drop (s)."""
    levelled_cycles: int = 0
    """Cycles the supervisor levelled the plate instead of acting."""
    failsafe_cycles: int = 0
    """Cycles the device reported its failsafe."""


def _run_ball(cfg: DemoConfig, session: DeploySession, device: DeviceSimHandle,
              scenario: Scenario, starts: ScenarioSet, world: WorldTruth) -> dict[str, Any]:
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
    ball = _Ball(t0=None if held else t_drop)
    samples: list[tuple[float, float]] = []
    misses_before = session.loop.scheduler.stats.deadline_misses

    def on_cycle(result: CycleResult) -> None:
        row = result.row
        if row.get("ball_found") == 1 and ball.first_seen_s is None:
            ball.first_seen_s = row["t_s"] - t_drop
        if ball.t0 is None and (ball.first_seen_s is not None
                                or time.monotonic() - t_drop > cfg.hold_timeout_s):
            device.release_ball()
            ball.t0 = time.monotonic()
            return
        if ball.t0 is None:
            return
        xy = world.ball_xy()
        if xy is not None:
            samples.append((row["t_s"], math.hypot(*xy)))
        ball.levelled_cycles += result.mode.value.startswith("level")
        ball.failsafe_cycles += row.get("device_state") == "failsafe"

    def off_plate() -> bool:
        s = world.state
        return bool(s is not None and s.episode == episode and s.off_plate)

    def should_stop() -> bool:
        if off_plate():
            return True
        # Over once a cycle has sampled the ball at or past the episode's end: stopping by the
        # clock instead would end an episode short whenever a stall spans its last cycles.
        return bool(ball.t0 is not None and samples
                    and samples[-1][0] >= ball.t0 + cfg.episode_s)

    session.run(cfg.episode_s + cfg.hold_timeout_s + 1.0, should_stop, on_cycle)
    dropped = off_plate()
    t0 = ball.t0 if ball.t0 is not None else t_drop
    t, dist = (np.asarray(v) for v in zip(*samples, strict=True)) if samples else (
        np.zeros(0), np.zeros(0))
    return {
        "index": scenario.index, "edge": bool(scenario.edge),
        "start_xy_m": [x, y], "start_velocity_mps": [vx, vy],
        **score_ball(t, dist, t0, period, cfg.episode_s, dropped),
        "first_seen_s": ball.first_seen_s,
        "released_after_s": t0 - t_drop,
        "late_cycles": session.loop.scheduler.stats.deadline_misses - misses_before,
        "levelled_cycles": ball.levelled_cycles,
        "failsafe_cycles": ball.failsafe_cycles}


def check_json_path(path: str | os.PathLike[str]) -> Path:
    """Check before the run that the summary can be written to ``path`` (``--json``): a file
    name in a folder of this user's that can be written, nothing there but a regular file (or
    a symlink, which is replaced, not followed).

    Raises:
        OutputPathError: ``path`` is a folder, a FIFO or device (``/dev/null`` would be
            replaced), or its folder cannot be created or written.
    """
    from ballplate.atomic import OutputPathError

    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    if st is not None and not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise OutputPathError(f"--json {path} is {kind}; give the name of a file to write")
    prepare_output_dir(path.parent, "--json's folder")
    return path


def run_demo(cfg: DemoConfig, progress: bool = True) -> dict[str, Any]:
    """Run the demo; returns the summary (also written to ``out_dir/summary.json``).

    A simulated device that dies mid-run ends the run early: the summary's ``device_error``
    says why and its figures cover the balls that ran.

    Raises:
        ValueError: the configuration cannot run (``--device avr`` without its tools, an unknown
            scenario set, an output folder that cannot be written).
        ballplate.deploy.policy.PolicyError: the policy cannot be loaded.
        ballplate.firmware_protocol.errors.ProtocolError: the device never answered.
    """
    from ballplate.calibration.file import default_calibration
    from ballplate.simulated.device_sim import FaultConfig, start_device_sim
    from ballplate.simulated.world_state import WorldStateReader

    if cfg.device == "avr":
        from ballplate.simulated.avr import missing_tools

        reason = missing_tools()
        if reason:
            raise ValueError(f"--device avr: {reason}")
    from ballplate.rigs import load_rig

    rig = load_rig(cfg.rig)
    default_rig = is_default_rig(rig)
    out = prepare_output_dir(cfg.out_dir)
    policy = _load_policy(cfg, rig)
    calibration = default_calibration(rig=rig)
    extra_args = ["--servo-frame-ms", str(cfg.servo_frame_ms)] if cfg.servo_frame_ms else []
    if cfg.sensor == "touch":
        calibration = calibration.with_section(touch=_touch_calibration(cfg))
        extra_args += ["--touch-panel", cfg.touch_rig]
    starts = demo_starts(cfg, rig)
    # The pure-simulation run first: it takes seconds, and it loads the simulator now, together
    # with the device process, so a long run never mixes two versions of the simulator's code.
    sim = sim_episodes(policy, starts) if cfg.compare_sim else None
    faults = FaultConfig(flip_rate=cfg.corrupt_rate, stall_at_s=cfg.stall_at_s,
                         stall_for_s=cfg.stall_for_s, reset_at_s=cfg.reset_at_s,
                         latency_ms=cfg.line_latency_ms, seed=cfg.faults_seed)
    tmp = tempfile.TemporaryDirectory(prefix="ballplate-demo-")
    world_path = str(Path(tmp.name) / "world.bin")
    t_wall = time.monotonic()
    device = start_device_sim(cfg.baudrate, world_state_path=world_path, faults=faults,
                              backend=cfg.device,
                              # the rig rig's device is the calibration's, as before rigs
                              rig=None if default_rig else cfg.rig,
                              extra_args=extra_args or None)
    killer = None
    if cfg.kill_device_at_s is not None:
        killer = threading.Timer(cfg.kill_device_at_s, device.process.kill)
        killer.daemon = True
        killer.start()
    try:
        world = WorldTruth(WorldStateReader(world_path).read)
        session = _session(cfg, policy, calibration, out, device, world, rig)
        with session:
            run = _run_balls(cfg, session, device, starts, world, progress)
    finally:
        if killer is not None:
            killer.cancel()
        device.stop()
        tmp.cleanup()
    summary = _summary(cfg, session, run, sim, time.monotonic() - t_wall)
    write_json_atomic(out / "summary.json", summary)
    return summary


def _load_policy(cfg: DemoConfig, rig: Any) -> PolicySpec:
    """The demo's policy for the rig; another rig's ONNX policy is refused in one line that
    says what runs on this rig instead.

    Raises:
        PolicyMismatchError: the policy was made for another rig.
    """
    from ballplate.deploy.policy import PolicyMismatchError
    from ballplate.deploy.runtime import load_policy

    try:
        return load_policy(cfg.controller, cfg.period_s, rig=rig)
    except PolicyMismatchError as exc:
        if "was made for rig" not in str(exc):
            raise
        what = "the shipped policy" if cfg.controller == "default" else cfg.controller
        said = str(exc).split("; use a policy")[0]
        raise PolicyMismatchError(f"{what} is made for another rig: {said}; on --rig {rig.name} "
                                  f"use --policy lqr, pid or moab-pid, or a policy trained "
                                  f"with --rig {rig.name}") from exc


def _session(cfg: DemoConfig, policy: PolicySpec, calibration: Calibration, out: Path,
             device: DeviceSimHandle, world: WorldTruth, rig: Any = None) -> DeploySession:
    """The deploy loop on the simulated device: its synthetic camera (a rig other than ``rig``:
    at the rig's camera rate and latency), the supervised link, the live view where asked."""
    from ballplate.deploy.link import SupervisedLink
    from ballplate.deploy.session import DeploySession
    from ballplate.firmware_protocol.client import LinkConfig
    from ballplate.simulated.camera import SyntheticCamera, live_states
    from ballplate.simulated.render import RenderConfig

    if cfg.sensor == "touch":
        return _touch_session(cfg, policy, calibration, out, device, world)
    # A USB camera of a hobby rig: 60 fps, frames reaching the host 30 ms after exposure
    # (inside the 20-60 ms the policy was trained with).
    fps, latency = cfg.camera_fps, cfg.camera_latency_s
    if rig is not None and not is_default_rig(rig):
        fps, latency = rig.sensor.rate_hz, rig.sensor.latency_s
    camera = SyntheticCamera(calibration, live_states(world.read), fps=fps,
                             latency_s=latency,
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
    return DeploySession(policy, calibration, camera, link, out, truth=world.ball_xy,
                         locator=TruthLocator(camera) if cfg.truth_measurements else None,
                         view=view, rig=rig)


def _touch_calibration(cfg: DemoConfig) -> Any:
    """The simulated panel's map, fitted as ``ballplate-calibrate touch`` fits one: a 5 × 5 grid
    of touches 20 mm inside the plate's edge (the ball's radius), 50 readings each, from a unit
    of the rig's panel with its own noise."""
    import random

    from ballplate.calibration.touch import average_touches, fit_touch, grid_points
    from ballplate.rigs import load_rig
    from ballplate.simulated.touch import PanelModel

    rig = load_rig(cfg.touch_rig)
    panel = PanelModel(rig.sensor, random.Random(cfg.seed + 7))  # type: ignore[arg-type]
    reach = rig.plate.size_m - rig.ball.radius_m
    weight = rig.ball.mass_kg * 9.80665
    points = []
    for x, y in grid_points(reach, reach, 5):
        rows = [panel.read(x, y, 0.0, 0.0, weight) for _ in range(50)]
        points.append(average_touches(x, y, [(r.raw_x, r.raw_y, r.touched) for r in rows],
                                      panel.full_scale))
    fit = fit_touch(points, panel.full_scale)
    logger.info("demo touch calibration: %s", fit.report(points).splitlines()[0])
    return fit.calibration


def _touch_session(cfg: DemoConfig, policy: PolicySpec, calibration: Calibration, out: Path,
                   device: DeviceSimHandle, world: WorldTruth) -> DeploySession:
    """The deploy loop on the panel's readings: what ``ballplate-deploy --sensor touch`` runs."""
    from ballplate.deploy.link import SupervisedLink
    from ballplate.deploy.session import DeploySession
    from ballplate.deploy.touch import TouchLocator, TouchSource
    from ballplate.firmware_protocol.client import LinkConfig
    from ballplate.rigs import load_rig

    rate = round(load_rig(cfg.touch_rig).sensor.rate_hz)
    link = SupervisedLink(device.device_path, cfg.baudrate,
                          LinkConfig(watchdog_ms=cfg.watchdog_ms, rearm_after_failsafe=True,
                                     touch_rate_hz=rate),
                          can_reopen=lambda: device.process.poll() is None)
    def truth() -> tuple[float, float] | None:
        # No camera reads the world state on this path: the truth reads it itself, each cycle.
        world.read()
        return world.ball_xy()

    return DeploySession(policy, calibration, TouchSource(link), link,  # type: ignore[arg-type]
                         out, truth=truth,
                         locator=TouchLocator.from_calibration(calibration))


@dataclass
class _Run:
    """The balls a run got through, and how it ended."""

    episodes: list[dict[str, Any]]
    device_status: dict[str, Any]
    device_error: str | None


def _run_balls(cfg: DemoConfig, session: DeploySession, device: DeviceSimHandle,
               starts: ScenarioSet, world: WorldTruth, progress: bool) -> _Run:
    """One ball per start of the scenario set, until the set ends or the device dies."""
    from tqdm import tqdm

    from ballplate.simulated.device_sim import DeviceSimError

    run = _Run([], {}, None)
    bar = tqdm(starts.scenarios, desc="demo", unit="ball", disable=not progress)
    try:
        for scenario in bar:
            run.episodes.append(_run_ball(cfg, session, device, scenario, starts, world))
            bar.set_postfix(success=f"{sum(e['success'] for e in run.episodes)}/"
                                    f"{len(run.episodes)}")
        run.device_status = device.status()
    except DeviceSimError as exc:
        # The device process died: the run ends here, and its summary says so.
        run.device_error = str(exc)
    return run


def _summary(cfg: DemoConfig, session: DeploySession, run: _Run,
             sim: list[dict[str, Any]] | None, wall_s: float) -> dict[str, Any]:
    """The session's summary with the demo's figures and, where run, the paired simulation."""
    episodes, device_status = run.episodes, run.device_status
    settle = [e["settle_2cm_s"] for e in episodes if e["settle_2cm_s"] is not None]
    summary = dict(session.summary or {})
    summary.update({
        "controller": cfg.controller,
        "rig": cfg.rig,
        "episodes": len(episodes),
        "episodes_planned": cfg.episodes,
        "device_error": run.device_error,
        "success_rate": sum(e["success"] for e in episodes) / max(1, len(episodes)),
        "drop_rate": sum(e["dropped"] for e in episodes) / max(1, len(episodes)),
        "settle_time_s_median": statistics.median(settle) if settle else None,
        "wall_s": wall_s,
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
    return summary
