"""``ballplate-identify``: make the simulator your plate, in two steps.

    ballplate-identify excite --port /dev/ttyUSB0 --camera 0 --calibration rig.json \\
        --out runs/excite
    ballplate-identify fit runs/excite -o fitted.json

``excite`` runs the excitation on a rig (about 70 s with the ball on the plate: the LQR with
tilt doublets and chirps, :mod:`ballplate.identify.excite`) and writes the run folder; ``fit``
fits the simulator's parameters to it (:mod:`ballplate.identify.fit`) and writes ``fitted.json``
and a figure of measured against simulated paths. On the simulated device the excitation is
``ballplate-demo --excite``. The spellings of the last release (``ballplate-identify RUN_DIR``,
``ballplate-deploy --excite``) still work, with a deprecation line.

Exit codes: 0 done, 1 the excitation was aborted (ball lost, plate off level, Ctrl-C) or the
device was lost, 2 bad input (an option, a file, a run that cannot be fitted), 130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ballplate.atomic import OutputPathError, prepare_output_dir, write_json_atomic
from ballplate.calibration.errors import CalibrationError
from ballplate.command import EXIT_FAILURE, UsageError, run_command
from ballplate.deploy.camera import CameraError
from ballplate.deploy.policy import PolicyError
from ballplate.fielddoc import field_help
from ballplate.firmware_protocol.errors import ProtocolError
from ballplate.firmware_protocol.ports import PortNotFoundError
from ballplate.identify.excite import (
    ExcitationConfig,
    ExcitationError,
    RigExcitationConfig,
    rig_session,
    run_excitation,
)
from ballplate.identify.fit import fit_run, fitted_document, load_run, plot_fit
from ballplate.options import add_options, config_from_args, option

__all__ = ["FitCommandConfig", "main"]

PROG = "ballplate-identify"
COMMANDS = ("excite", "fit")


@dataclass(frozen=True)
class FitCommandConfig:
    """What ``ballplate-identify fit`` does: the one declaration of its options."""

    run_dir: str
    """The --out folder of the excitation (ballplate-identify excite, ballplate-demo --excite)."""
    output: str = field(default="fitted.json", metadata=option(
        "-o", alias="--output", metavar="FITTED_JSON"))
    """Where to write the fit."""
    plot: str | None = field(default=None, metadata=option("--plot", metavar="PNG"))
    """Measured against simulated paths (unset: FITTED_paths.png next to the output)."""
    progress: bool = field(default=True, metadata=option("--no-progress", negate=True))
    """A progress bar."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.splitlines()[2:5]))
    commands = p.add_subparsers(dest="command", required=True, metavar="{excite,fit}")
    excite = commands.add_parser(
        "excite", help="the excitation on a rig, ball on the plate (about 70 s)",
        description="Run the identification excitation on a rig: the LQR with tilt doublets "
                    "and chirps while the ball rolls; then ballplate-identify fit OUT.")
    add_options(excite, RigExcitationConfig)
    excite.add_argument("-v", "--verbose", action="store_true", help="log link events")
    fit = commands.add_parser(
        "fit", help="fit the simulator's parameters to an excitation run",
        description="Fit the simulator's parameters of a plate to the telemetry of an "
                    "excitation run (ballplate-identify excite).")
    fit.add_argument("run_dir", metavar="RUN_DIR",
                     help=field_help(FitCommandConfig, "run_dir", None))
    add_options(fit, FitCommandConfig)
    return p


