"""The firmware built for an ATmega328P with the Debian AVR toolchain, and run on simavr.

The tests that need avr-gcc or simavr skip, naming the packages, where they are missing; the
device behaviour over the pty (handshake, watchdog, stall, reset, noisy line, ball drops) is in
test_link_over_pty.py, run against both backends.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.client import LinkConfig
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.simulated.avr import (
    FIRMWARE_DIR,
    AvrMcu,
    PulseMap,
    build_firmware,
    main,
    missing_tools,
    servo_header,
)

_MISSING = missing_tools()
needs_avr = pytest.mark.skipif(_MISSING is not None, reason=_MISSING or "")


def test_one_baud_rate_default_for_the_firmware_and_every_tool() -> None:
    from ballplate.deploy import cli as deploy_cli
    from ballplate.simulated import demo, device_sim
    from ballplate.simulated.device_sim.__main__ import parse_config

    header = (FIRMWARE_DIR / "ballplate" / "src" / "bp_protocol.h").read_text()
    firmware = int(re.search(r"#define BP_DEFAULT_BAUD (\d+)UL", header).group(1))
    assert firmware == DEFAULT_BAUDRATE == 250000
    assert LinkConfig().baudrate == DEFAULT_BAUDRATE
    assert parse_config([]).baudrate == DEFAULT_BAUDRATE
    assert demo._parser().parse_args([]).baud == DEFAULT_BAUDRATE
    deploy_args = ["--port", "x", "--calibration", "sim"]
    assert deploy_cli._parser().parse_args(deploy_args).baud == DEFAULT_BAUDRATE
    assert device_sim.DeviceSimConfig().baudrate == DEFAULT_BAUDRATE


@needs_avr
def test_make_builds_the_elf_and_hex_within_the_size_budget(tmp_path: Path) -> None:
    result = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"BUILD={tmp_path}"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    m = re.search(r"flash (\d+) of 16384 bytes, RAM (\d+) of 1024 bytes", result.stdout)
    assert m, result.stdout
    flash, ram = int(m.group(1)), int(m.group(2))
    assert 2000 < flash <= 16384 and 100 < ram <= 1024
    assert (tmp_path / "ballplate.elf").stat().st_size > 0
    hex_lines = (tmp_path / "ballplate.hex").read_text().splitlines()
    assert hex_lines[0].startswith(":") and hex_lines[-1] == ":00000001FF"
    # the hex holds exactly the flash image avr-size counted
    data = sum(int(line[1:3], 16) for line in hex_lines if line[7:9] == "00")
    assert data == flash
    # the three-servo build of a rig (servo 3 on Timer2, the clock on Timer0) fits too
    three = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"BUILD={tmp_path / 'moab'}",
                            "RIG=moab", f"PYTHON={sys.executable}"],
                           capture_output=True, text=True)
    assert three.returncode == 0, three.stdout + three.stderr
    m3 = re.search(r"flash (\d+) of 16384 bytes, RAM (\d+) of 1024 bytes", three.stdout)
    assert m3 and flash < int(m3.group(1)) <= 16384 and ram < int(m3.group(2)) <= 1024
    assert "#define BP_SERVO_COUNT 3" in (tmp_path / "moab" / "bp_servo_config.h").read_text()


def _handshake_and_arm(mcu: AvrMcu) -> codec.StreamDecoder:
    dec = codec.StreamDecoder()
    frames: list[codec.Message] = []
    time.sleep(0.2)
    mcu.send(b"\x00" + codec.encode_frame(codec.Hello(codec.PROTOCOL_MAJOR, 0, 3), 1))
    end = time.monotonic() + 2.0
    reply = None
    while reply is None and time.monotonic() < end:
        for e in mcu.events():
            if e.kind == "U":
                frames += [f.message for f in dec.feed(e.data)]
        reply = next((m for m in frames if isinstance(m, codec.HelloReply) and m.nonce == 3),
                     None)
        time.sleep(0.01)
    assert reply is not None, "the firmware did not answer HELLO"
    mcu.send(b"\x00" + codec.encode_frame(
        codec.Arm(5000, 65535, -4500, 4500, -4500, 4500, 0, 0, reply.boot_id), 2))
    return dec


def _pulses_after(mcu: AvrMcu, seconds: float) -> dict[int, float]:
    widths: dict[int, float] = {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for e in mcu.events():
            if e.kind == "P":
                widths[e.channel] = e.width_us
        time.sleep(0.01)
    return widths


@needs_avr
def test_the_calibrations_pulse_mapping_reaches_the_pins(tmp_path: Path) -> None:
    from ballplate.calibration.file import default_calibration, save_calibration

    base = default_calibration()
    servo = dataclasses.replace(base.servo, pulse_centre_us=(1520.0, 1480.0),
                                pulse_us_per_deg=(10.0, 12.5))
    path = tmp_path / "rig.json"
    save_calibration(dataclasses.replace(base, servo=servo), path)
    assert "BP_SERVO2_CENTRE_TICKS 2960" in servo_header(servo)
    build = build_firmware(calibration_path=str(path), build_dir=tmp_path / "build")
    pulses = PulseMap.from_calibration(servo)
    with AvrMcu(build) as mcu:
        _handshake_and_arm(mcu)
        mcu.send(codec.encode_frame(codec.Setpoint(1000, -500, 0), 3))
        widths = _pulses_after(mcu, 0.3)
    # measured on OC1A/OC1B: centre + angle x µs per degree, to the timer tick (0.5 µs)
    assert widths[0] == pytest.approx(1520.0 + 10.0 * 10.0, abs=0.3)
    assert widths[1] == pytest.approx(1480.0 - 5.0 * 12.5, abs=0.3)
    assert pulses.deg(0, widths[0]) == pytest.approx(10.0, abs=pulses.resolution_deg(0))
    assert pulses.deg(1, widths[1]) == pytest.approx(-5.0, abs=pulses.resolution_deg(1))


@needs_avr
def test_pulses_run_at_50_hz_from_boot(tmp_path: Path) -> None:
    build = build_firmware()
    with AvrMcu(build, measure=True) as mcu:  # measure mode reports every pulse
        time.sleep(0.5)
        events = mcu.events()
    falls = [e.cycle for e in events if e.kind == "P" and e.channel == 0]
    assert len(falls) > 10
    # one pulse every 20 ms (320000 cycles at 16 MHz), to the cycle
    assert {b - a for a, b in zip(falls, falls[1:], strict=False)} == {320000}
    assert all(abs(e.width_us - 1500.0) < 0.3 for e in events if e.kind == "P")
    assert not [e for e in events if e.kind == "N"]


def test_bad_input_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from ballplate.simulated import device_sim

    assert main(["servo-header", str(tmp_path / "missing.json")]) == 2
    assert "missing.json" in capsys.readouterr().err
    assert device_sim.main(["--backend", "avr", "--protocol-major", "3", "--no-physics"]) == 2
    err = capsys.readouterr().err
    assert "avr backend runs the real firmware" in err and "Traceback" not in err


def test_a_missing_toolchain_is_named_in_one_line(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture) -> None:
    from ballplate.simulated import avr, device_sim

    reason = "the avr backend needs avr-gcc: apt-get install " + " ".join(avr.APT_PACKAGES)
    monkeypatch.setattr(avr, "missing_tools", lambda: reason)
    assert device_sim.main(["--backend", "avr", "--no-physics"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"ballplate-device-sim: error: {reason}"


@needs_avr
def test_three_servo_build_pulses_on_every_channel(tmp_path: Path) -> None:
    # moab's firmware: servo 3 on Timer2's OC2B (pin 3), counted out in 0.5 µs ticks as the
    # Timer1 channels are; every width to the tick, whatever the interrupt latency
    build = build_firmware(rig="moab", build_dir=tmp_path / "build")
    assert build.servo_count == 3
    pulses = PulseMap()
    with AvrMcu(build, measure=True) as mcu:
        dec = codec.StreamDecoder()
        time.sleep(0.2)
        mcu.send(b"\x00" + codec.encode_frame(codec.Hello(codec.PROTOCOL_MAJOR, 0, 3), 1))
        reply = None
        end = time.monotonic() + 2.0
        while reply is None and time.monotonic() < end:
            for e in mcu.events():
                if e.kind == "U":
                    reply = next((f.message for f in dec.feed(e.data)
                                  if isinstance(f.message, codec.HelloReply)
                                  and f.message.nonce == 3), reply)
            time.sleep(0.01)
        assert reply is not None and reply.servo_count == 3
        mcu.send(b"\x00" + codec.encode_frame(codec.Arm(
            5000, 65535, -4500, 4500, -4500, 4500, 0, 0, reply.boot_id, -4500, 4500, 0), 2))
        targets = [(1000, -500, 2500), (-4000, 3000, -3333), (0, 0, 4500)]
        for k, target in enumerate(targets):
            mcu.send(codec.encode_frame(codec.Setpoint(target[0], target[1], 0, target[2]),
                                        3 + k))
            time.sleep(0.15)
            events = [e for e in mcu.events() if e.kind == "P"]
            last = {e.channel: e.width_us for e in events}
            assert sorted(last) == [0, 1, 2], events[-6:]
            for ch in range(3):
                want = 1500.0 + target[ch] / 100.0 * pulses.us_per_deg[ch]
                assert last[ch] == pytest.approx(want, abs=0.3), (k, ch)
        # servo 3 pulses once per 20 ms frame, as the Timer1 channels do (its start follows the
        # frame's interrupt, so the frame may shift by a tick)
        time.sleep(0.3)
        events = [e for e in mcu.events() if e.kind == "P" and e.channel == 2]
    falls = [e.cycle for e in events]
    assert len(falls) >= 4
    assert all(abs(b - a - 320000) <= 16 for a, b in zip(falls, falls[1:], strict=False))
    # Its width is the commanded one to within one CPU cycle (1/16 µs, 0.006°): on a loaded
    # host simavr measured 1999.9375 µs for 2000 once (an interrupt in the edge's cycle).
    want = 1500.0 + 45.0 * pulses.us_per_deg[2]
    assert all(abs(e.width_us - want) <= 1 / 16 + 1e-9 for e in events), sorted(
        {e.width_us for e in events})
