"""``ballplate-deploy``: run a policy on a plate (real, or the simulated device).

Example on a rig::

    ballplate-deploy --policy default --port /dev/ttyUSB0 --camera 0 \\
        --calibration rig.json --duration 60 --out runs/deploy

Every cycle is logged to ``telemetry.csv`` in ``--out``; at the end come ``summary.json`` and the
PNG plots ``trajectory.png``, ``tilt.png`` and ``latency_hist.png``. Ctrl-C stops the loop, levels
the plate, disarms the device and still writes everything.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import Calibration, default_calibration, load_calibration
from ballplate.deploy.atomic import write_json_atomic
from ballplate.deploy.camera import Camera, CameraError, SyntheticCamera
from ballplate.deploy.link import SupervisedLink
from ballplate.deploy.loop import ControlLoop, CycleResult, LoopConfig
from ballplate.deploy.policy import PolicyError
from ballplate.deploy.runtime import (
    PolicySpec,
    load_policy,
    make_builder,
    make_camera,
    safety_config,
)
from ballplate.deploy.supervisor import SafetySupervisor
from ballplate.deploy.telemetry import TelemetryLog, load_telemetry, plot_telemetry, summarize
from ballplate.deploy.tracker import BallLocator
from ballplate.firmware_protocol.errors import ProtocolError

__all__ = ["DeploySession", "main"]

log = logging.getLogger("ballplate.deploy")


class DeploySession:
    """One run of the loop with its parts; a context manager that always levels and disarms.

    ``truth`` (simulation only) returns the true plate-frame ball position for the telemetry;
    ``locator`` replaces the tracker (default: :class:`ballplate.deploy.tracker.BallLocator` of the
    calibration; the demo's ground-truth diagnostic passes another).
    """

    def __init__(self, policy: PolicySpec, calibration: Calibration, camera: Camera,
                 link: SupervisedLink, out_dir: str | Path,
                 truth: Callable[[], tuple[float, float] | None] | None = None,
                 tilt_limit_rad: float | None = None, locator: Any = None) -> None:
        self.policy = policy
        self.calibration = calibration
        self.camera = camera
        self.link = link
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.servo_map = calibration.servo_map()
        self.telemetry = TelemetryLog(self.out_dir / "telemetry.csv")
        self.loop = ControlLoop(
            camera=camera, locator=locator if locator is not None else BallLocator(calibration),
            builder=make_builder(policy, calibration),
            controller=policy.controller,
            supervisor=SafetySupervisor(safety_config(policy, tilt_limit_rad), policy.period_s),
            tilt_to_servo=self.servo_map.tilt_to_servo, link=link,
            config=LoopConfig(period_s=policy.period_s,
                              camera_latency_s=self._camera_latency()),
            telemetry=self.telemetry, truth=truth)
        self.summary: dict[str, Any] | None = None

    def _camera_latency(self) -> float:
        # A synthetic frame is stamped with its exposure time; a real one when it arrived, so the
        # estimator dates it back by the latency the policy was trained with.
        return 0.0 if isinstance(self.camera, SyntheticCamera) else self.policy.assumed_latency_s

    def __enter__(self) -> DeploySession:
        self.camera.open()
        try:
            self.link.connect()
        except BaseException:
            self.camera.close()
            raise
        return self

    def run(self, duration_s: float | None = None,
            should_stop: Callable[[], bool] | None = None,
            on_cycle: Callable[[CycleResult], None] | None = None) -> None:
        """Run the loop (levels the plate at the end, also on Ctrl-C)."""
        self.loop.run(duration_s, should_stop, on_cycle)

    def __exit__(self, *exc: object) -> None:
        try:
            self.loop.level_plate()
        finally:
            self.link.close()
            self.camera.close()
            self.finish()

    def finish(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Close the telemetry, write summary.json and the plots; return the summary."""
        path = self.telemetry.close()
        columns = load_telemetry(path)
        summary = summarize(columns, self.loop.scheduler.stats.deadline_misses,
                            {"policy": self.policy.name, "period_s": self.policy.period_s,
                             **(self.summary or {}), **(extra or {})})
        self.summary = summary
        write_json_atomic(self.out_dir / "summary.json", summary)
        if summary["cycles"]:
            plot_telemetry(columns, self.out_dir, self.calibration.plate.plate_half_size_m)
        return summary


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ballplate-deploy", description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="default",
                   help="'default' (the shipped policy), PATH.onnx, 'pid' or 'lqr'")
    p.add_argument("--port", required=True,
                   help="pyserial URL of the device: /dev/ttyUSB0, a pty path, socket://, spy://")
    p.add_argument("--baud", type=int, default=250000,
                   help="serial line speed (the reference firmware uses 250000)")
    p.add_argument("--camera", default="0",
                   help="camera device index, a URL/path for OpenCV, or 'sim' (synthetic)")
    p.add_argument("--world-state", help="world-state file of the simulated device (--camera sim)")
    p.add_argument("--calibration",
                   help="calibration JSON (ballplate-calibrate); default: the simulated rig's")
    p.add_argument("--period-ms", type=float,
                   help="control period for pid/lqr (a trained policy uses its own)")
    p.add_argument("--tilt-limit-deg", type=float,
                   help="tighter tilt limit than the policy's (degrees)")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds to run (default: until Ctrl-C)")
    p.add_argument("--out", default="runs/deploy", help="folder for telemetry, summary, plots")
    p.add_argument("--excite", action="store_true",
                   help="run the identification excitation (LQR with tilt steps and chirps, "
                        "ball on the plate) instead of a policy; then ballplate-identify --out")
    p.add_argument("-v", "--verbose", action="store_true", help="log link events")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ballplate-deploy``."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.excite:
        from ballplate.deploy.excite import deploy_excitation

        return deploy_excitation(args)
    try:
        calibration = (load_calibration(args.calibration) if args.calibration
                       else default_calibration())
        policy = load_policy(args.policy, None if args.period_ms is None
                             else args.period_ms / 1000.0)
        camera = make_camera(args.camera, calibration, args.world_state)
        link = SupervisedLink(args.port, args.baud)
        tilt = None if args.tilt_limit_deg is None else math.radians(args.tilt_limit_deg)
        session = DeploySession(policy, calibration, camera, link, args.out,
                                tilt_limit_rad=tilt)
    except (CalibrationError, PolicyError, CameraError, ValueError) as exc:
        print(f"ballplate-deploy: {exc}", file=sys.stderr)
        return 2
    try:
        with session:
            print(f"ballplate-deploy: {policy.name} at {1 / policy.period_s:.0f} Hz on "
                  f"{args.port}; Ctrl-C to stop", file=sys.stderr)
            try:
                session.run(args.duration)
            except KeyboardInterrupt:
                print("ballplate-deploy: stopping: levelling and disarming", file=sys.stderr)
    except (ProtocolError, CameraError) as exc:
        print(f"ballplate-deploy: {exc}", file=sys.stderr)
        return 1
    s = session.summary or {}
    print(f"cycles {s.get('cycles')}, deadline misses {s.get('deadline_misses')}, latency p50 "
          f"{s.get('latency_ms_p50')} ms p99 {s.get('latency_ms_p99')} ms, link errors "
          f"{s.get('link_errors')}; outputs in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
