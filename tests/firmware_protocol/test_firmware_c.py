"""The reference C firmware, built on the host with the system C compiler.

Its own unit tests run against the shared wire vectors, and the C device logic and its Python
port (``device_core.py``) are run on the same event traces and must agree on every output byte,
every servo position and every state.
"""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.vectors import VECTORS_PATH
from ballplate.simulated.device_core import DeviceCore

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware_protocol" / "firmware"
SOURCES = [FIRMWARE / "ballplate" / "src" / "bp_protocol.c",
           FIRMWARE / "ballplate" / "src" / "bp_device.c",
           FIRMWARE / "ballplate" / "src" / "bp_servo_pulse.c",
           FIRMWARE / "ballplate" / "src" / "bp_touch.c"]
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-O1",
         f"-I{FIRMWARE / 'ballplate' / 'src'}"]


def _compiler() -> str:
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc/gcc/clang) on PATH: the C firmware tests need one")
    return cc


@pytest.fixture(scope="module", params=[2, 3], ids=["2servos", "3servos"])
def servo_count(request: pytest.FixtureRequest) -> int:
    """The firmware's BP_SERVO_COUNT: each build is tested on its own."""
    return request.param


@pytest.fixture(scope="module")
def c_programs(tmp_path_factory: pytest.TempPathFactory, servo_count: int) -> dict[str, Path]:
    cc = _compiler()
    out = tmp_path_factory.mktemp(f"firmware{servo_count}")
    programs = {}
    for name in ("test_firmware", "trace_main"):
        exe = out / name
        cmd = [cc, *FLAGS, f"-DBP_SERVO_COUNT={servo_count}", *map(str, SOURCES),
               str(FIRMWARE / "tests" / f"{name}.c"), "-o", str(exe)]
        result = subprocess.run(cmd, capture_output=True, text=True)
        assert result.returncode == 0, f"{' '.join(cmd)}\n{result.stderr}"
        programs[name] = exe
    return programs


