"""Issue 16: a matrix of bad input across every command. Each ends in one line on stderr naming
the problem, exit code 2, no traceback, and nothing half-written."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from ballplate.calibration.file import default_calibration, save_calibration
from ballplate.deploy.policy import default_policy_path


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Broken and mismatched inputs, made once."""
    d = tmp_path_factory.mktemp("bad")
    out: dict[str, Path] = {}
    out["garbage.onnx"] = d / "garbage.onnx"
    out["garbage.onnx"].write_bytes(b"\x08\x01not an onnx model" * 50)
    out["empty.onnx"] = d / "empty.onnx"
    out["empty.onnx"].write_bytes(b"")
    out["garbage.pth"] = d / "garbage.pth"
    out["garbage.pth"].write_bytes(b"PK\x03\x04 not a checkpoint")
    out["a_file"] = d / "a_file"
    out["a_file"].write_text("x")
    out["notes.txt"] = d / "notes.txt"
    out["notes.txt"].write_text("a user's notes\n")
    out["fifo"] = d / "fifo"
    os.mkfifo(out["fifo"])
    out["a_folder"] = d / "a_folder"
    out["a_folder"].mkdir()
    out["empty.bin"] = d / "empty.bin"
    out["empty.bin"].write_bytes(b"")
    good = d / "good.json"
    save_calibration(default_calibration(), good)
    out["good.json"] = good
    base = json.loads(good.read_text())

    def calibration(name: str, mutate) -> None:
        data = json.loads(json.dumps(base))
        mutate(data)
        out[name] = d / name
        out[name].write_text(json.dumps(data))

    calibration("bool_number.json", lambda c: c["plate"].update(plate_half_size_m=True))
    calibration("string_number.json", lambda c: c["plate"].update(ball_radius_m="0.02"))
    calibration("far_camera.json", lambda c: c["plate"].update(tvec_m=[0.0, 0.0, 69.0]))
    calibration("bool_gain.json", lambda c: c["servo"].update(gain=[True, 1.0]))
    out["deep.json"] = d / "deep.json"
    out["deep.json"].write_text("[" * 200_000)
    out["hugeint.json"] = d / "hugeint.json"
    out["hugeint.json"].write_text(good.read_text().replace('"ball_radius_m": 0.02',
                                                            '"ball_radius_m": ' + "9" * 5000))
    out["inf.json"] = d / "inf.json"
    out["inf.json"].write_text(good.read_text().replace('"ball_radius_m": 0.02',
                                                        '"ball_radius_m": 1e999'))
    onnx = pytest.importorskip("onnx")
    for name, key, value in (("period0.onnx", "control_period_s", "0"),
                             ("periodnan.onnx", "control_period_s", "nan"),
                             ("boundnan.onnx", "action_bound_rad", "nan"),
                             ("tilt3.onnx", "tilt_limit_rad", "3.0"),
                             ("estimator.onnx", "estimator", '{"position_noise_m": -1}'),
                             ("latency.onnx", "assumed_latency_s", "soon")):
        model = onnx.load(str(default_policy_path()))
        for prop in model.metadata_props:
            if prop.key == key:
                prop.value = value
        out[name] = d / name
        onnx.save(model, str(out[name]))
    return out


BROKEN_POLICIES = ["garbage.onnx", "empty.onnx", "period0.onnx", "periodnan.onnx",
                   "boundnan.onnx", "tilt3.onnx", "estimator.onnx", "latency.onnx"]
BAD_CALIBRATIONS = ["bool_number.json", "string_number.json", "far_camera.json",
                    "bool_gain.json", "deep.json", "hugeint.json", "inf.json"]