def _cmd_excite(cfg: RigExcitationConfig) -> int:
    config = ExcitationConfig()
    try:
        session, controller = rig_session(cfg, config)
    except (PortNotFoundError, CameraError) as exc:  # not yet a run that failed: the user's fix
        raise UsageError(str(exc)) from exc
    try:
        with session:
            print(f"{PROG}: excitation on {cfg.port}: put the ball near the centre of the "
                  f"plate; Ctrl-C to stop", file=sys.stderr)
            run_excitation(session, config, controller, extra={"device": cfg.port})
    except ExcitationError as exc:
        print(f"{PROG}: excitation aborted: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"{PROG}: excitation stopped: levelling and disarming", file=sys.stderr)
        return EXIT_FAILURE
    print(f"{PROG}: excitation done; identify with: {PROG} fit {cfg.out_dir} -o fitted.json")
    return 0


def _cmd_fit(cfg: FitCommandConfig) -> int:
    out = Path(cfg.output)
    plot = Path(cfg.plot) if cfg.plot else out.with_name(out.stem + "_paths.png")
    # The fit takes a while: a path that cannot be written is refused before it, not after.
    for path, what in ((out, "-o"), (plot, "--plot")):
        if path.is_symlink():
            raise OutputPathError(f"{what} {path} is a symbolic link; give a plain path")
        if path.is_dir():
            raise OutputPathError(f"{what} {path} is a folder; give a file name")
        prepare_output_dir(path.parent, f"{what}'s folder")
    data = load_run(cfg.run_dir)
    result = fit_run(data, progress=cfg.progress)
    doc = fitted_document(result, cfg.run_dir)
    try:
        write_json_atomic(out, doc)
        plot_fit(result, plot)
    except OSError as exc:  # the disk filled, or the folder changed during the fit
        raise OutputPathError(f"cannot write {exc.filename or out} "
                              f"({exc.strerror or exc})") from exc
    e = doc["estimates"]
    print(f"effective gain     {np.round(e['effective_gain']['value'], 4).tolist()} "
          f"± {np.round(e['effective_gain']['std'], 4).tolist()}")
    print(f"effective offset   {np.round(e['effective_offset_rad']['value'], 4).tolist()} rad "
          f"± {np.round(e['effective_offset_rad']['std'], 4).tolist()}")
    print(f"servo speed        {e['servo_speed_radps']['value']:.2f} ± "
          f"{e['servo_speed_radps']['std']:.2f} rad/s")
    print(f"command delay      {1000 * e['command_delay_s']['value']:.1f} ± "
          f"{1000 * e['command_delay_s']['std']:.1f} ms")
    print(f"camera             {e['camera_frame_rate_hz']['value']:.1f} frames/s, latency "
          f"{1000 * e['camera_latency_s']['value']:.1f} ms")
    print(f"rolling resistance {e['rolling_resistance']['value']:.4f} ± "
          f"{e['rolling_resistance']['std']:.4f}")
    f = doc["fit"]
    if f.get("score") is not None:
        print(f"held-out fit       score {f['score']:.3f}, RMS {f['heldout_rms_mm']:.2f} mm "
              f"(rig preset {f['preset_rms_mm']:.2f} mm)")
    for w in doc["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    print(f"written {out} and {plot}")
    return 0


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.command == "excite":
        logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                            format="%(levelname)s %(name)s: %(message)s")
        return _cmd_excite(config_from_args(RigExcitationConfig, args))
    return _cmd_fit(config_from_args(FitCommandConfig, args, run_dir=args.run_dir))


def _upgrade_main(argv: list[str]) -> list[str]:
    """The last release's ``ballplate-identify RUN_DIR [-o ...]`` as ``fit RUN_DIR [-o ...]``,
    with a deprecation line; any other argument list as it is."""
    if not argv or argv[0] in (*COMMANDS, "-h", "--help"):
        return argv
    print(f"{PROG}: deprecated: '{PROG} RUN_DIR' is now '{PROG} fit RUN_DIR'; the old spelling "
          f"goes in the next release", file=sys.stderr)
    return ["fit", *argv]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ballplate-identify`` (exit codes: see the module docstring)."""
    given = _upgrade_main(list(sys.argv[1:] if argv is None else argv))
    return run_command(PROG, lambda: _run(given),
                       usage_errors=(CalibrationError, PolicyError),
                       failures=(ProtocolError, CameraError))


if __name__ == "__main__":
    sys.exit(main())
