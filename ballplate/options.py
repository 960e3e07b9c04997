"""Command-line options declared on the fields of a config dataclass.

A field that a command takes as an option says how it is spelled in its ``metadata``
(:func:`option`); everything else comes from the field itself: the type and the default from its
declaration, the help from the docstring under it (:mod:`ballplate.fielddoc`).
:func:`add_options` puts the fields on a parser and :func:`config_from_args` builds the config
from what was parsed, so a field is declared once::

    baudrate: int = field(default=DEFAULT_BAUDRATE, metadata=option("--baud", lo=50, hi=4_000_000))
    \"\"\"Line speed (the firmware's default).\"\"\"

An option's ``dest`` is its flag's name (``--baud`` → ``args.baud``), so a namespace reads the
same as one of a hand-written parser.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from ballplate.command import bounded_float, bounded_int
from ballplate.fielddoc import field_help

__all__ = ["Option", "add_options", "config_from_args", "ms_to_s", "option"]

T = TypeVar("T")


def ms_to_s(value: float) -> float:
    """Milliseconds to seconds (an option given in ms for a field in s)."""
    return value / 1000


@dataclass(frozen=True)
class Option:
    """How a config field is spelled on the command line."""

    flag: str
    """The option, e.g. ``--baud``; its name without the dashes is the namespace's ``dest``."""
    lo: float | None = None
    """Smallest value accepted (numbers only; None: no lower bound)."""
    hi: float | None = None
    """Largest value accepted (numbers only; None: no upper bound)."""
    lo_open: bool = False
    """``lo`` itself is refused."""
    choices: tuple[str, ...] | None = None
    """The values accepted (None: any)."""
    negate: bool = False
    """For a field that defaults to True: a flag that sets it False (``--no-compare-sim``)."""
    from_flag: Callable[[Any], Any] | None = None
    """Turns the option's value into the field's (a unit, e.g. :func:`ms_to_s`); the field's
    default must then be None."""
    unit: str = ""
    """The unit the option is given in, shown in the help."""
    alias: str | None = None
    """An old spelling that keeps working but is not shown in the help."""
    const: Any = None
    """The value of the flag given without one (None: the flag needs a value)."""
    metavar: str | None = None
    """The value's name in the help."""
    group: str | None = None
    """Title of the help section the option is listed in (None: the parser's own)."""

    @property
    def dest(self) -> str:
        """The namespace attribute the option is parsed into."""
        return self.flag.lstrip("-").replace("-", "_")


def option(flag: str, **spelling: Any) -> dict[str, Option]:
    """A field's ``metadata`` that makes it the option ``flag`` (keywords: :class:`Option`'s)."""
    return {"option": Option(flag, **spelling)}


def _options(cls: type) -> list[tuple[dataclasses.Field[Any], Option]]:
    return [(f, f.metadata["option"]) for f in dataclasses.fields(cls) if "option" in f.metadata]


def _scalar(hint: Any) -> Any:
    """``int`` of ``int | None``; the hint itself otherwise."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _int(bound: float | None) -> int | None:
    return None if bound is None else int(bound)


def _range(opt: Option) -> str:
    def num(x: float) -> str:
        return str(int(x)) if float(x).is_integer() else f"{x:g}"

    unit = f" {opt.unit}" if opt.unit else ""
    if opt.lo is not None and opt.hi is not None:
        return f"{'>' if opt.lo_open else ''}{num(opt.lo)}..{num(opt.hi)}{unit}"
    if opt.lo is not None:
        return f"{'>' if opt.lo_open else '>='} {num(opt.lo)}{unit}"
    if opt.hi is not None:
        return f"<= {num(opt.hi)}{unit}"
    return f"in {opt.unit}" if opt.unit else ""


def _help(cls: type, f: dataclasses.Field[Any], opt: Option, default: Any) -> str:
    """The option's help: the field's docstring, its range, unit and default."""
    text = field_help(cls, f.name, None)
    if opt.negate:
        return f"turns off: {text}"
    span = _range(opt)
    notes = [span] if span else []
    if opt.const is not None:
        notes.append(f"{opt.flag} alone: {opt.const}")
    if default is not dataclasses.MISSING and default is not None and default is not False:
        notes.append(f"default: {default}")
    # field_help's text is escaped for argparse already; the notes are escaped here
    return f"{text} ({'; '.join(notes).replace('%', '%%')})" if notes else text


def add_options(parser: argparse.ArgumentParser, cls: type) -> None:
    """Add an option to ``parser`` for every field of the dataclass ``cls`` that has one, in the
    order of the fields; a field without a default is a required option.

    Raises:
        TypeError: a field's option does not fit its type or default (a programming error).
        KeyError: a field with an option has no docstring (its help).
    """
    hints = typing.get_type_hints(cls)
    groups: dict[str, argparse._ArgumentGroup] = {}
    for f, opt in _options(cls):
        target: Any = parser
        if opt.group is not None:
            if opt.group not in groups:
                groups[opt.group] = parser.add_argument_group(opt.group)
            target = groups[opt.group]
        kind = _scalar(hints[f.name])
        default = _default(f)
        kwargs: dict[str, Any] = {"dest": opt.dest, "help": _help(cls, f, opt, default)}
        if kind is bool:
            if default is not opt.negate:
                raise TypeError(f"{cls.__name__}.{f.name}: a flag sets a bool field that "
                                f"defaults to False (negate=True: one that defaults to True)")
            target.add_argument(opt.flag, action="store_true", **kwargs)
            continue
        if kind not in (int, float, str):
            raise TypeError(f"{cls.__name__}.{f.name}: no option for a field of type {kind!r}")
        if opt.from_flag is not None and default is not None:
            raise TypeError(f"{cls.__name__}.{f.name}: an option converted by from_flag needs "
                            f"the default None")
        parse: dict[str, Any] = {}
        bounded = opt.lo is not None or opt.hi is not None
        if kind is int:
            parse["type"] = bounded_int(_int(opt.lo), _int(opt.hi)) if bounded else int
        elif kind is float:  # always bounded_float: it refuses nan and inf
            parse["type"] = bounded_float(opt.lo, opt.hi, lo_open=opt.lo_open)
        if opt.choices is not None:
            parse["choices"] = opt.choices
        if opt.const is not None:
            parse.update(nargs="?", const=opt.const)
        if opt.metavar is not None:
            kwargs["metavar"] = opt.metavar
        if default is dataclasses.MISSING:
            if opt.alias is not None:  # argparse would still ask for the main spelling
                raise TypeError(f"{cls.__name__}.{f.name}: a required option has no alias")
            kwargs["required"] = True
        else:
            kwargs["default"] = default
        target.add_argument(opt.flag, **parse, **kwargs)
        if opt.alias is not None:
            target.add_argument(opt.alias, dest=opt.dest, default=argparse.SUPPRESS,
                                help=argparse.SUPPRESS, **parse)


def config_from_args(cls: type[T], args: argparse.Namespace, **given: Any) -> T:
    """The config ``cls`` from a namespace parsed with :func:`add_options`; ``given`` sets
    fields directly (those without an option, or ones a command decides itself).

    Raises:
        ValueError: the config refuses the values (its own checks).
    """
    values = dict(given)
    for f, opt in _options(cls):
        if f.name in given:
            continue
        value = getattr(args, opt.dest)
        if opt.negate:
            value = not value
        elif opt.from_flag is not None and value is not None:
            value = opt.from_flag(value)
        values[f.name] = value
    return cls(**values)