def _run(main, argv: list[str], capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    return code, err


def _assert_clean_usage_error(code, err, what) -> None:
    assert code == 2, (what, code, err)
    assert "Traceback" not in err, (what, err)
    lines = [line for line in err.strip().splitlines() if line.strip()]
    # argparse prints its usage line first; everything else is exactly one line
    assert lines and len([ln for ln in lines if not ln.startswith(("usage:", " "))]) == 1, err


def _deploy_argv(tmp_path: Path, files, **changes: str) -> list[str]:
    args = {"--policy": "pid", "--port": str(tmp_path / "no-tty"), "--calibration":
            str(files["good.json"]), "--duration": "1", "--out": str(tmp_path / "out")}
    args.update(changes)
    return [x for kv in args.items() for x in kv]


DEPLOY_CASES = (
    [{"--policy": str_} for str_ in BROKEN_POLICIES]
    + [{"--calibration": c} for c in BAD_CALIBRATIONS]
    + [{"--baud": "0"}, {"--baud": "fast"}, {"--period-ms": "0"}, {"--duration": "-1"},
       {"--duration": "nan"}, {"--tilt-limit-deg": "90"}, {"--tilt-limit-deg": "inf"},
       {"--out": "a_file"}, {"--out": "/proc/ballplate"},
       {"--camera": "sim", "--world-state": "missing.bin"},
       {"--calibration": "missing.json"},
       # issue 21: a FIFO or a folder is not read (a FIFO hung the read), a port that cannot be
       # opened is the user's wrong --port
       {"--calibration": "fifo"}, {"--calibration": "a_folder"},
       {"--calibration": "sim", "--camera": "sim", "--world-state": "empty.bin"}])


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case", DEPLOY_CASES, ids=[",".join(f"{k}={v}" for k, v in c.items())
                                                    for c in DEPLOY_CASES])
def test_deploy_bad_input(case, files, tmp_path, capsys) -> None:
    from ballplate.deploy.cli import main

    resolved = {k: str(files[v]) if v in files else
                (str(tmp_path / v) if v.endswith((".json", ".bin")) else v)
                for k, v in case.items()}
    code, err = _run(main, _deploy_argv(tmp_path, files, **resolved), capsys)
    _assert_clean_usage_error(code, err, case)
    out = tmp_path / "out"
    assert not out.exists() or not list(out.glob("telemetry.csv*"))


EVAL_CASES = ([["--controller", p] for p in BROKEN_POLICIES + ["garbage.pth"]]
              + [["--episodes", "1e12"], ["--episodes", "1000000000000"], ["--episodes", "0"],
                 ["--out", "a_file"], ["--out", "/proc/ballplate"], ["--preset", "bogus"],
                 ["--controller", str(default_policy_path()), "--preset", "seed"],
                 ["--controller", "mpc"], ["--seed", "-1"]])


@pytest.mark.parametrize("argv", EVAL_CASES, ids=[" ".join(Path(a).name for a in c)
                                                  for c in EVAL_CASES])
def test_eval_bad_input(argv, files, tmp_path, capsys) -> None:
    from ballplate.training.evaluate import main

    argv = [str(files[a]) if a in files else a for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "eval")]
    code, err = _run(main, [*argv, "--episodes", "2", "--no-progress"]
                     if "--episodes" not in argv else [*argv, "--no-progress"], capsys)
    _assert_clean_usage_error(code, err, argv)
    assert not list(tmp_path.glob("eval/*.json"))


DEMO_CASES = ([["--controller", p] for p in BROKEN_POLICIES]
              + [["--episodes", "1e12"], ["--episodes", "1000000000000"],
                 ["--corrupt-rate", "2"], ["--period-ms", "0"], ["--episode-s", "nan"],
                 ["--out", "a_file"], ["--out", "/proc/ballplate"],
                 # issue 21: refused before the run, not after it
                 ["--json", "a_folder"], ["--json", "fifo"], ["--json", "/proc/ballplate/s.json"],
                 ["--json", "{a_file}/s.json"]])


@pytest.mark.parametrize("argv", DEMO_CASES, ids=[" ".join(Path(a).name for a in c)
                                                  for c in DEMO_CASES])
