"""Command options from config dataclasses (``ballplate.options``): the config is the one
declaration of a command's fields, its options and their help come from it."""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass, field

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
