"""``ballplate-rig``: help, list, check (summary and PNG), servos; bad input exits 2 in one
line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ballplate.rigs import BUILTIN_RIGS
from ballplate.rigs.cli import main

THREE_SERVO = """
schema = 1
[plate]
shape = "round"
size_m = 0.1
[ball]
radius_m = 0.02
mass_kg = 0.0027
[mechanism]
kind = "three-servo"
arm_length_m = 0.05
rod_length_m = 0.06
base_radius_m = {base}
attachment_radius_m = 0.08
nominal_height_m = 0.07
[servos]
speed_rad_per_s = 6.0
range_deg = [0, 180]
[control]
rate_hz = 50
tilt_limit_deg = {limit}
[sensor]
kind = "camera"
rate_hz = 60
latency_s = 0.03
resolution_px = [640, 480]
mount = "below"
"""


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--help"], ["check", "--help"], ["servos", "--help"]):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 0
        assert "usage:" in capsys.readouterr().out


def test_list(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(["list"], capsys)
    assert code == 0
    assert [line.split()[0] for line in out.splitlines()] == list(BUILTIN_RIGS)


def test_check_prints_the_summary_and_writes_the_png(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "moab.png"
    code, out, err = _run(["check", "moab", "--png", str(png)], capsys)
    assert code == 0, err
    assert "rig moab (hash " in out and "three-servo" in out and "camera below" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert list(tmp_path.iterdir()) == [png]  # no temporary file left behind


def test_check_a_good_three_servo_file(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "three.toml"
    path.write_text(THREE_SERVO.format(base=0.08, limit=12))
    code, out, err = _run(["check", str(path), "--png", str(tmp_path / "three.png")], capsys)
    assert code == 0, err
    assert "rig three " in out and "arms      at least" in out


@pytest.mark.parametrize(("base", "limit", "message"), [
    (0.08, 40, "cannot reach its own tilt limit control.tilt_limit_rad = 0.698132 "
               "(40.00°)"),
    (0.005, 5, "servo 1's and servo 2's arms collide"),
])
def test_check_refuses_bad_mechanisms(base: float, limit: float, message: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(THREE_SERVO.format(base=base, limit=limit))
    png = tmp_path / "bad.png"
    code, out, err = _run(["check", str(path), "--png", str(png)], capsys)
    assert code == 2
    assert out == ""
    assert err.startswith("ballplate-rig: error: ") and message in err
    assert err.count("\n") == 1
    assert not png.exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["check", "nosuch"], "neither a built-in rig"),
    (["check", "missing.toml"], "missing.toml: no such rig file"),
    (["servos", "rig", "--tilt-deg", "5"], "not two finite numbers"),
    (["servos", "rig", "--tilt-deg", "a,b"], "not two numbers"),
    (["servos", "rig", "--tilt-deg", "85,0"], "beyond servos.range_deg"),
])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], message: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert "Traceback" not in err


def test_servos_moab_in_the_devices_conventions(capsys: pytest.CaptureFixture[str]) -> None:
    reference = json.loads((Path(__file__).resolve().parents[1] / "data"
                            / "moab_servo_reference.json").read_text())["rows"]
    row = next(r for r in reference if r[:2] == [10.0, -5.0])
    code, out, _ = _run(["servos", "moab", "--tilt-deg", "10,-5", "--json", "--exact"], capsys)
    assert code == 0
    result = json.loads(out)
    assert result["servo_deg"] == pytest.approx(row[2:], abs=1e-9)
    assert result["convention"] == "moabian (pitch, roll)"
    assert len(result["exact_servo_deg"]) == 3
    code, out, _ = _run(["servos", "moab", "--tilt-deg", "10,-5"], capsys)
    assert code == 0 and out.startswith("moab: tilt 10, -5 deg (moabian (pitch, roll)) -> ")


def test_servos_rig_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(["servos", "rig", "--tilt-deg", "5,-3", "--json"], capsys)
    assert code == 0
    assert json.loads(out)["servo_deg"] == pytest.approx([5.0, -3.0])