def test_demo_bad_input(argv, files, tmp_path, capsys) -> None:
    from ballplate.simulated.demo import main

    argv = [str(files[a]) if a in files else a.format(a_file=files["a_file"]) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "demo")]
    code, err = _run(main, [*argv, "--no-compare-sim", "--episodes", "1", "--episode-s", "2"]
                     if "--json" in argv else [*argv, "--no-compare-sim"], capsys)
    _assert_clean_usage_error(code, err, argv)
    assert not list(tmp_path.glob("demo/telemetry.csv*"))  # refused before the run
    assert files["fifo"].exists() and not files["fifo"].is_file()


DEVICE_SIM_CASES = [
    ["--protocol-major", "300"], ["--baud", "0"], ["--tick-hz", "0"],
    ["--uart-buffer", "99999999"], ["--garbage-bytes", "-5"], ["--flip-rate", "2"],
    # issue 21: nothing at a path is replaced that is not the simulator's own
    ["--world-state", "notes.txt"], ["--world-state", "fifo"], ["--world-state", "a_folder"],
    ["--link", "notes.txt"], ["--control", "notes.txt"], ["--calibration", "fifo"],
    ["--world-state", "notes.txt", "--link", "{tmp}/tty"],
    ["--control", "{tmp}/" + "c" * 120 + ".sock"]]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("argv", DEVICE_SIM_CASES, ids=[" ".join(Path(a).name[:20] for a in c)
                                                       for c in DEVICE_SIM_CASES])
def test_device_sim_bad_input(argv, files, tmp_path, capsys) -> None:
    from ballplate.simulated.device_sim import main

    before = {name: files[name].read_text() for name in ("notes.txt", "good.json")}
    argv = [str(files[a]) if a in files else a.format(tmp=tmp_path) for a in argv]
    physics = [] if "--calibration" in argv else ["--no-physics"]  # read with the plate only
    code, err = _run(main, [*physics, *argv], capsys)
    _assert_clean_usage_error(code, err, argv)
    assert {name: files[name].read_text() for name in before} == before
    assert list(tmp_path.iterdir()) == []  # no link, socket or temporary file left
    assert files["fifo"].exists() and not files["fifo"].is_file()


CONTROL_LINES = [
    '{"cmd": "fault", "garbage_bytes": 1e999}', '{"cmd": "fault", "garbage_bytes": 1.5}',
    '{"cmd": "fault", "stall_s": 1e999}', '{"cmd": "fault", "drop_rate": 5}',
    '{"cmd": "fault", "latency_ms": Infinity}', '{"cmd": "fault", "flip_rate": 0.1, "reset": 2}',
    '{"cmd": "fault", "drop_rate": 0.5, "latency_ms": -1}', '{"cmd": "fault", "nope": 1}',
    '{"cmd": "fault", "stall_s": ' + "9" * 5001 + "}", "[" * 60_000,  # < CONTROL_LINE_BYTES
    '{"cmd": ' + '{"a": ' * 5_000 + "1" + "}" * 5_000 + "}", '"status"', "{not json",
    '{"cmd": "drop", "x_m": NaN}', '{"cmd": "explode"}']


def test_device_sim_control_socket_bad_lines(tmp_path) -> None:
    """Issue 21: every bad control line is answered ok:false, changes nothing, and the device
    lives on (garbage_bytes 1e999 and deep nesting killed it; drop_rate 5 took effect)."""
    import socket

    from ballplate.simulated.device_sim import start_device_sim

    with start_device_sim(115200, physics=False) as device:
        faults = device.status()["faults"]
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(device.control_path)
        s.settimeout(30)
        buf = b""
        for line in CONTROL_LINES:
            s.sendall(line.encode() + b"\n")
            while b"\n" not in buf:
                chunk = s.recv(65536)
                assert chunk, f"the device closed the socket after {line[:60]!r}"
                buf += chunk
            reply, _, buf = buf.partition(b"\n")
            assert json.loads(reply)["ok"] is False, (line[:60], reply)
        s.close()
        status = device.status()
        assert status["faults"] == faults and status["counters"]["garbage_bytes"] == 0
        assert device.process.poll() is None


