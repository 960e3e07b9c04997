"""``ballplate-calibrate``: the calibration steps of a rig, each writing its section of one file.

    ballplate-calibrate camera --images DIR --pattern 9x6 --square-mm 25 -c rig.json
    ballplate-calibrate plate  --image level.png --aruco -c rig.json        (or --corners / --click)
    ballplate-calibrate color  --image frame.png --point 320,240 -c rig.json (or --region x,y,w,h;
                               --image/--point again for more frames, --check DIR to test)
    ballplate-calibrate servo  --mechanism direct --guided --port /dev/ttyUSB0 -c rig.json
    ballplate-calibrate touch  --port /dev/ttyUSB0 --grid 5 --half-size-m 0.13 -c rig.json
                               (or --readings touches.csv: a touch panel instead of the camera)
    ballplate-calibrate show rig.json
    ballplate-calibrate import-camera camera_info.yaml -c rig.json  (ROS or OpenCV FileStorage)
    ballplate-calibrate export-camera -c rig.json -o camera.yaml --format ros|opencv
    ballplate-calibrate markers -o plate.png           (printable ArUco plate template)
    ballplate-calibrate default -o sim.json            (the simulated rig)
    ballplate-calibrate synthetic-frame ...            (deprecated: ballplate-render ...)

Every step validates its inputs and refuses with a message saying what to do; the file is
replaced atomically after each step.
"""

from __future__ import annotations

import argparse
import inspect
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import (
    SIM_BALL_RADIUS_M,
    SIM_PLATE_HALF_SIZE_M,
    update_calibration_file,
    write_image_atomic,
)
from ballplate.calibration.guided_servo import guided_servo_over_link, guided_servo_procedure
from ballplate.calibration.plate import ArucoLayout, ArucoMarker, PlateCalibration
from ballplate.calibration.servo import MECHANISMS, LinkageGeometry, ServoCalibration
from ballplate.command import run_command
from ballplate.fielddoc import field_help

if TYPE_CHECKING:
    from ballplate.calibration.camera import CameraCalibration

__all__ = ["guided_servo_over_link", "guided_servo_procedure", "main"]

SYNTHETIC_FRAME_COMMAND = "ballplate.simulated.frames"
"""What ``synthetic-frame`` hands over to (``ballplate-render``), named and never imported."""


def _floats(text: str, n: int | None = None) -> list[float]:
    try:
        values = [float(v) for v in text.replace(";", " ").replace(",", " ").split()]
    except ValueError as exc:
        raise CalibrationError(f"expected numbers separated by commas, got {text!r}") from exc
    if n is not None and len(values) != n:
        raise CalibrationError(f"expected {n} numbers, got {len(values)} in {text!r}")
    return values


def _read_image(path: str) -> np.ndarray:
    import cv2

    image = cv2.imread(path, cv2.IMREAD_COLOR)
    if image is None:
        raise CalibrationError(f"cannot read image {path}: missing file or not an image")
    return image


def _camera_section(path: Path) -> CameraCalibration:
    from ballplate.calibration.file import read_sections

    sections = read_sections(path)
    if "camera" not in sections:
        raise CalibrationError(f"{path} has no camera section yet: run `ballplate-calibrate "
                               f"camera --images DIR -c {path}` first (or start from "
                               f"`ballplate-calibrate default -o {path}` for the simulated rig)")
    return sections["camera"]


def _write_section(path: str, name: str, value: Any) -> str:
    """Put one section into the calibration file at ``path`` (the others kept); the line that
    says so."""
    update_calibration_file(path, **{name: value})
    return f"{name} section written to {path}"


def _cmd_camera(args: argparse.Namespace) -> int:
    from ballplate.calibration.camera import calibrate_camera, parse_pattern

    report = calibrate_camera(Path(args.images), parse_pattern(args.pattern),
                              args.square_mm / 1000.0, args.min_images, args.max_rms_px)
    print(report.summary())
    if not args.square_mm_given:
        print("note: --square-mm not given; 1 mm assumed (intrinsics do not depend on it)")
    print(_write_section(args.calibration, "camera", report.calibration))
    return 0


