"""Every option of every command explains itself in ``--help``."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


class _Parsed(BaseException):
    """Raised instead of parsing, carrying the parser a command built."""

    def __init__(self, parser: argparse.ArgumentParser) -> None:
        super().__init__(parser.prog)
        self.parser = parser


def _parser_of(entry_point: str, monkeypatch: pytest.MonkeyPatch) -> argparse.ArgumentParser:
    module_name, func_name = entry_point.split(":")
    main = getattr(importlib.import_module(module_name), func_name)

    def capture(self: argparse.ArgumentParser, *args: object, **kwargs: object) -> None:
        raise _Parsed(self)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    monkeypatch.setattr(argparse.ArgumentParser, "parse_known_args", capture)
    with pytest.raises(_Parsed) as caught:
        main([])
    return caught.value.parser


def _undocumented(parser: argparse.ArgumentParser, prefix: str) -> list[str]:
    missing = []
    for action in parser._actions:
        if action.help == argparse.SUPPRESS:
            continue  # a hidden alias of a documented option
        name = "/".join(action.option_strings) or action.dest
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for command, sub in action.choices.items():
                if not helps.get(command):
                    missing.append(f"{prefix} {command} (the subcommand)")
                missing += _undocumented(sub, f"{prefix} {command}")
        elif not (action.help and action.help.strip()):
            missing.append(f"{prefix} {name}")
    return missing


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_every_option_has_help_text(script: str, monkeypatch: pytest.MonkeyPatch) -> None:
    parser = _parser_of(SCRIPTS[script], monkeypatch)
    assert parser.description, f"{script} has no description"
    assert _undocumented(parser, script) == []


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_help_prints(script: str, capsys: pytest.CaptureFixture[str]) -> None:
    module_name, func_name = SCRIPTS[script].split(":")
    main = getattr(importlib.import_module(module_name), func_name)
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    assert "usage:" in capsys.readouterr().out


# The ``python -m`` commands that are no console script (issue 20: they end through
# ``ballplate.command.run_command`` too).
MODULE_COMMANDS = ["ballplate.training.compare:main", "ballplate.training.residual:main",
                   "ballplate.simulated.avr:main", "ballplate.firmware_protocol.vectors:main"]


@pytest.mark.parametrize("entry_point", MODULE_COMMANDS)
def test_every_option_of_the_module_commands_has_help_text(
        entry_point: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = _parser_of(entry_point, monkeypatch)
    assert parser.description, f"{entry_point} has no description"
    assert _undocumented(parser, entry_point) == []
    monkeypatch.undo()
    module_name, func_name = entry_point.split(":")
    with pytest.raises(SystemExit) as exit_:
        getattr(importlib.import_module(module_name), func_name)(["--help"])
    assert exit_.value.code == 0
    assert "usage: python -m ballplate." in capsys.readouterr().out