def test_telemetry_export_bad_run_folders(files, tmp_path, capsys) -> None:
    """Issue 21: a malformed telemetry.csv or summary.json is one line, exit 2, no file."""
    pytest.importorskip("mcap")
    from ballplate.deploy.telemetry import TELEMETRY_COLUMNS
    from ballplate.deploy.telemetry_export import main

    header = ",".join(TELEMETRY_COLUMNS)
    row = ",".join("1" for _ in TELEMETRY_COLUMNS)
    cases = {"extra_field": (f"{header}\n{row}\n{row},surplus\n", None),
             "200kB_field": (f"{header}\n{'9' * 200_000}{row[1:]}\n", None),
             "deep_summary": (f"{header}\n{row}\n", "[" * 100_000),
             "fifo_summary": (f"{header}\n{row}\n", "fifo")}
    for name, (csv_text, summary) in cases.items():
        run = tmp_path / name
        run.mkdir()
        (run / "telemetry.csv").write_text(csv_text)
        if summary == "fifo":
            os.mkfifo(run / "summary.json")
        elif summary is not None:
            (run / "summary.json").write_text(summary)
        code, err = _run(main, ["export", str(run), "--mcap"], capsys)
        _assert_clean_usage_error(code, err, name)
        assert not (run / "telemetry.mcap").exists()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("argv", [["default", "-o", "notes.txt"], ["default", "-o", "fifo"],
                                  ["default", "-o", "a_folder"], ["show", "fifo"],
                                  ["default", "-o", "garbage.onnx"]])
def test_calibrate_refuses_what_is_not_a_calibration(argv, files, capsys) -> None:
    """Issue 21: ``default -o notes.txt`` overwrote the notes and exited 0."""
    from ballplate.calibration.cli import main

    before = {n: files[n].read_bytes() for n in ("notes.txt", "garbage.onnx")}
    code, err = _run(main, [str(files[a]) if a in files else a for a in argv], capsys)
    _assert_clean_usage_error(code, err, argv)
    assert {n: files[n].read_bytes() for n in before} == before
    assert files["fifo"].exists() and not files["fifo"].is_file()


@pytest.mark.parametrize("corners", [
    "100,100 200,200 300,300 400,400",          # collinear
    "326,234 314,234 314,246 326,246",          # a 12 px plate: the camera would be ~15 m away
    "400,100 100,400 100,100 400,400",          # crossed (not in order)
])
def test_calibrate_plate_refuses_degenerate_corners(corners, files, tmp_path, capsys) -> None:
    import cv2

    from ballplate.calibration.cli import main

    rig = tmp_path / "rig.json"
    rig.write_text(files["good.json"].read_text())
    before = rig.read_text()
    image = tmp_path / "level.png"
    cv2.imwrite(str(image), np.zeros((480, 640, 3), np.uint8))
    code, err = _run(main, ["plate", "--image", str(image), "--corners", corners, "-c",
                            str(rig)], capsys)
    _assert_clean_usage_error(code, err, corners)
    assert rig.read_text() == before  # nothing written


def test_calibration_bad_numbers_are_refused_on_load(files) -> None:
    from ballplate.calibration.errors import CalibrationError
    from ballplate.calibration.file import load_calibration

    for name in BAD_CALIBRATIONS:
        with pytest.raises(CalibrationError):
            load_calibration(files[name])


def test_export_of_a_broken_checkpoint_is_bad_input(files, tmp_path, capsys) -> None:
    pytest.importorskip("torch")
    from ballplate.training.export import main

    code, err = _run(main, [str(files["garbage.pth"]), "-o", str(tmp_path / "p.onnx")], capsys)
    _assert_clean_usage_error(code, err, "export")
    assert not (tmp_path / "p.onnx").exists()


