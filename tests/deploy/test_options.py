"""Command options from config dataclasses (``ballplate.options``): the config is the one
declaration of a command's fields, its options and their help come from it."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

import pytest

from ballplate.deploy.cli import DeployConfig
from ballplate.deploy.cli import _parser as deploy_parser
from ballplate.fielddoc import field_docs
from ballplate.options import add_options, config_from_args, ms_to_s, option
from ballplate.simulated.demo import DemoConfig
from ballplate.simulated.demo import _parser as demo_parser


@dataclass
class _Example:
    """A config for the tests."""

    name: str = field(metadata=option("--name"))
    """A required name."""
    count: int = field(default=3, metadata=option("--count", lo=1, hi=10, alias="--number"))
    """How many, 100 % of them."""
    period_s: float | None = field(default=None, metadata=option(
        "--period-ms", lo=1.0, hi=100.0, unit="ms", from_flag=ms_to_s, group="timing"))
    """A period."""
    enabled: bool = field(default=True, metadata=option("--no-enabled", negate=True))
    """Whether it is on."""
    verbose: bool = field(default=False, metadata=option("--verbose"))
    """Talk more."""
    port: int | None = field(default=None, metadata=option("--port", const=80, metavar="N"))
    """A port."""
    hidden: float = 1.5
    """Not an option."""


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_options(p, _Example)
    return p.parse_args(argv)


def test_options_build_the_config_back() -> None:
    cfg = config_from_args(_Example, _parse(["--name", "a"]))
    assert cfg == _Example(name="a")
    cfg = config_from_args(_Example, _parse(["--name", "b", "--number", "10", "--period-ms",
                                             "20", "--no-enabled", "--verbose", "--port"]),
                           hidden=2.0)
    assert cfg == _Example(name="b", count=10, period_s=0.02, enabled=False, verbose=True,
                           port=80, hidden=2.0)
    assert config_from_args(_Example, _parse(["--name", "c", "--port", "8"])).port == 8


@pytest.mark.parametrize("argv", [[], ["--name", "a", "--count", "0"],
                                  ["--name", "a", "--count", "2.5"],
                                  ["--name", "a", "--period-ms", "nan"],
                                  ["--name", "a", "--hidden", "2"]])
def test_options_refuse_what_the_field_does_not_take(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        _parse(argv)
    assert caught.value.code == 2


def test_help_comes_from_the_docstrings() -> None:
    p = argparse.ArgumentParser()
    add_options(p, _Example)
    text = p.format_help()
    assert "--number" not in text and "--hidden" not in text
    assert "How many, 100 % of them. (1..10; default: 3)" in " ".join(text.split())
    assert "A period. (1..100 ms)" in " ".join(text.split())
    assert "timing:" in text


def test_an_option_that_does_not_fit_its_field_is_a_programming_error() -> None:
    @dataclass
    class Bad:
        on: bool = field(default=True, metadata=option("--on"))
        """Always on."""

    @dataclass
    class Renamed:
        path: str = field(metadata=option("--path", alias="--file"))
        """Required."""

    for cls in (Bad, Renamed):
        with pytest.raises(TypeError, match=f"{cls.__name__}\\."):
            add_options(argparse.ArgumentParser(), cls)


@pytest.mark.parametrize("cls", [DemoConfig, DeployConfig])
def test_every_option_of_the_commands_is_a_documented_field(cls: type) -> None:
    docs = field_docs(cls)
    with_option = [f.name for f in dataclasses.fields(cls) if "option" in f.metadata]
    assert with_option and all(name in docs for name in with_option)


def test_the_deploy_config_from_the_command_line() -> None:
    args = deploy_parser().parse_args(["--port", "/dev/ttyUSB0", "--calibration", "rig.json",
                                       "--period-ms", "10", "--tilt-limit-deg", "10",
                                       "--duration", "5", "--view"])
    cfg = config_from_args(DeployConfig, args)
    assert cfg == DeployConfig(port="/dev/ttyUSB0", calibration="rig.json", period_s=0.01,
                               tilt_limit_rad=math.radians(10), duration_s=5.0, view_port=8765)
    assert args.baud == cfg.baudrate and args.out == cfg.out_dir == "runs/deploy"


def test_the_demo_config_from_the_command_line() -> None:
    args = demo_parser().parse_args(["--controller", "pid", "--period-ms", "10",
                                     "--no-compare-sim", "--device-default-physics",
                                     "--episodes", "3"])
    cfg = config_from_args(DemoConfig, args)
    assert cfg == DemoConfig(controller="pid", period_s=0.01, compare_sim=False,
                             scenario_physics=False, episodes=3)
    assert config_from_args(DemoConfig, demo_parser().parse_args([])) == DemoConfig()


# ----------------------------------------------------------------------------- every field
@dataclass
class _Inner:
    """A nested config."""

    rate: float = 0.0
    """A rate."""
    limit_m: float | None = None
    """A limit."""


@dataclass
class _Whole:
    """A config whose every field is an option."""

    sizes: tuple[int, ...] = (4, 4)
    """Layer widths."""
    start: tuple[float, float] | None = field(default=None, metadata=option(
        "--start", metavar=("X", "Y")))
    """A start point."""
    extra: dict[str, Any] = field(default_factory=dict)
    """More keywords."""
    fast: bool = False
    """Go fast."""
    count: int = field(default=2, metadata=option("--count", lo=1, hi=9))
    """How many."""
    inner: _Inner = field(default_factory=_Inner)
    """The nested part."""


def _whole(argv: list[str], only_given: bool = False) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_options(p, _Whole, every_field=True, only_given=only_given)
    return p.parse_args(argv)


def test_every_field_with_nested_groups_tuples_and_json() -> None:
    assert config_from_args(_Whole, _whole([]), every_field=True) == _Whole()
    cfg = config_from_args(_Whole, _whole(
        ["--sizes", "8,16,", "--start", "0.5", "-1", "--extra", '{"a": [1]}', "--fast",
         "--count", "9", "--rate", "0.25", "--limit-m", "2"]), every_field=True)
    assert cfg == _Whole(sizes=(8, 16), start=(0.5, -1.0), extra={"a": [1]}, fast=True,
                         count=9, inner=_Inner(rate=0.25, limit_m=2.0))
    assert config_from_args(_Whole, _whole(["--sizes", ""]), every_field=True).sizes == ()
    assert config_from_args(_Whole, _whole(["--no-fast"]), every_field=True).fast is False


@pytest.mark.parametrize("argv", [["--sizes", "8,x"], ["--start", "1"], ["--start", "1", "nan"],
                                  ["--extra", "[1]"], ["--extra", "{"], ["--count", "10"],
                                  ["--rate", "inf"], ["--limit-m", "none"]])
def test_every_field_refuses_what_the_field_does_not_take(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        _whole(argv)
    assert caught.value.code == 2


def test_only_given_options_override_a_base_and_may_unset_an_optional_number() -> None:
    base = _Whole(sizes=(1,), fast=True, inner=_Inner(rate=0.5, limit_m=3.0))
    args = _whole(["--no-fast", "--limit-m", "none", "--count", "3"], only_given=True)
    assert sorted(vars(args)) == ["count", "fast", "limit_m"]
    changed = _Whole(sizes=(1,), fast=False, count=3, inner=_Inner(rate=0.5, limit_m=None))
    assert config_from_args(_Whole, args, base=base, every_field=True,
                            only_given=True) == changed
    from ballplate.options import given_values

    assert given_values(_Whole, args, every_field=True, only_given=True) == {
        "fast": False, "count": 3, "inner": {"limit_m": None}}
    assert config_from_args(_Whole, _whole([], only_given=True), base=base,
                            every_field=True, only_given=True) == base


def test_every_field_help_names_the_nested_section_the_ranges_and_the_defaults() -> None:
    p = argparse.ArgumentParser()
    add_options(p, _Whole, every_field=True, only_given=True)
    text = " ".join(p.format_help().split())
    assert "inner: The nested part." in text
    assert "Layer widths. (default: 4,4)" in text
    assert "How many. (1..9; default: 2)" in text
    assert "A limit. (none: unset)" in text
    assert "--fast, --no-fast Go fast. (default: False)" in text
    assert "--start X Y" in text


def test_two_options_into_one_name_are_a_programming_error() -> None:
    @dataclass
    class Clash:
        rate: float = 1.0
        """Outer rate."""
        inner: _Inner = field(default_factory=_Inner)
        """Holds another rate."""

    with pytest.raises(TypeError, match="Clash.rate"):
        add_options(argparse.ArgumentParser(), Clash, every_field=True)


def _argv_of(parser: argparse.ArgumentParser, values: dict[str, Any]) -> list[str]:
    """The command line that sets ``values`` ({dest: value}), written from the parser's own
    actions (a test helper: commands never turn a config back into options)."""
    by_dest = {a.dest: a for a in parser._actions if a.option_strings
               and a.help != argparse.SUPPRESS}
    argv: list[str] = []
    for dest, value in values.items():
        action = by_dest[dest]
        flag = action.option_strings[0]
        if isinstance(action, argparse.BooleanOptionalAction):
            argv.append(flag if value else action.option_strings[1])
        elif action.nargs == 0:
            argv.append(flag)
        elif isinstance(value, tuple) and isinstance(action.nargs, int):
            argv += [flag, *map(str, value)]
        elif isinstance(value, tuple):
            argv += [flag, ",".join(map(str, value))]
        elif isinstance(value, dict):
            argv += [flag, json.dumps(value)]
        else:
            argv += [flag, str(value)]
    return argv


def test_the_training_config_round_trips_through_its_options() -> None:
    from ballplate.training.cli import _parser as train_parser
    from ballplate.training.cli import config_from_args as train_config
    from ballplate.training.config import SACConfig

    changed = SACConfig(seed=3, seeds=(1, 2), env_kwargs={"reward": {"precision_bonus": 0.5}},
                        hidden_sizes=(64, 32), target_entropy=-3.5, mirror_augmentation=True,
                        compile=False, gamma=0.9, run_name="x", eval_scenarios="edge")
    values = {f.name: getattr(changed, f.name) for f in dataclasses.fields(SACConfig)}
    parser = train_parser()
    assert train_config(parser.parse_args(_argv_of(parser, values))) == changed
    assert train_config(parser.parse_args([])) == SACConfig()
    # a flag overrides the file; ``none`` unsets an optional number the file set
    assert train_config(parser.parse_args(["--target-entropy", "none", "--compile"]),
                        {"target_entropy": -2.0, "compile": False}) == SACConfig()


def test_the_device_sim_config_round_trips_through_its_options() -> None:
    from ballplate.simulated.device_sim import DeviceSimConfig, FaultConfig
    from ballplate.simulated.device_sim.__main__ import _parser as sim_parser
    from ballplate.simulated.device_sim.__main__ import parse_config

    changed = DeviceSimConfig(
        baudrate=57600, backend="python", tick_hz=500.0, physics=False, link_path="/tmp/l",
        initial_ball=(0.01, -0.02, 0.1, 0.0), protocol_major=2, servo_frame_ms=20.0,
        faults=FaultConfig(drop_rate=0.1, latency_ms=3.0, stall_at_s=1.5, seed=7))
    values = {f.name: getattr(changed, f.name) for f in dataclasses.fields(DeviceSimConfig)
              if f.name != "faults" and getattr(changed, f.name) is not None}
    values.update({f.name: getattr(changed.faults, f.name)
                   for f in dataclasses.fields(FaultConfig)
                   if getattr(changed.faults, f.name) is not None})
    values["physics"] = True  # --no-physics: given, it turns physics off
    assert parse_config(_argv_of(sim_parser(), values)) == changed
    assert parse_config(["--config-json", changed.to_json(), "--stall-at-s", "none"]) == \
        dataclasses.replace(changed, faults=dataclasses.replace(changed.faults, stall_at_s=None))


def test_the_device_sim_help_has_a_section_for_the_faults() -> None:
    from ballplate.simulated.device_sim.__main__ import _parser as sim_parser

    text = " ".join(sim_parser().format_help().split())
    assert "faults: Injected faults." in text
    assert "--ball X_M Y_M VX_MPS VY_MPS" in text
    assert "--no-physics turns off: Simulate the plate and ball" in text
    assert "--backend {python,avr}" in text


def test_the_training_help_shows_tuples_optional_numbers_and_switch_pairs() -> None:
    from ballplate.training.cli import _parser as train_parser

    text = " ".join(train_parser().format_help().split())
    assert "SAC configuration (override the config file):" in text
    assert "--hidden-sizes HIDDEN_SIZES" in text and "(default: 256,256)" in text
    assert "--target-entropy TARGET_ENTROPY" in text and "(none: unset)" in text
    assert "--compile, --no-compile" in text
