"""``ballplate-calibrate touch``: the touch panel's raw-to-metres map from touches at known
points, read from the device or from a file of readings.

    ballplate-calibrate touch --port /dev/ttyUSB0 --grid 5 --half-size-m 0.13 -c rig.json
    ballplate-calibrate touch --readings touches.csv -c rig.json

With ``--port`` the device (firmware with a panel, or ``ballplate-device-sim --touch-panel``)
sends its readings while the command asks for the ball at each grid point in turn (Enter when
it rests there); ``--readings`` takes a CSV of ``x_m,y_m,raw_x,raw_y,touched`` rows, many per
point. Either way each point is the mean of its touched readings, :func:`fit_touch` fits the
map and the residual report is printed before the ``touch`` section is written.
"""

from __future__ import annotations

import argparse
import csv
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import update_calibration_file
from ballplate.calibration.touch import (
    TouchPoint,
    average_touches,
    fit_touch,
    grid_points,
)

__all__ = ["add_touch_command", "collect_over_link", "read_touch_csv"]

READ_S = 0.5
"""How long the readings at one point are collected (100 readings at 200/s)."""


def read_touch_csv(path: Path, full_scale: int) -> list[TouchPoint]:
    """Known points and their mean touched readings from a CSV of readings.

    Raises:
        CalibrationError: the file is missing, lacks a column, holds a non-number, or a point
            has too few touches or a value outside the ADC's range.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationError(f"{path}: no such readings file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read it ({exc})") from None
    rows = list(csv.DictReader(text.splitlines()))
    need = ("x_m", "y_m", "raw_x", "raw_y")
    if not rows or any(k not in rows[0] for k in need):
        raise CalibrationError(f"{path}: expected a CSV with the columns "
                               f"{','.join(need)},touched (one row per reading)")
    groups: dict[tuple[float, float], list[tuple[int, int, bool]]] = defaultdict(list)
    for i, row in enumerate(rows, start=2):
        try:
            key = (float(row["x_m"]), float(row["y_m"]))
            touched = str(row.get("touched", "1")).strip().lower() not in ("0", "false", "")
            groups[key].append((int(float(row["raw_x"])), int(float(row["raw_y"])), touched))
        except (TypeError, ValueError):
            raise CalibrationError(f"{path}:{i}: not a number in {dict(row)}") from None
    return [average_touches(x, y, rs, full_scale) for (x, y), rs in groups.items()]


def collect_over_link(port: str, points: list[tuple[float, float]], ask: Callable[[str], str],
                      baudrate: int | None = None, rate_hz: int = 200,
                      read_s: float = READ_S, full_scale: int = 1023) -> list[TouchPoint]:
    """Ask for the ball at each point, then average the panel's readings there.

    Raises:
        CalibrationError: no touch at a point (a panel that never reports one), values out of
            the ADC's range.
        ProtocolError: the device cannot be reached or has no touch panel.
    """
    from ballplate.firmware_protocol.client import LinkConfig, ServoLink

    out = []
    with ServoLink(port, baudrate, LinkConfig(touch_rate_hz=rate_hz)) as link:
        for i, (x, y) in enumerate(points, start=1):
            ask(f"[{i}/{len(points)}] put the ball at x = {x * 1e3:+.1f} mm, y = "
                f"{y * 1e3:+.1f} mm and let it rest; Enter to read ")
            link.read()
            link.touch_readings()  # what came while the ball was being placed
            end = time.monotonic() + read_s
            rows: list[tuple[int, int, bool]] = []
            while time.monotonic() < end:
                time.sleep(0.01)
                link.read()
                rows += [(r.sample.raw_x, r.sample.raw_y, r.touched)
                         for r in link.touch_readings()]
            out.append(average_touches(x, y, rows, full_scale))
    return out


def _cmd_touch(args: argparse.Namespace) -> int:
    full = (1 << args.adc_bits) - 1
    if args.readings is not None:
        points = read_touch_csv(args.readings, full)
    elif args.port is not None:
        if args.half_size_m is None:
            raise CalibrationError("--port needs --half-size-m: how far from the centre the "
                                   "outer grid points lie (metres)")
        points = collect_over_link(args.port, grid_points(args.half_size_m, args.half_size_m,
                                                           args.grid),
                                   input, args.baud, full_scale=full)
    else:
        raise CalibrationError("give --readings FILE (a CSV of readings at known points) or "
                               "--port PORT (read the device while you place the ball)")
    fit = fit_touch(points, full, args.degree)
    print(fit.report(points))
    update_calibration_file(args.calibration, touch=fit.calibration)
    print(f"touch section written to {args.calibration}")
    return 0


def add_touch_command(sub: argparse._SubParsersAction[argparse.ArgumentParser],
                      calib_arg: Callable[[argparse.ArgumentParser], None]) -> None:
    """The ``touch`` subcommand."""
    q = sub.add_parser("touch", help="touch panel: raw values -> plate metres from touches at "
                                     "known points")
    q.add_argument("--readings", type=Path, default=None,
                   help="CSV of readings at known points: x_m,y_m,raw_x,raw_y,touched")
    q.add_argument("--port", default=None,
                   help="read the panel over this pyserial URL (the device, or "
                        "ballplate-device-sim --touch-panel's pty) while you place the ball")
    q.add_argument("--baud", type=int, default=None,
                   help="with --port: serial line speed (default: the firmware's, 250000)")
    q.add_argument("--grid", type=int, default=5,
                   help="with --port: points a side of the square grid of known points "
                        "(5: 25 points, enough for the cubic map)")
    q.add_argument("--half-size-m", type=float, default=None,
                   help="with --port: distance of the outer grid points from the centre (m; "
                        "the plate's half size less the ball's radius)")
    q.add_argument("--degree", type=int, choices=(1, 2, 3), default=None,
                   help="polynomial degree of the map (default: the highest the points "
                        "allow: 3 from 15 points, 2 from 9, else affine)")
    q.add_argument("--adc-bits", type=int, default=10,
                   help="the ADC's resolution (10 on the ATmega328P)")
    calib_arg(q)
    q.set_defaults(func=_cmd_touch)
