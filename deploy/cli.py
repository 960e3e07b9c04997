"""``ballplate-deploy``: run a policy on a plate (real, or the simulated device).

Example on a rig::

    ballplate-deploy --policy default --port /dev/ttyUSB0 --camera 0 \\
        --calibration rig.json --duration 60 --out runs/deploy

With a 4-wire resistive touch panel instead of the camera (issue 25)::

    ballplate-deploy --sensor touch --port /dev/ttyUSB0 --calibration rig.json

Every cycle is logged to ``telemetry.csv`` in ``--out``; at the end come ``summary.json`` and the
PNG plots ``trajectory.png``, ``tilt.png`` and ``latency_hist.png``. Ctrl-C stops the loop, levels
the plate, disarms the device and still writes everything. The device is armed with the
calibration's level pose (its failsafe and disarm target) and the servo box of the tilt limit.

Exit codes: 0 done, 1 the device was lost and not recovered (or never answered), 2 bad input,
130 interrupted before the loop ran.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import subprocess
import sys
from dataclasses import dataclass, field

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import Calibration, default_calibration, load_calibration
from ballplate.command import EXIT_FAILURE, UsageError, run_command
from ballplate.deploy.camera import Camera, CameraError, open_camera
from ballplate.deploy.link import SupervisedLink
from ballplate.deploy.loop import Locator
from ballplate.deploy.policy import PolicyError
from ballplate.deploy.runtime import load_policy
from ballplate.deploy.session import DeploySession
from ballplate.deploy.telemetry import summary_table
from ballplate.deploy.touch import TouchLocator, TouchSource
from ballplate.deploy.view import LiveView, ViewError
from ballplate.firmware_protocol.client import LinkConfig
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.firmware_protocol.errors import (
    PortOpenError,
    ProtocolError,
    ServoCountMismatchError,
)
from ballplate.firmware_protocol.ports import PortNotFoundError, resolve_port
from ballplate.options import add_options, config_from_args, ms_to_s, option

__all__ = ["DeployConfig", "DeploySession", "RigConnectionConfig", "main"]  # session re-exported


@dataclass(frozen=True)
class RigConnectionConfig:
    """The options of every command that runs a loop on a rig: its device, calibration and
    camera (``ballplate-deploy``, ``ballplate-identify excite``)."""

    port: str = field(metadata=option("--port"))
    """pyserial URL of the device: /dev/ttyUSB0, a pty path, socket://, spy://, or 'auto' (the one
    Arduino/USB-serial board plugged in; see ballplate-ports)."""
    calibration: str = field(metadata=option("--calibration"))
    """Calibration JSON of this rig (ballplate-calibrate), or 'sim' for the simulated rig's (only
    right for the simulated device)."""
    baudrate: int = field(default=DEFAULT_BAUDRATE,
                          metadata=option("--baud", lo=50, hi=4_000_000))
    """Serial line speed (the firmware's default)."""
    camera: str = field(default="0", metadata=option("--camera"))
    """Camera device index, a URL/path for OpenCV, or a plugged-in source: 'sim' (synthetic frames
    of the simulated device's world state)."""
    world_state: str | None = field(default=None, metadata=option("--world-state"))
    """World-state file of the simulated device (--camera sim)."""


@dataclass(frozen=True)
class DeployConfig(RigConnectionConfig):
    """What ``ballplate-deploy`` runs: the one declaration of its options."""

    policy: str = field(default="default", metadata=option("--policy"))
    """'default' (the shipped policy), PATH.onnx, 'pid' or 'lqr'."""
    period_s: float | None = field(default=None, metadata=option(
        "--period-ms", lo=1.0, hi=1000.0, unit="ms", from_flag=ms_to_s))
    """Control period for pid/lqr (a trained policy uses its own)."""
    tilt_limit_rad: float | None = field(default=None, metadata=option(
        "--tilt-limit-deg", lo=0.0, hi=45.0, lo_open=True, unit="degrees",
        from_flag=math.radians))
    """A tilt limit tighter than the policy's (unset: the policy's)."""
    duration_s: float | None = field(default=None, metadata=option(
        "--duration", lo=0.0, lo_open=True, unit="s"))
    """Seconds to run (unset: until Ctrl-C)."""
    out_dir: str = field(default="runs/deploy", metadata=option("--out"))
    """Folder for telemetry, summary, plots."""
    view_port: int | None = field(default=None, metadata=option(
        "--view", const=8765, metavar="PORT"))
    """Serve a live view at http://127.0.0.1:PORT/ (unset: no view)."""
    rig: str = field(default="rig", metadata=option("--rig"))
    """The plate: a built-in rig's name (ballplate-rig list) or a rig file (docs/rigs.md). A
    policy made for another rig is refused; a three-servo rig maps tilts through its own
    mechanism and needs a device of three servos."""
    sensor: str = field(default="camera", metadata=option("--sensor",
                                                          choices=("camera", "touch")))
    """What measures the ball: 'camera' (--camera), or 'touch': the resistive panel read by the
    firmware, its readings over the servo link (needs the calibration's touch section)."""
    touch_rate_hz: int = field(default=200, metadata=option("--touch-rate", lo=1, hi=400,
                                                            unit="readings/s"))
    """With --sensor touch: panel readings per second asked of the device."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ballplate-deploy", description=__doc__.splitlines()[0])
    add_options(p, DeployConfig)
    p.add_argument("--excite", action="store_true",
                   help="deprecated: 'ballplate-identify excite' with the same options")
    p.add_argument("-v", "--verbose", action="store_true", help="log link events")
    return p


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    cfg = config_from_args(DeployConfig, args)
    if args.excite:
        return _excite_main(args)
    from ballplate.rigs import load_rig

    rig = load_rig(cfg.rig)
    calibration = (default_calibration(rig=rig) if cfg.calibration == "sim"
                   else load_calibration(cfg.calibration))
    policy = load_policy(cfg.policy, cfg.period_s, rig=rig)
    try:
        port = resolve_port(cfg.port)
    except PortNotFoundError as exc:  # a ProtocolError, but the user's to fix: exit 2
        raise UsageError(str(exc)) from exc
    camera, locator, link = _sensor(cfg, calibration, port)
    view = None
    try:
        if cfg.view_port is not None:
            view = LiveView(cfg.view_port, plate_half_size_m=calibration.plate.plate_half_size_m)
            print(f"ballplate-deploy: live view at {view.url}", file=sys.stderr)
        session = DeploySession(policy, calibration, camera, link, cfg.out_dir,
                                tilt_limit_rad=cfg.tilt_limit_rad, view=view, rig=rig,
                                locator=locator)
    except BaseException:
        if view is not None:
            view.close()
        raise
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(session)
        except (PortOpenError, ServoCountMismatchError) as exc:
            # ProtocolErrors, but a wrong --port, or a --rig of another servo count than the
            # device's, is the user's to fix: exit 2
            raise UsageError(str(exc)) from exc
        print(f"ballplate-deploy: {policy.name} at {1 / policy.period_s:.0f} Hz on "
              f"{cfg.port} (rig {rig.name}, {rig.servo_count} servos); Ctrl-C to stop",
              file=sys.stderr)
        try:
            session.run(cfg.duration_s)
        except KeyboardInterrupt:
            print("ballplate-deploy: stopping: levelling and disarming", file=sys.stderr)
    s = session.summary or {}
    print(f"ballplate-deploy: {policy.name} on {cfg.port}")
    print(summary_table(s))
    if cfg.sensor == "touch":
        print(f"touch panel: {s.get('touch_readings')} readings at {s.get('touch_rate_hz')}/s, "
              f"{s.get('touch_touched')} touched, {s.get('touch_lost_on_wire')} lost on the "
              f"wire, {s.get('touch_silences')} silences (longest "
              f"{s.get('touch_longest_silence_s')} s)")
    print(f"telemetry, summary.json and plots in {cfg.out_dir}")
    if s.get("device_lost_at_end"):
        print(f"ballplate-deploy: the device was lost ({s.get('final_device_state')}) and not "
              f"recovered by the end of the run", file=sys.stderr)
        return EXIT_FAILURE
    return 0


def _sensor(cfg: DeployConfig, calibration: Calibration, port: str
            ) -> tuple[Camera, Locator | None, SupervisedLink]:
    """The ball sensor's source and locator (None: the calibration's tracker) and the link."""
    if cfg.sensor == "camera":
        camera = open_camera(cfg.camera, calibration, {"world_state": cfg.world_state})
        return camera, None, SupervisedLink(port, cfg.baudrate)
    if cfg.view_port is not None:
        raise UsageError("--view shows camera frames; with --sensor touch leave it out (the "
                         "telemetry and its plots show the panel's path)")
    locator = TouchLocator.from_calibration(calibration)
    link = SupervisedLink(port, cfg.baudrate, LinkConfig(rearm_after_failsafe=True,
                                                         touch_rate_hz=cfg.touch_rate_hz))
    return TouchSource(link), locator, link  # type: ignore[return-value]


_EXCITE_FLAGS = ("port", "calibration", "baud", "camera", "world_state", "period_ms",
                 "tilt_limit_deg", "out")
"""The options ``ballplate-identify excite`` shares with this command, by ``dest``."""


def _excite_main(args: argparse.Namespace) -> int:
    """``--excite`` (deprecated): ``ballplate-identify excite`` with the options it shares, run
    as a process of its own: identification sits a floor above deploy, which never imports it.
    """
    print("ballplate-deploy: deprecated: --excite is now 'ballplate-identify excite' (the same "
          "options); --excite goes in the next release", file=sys.stderr, flush=True)
    forwarded = ["-v"] if args.verbose else []
    for dest in _EXCITE_FLAGS:
        if getattr(args, dest) is not None:
            forwarded += [f"--{dest.replace('_', '-')}", str(getattr(args, dest))]
    child = subprocess.Popen([sys.executable, "-m", "ballplate.identify.cli", "excite",
                              *forwarded])
    while True:
        try:
            return child.wait()
        except KeyboardInterrupt:  # the excitation got it too: it levels, disarms, then exits
            continue


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ballplate-deploy`` (exit codes: see the module docstring)."""
    return run_command("ballplate-deploy", lambda: _run(argv),
                       usage_errors=(CalibrationError, PolicyError, ViewError),
                       failures=(ProtocolError, CameraError))


if __name__ == "__main__":
    sys.exit(main())
