"""``ballplate-rig``: list the built-in rigs, check a rig file, and the servo angles of a tilt.

    ballplate-rig list
    ballplate-rig check NAME|FILE [--png OUT.png]
    ballplate-rig servos NAME|FILE --tilt-deg PITCH,ROLL [--json] [--exact]

``check`` prints the rig's summary (or one line saying what is wrong, exit 2) and draws the
plate and mechanism. ``servos`` prints the servo commands that tilt the plate by PITCH about the
first axis and ROLL about the second (the toolkit's θx, θy in degrees), or, for a rig whose
device has its own mapping (``moab``), the device's pitch and roll in its own conventions and
the angles that mapping returns; ``--exact`` adds the exact inverse kinematics.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

from ballplate.command import run_command
from ballplate.rigs import (
    BUILTIN_RIGS,
    OutOfReachError,
    RigError,
    ThreeServoMechanism,
    check_rig,
    device_servo_angles,
    load_rig,
    moabian_to_tilt,
    rig_kinematics,
)

PROG = "ballplate-rig"


def _pair(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not two numbers PITCH,ROLL") from None
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r} is not two finite numbers PITCH,ROLL "
                                         f"(degrees, e.g. 5,-3)")
    if any(abs(v) >= 90 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: each angle must be within ±90°")
    return values  # type: ignore[return-value]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Describe a plate once: list the built-in rigs, check a rig "
        "file (summary and a picture), print the servo angles of a tilt.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="the built-in rigs, one per line with a short description",
                   description="The built-in rigs.")
    check = sub.add_parser("check", help="validate a rig and print its summary",
                           description="Validate a rig (a built-in name or a TOML file) and "
                           "print its summary; bad rigs get one line and exit 2.")
    check.add_argument("rig", metavar="NAME|FILE", help="a built-in rig name or a rig file")
    check.add_argument("--png", metavar="OUT.png",
                       help="also draw the plate and mechanism (top and side view, arms at "
                       "level and at full tilt) into this PNG")
    servos = sub.add_parser("servos", help="the servo angles for a tilt",
                            description="The servo commands for a plate tilt, in the rig's "
                            "servo convention (for moab: the device's own).")
    servos.add_argument("rig", metavar="NAME|FILE", help="a built-in rig name or a rig file")
    servos.add_argument("--tilt-deg", metavar="PITCH,ROLL", type=_pair, required=True,
                        help="the tilt in degrees: the toolkit's (θx, θy), or for a rig with "
                        "its device's mapping (moab) that device's pitch and roll")
    servos.add_argument("--json", action="store_true", help="print one JSON object")
    servos.add_argument("--exact", action="store_true",
                        help="also print the exact inverse kinematics where the device uses an "
                        "approximate mapping")
    return parser


def _cmd_list() -> None:
    for name in BUILTIN_RIGS:
        rig = load_rig(name)
        print(f"{name:12s} {rig.description}")


def _cmd_check(args: argparse.Namespace) -> None:
    rig = load_rig(args.rig)
    try:
        report = check_rig(rig)
    except RigError as exc:
        raise RigError(f"{args.rig}: {exc}") from None
    if args.png:
        from ballplate.rigs.figure import save_rig_figure

        save_rig_figure(rig, report, args.png)
    print(report.summary(rig))
    if args.png:
        print(f"  figure    {args.png}")


def _cmd_servos(args: argparse.Namespace) -> None:
    rig = load_rig(args.rig)
    first, second = args.tilt_deg
    mech = rig.mechanism
    device = isinstance(mech, ThreeServoMechanism) and mech.device_mapping != "exact"
    if device:
        theta_x, theta_y = moabian_to_tilt(first, second)
        convention = f"{mech.device_mapping} (pitch, roll)"  # type: ignore[union-attr]
    else:
        theta_x, theta_y = math.radians(first), math.radians(second)
        convention = "toolkit (theta_x, theta_y)"
    servo = [float(v) for v in device_servo_angles(rig, theta_x, theta_y)]
    out: dict[str, object] = {
        "rig": rig.name, "rig_hash": rig.content_hash(), "convention": convention,
        "tilt_deg": [first, second],
        "theta_rad": [theta_x, theta_y], "servo_deg": servo}
    if device and args.exact:
        kin = rig_kinematics(rig)
        try:
            out["exact_servo_deg"] = [float(v) for v in kin.servo_angles(theta_x, theta_y)]
        except OutOfReachError as exc:
            out["exact_servo_deg"] = None
            out["exact_error"] = str(exc)
    if args.json:
        print(json.dumps(out))
        return
    print(f"{rig.name}: tilt {first:g}, {second:g} deg ({convention}) -> servos "
          + ", ".join(f"{v:.3f}" for v in servo) + " deg")
    if "exact_servo_deg" in out:
        exact = out["exact_servo_deg"]
        print("  exact inverse kinematics: " + (", ".join(f"{v:.3f}" for v in exact) + " deg"
                                                if exact else str(out["exact_error"])))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ballplate-rig``."""
    args = _parser().parse_args(argv)

    def body() -> None:
        if args.command == "list":
            _cmd_list()
        elif args.command == "check":
            _cmd_check(args)
        else:
            _cmd_servos(args)

    return run_command(PROG, body, usage_errors=(RigError, OutOfReachError))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
