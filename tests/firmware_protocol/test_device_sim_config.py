"""The simulated device's configuration is declared once: the command's options come from the
dataclass fields, and a child process gets the whole config as JSON."""

from __future__ import annotations

import dataclasses

import pytest

from ballplate.simulated.device_sim import (
    DeviceSimConfig,
    DeviceSimError,
    FaultConfig,
    start_device_sim,
)
from ballplate.simulated.device_sim.__main__ import _parser, parse_config


def test_the_json_form_round_trips_every_field() -> None:
    config = DeviceSimConfig(
        baudrate=115200, backend="python", tick_hz=500.0, servo_speed_deg_per_s=300.0,
        boot_time_s=0.1, uart_rx_buffer_bytes=32, physics=False, calibration_path="cal.json",
        world_state_path="/tmp/w.bin", control_path="/tmp/c.sock", link_path="/tmp/tty",
        initial_ball=(0.01, -0.02, 0.1, 0.0), protocol_major=2, servo_frame_ms=20.0,
        faults=FaultConfig(drop_rate=0.1, flip_rate=0.2, garbage_period_s=1.0, garbage_bytes=8,
                           latency_ms=3.0, stall_at_s=1.5, stall_for_s=0.3, reset_at_s=2.5,
                           seed=7))
    assert DeviceSimConfig.from_json(config.to_json()) == config
    assert DeviceSimConfig.from_json("{}") == DeviceSimConfig()


@pytest.mark.parametrize(("text", "named"), [
    ('{"baudrate": "115200"}', "DeviceSimConfig.baudrate"),
    ('{"physics": 1}', "DeviceSimConfig.physics"),
    ('{"initial_ball": [0, 0]}', "DeviceSimConfig.initial_ball"),
    ('{"faults": {"seed": 1.5}}', "FaultConfig.seed"),
    ('{"faults": {"flip_rate": 2}}', "FaultConfig.flip_rate"),
    ('{"faults": 3}', "DeviceSimConfig.faults"),
    ('{"baud": 115200}', "unknown DeviceSimConfig field(s) ['baud']"),
    ('{"faults": {"rate": 0}}', "unknown FaultConfig field(s) ['rate']"),
    ("[1, 2]", "JSON object"),
    ("{", "not valid JSON"),
])
def test_a_bad_json_config_names_the_problem(text: str, named: str) -> None:
    with pytest.raises(ValueError) as caught:
        DeviceSimConfig.from_json(text)
    assert named in str(caught.value)


def test_every_field_has_an_option_with_its_docstring_as_help() -> None:
    parser = _parser()
    by_dest = {a.dest: a for a in parser._actions}
    for cls in (DeviceSimConfig, FaultConfig):
        for f in dataclasses.fields(cls):
            if f.name == "faults":
                continue
            assert f.name in by_dest, f.name
            assert by_dest[f.name].help and by_dest[f.name].option_strings, f.name
    assert by_dest["baudrate"].option_strings == ["--baud"]
    assert by_dest["physics"].option_strings == ["--no-physics"]
    assert "top speed" in by_dest["servo_speed_deg_per_s"].help


def test_the_options_give_the_config_and_change_a_json_config() -> None:
    assert parse_config([]) == DeviceSimConfig()
    config = parse_config(["--baud", "115200", "--no-physics", "--ball", "0.05", "0", "0", "0",
                           "--flip-rate", "0.01", "--seed", "3", "--uart-buffer", "0"])
    assert config == DeviceSimConfig(baudrate=115200, physics=False,
                                     initial_ball=(0.05, 0.0, 0.0, 0.0), uart_rx_buffer_bytes=0,
                                     faults=FaultConfig(flip_rate=0.01, seed=3))
    base = DeviceSimConfig(baudrate=57600, tick_hz=500.0,
                           faults=FaultConfig(drop_rate=0.1, latency_ms=5.0))
    changed = parse_config(["--config-json", base.to_json(), "--latency-ms", "1",
                            "--servo-frame-ms", "20"])
    assert changed == dataclasses.replace(
        base, servo_frame_ms=20.0, faults=FaultConfig(drop_rate=0.1, latency_ms=1.0))


def test_a_whole_number_for_a_float_field_is_a_float_as_on_the_command_line() -> None:
    faults = FaultConfig(latency_ms=2, stall_at_s=1)
    assert type(faults.latency_ms) is float and type(faults.stall_at_s) is float
    assert DeviceSimConfig.from_json('{"tick_hz": 500}').tick_hz.is_integer()
    assert type(DeviceSimConfig.from_json('{"tick_hz": 500}').tick_hz) is float


def test_start_device_sim_refuses_a_bad_config_before_starting_a_process() -> None:
    with pytest.raises(DeviceSimError, match="protocol_major"):
        start_device_sim(physics=False, protocol_major=300)
    with pytest.raises(DeviceSimError, match="backend"):
        start_device_sim(physics=False, backend="fpga")
