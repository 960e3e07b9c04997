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
import sys
from typing import Any

from ballplate.atomic import write_json_atomic
from ballplate.command import EXIT_FAILURE, UsageError, run_command
from ballplate.deploy.telemetry import summary_table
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
    print(f"ballplate-demo: {summary.get('controller')} on the simulated device")
    print(summary_table(summary, _ball_rows(summary)))
    print(f"telemetry, summary.json and plots in {cfg.out_dir}"
          + (f"; the summary also in {args.json}" if args.json else ""))
    if summary.get("device_error") or summary.get("device_lost_at_end"):
        print(f"ballplate-demo: the simulated device was lost and not recovered "
              f"({summary.get('device_error') or summary.get('final_device_state')}); "
              f"{summary['episodes']} of {cfg.episodes} balls ran", file=sys.stderr)
        return EXIT_FAILURE
    return 0


def _ball_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """The demo's own rows of the closing table: balls kept and centred, beside the simulator."""
    def counts(results: list[dict[str, Any]]) -> tuple[int, int, int]:
        return (sum(not r["dropped"] for r in results), sum(bool(r["success"]) for r in results),
                len(results))

    kept, centred, n = counts(summary.get("episode_results") or [])
    rows = [("balls kept", f"{kept} of {n}"), ("balls centred", f"{centred} of {n}")]
    sim = summary.get("sim_episode_results")
    if sim:
        sim_kept, sim_centred, sim_n = counts(sim)
        rows = [("balls kept", f"{kept} of {n} (simulation: {sim_kept} of {sim_n})"),
                ("balls centred", f"{centred} of {n} (simulation: {sim_centred} of {sim_n})")]
    settle = summary.get("settle_time_s_median")
    rows.append(("settle time, median", "-" if settle is None else f"{settle:.2f} s"))
    return rows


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