def test_train_into_a_file_is_bad_input(files, tmp_path, capsys) -> None:
    pytest.importorskip("torch")
    from ballplate.training.train import main

    code, err = _run(main, ["--runs-dir", str(files["a_file"]), "--total-env-steps", "100"],
                     capsys)
    _assert_clean_usage_error(code, err, "train")


def test_numbers_refused_at_the_command_line_say_why() -> None:
    import argparse

    from ballplate.command import bounded_float, bounded_int

    for parse, text in ((bounded_int(1, 10), "true"), (bounded_int(1, 10), "0"),
                        (bounded_float(0, lo_open=True), "nan"),
                        (bounded_float(0, lo_open=True), "0")):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)
    assert bounded_float(0, 1)("0.5") == 0.5 and not math.isnan(bounded_int(1)("3"))


# Issue 20: every command's main goes through ballplate.command.run_command.
OTHER_COMMANDS = {
    "train --seeds": ("ballplate.training.train", ["--seeds", "1,x"]),
    "train --target-entropy": ("ballplate.training.train", ["--target-entropy", "nan"]),
    "train --hidden-sizes": ("ballplate.training.train", ["--hidden-sizes", "0", "--run-name",
                                                          "{tmp}/r"]),
    "train --env-kwargs": ("ballplate.training.train", ["--env-kwargs", "[1]"]),
    "train --resume": ("ballplate.training.train", ["--resume", "{tmp}"]),
    "compare --episodes": ("ballplate.training.compare", ["lqr", "--episodes", "0"]),
    "compare policy": ("ballplate.training.compare", ["{missing}/p.onnx", "--episodes", "1",
                                                      "--sets", "edge", "--seeds", "0",
                                                      "--no-progress"]),
    "residual policy": ("ballplate.training.residual", ["{missing}/p.onnx", "-o", "{tmp}/b.pth"]),
    "residual --gate-radius-m": ("ballplate.training.residual", ["p.onnx", "-o", "b.pth",
                                                                 "--gate-radius-m", "0"]),
    "telemetry run": ("ballplate.deploy.telemetry_export", ["export", "{missing}", "--mcap"]),
    "ports --json=x": ("ballplate.firmware_protocol.ports", ["--json=x"]),
    "vectors into a file": ("ballplate.firmware_protocol.vectors", ["{a_file}/vectors.txt"]),
    "avr servo-header": ("ballplate.simulated.avr", ["servo-header", "{missing}/rig.json"]),
    "avr bad calibration": ("ballplate.simulated.avr", ["servo-header", "bool_gain.json"]),
    "sweep --max-concurrent": ("ballplate.training.sweep", ["--out", "{tmp}/s",
                                                           "--max-concurrent", "0"]),
    "sweep --grid": ("ballplate.training.sweep", ["--out", "{tmp}/s", "--grid", "nofield=1,2"]),
    "device-sim --stall-at-s": ("ballplate.simulated.device_sim", ["--no-physics",
                                                                   "--stall-at-s", "x"]),
    "device-sim --config-json": ("ballplate.simulated.device_sim", ["--config-json", "[1]"]),
}


@pytest.mark.parametrize("case", sorted(OTHER_COMMANDS))
def test_other_commands_bad_input(case, files, tmp_path, capsys) -> None:
    import importlib

    module, argv = OTHER_COMMANDS[case]
    if module.startswith("ballplate.training"):
        pytest.importorskip("torch")
    main = importlib.import_module(module).main
    argv = [str(files[a]) if a in files else
            a.format(tmp=tmp_path, missing=tmp_path / "missing", a_file=files["a_file"])
            for a in argv]
    code, err = _run(main, argv, capsys)
    _assert_clean_usage_error(code, err, case)
    assert not (tmp_path / "missing").exists()
    assert not list(tmp_path.glob("*.pth")) and not (tmp_path / "s").exists()