def _cmd_import_camera(args: argparse.Namespace) -> int:
    from ballplate.calibration.camera_formats import import_camera

    camera, fmt = import_camera(args.file)
    K = camera.camera_matrix
    print(f"{args.file}: {'ROS camera_info' if fmt == 'ros' else 'OpenCV FileStorage'}, "
          f"{camera.image_size[0]}x{camera.image_size[1]}, fx={K[0, 0]:.1f} fy={K[1, 1]:.1f} "
          f"cx={K[0, 2]:.1f} cy={K[1, 2]:.1f} px, {camera.dist_coeffs.size} distortion "
          f"coefficients")
    print(_write_section(args.calibration, "camera", camera))
    return 0


def _cmd_export_camera(args: argparse.Namespace) -> int:
    from ballplate.calibration.camera_formats import export_camera

    options = {"camera_name": args.camera_name} if args.format == "ros" else {}
    path = export_camera(_camera_section(args.calibration), args.output, args.format, **options)
    print(f"camera calibration written to {path} ({args.format})")
    return 0


def _cmd_plate(args: argparse.Namespace) -> int:
    from ballplate.calibration.plate import calibrate_plate_aruco, calibrate_plate_corners

    camera = _camera_section(args.calibration)
    image = _read_image(args.image)
    if (image.shape[1], image.shape[0]) != camera.image_size:
        raise CalibrationError(f"{args.image} is {image.shape[1]}x{image.shape[0]} but the "
                               f"camera was calibrated at {camera.image_size[0]}x"
                               f"{camera.image_size[1]}")
    half = args.plate_size_m / 2
    if args.aruco:
        layout = ArucoLayout.corners_of_plate(half, args.marker_size_m, args.marker_inset_m,
                                              args.dictionary)
        plate = calibrate_plate_aruco(image, camera, layout, half, args.ball_radius_m,
                                      args.pivot_height_m, args.per_frame)
    else:
        if args.per_frame:
            raise CalibrationError("--per-frame needs --aruco (markers to measure the pose)")
        if args.corners:
            values = _floats(args.corners, 8)
            corners = [values[i:i + 2] for i in range(0, 8, 2)]
        elif args.click:
            from ballplate.calibration.markers import click_corners

            corners = click_corners(image)
        else:
            raise CalibrationError("give the plate corners (--corners), click them (--click) or "
                                   "use markers (--aruco)")
        plate = calibrate_plate_corners(corners, camera, half, args.ball_radius_m,
                                        args.pivot_height_m)
    print(f"plate pose found ({plate.method}), reprojection error {plate.reprojection_px:.2f} px;"
          f" camera {np.linalg.norm(plate.tvec_m):.3f} m from the plate centre")
    print(_write_section(args.calibration, "plate", plate))
    return 0


