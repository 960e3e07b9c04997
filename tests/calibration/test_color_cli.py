"""``ballplate-calibrate color`` from several frames, checked on frames under other light."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from ballplate.calibration.cli import main
from ballplate.calibration.file import default_calibration, read_sections
from ballplate.calibration.plate import plate_rotation
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene

CAL = default_calibration()


def _frames(folder: Path, n: int, gain: float, seed: int) -> list[tuple[Path, np.ndarray]]:
    """Realistic frames of the simulated rig at one lighting gain; paths and ball centres."""
    folder.mkdir(parents=True, exist_ok=True)
    renderer = FrameRenderer(CAL, RenderConfig.realistic(gain_range=(gain, gain),
                                                         hand_probability=0.0, seed=seed))
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        tilt = (float(rng.uniform(-0.15, 0.15)), float(rng.uniform(-0.15, 0.15)))
        xy = rng.uniform(-0.12, 0.12, 2)
        scene = Scene(plate_rotation(*tilt) @ np.array([*xy, 0.02]), 0.02, tilt, 0.15)
        image, truth = renderer.render(scene)
        path = folder / f"frame{k:02d}.png"
        cv2.imwrite(str(path), image)
        out.append((path, truth.ball_center_px))
    return out


def _point(c: np.ndarray) -> str:
    return f"{c[0]:.0f},{c[1]:.0f}"


def test_colour_from_two_frames_holds_under_dimmer_and_brighter_light(tmp_path: Path,
                                                                      capsys) -> None:
    rig = tmp_path / "rig.json"
    assert main(["default", "-o", str(rig)]) == 0
    samples = _frames(tmp_path / "samples", 2, 1.0, 1)
    _frames(tmp_path / "dim", 12, 0.55, 2)
    _frames(tmp_path / "bright", 12, 1.35, 3)
    args = ["color", "-c", str(rig)]
    for path, centre in samples:
        args += ["--image", str(path), "--point", _point(centre)]
    args += ["--check", str(tmp_path / "dim"), str(tmp_path / "bright" / "*.png")]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "from" in out and "2 frame(s)" in out
    found, total = (int(v) for v in re.search(r"finds the ball in (\d+) of (\d+) check",
                                              out).groups())
    assert total == 24 and found >= 23
    color = read_sections(rig)["color"]
    assert color.hsv_lower[2] <= 60  # the dark limb is inside the range


def test_check_alone_reports_the_files_colour_and_lists_misses(tmp_path: Path, capsys) -> None:
    rig = tmp_path / "rig.json"
    assert main(["default", "-o", str(rig)]) == 0
    frames = _frames(tmp_path / "f", 3, 1.0, 4)
    blank = tmp_path / "f" / "nothing.png"
    cv2.imwrite(str(blank), np.full((480, 640, 3), 200, np.uint8))
    before = rig.read_bytes()
    assert main(["color", "-c", str(rig), "--check", str(tmp_path / "f")]) == 0
    out = capsys.readouterr().out
    assert "in 3 of 4 check frames" in out and "not found: " + str(blank) in out
    assert rig.read_bytes() == before  # only checked, nothing written
    assert frames


def test_bad_colour_arguments_exit_2_with_one_line(tmp_path: Path, capsys) -> None:
    rig = tmp_path / "rig.json"
    frames = _frames(tmp_path / "f", 2, 1.0, 5)
    a, b = (str(p) for p, _ in frames)
    assert main(["color", "-c", str(rig), "--image", a, "--image", b, "--point", "1,1",
                 "--point", "2,2", "--point", "3,3"]) == 2
    assert "2 frames but 3 points" in capsys.readouterr().err
    assert main(["color", "-c", str(rig), "--image", a]) == 2
    assert "--point" in capsys.readouterr().err
    assert main(["color", "-c", str(rig), "--check", str(tmp_path / "none*.png")]) == 2
    assert "no such image" in capsys.readouterr().err
    assert main(["color", "-c", str(rig)]) == 2
    assert not rig.exists()
