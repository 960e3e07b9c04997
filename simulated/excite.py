"""The identification excitation on the simulated device (``ballplate-demo --excite``).

The same run as ``ballplate-identify excite`` on a rig (:mod:`ballplate.identify.excite`: the
excitation controller in the deploy loop's policy slot), with the simulated device behind a
pseudo-terminal and the synthetic camera in front of it, the device's plate given a hidden
physics (:func:`device_truth`, ``--device-physics``). The benchmark
``benchmarks/bench_identify.py`` and the identification tests draw their runs from
:func:`demo_excitation`.
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ballplate.atomic import write_json_atomic
from ballplate.calibration.file import default_calibration
from ballplate.deploy.link import SupervisedLink
from ballplate.firmware_protocol.client import LinkConfig
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.identify.excite import (
    ExcitationConfig,
    ExcitationError,
    excitation_session,
    run_excitation,
)
from ballplate.observation import plate_rotation
from ballplate.sim.config import EpisodeParams
from ballplate.sim.presets import make_config
from ballplate.sim.randomization import sample_episode_params
from ballplate.simulated.camera import SyntheticCamera
from ballplate.simulated.demo.config import DemoConfig
from ballplate.simulated.device_sim import DeviceSimConfig, FaultConfig, start_device_sim
from ballplate.simulated.world_state import WorldState, WorldStateReader

__all__ = ["DelayedWorld", "demo_excitation", "demo_main", "device_truth", "load_truth_file"]


def device_truth(overrides: Mapping[str, Any] | None, preset: str = "rig") -> EpisodeParams:
    """Episode parameters for the simulated device: the preset's centre, with ``overrides``.

    ``overrides`` holds any subset of the keys of an episode's ``info["params"]``
    (:class:`ballplate.sim.randomization.EpisodeParams`).

    Raises:
        ValueError: an unknown key or a value the simulator refuses.
    """
    config = make_config(preset)
    centre = sample_episode_params(np.random.default_rng(0), config.randomization.fixed(),
                                   config.physics)
    return centre.with_overrides(dict(overrides or {}))


def load_truth_file(path: str | Path) -> dict[str, Any]:
    """Read a ``--device-physics`` file: a JSON object of episode parameters.

    Raises:
        ValueError: the file is missing, not JSON, or not an object of known keys.
    """
    try:
        raw = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"--device-physics {path}: cannot read it ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"--device-physics {path}: not JSON ({exc.msg} at line "
                         f"{exc.lineno}); give a JSON object of episode parameters") from None
    if isinstance(raw, dict) and isinstance(raw.get("physics"), dict):
        raw = raw["physics"]  # a fitted.json works too
    if not isinstance(raw, dict):
        raise ValueError(f"--device-physics {path}: expected a JSON object of episode "
                         f"parameters (the keys of info['params'])")
    try:
        device_truth(raw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--device-physics {path}: {exc}") from None
    return raw


class DelayedWorld:
    """The simulated device's world state as a camera with latency ``latency_s`` sees it.

    A thread samples the world-state file every millisecond; a call returns the state nearest
    to ``latency_s`` old (the device publishes one per physics step, about 4 ms apart). The
    synthetic camera's own latency samples the states only when a frame is asked for, once a
    control cycle, which adds up to a cycle to the latency.
    """

    def __init__(self, read: Callable[[], WorldState | None], latency_s: float,
                 clock: Callable[[], float] | None = None, history_s: float = 2.0) -> None:
        self._read = read
        self.latency_s = float(latency_s)
        self._clock = clock or time.monotonic
        self._history: deque[tuple[float, WorldState]] = deque(
            maxlen=int(history_s * 1000) + 10)
        self._lock = threading.Lock()
        self._running = True
        self.latest: WorldState | None = None
        self._thread = threading.Thread(target=self._poll, name="delayed-world", daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        last_t = None
        while self._running:
            state = self._read()
            if state is not None and state.t_s != last_t:
                last_t = state.t_s
                with self._lock:
                    self._history.append((float(state.t_s), state))
                    self.latest = state
            time.sleep(0.001)

    def __call__(self) -> WorldState | None:
        cutoff = self._clock() - self.latency_s
        with self._lock:
            newer = None
            for t, state in reversed(self._history):
                if t <= cutoff:
                    if newer is not None and newer[0] - cutoff < cutoff - t:
                        return newer[1]
                    return state
                newer = (t, state)
        return None

    def close(self) -> None:
        """Stop the sampling thread."""
        self._running = False
        self._thread.join(timeout=1.0)


def demo_excitation(out_dir: str | Path, truth: Mapping[str, Any] | None = None,
                    config: ExcitationConfig | None = None, period_s: float = 0.02,
                    baudrate: int = DEFAULT_BAUDRATE, watchdog_ms: int = 250) -> dict[str, Any]:
    """The excitation on the simulated device whose plate has the physics ``truth``.

    ``truth``: any subset of an episode's parameters (the rest: the ``rig`` preset's centre).
    The device gets the ball, contact, servo speed, mount offset and linkage gain and trim;
    the synthetic camera the frame rate (``camera_hz``) and latency
    (``observation_latency_s``); the serial line ``action_delay_s`` as extra one-way latency.
    The camera's noise and dropouts are the tracker's own on the rendered frames. The device's
    parameters are written to ``device_truth.json`` beside the run (``ballplate-identify`` does
    not read it). Returns ``excitation.json``'s content.

    Raises:
        ExcitationError: as :func:`ballplate.identify.excite.run_excitation`.
    """
    config = config or ExcitationConfig()
    params = device_truth(truth)
    nominal = make_config("rig").physics
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "device_truth.json", {"physics": params.to_dict(),
                                                  "given": sorted(truth or {})})
    calibration = default_calibration()
    # The device's own servos slew behind the firmware's limit, at the simulator's default.
    servo_speed = DeviceSimConfig().servo_speed_deg_per_s
    tmp = tempfile.TemporaryDirectory(prefix="ballplate-excite-")
    world_path = str(Path(tmp.name) / "world.bin")
    device = start_device_sim(baudrate, world_state_path=world_path,
                              servo_speed_deg_per_s=servo_speed,
                              faults=FaultConfig(latency_ms=1000.0 * params.action_delay_s))
    closers: list[Callable[[], None]] = []
    try:
        world = DelayedWorld(WorldStateReader(world_path).read, params.observation_latency_s)
        closers.append(world.close)

        def true_xy() -> tuple[float, float] | None:
            s = world.latest
            if s is None or not s.ball_visible:
                return None
            p = plate_rotation(*s.tilt_rad).T @ np.asarray(s.ball_position_world_m, float)
            return float(p[0]), float(p[1])

        camera = SyntheticCamera(calibration, world, fps=params.camera_hz)
        link = SupervisedLink(device.device_path, baudrate,
                              LinkConfig(watchdog_ms=watchdog_ms, rearm_after_failsafe=True))
        session, controller = excitation_session(calibration, camera, link, out, period_s,
                                                 config, truth=true_xy)
        with session:
            device.drop_ball(0.0, 0.0, 0.0, 0.0, 0.0, hold=True,
                             physics=params.physics(nominal).to_dict(),
                             servo_gain=params.servo_gain,
                             servo_offset_rad=params.servo_offset_rad)
            slew = min(link.config.slew_limit_deg_per_s, servo_speed)
            return run_excitation(session, config, controller, on_start=device.release_ball,
                                  extra={"device": "simulated", "command_slew_deg_per_s": slew})
    finally:
        for close in closers:
            close()
        device.stop()
        tmp.cleanup()


def demo_main(cfg: DemoConfig, *, excite: bool, device_physics: str | None = None,
              quick: bool = False) -> int:
    """``ballplate-demo --excite [--device-physics truth.json] [--excite-quick]``: the
    excitation on the simulated device, into ``cfg.out_dir`` at ``cfg.period_s``; returns the
    exit status."""
    import sys

    if not excite:
        print("ballplate-demo: --device-physics needs --excite", file=sys.stderr)
        return 2
    try:
        truth = load_truth_file(device_physics) if device_physics else None
        period = 0.02 if cfg.period_s is None else cfg.period_s
        config = ExcitationConfig.quick() if quick else ExcitationConfig()
        meta = demo_excitation(cfg.out_dir, truth, config, period_s=period)
    except ValueError as exc:
        print(f"ballplate-demo: {exc}", file=sys.stderr)
        return 2
    except ExcitationError as exc:
        print(f"ballplate-demo: excitation aborted: {exc}", file=sys.stderr)
        return 1
    print(f"ballplate-demo: excitation done ({meta['cycles']} cycles, "
          f"{len(meta['probes_done'])} probes, {len(meta['probes_cut'])} cut short); "
          f"identify with: ballplate-identify fit {cfg.out_dir} -o fitted.json")
    return 0
