"""``ballplate-demo``: the whole toolkit in the loop, without hardware.

It starts the simulated device as a separate process on a pseudo-terminal, points the synthetic
camera at the world state it publishes and runs the real deploy loop with the shipped default
policy; each ball is scored from the simulator's ground truth with the definitions of
``ballplate-eval``, and the same starts are also run in pure simulation
(:func:`ballplate.simulated.demo.run.run_demo`). With ``--excite`` it runs the identification
excitation on the simulated device instead (:mod:`ballplate.simulated.excite`).

This module only parses the command line (the options of :class:`DemoConfig`'s fields and the
command's own) and prints; exit codes 0 ok, 1 the device was lost or never answered, 2 bad
input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import sys

from ballplate.atomic import write_json_atomic
from ballplate.command import EXIT_FAILURE, UsageError, run_command
from ballplate.options import add_options, config_from_args
from ballplate.simulated.demo.config import DemoConfig
from ballplate.simulated.demo.run import check_json_path, run_demo

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ballplate-demo", description=__doc__.splitlines()[0])
    add_options(p, DemoConfig)
    p.add_argument("--json", help="also write the summary JSON here")
    x = p.add_argument_group("identification (docs/identify.md)")
    x.add_argument("--excite", action="store_true",
                   help="run the identification excitation on the simulated device instead of "
                        "dropping balls; then ballplate-identify fit OUT -o fitted.json")
    x.add_argument("--device-physics", metavar="JSON",
                   help="with --excite: the device's physics (any keys of an episode's "
                        "info['params']; the rest from the rig preset's centre)")
    x.add_argument("--excite-quick", action="store_true",
                   help="with --excite: the short schedule (about 35 s instead of 70 s)")
    return p


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:  # the simulated device's plate is the simulator's: a deploy-only install lacks it
        import gymnasium  # noqa: F401
        import pybullet  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"ballplate-demo simulates the plate, which needs the 'train' extra "
                         f"({exc.name} is not installed): pip install 'ballplate[train]'") from exc
    cfg = config_from_args(DemoConfig, args)
    if args.excite or args.device_physics:
        from ballplate.simulated.excite import demo_main

        return demo_main(cfg, excite=args.excite, device_physics=args.device_physics,
                         quick=args.excite_quick)
    if args.json:
        check_json_path(args.json)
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
    from ballplate.deploy.view import ViewError
    from ballplate.firmware_protocol.errors import ProtocolError
    from ballplate.simulated.device_sim import DeviceSimError

    return run_command("ballplate-demo", lambda: _run(argv),
                       usage_errors=(PolicyError, CalibrationError, ViewError),
                       failures=(ProtocolError, DeviceSimError, CameraError))