def test_c_unit_tests_and_shared_vectors(c_programs: dict[str, Path]) -> None:
    result = subprocess.run([str(c_programs["test_firmware"]), str(VECTORS_PATH), "300000"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 false accepts" in result.stdout
    assert "all C checks passed" in result.stdout
    assert "of another length dropped as such" in result.stdout


# ---------------------------------------------------------------------------- traces
def _trace(seed: int, n_events: int = 3000, servo_count: int = 2) -> list[str]:
    """A random but plausible session: handshakes, arming, set-points (some of the other servo
    count's length), gaps, garbage."""
    rng = random.Random(seed)
    boot_id = rng.getrandbits(32)
    lines = [f"init {boot_id} {rng.choice([0, 4, 6])}"]
    t = rng.randrange(0, 2**32)  # start anywhere: exercises the 32-bit clock wrap
    seq = 0

    def frame(message: codec.Message) -> str:
        nonlocal seq
        seq = (seq + 1) & 0xFF
        return codec.encode_frame(message, seq).hex()

    for _ in range(n_events):
        t = (t + rng.choice([100, 500, 1000, 1000, 1000, 3000, 20000, 120000])) & 0xFFFFFFFF
        r = rng.random()
        if r < 0.45:
            lines.append(f"tick {t}")
            continue
        # mostly frames of the device's own servo count, some of the other's
        three = (servo_count == 3) != (rng.random() < 0.05)
        if r < 0.70:
            msg: codec.Message = codec.Setpoint(
                rng.randint(-9000, 9000), rng.randint(-9000, 9000), rng.getrandbits(32),
                *([rng.randint(-9000, 9000)] if three else []))
        elif r < 0.76:
            lo1, lo2, lo3 = (rng.randint(-6000, 0) for _ in range(3))
            hi1, hi2, hi3 = (rng.randint(1, 6000) for _ in range(3))
            msg = codec.Arm(rng.choice([10, 50, 100, 300, 6000]), rng.choice([0, 30, 600, 65535]),
                            lo1, hi1, lo2, hi2, rng.randint(lo1, hi1), rng.randint(lo2, hi2),
                            boot_id if rng.random() < 0.85 else rng.getrandbits(32),
                            *([lo3, hi3, rng.randint(lo3, hi3)] if three else []))
        elif r < 0.80:
            msg = codec.Hello(rng.choice([2, 2, 2, 1, 3]), rng.randint(0, 3), rng.getrandbits(32))
        elif r < 0.83:
            msg = codec.Disarm()
        elif r < 0.86:
            msg = codec.Ping(rng.getrandbits(32))
        elif r < 0.89:
            msg = codec.GetConfig(rng.choice([1, 2, 3, 9]))
        elif r < 0.92:
            msg = codec.SetConfig(rng.choice([1, 2, 3, 9]), rng.choice([0, 1, 4, 5, 20, 90,
                                                                        1000, 70000, -1]))
        elif r < 0.94:
            # a device message sent to the device, of either length
            msg = codec.Telemetry(*[0] * (13 if three else 12))
        else:
            garbage = bytes(rng.randrange(256) for _ in range(rng.randint(1, 80)))
            lines.append(f"rx {t} {garbage.hex()}")
            continue
        wire = bytearray.fromhex(frame(msg))
        if rng.random() < 0.05:
            wire[rng.randrange(len(wire) - 1)] ^= 1 << rng.randrange(8)
        lines.append(f"rx {t} {wire.hex()}")
    return lines


def _run_python(lines: list[str], servo_count: int = 2) -> list[str]:
    out: list[str] = []
    tx = bytearray()
    servo = [0] * servo_count
    dev: DeviceCore | None = None

    def servo_write(ch: int, cdeg: int) -> None:
        servo[ch] = cdeg

    for line in lines:
        kind, *rest = line.split()
        tx.clear()
        if kind == "init":
            dev = DeviceCore(int(rest[0]), tx.extend, servo_write, int(rest[1]),
                             servo_count=servo_count)
            servo[:] = [0] * servo_count
        elif kind == "rx":
            assert dev is not None
            dev.rx_bytes(bytes.fromhex(rest[1]), int(rest[0]))
        else:
            assert dev is not None
            dev.tick(int(rest[0]))
        assert dev is not None
        out.append(" ".join([tx.hex() or "-", *map(str, servo), str(dev.state)]))
    return out


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_c_and_python_device_logic_agree(c_programs: dict[str, Path], seed: int,
                                         servo_count: int) -> None:
    lines = _trace(seed, servo_count=servo_count)
    result = subprocess.run([str(c_programs["trace_main"])], input="\n".join(lines) + "\n",
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    c_out = result.stdout.splitlines()
    py_out = _run_python(lines, servo_count)
    assert len(c_out) == len(py_out) == len(lines)
    for i, (c, p) in enumerate(zip(c_out, py_out, strict=True)):
        assert c == p, f"event {i}: {lines[i]}\n  C:      {c}\n  Python: {p}"
    # the trace really exercised the state machine
    states = {line.rsplit(" ", 1)[1] for line in py_out}
    assert {"1", "2", "3"} <= states


def test_c_firmware_under_address_and_undefined_behaviour_sanitizers(
        tmp_path: Path, servo_count: int) -> None:
    cc = _compiler()
    exe = tmp_path / "test_firmware_asan"
    cmd = [cc, *FLAGS, f"-DBP_SERVO_COUNT={servo_count}", "-g", "-fsanitize=address,undefined",
           "-fno-sanitize-recover=all",
           *map(str, SOURCES), str(FIRMWARE / "tests" / "test_firmware.c"), "-o", str(exe)]
    built = subprocess.run(cmd, capture_output=True, text=True)
    if built.returncode != 0:
        pytest.skip(f"{cc} cannot build with -fsanitize=address,undefined here: "
                    f"{built.stderr.strip()[:200]}")
    result = subprocess.run([str(exe), str(VECTORS_PATH), "100000"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "all C checks passed" in result.stdout
