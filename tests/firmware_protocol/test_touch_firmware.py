"""The C firmware's touch panel (bp_touch.c and its hooks in bp_device.c, built with BP_TOUCH)
against its Python port (DeviceCore._touch_tick): the same script, byte for byte; and the AVR
build with the panel within the flash and RAM budget."""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from ballplate.firmware_protocol import codec
from ballplate.simulated.device_core import DeviceCore

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware_protocol" / "firmware"
SRC = FIRMWARE / "ballplate" / "src"
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-O1",
         "-DBP_TOUCH", f"-I{SRC}"]


@pytest.fixture(scope="module")
def touch_program(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc/gcc/clang) on PATH")
    exe = tmp_path_factory.mktemp("touch") / "test_touch"
    sources = [SRC / n for n in ("bp_protocol.c", "bp_device.c", "bp_touch.c")]
    subprocess.run([cc, *FLAGS, *map(str, sources), str(FIRMWARE / "tests" / "test_touch.c"),
                    "-o", str(exe)], check=True, capture_output=True, text=True)
    return exe


def _script(seed: int) -> list[tuple]:
    rng = random.Random(seed)
    full = 1023
    events: list[tuple] = []
    for _ in range(40):
        if rng.random() < 0.3:
            events.append(("reading", rng.randrange(0, 20), rng.randrange(0, 20), 0, full,
                           800))
        else:
            z1 = rng.randrange(50, 400)
            events.append(("reading", rng.randrange(0, full + 1), rng.randrange(0, full + 1),
                           z1, z1 + rng.randrange(0, 900), rng.randrange(300, 1000)))
    t = 0
    def rx(message: codec.Message, seq: int) -> tuple:
        return ("rx", t + 10, codec.encode_frame(message, seq))
    events += [("tick", 0), rx(codec.Hello(codec.PROTOCOL_MAJOR, codec.PROTOCOL_MINOR, 9), 0),
               rx(codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ, rng.choice((100, 200, 333))), 1)]
    arm = codec.Arm(500, 300, -4500, 4500, -4500, 4500, 0, 0, 7)
    for i in range(1, 120):
        t = i * 1000 + rng.randrange(0, 400)
        events.append(("tick", t))
        if i == 40:
            events.append(rx(arm, 2))
        if i == 60:  # allowed while armed; the telemetry period is not
            events.append(rx(codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ, 50), 3))
            events.append(rx(codec.SetConfig(codec.ConfigKey.TELEMETRY_PERIOD_MS, 10), 4))
        if i == 90:
            events.append(rx(codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ, 401), 5))
        if i % 10 == 5:
            events.append(rx(codec.Setpoint(100 * i, -50 * i, t), 6 + i))
    return events


def _python(events: list[tuple]) -> list[str]:
    out: list[str] = []
    readings = [e[1:] for e in events if e[0] == "reading"]
    it = iter(readings)
    core = DeviceCore(7, lambda b: out.append(b.hex()), lambda ch, cdeg: None,
                      codec.Capability.TELEMETRY_ON_SETPOINT,
                      touch_read=lambda us: next(it, readings[0]))
    for e in events:
        if e[0] == "tick":
            core.tick(e[1])
        elif e[0] == "rx":
            core.rx_bytes(e[2], e[1])
    return out


def _c(program: Path, events: list[tuple]) -> list[str]:
    lines = []
    for e in events:
        if e[0] == "reading":
            lines.append("reading " + " ".join(str(v) for v in e[1:]))
        elif e[0] == "tick":
            lines.append(f"tick {e[1]}")
        else:
            lines.append(f"rx {e[1]} {e[2].hex()}")
    run = subprocess.run([str(program)], input="\n".join(lines) + "\n", capture_output=True,
                         text=True, check=True)
    return run.stdout.split()


@pytest.mark.parametrize("seed", range(6))
def test_c_and_python_send_the_same_bytes(touch_program: Path, seed: int) -> None:
    events = _script(seed)
    python, c = _python(events), _c(touch_program, events)
    assert c == python
    decoder = codec.StreamDecoder()
    messages = [f.message for f in decoder.feed(bytes.fromhex("".join(python)))]
    samples = [m for m in messages if isinstance(m, codec.TouchSample)]
    assert len(samples) > 8 and decoder.dropped == 0
    assert any(m == codec.ConfigValue(codec.ConfigKey.TOUCH_RATE_HZ, 50) for m in messages)
    naks = [m.error for m in messages if isinstance(m, codec.Nak)]
    assert naks == [codec.ErrorCode.BAD_STATE, codec.ErrorCode.BAD_ARGUMENT]
    assert messages[0].capabilities & codec.Capability.TOUCH_PANEL


def test_the_avr_build_with_the_panel_fits_the_budget(tmp_path: Path) -> None:
    if shutil.which("avr-gcc") is None or shutil.which("make") is None:
        pytest.skip("no AVR toolchain (apt-get install gcc-avr avr-libc binutils-avr)")
    run = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={tmp_path}", "TOUCH=1"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "over the size budget" not in run.stdout
    assert "flash" in run.stdout and "of 16384 bytes" in run.stdout