def _check_frames(patterns: Sequence[str]) -> list[str]:
    """Image paths from files, folders and glob patterns (sorted, each once)."""
    import glob

    paths: list[str] = []
    for pattern in patterns:
        p = Path(pattern)
        if p.is_dir():
            found = sorted(str(f) for f in p.iterdir()
                           if f.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp"))
        else:
            found = sorted(glob.glob(pattern))
        if not found:
            raise CalibrationError(f"--check {pattern}: no such image, folder or pattern")
        paths.extend(f for f in found if f not in paths)
    return paths


def _cmd_color(args: argparse.Namespace) -> int:
    from ballplate.calibration.color import color_range, sample_ball_pixels
    from ballplate.calibration.file import read_sections

    images = args.image or []
    where = args.point if args.point else args.region
    if not images and not args.check:
        raise CalibrationError("give the sample frames (--image, with --point or --region "
                               "on the ball) or frames to check (--check)")
    if images and not where:
        raise CalibrationError("give a point on the ball (--point x,y) or a box around it "
                               "(--region x,y,w,h) for the sample frames")
    if images and len(where) not in (1, len(images)):
        raise CalibrationError(f"{len(images)} frames but {len(where)} "
                               f"{'points' if args.point else 'regions'}: give one for all "
                               f"frames or one per frame, in the same order")
    check = _check_frames(args.check) if args.check else []
    color = None
    if images:
        samples = []
        for k, path in enumerate(images):
            spot = where[0] if len(where) == 1 else where[k]
            point = _floats(spot, 2) if args.point else None
            region = None if args.point else [int(v) for v in _floats(spot, 4)]
            try:
                samples.append(sample_ball_pixels(_read_image(path), point, args.radius_px,
                                                  region))
            except CalibrationError as exc:
                raise CalibrationError(f"{path}: {exc}") from exc
        color = color_range(np.concatenate(samples))
        print(f"ball colour HSV {color.hsv_lower} .. {color.hsv_upper}"
              + (" (hue wraps through 0)" if color.wraps else "")
              + f", from {sum(len(s) for s in samples)} pixels of {len(images)} frame(s)")
    sections = read_sections(args.calibration)
    if color is None:
        if "color" not in sections:
            raise CalibrationError(f"{args.calibration} has no color section to check: give "
                                   f"sample frames with --image")
        color = sections["color"]
    if check:
        found, paths, misses = _detect_in(check, color, sections)
        print(f"the tracker with this colour finds the ball in {found} of {len(paths)} "
              f"check frames ({found / len(paths):.0%})")
        for path in misses[:10]:
            print(f"  not found: {path}")
        if len(misses) > 10:
            print(f"  ... and {len(misses) - 10} more")
    if images:
        print(_write_section(args.calibration, "color", color))
    return 0


def _detect_in(paths: list[str], color: Any, sections: dict[str, Any]
               ) -> tuple[int, list[str], list[str]]:
    """How many frames the tracker finds the ball in with this colour; and the misses.

    With the file's camera and plate sections the tracker knows the ball's apparent size (as it
    does when deploying); without them it gates on size only."""
    from dataclasses import replace

    from ballplate.calibration.file import default_calibration
    from ballplate.calibration.tracker import BallLocator, TrackerConfig, detect_ball

    if "camera" in sections and "plate" in sections:
        cal = replace(default_calibration(), camera=sections["camera"], plate=sections["plate"],
                      color=color)
        config = BallLocator.default_config(cal)
    else:
        config = TrackerConfig(color)
    misses = []
    for path in paths:
        if not detect_ball(_read_image(path), config).found:
            misses.append(path)
    return len(paths) - len(misses), paths, misses


def _cmd_servo(args: argparse.Namespace) -> int:
    from ballplate.calibration.servo import ServoMap

    common: dict[str, object] = {}
    if args.zero_deg:
        common["zero_offset_deg"] = tuple(_floats(args.zero_deg, 2))
    if args.sign:
        common["sign"] = tuple(int(v) for v in _floats(args.sign, 2))
    if args.gain:
        common["gain"] = tuple(_floats(args.gain, 2))
    if args.limit_deg is not None:
        common["limit_deg"] = args.limit_deg
    if args.max_tilt_rad is not None:
        common["max_tilt_rad"] = args.max_tilt_rad
    if args.mechanism == "direct":
        cal = ServoCalibration(mechanism="direct", **common)  # type: ignore[arg-type]
    else:
        cal = ServoCalibration.linkage_preset(
            args.plate_size_m / 2, args.layout, args.horn_length_m, args.rod_length_m,
            args.attachment_fraction, **common)
    if args.guided and args.port:
        cal = guided_servo_over_link(cal, args.port, input, baudrate=args.baud)
    elif args.guided:
        def send(s1: float, s2: float) -> None:
            print(f"  -> set servo 1 to {s1:+.2f}°, servo 2 to {s2:+.2f}° "
                  f"(from the servo centre)")

        cal = guided_servo_procedure(cal, send, input)
    smap = ServoMap(cal)
    t = cal.max_tilt_rad
    print(f"servo map ({cal.mechanism}): ±{t:.2f} rad tilt -> servo 1 "
          f"{smap.tilt_to_servo(t, 0)[0]:+.1f}°/{smap.tilt_to_servo(-t, 0)[0]:+.1f}°, servo 2 "
          f"{smap.tilt_to_servo(0, t)[1]:+.1f}°/{smap.tilt_to_servo(0, -t)[1]:+.1f}°")
    print(_write_section(args.calibration, "servo", cal))
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from ballplate.calibration.file import SECTIONS, read_sections

    sections = read_sections(args.file)
    if not Path(args.file).exists():
        raise CalibrationError(f"{args.file} does not exist")
    for name in SECTIONS:
        if name not in sections:
            print(f"{name}: MISSING (run `ballplate-calibrate {name} ...`)")
            continue
        s = sections[name]
        if name == "camera":
            K = s.camera_matrix
            print(f"camera: {s.image_size[0]}x{s.image_size[1]}, fx={K[0, 0]:.1f} "
                  f"fy={K[1, 1]:.1f} cx={K[0, 2]:.1f} cy={K[1, 2]:.1f}, rms {s.rms_px:.3f} px")
        elif name == "plate":
            print(f"plate: {2 * s.plate_half_size_m:.3f} m, ball radius {s.ball_radius_m:.4f} m, "
                  f"{s.method}{', pose per frame' if s.per_frame else ''}, camera "
                  f"{np.linalg.norm(s.tvec_m):.3f} m away")
        elif name == "color":
            print(f"color: HSV {s.hsv_lower} .. {s.hsv_upper}")
        else:
            print(f"servo: {s.mechanism}, zero {s.zero_offset_deg}, sign {s.sign}, gain "
                  f"{s.gain}, max tilt {s.max_tilt_rad} rad")
    if "touch" in sections:
        t = sections["touch"]
        print(f"touch: degree {t.degree} map from {t.points} points, residual RMS "
              f"{t.residual_rms_m * 1e3:.2f} mm, max {t.residual_max_m * 1e3:.2f} mm "
              f"(ADC full scale {t.full_scale})")
    missing = [n for n in SECTIONS if n not in sections]
    return 1 if missing else 0


def _cmd_default(args: argparse.Namespace) -> int:
    from ballplate.calibration.file import default_calibration, save_calibration

    save_calibration(default_calibration(args.plate_size_m / 2, args.ball_radius_m), args.output)
    print(f"calibration of the simulated rig written to {args.output}")
    return 0


def _cmd_markers(args: argparse.Namespace) -> int:
    from ballplate.calibration.markers import aruco_sheet

    half = args.plate_size_m / 2
    layout = ArucoLayout.corners_of_plate(half, args.marker_size_m, args.marker_inset_m,
                                          args.dictionary)
    sheet = aruco_sheet(layout, half, args.dpi)
    side = sheet.shape[0]
    write_image_atomic(args.output, sheet)
    print(f"plate template {args.plate_size_m * 1000:.0f} mm square at {args.dpi} dpi "
          f"({side}x{side} px) written to {args.output}: print at 100 % scale, check the marker "
          f"side measures {args.marker_size_m * 1000:.0f} mm, glue it with +x to the right")
    return 0


def _synthetic_frame_hand_over_main(argv: Sequence[str]) -> int:
    """The old spelling of ``ballplate-render``, kept for one release: warn in one line and run
    the simulated room's command with the same arguments (calibration never imports that
    room, not even lazily; docs/architecture.md)."""
    import subprocess

    print("ballplate-calibrate synthetic-frame is deprecated and will be removed in the next "
          "release: run ballplate-render (the same options)", file=sys.stderr, flush=True)
    sys.stdout.flush()
    return subprocess.run([sys.executable, "-m", SYNTHETIC_FRAME_COMMAND, *argv]).returncode


def _default(function: Callable[..., Any], name: str) -> Any:
    """The default of parameter ``name`` of ``function``: an option that feeds it shows and
    uses that default instead of declaring its own."""
    return inspect.signature(function).parameters[name].default


def _plate_size_arg(q: argparse.ArgumentParser) -> None:
    q.add_argument("--plate-size-m", type=float, default=2 * SIM_PLATE_HALF_SIZE_M,
                   help="side of the plate (m)")


def _ball_radius_arg(q: argparse.ArgumentParser) -> None:
    q.add_argument("--ball-radius-m", type=float, default=SIM_BALL_RADIUS_M,
                   help=field_help(PlateCalibration, "ball_radius_m", SIM_BALL_RADIUS_M))


def _aruco_args(q: argparse.ArgumentParser) -> None:
    """The options of :meth:`ArucoLayout.corners_of_plate` (its defaults, the fields' help)."""
    corners = ArucoLayout.corners_of_plate
    q.add_argument("--marker-size-m", type=float, default=_default(corners, "marker_size_m"),
                   help="ArUco markers. " + field_help(ArucoMarker, "size_m",
                                                       _default(corners, "marker_size_m")))
    q.add_argument("--marker-inset-m", type=float, default=_default(corners, "inset_m"),
                   help="gap between a marker and the plate edges (m)")
    q.add_argument("--dictionary", default=_default(corners, "dictionary"),
                   help=field_help(ArucoLayout, "dictionary", _default(corners, "dictionary")))


def _servo_args(q: argparse.ArgumentParser) -> None:
    """The options of a :class:`ServoCalibration` and of its
    :meth:`~ServoCalibration.linkage_preset` (their defaults, the fields' help)."""
    preset = ServoCalibration.linkage_preset
    q.add_argument("--mechanism", choices=MECHANISMS, default=ServoCalibration.mechanism,
                   help=field_help(ServoCalibration, "mechanism"))
    q.add_argument("--layout", choices=("edges", "corners"), default=_default(preset, "layout"),
                   help="linkage: rods to the edges or towards the corners")
    _plate_size_arg(q)
    for name, flag in (("horn_length_m", "--horn-length-m"), ("rod_length_m", "--rod-length-m")):
        q.add_argument(flag, type=float, default=_default(preset, name),
                       help="Linkage only. " + field_help(LinkageGeometry, name,
                                                          _default(preset, name)))
    q.add_argument("--attachment-fraction", type=float,
                   default=_default(preset, "attachment_fraction"),
                   help="linkage: rod attachment distance as a fraction of the half size")
    for name, flag, metavar in (("zero_offset_deg", "--zero-deg", "S1,S2"),
                                ("sign", "--sign", "±1,±1"), ("gain", "--gain", "G1,G2")):
        q.add_argument(flag, metavar=metavar, help=field_help(ServoCalibration, name))
    q.add_argument("--limit-deg", type=float, default=None,
                   help=field_help(ServoCalibration, "limit_deg"))
    max_tilt = field_help(ServoCalibration, "max_tilt_rad", None)
    q.add_argument("--max-tilt-rad", type=float, default=None,
                   help=f"{max_tilt} (default: {ServoCalibration.max_tilt_rad} direct, "
                        f"{_default(preset, 'max_tilt_rad')} linkage)")


def _calib_arg(q: argparse.ArgumentParser) -> None:
    q.add_argument("-c", "-o", "--calibration", type=Path, required=True,
                   help="calibration file to create or update (JSON)")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ballplate-calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    _camera_commands(sub)
    _plate_and_colour_commands(sub)
    _servo_and_file_commands(sub)
    from ballplate.calibration.touch_cli import add_touch_command

    add_touch_command(sub, _calib_arg)
    return p


def _camera_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``camera``, ``import-camera``, ``export-camera``: the intrinsics."""
    q = sub.add_parser("camera", help="intrinsics and distortion from chessboard photos")
    q.add_argument("--images", required=True, help="folder of chessboard photos")
    q.add_argument("--pattern", default="9x6", help="inner corners, columns x rows (9x6)")
    q.add_argument("--square-mm", type=float, default=None, help="side of one square (mm)")
    q.add_argument("--min-images", type=int, default=5, help="refuse with fewer usable images")
    q.add_argument("--max-rms-px", type=float, default=1.0, help="refuse above this RMS error")
    _calib_arg(q)
    q.set_defaults(func=_cmd_camera)

    q = sub.add_parser("import-camera",
                       help="camera section from a ROS camera_info YAML or an OpenCV "
                            "FileStorage file (YAML, XML, JSON)")
    q.add_argument("file", type=Path, help="the ROS or OpenCV calibration file to read")
    _calib_arg(q)
    q.set_defaults(func=_cmd_import_camera)

    q = sub.add_parser("export-camera",
                       help="camera section as ROS camera_info YAML or OpenCV FileStorage")
    q.add_argument("-c", "--calibration", type=Path, required=True,
                   help="calibration file (JSON) holding the camera section")
    q.add_argument("-o", "--output", type=Path, required=True,
                   help="file to write (.yaml for ROS; .yml, .xml or .json for OpenCV)")
    q.add_argument("--format", choices=("ros", "opencv"), default="ros",
                   help="'ros': camera_info YAML (camera_calibration, camera_info_manager); "
                        "'opencv': cv::FileStorage as OpenCV's calibration sample writes it")
    q.add_argument("--camera-name", default="ballplate_camera",
                   help="camera_name of the ROS file")
    q.set_defaults(func=_cmd_export_camera)


def _plate_and_colour_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``plate`` (the camera's pose over the level plate) and ``color`` (the ball's range)."""
    q = sub.add_parser("plate", help="camera pose relative to the level plate")
    q.add_argument("--image", required=True, help="photo of the level plate")
    how = q.add_mutually_exclusive_group()
    how.add_argument("--corners", help="pixels of corners +x+y, -x+y, -x-y, +x-y: 'x,y x,y ...'")
    how.add_argument("--click", action="store_true", help="click the four corners")
    how.add_argument("--aruco", action="store_true", help="find the ArUco corner markers")
    q.add_argument("--per-frame", action="store_true",
                   help="measure the plate pose from the markers in every frame")
    _plate_size_arg(q)
    _ball_radius_arg(q)
    q.add_argument("--pivot-height-m", type=float, default=PlateCalibration.pivot_height_m,
                   help=field_help(PlateCalibration, "pivot_height_m"))
    _aruco_args(q)
    _calib_arg(q)
    q.set_defaults(func=_cmd_plate)

    q = sub.add_parser("color", help="the ball's HSV range from one or several sample frames, "
                                     "checked on other frames")
    q.add_argument("--image", action="append",
                   help="a frame with the ball in view; repeat for several (other lighting, "
                        "other places on the plate)")
    where = q.add_mutually_exclusive_group()
    where.add_argument("--point", action="append",
                       help="a pixel on the ball: x,y (one for all frames, or one per --image)")
    where.add_argument("--region", action="append",
                       help="a box on the ball: x,y,width,height (one for all, or one per "
                            "--image)")
    q.add_argument("--radius-px", type=float, default=6.0, help="sample radius around --point")
    q.add_argument("--check", nargs="+", metavar="FRAMES",
                   help="images, folders or glob patterns of frames (e.g. under other light) "
                        "to report how many the tracker finds the ball in; alone, checks the "
                        "file's colour")
    _calib_arg(q)
    q.set_defaults(func=_cmd_color)


def _servo_and_file_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``servo``, ``show``, ``default``, ``markers`` and the deprecated ``synthetic-frame``."""
    q = sub.add_parser("servo", help="tilt <-> servo angle mapping, guided levelling")
    _servo_args(q)
    q.add_argument("--guided", action="store_true",
                   help="interactive levelling, sign and gain procedure")
    q.add_argument("--port", default=None,
                   help="with --guided: drive the servos over this pyserial URL (the device, "
                        "'auto' for the one board plugged in, or ballplate-device-sim's pty); "
                        "without it the angles are printed")
    q.add_argument("--baud", type=int, default=None,
                   help="with --port: serial line speed (default: the firmware's, 250000)")
    _calib_arg(q)
    q.set_defaults(func=_cmd_servo)

    q = sub.add_parser("show", help="validate a calibration file and summarise it")
    q.add_argument("file", type=Path, help="calibration file (JSON) to check")
    q.set_defaults(func=_cmd_show)

    q = sub.add_parser("default", help="write the calibration of the simulated rig")
    q.add_argument("-o", "--output", type=Path, required=True,
                   help="calibration file (JSON) to write")
    _plate_size_arg(q)
    _ball_radius_arg(q)
    q.set_defaults(func=_cmd_default)

    q = sub.add_parser("markers", help="printable plate template with the ArUco corner markers")
    q.add_argument("-o", "--output", required=True, help="PNG to write")
    _plate_size_arg(q)
    _aruco_args(q)
    q.add_argument("--dpi", type=int, default=150,
                   help="print resolution: dots per inch of the PNG at true size")
    q.set_defaults(func=_cmd_markers)

    q = sub.add_parser("synthetic-frame", add_help=False,
                       help="deprecated: hands over to ballplate-render (a rendered frame of "
                            "the simulated rig), with the same options")
    q.add_argument("options", nargs=argparse.REMAINDER, help="ballplate-render's options")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ballplate-calibrate``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["synthetic-frame"]:
        return _synthetic_frame_hand_over_main(argv[1:])
    args = _parser().parse_args(argv)
    if getattr(args, "command", None) == "camera":
        args.square_mm_given = args.square_mm is not None
        args.square_mm = args.square_mm or 1.0
    try:
        return run_command(f"ballplate-calibrate {args.command}", lambda: int(args.func(args)),
                           usage_errors=(CalibrationError,))
    except EOFError:
        print(f"\nballplate-calibrate {args.command}: stopped; nothing written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
