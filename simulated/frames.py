"""A rendered camera frame of a rig, to run the plate and colour steps without one.

    ballplate-render -o frame.png [--ball-x-m 0.05] [--tilt-rad 0,0] [--realistic --gain 0.6]
    python -m ballplate.simulated.frames -o frame.png ...      (the same)

:func:`synthetic_frame` draws the frame (``ballplate.simulated.render``); the command writes it
atomically and prints where the ball's centre is in the image. ``ballplate-calibrate
synthetic-frame`` (its old spelling) hands over to this command for one release.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import (
    Calibration,
    default_calibration,
    load_calibration,
    write_image_atomic,
)
from ballplate.command import run_command
from ballplate.observation import plate_rotation
from ballplate.simulated.render import FrameRenderer, GroundTruth, RenderConfig, Scene

__all__ = ["main", "synthetic_frame"]

PROG = "ballplate-render"


def synthetic_frame(calibration: Calibration, tilt_rad: tuple[float, float],
                    ball_xy_m: tuple[float, float], ball: bool = True, seed: int = 0,
                    realistic: bool = False, gain: float | None = None
                    ) -> tuple[np.ndarray, GroundTruth]:
    """A rendered BGR frame of the rig of ``calibration`` and its ground truth.

    The plate tilted by ``tilt_rad`` (θx, θy), the ball (unless ``ball`` is false) resting at
    ``ball_xy_m`` on it (plate frame); ``realistic`` adds shading, highlight, shadow, noise,
    uneven light and JPEG (``RenderConfig.realistic``), ``gain`` fixes the lighting gain. The
    truth says where the ball's centre is in the image.

    Raises:
        CalibrationError: a ``gain`` the renderer refuses (named as the command's ``--gain``).
    """
    r = calibration.plate.ball_radius_m
    position = plate_rotation(*tilt_rad) @ np.array([ball_xy_m[0], ball_xy_m[1], r])
    scene = Scene(position, r, (tilt_rad[0], tilt_rad[1]), calibration.plate.plate_half_size_m,
                  ball)
    config = (RenderConfig.realistic(seed=seed, hand_probability=0.0)
              if realistic else RenderConfig(seed=seed))
    if gain is not None:
        try:
            config = replace(config, gain_range=(gain, gain))
        except ValueError as exc:
            raise CalibrationError(f"--gain {gain}: {exc}") from exc
    return FrameRenderer(calibration, config).render(scene)


def _tilt(text: str) -> tuple[float, float]:
    try:
        values = [float(v) for v in text.replace(";", " ").replace(",", " ").split()]
    except ValueError as exc:
        raise CalibrationError(f"expected numbers separated by commas, got {text!r}") from exc
    if len(values) != 2:
        raise CalibrationError(f"expected 2 numbers, got {len(values)} in {text!r}")
    return values[0], values[1]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.add_argument("--calibration", "-c", default=None, help="rig (default: the simulated one)")
    p.add_argument("--ball-x-m", type=float, default=0.0, help="ball position on the plate, x (m)")
    p.add_argument("--ball-y-m", type=float, default=0.0, help="ball position on the plate, y (m)")
    p.add_argument("--tilt-rad", default="0,0", help="plate tilt θx,θy (rad)")
    p.add_argument("--no-ball", action="store_true", help="the plate alone, without the ball")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the renderer (noise, lighting, distractors)")
    p.add_argument("--realistic", action="store_true",
                   help="shading, highlight, shadow, noise, uneven light, JPEG (RenderConfig."
                        "realistic)")
    p.add_argument("--gain", type=float, default=None,
                   help="lighting gain (e.g. 0.6 for a dimmer room)")
    return p


def _render(args: argparse.Namespace) -> int:
    cal = load_calibration(args.calibration) if args.calibration else default_calibration()
    image, truth = synthetic_frame(cal, _tilt(args.tilt_rad), (args.ball_x_m, args.ball_y_m),
                                   ball=not args.no_ball, seed=args.seed,
                                   realistic=args.realistic, gain=args.gain)
    write_image_atomic(args.output, image)
    if truth.ball_visible:
        print(f"ball centre at pixel ({truth.ball_center_px[0]:.1f}, "
              f"{truth.ball_center_px[1]:.1f}), radius {truth.ball_radius_px:.1f} px")
    print(f"frame written to {args.output}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ballplate-render``; returns the exit status."""
    args = _parser().parse_args(argv)
    return run_command(PROG, lambda: _render(args), usage_errors=(CalibrationError,))


if __name__ == "__main__":
    raise SystemExit(main())
