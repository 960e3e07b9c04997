"""Command-line options from the fields of a config dataclass: the one generator every
``ballplate-*`` command uses.

A config field is declared once; its option comes from it: the type and the default from the
declaration, the help from the docstring under it (:mod:`ballplate.fielddoc`), and, where the
option is not simply ``--field-name``, its spelling from the field's ``metadata``
(:func:`option`)::

    baudrate: int = field(default=DEFAULT_BAUDRATE, metadata=option("--baud", lo=50, hi=4_000_000))
    \"\"\"Line speed (the firmware's default).\"\"\"

:func:`add_options` puts the fields on a parser and :func:`config_from_args` builds the config
back from what was parsed. What a field's type becomes:

========================  ==================================================================
``int``, ``float``        a number (``lo``/``hi``: its range, shown in the help with ``unit``;
                          a float is always finite)
``str``                   the text (``choices``: the values accepted)
``bool``                  ``--flag`` for a field that defaults to False, ``--no-flag``
                          (``negate``) for one that defaults to True, ``--flag/--no-flag``
                          (``pair``; every field without a spelling of its own)
``X | None``              X; with ``only_given`` a number may also be ``none``
``tuple[X, ...]``         one comma-separated value (``--seeds 0,1,2``; empty: ``()``)
``tuple[X, X, X]``        that many values (``--ball 0.05 0 0 0``)
``dict[str, ...]``        a JSON object
a dataclass               a help section of its own fields (its title the field's name)
========================  ==================================================================

Two ways to read a command line:

- every option has its default in the namespace and :func:`config_from_args` builds the whole
  config (``ballplate-deploy``, ``ballplate-demo``);
- ``only_given``: an option is in the namespace only when given, and it overrides a base config
  (a config file, ``--config-json``): :func:`config_from_args` with ``base=``, or
  :func:`given_values` for a plain dict (``ballplate-train``, ``ballplate-device-sim``).

With ``every_field`` a field without :func:`option` metadata is an option too, spelled
``--field-name``; without it only the fields that carry one are. An option's ``dest`` is its
flag's name (``--baud`` → ``args.baud``), so a namespace reads the same as one of a
hand-written parser; with ``only_given`` it is the field's name (``args.baudrate``), so that
what was given reads as the part of a config it changes. The dests of a nested config's fields
are theirs too, so the names must not repeat. The functions that read a namespace take the same
``every_field`` and ``only_given`` as :func:`add_options` was given. A child process gets a
config as JSON, not as a command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, TypeVar

from ballplate.command import bounded_float, bounded_int
from ballplate.fielddoc import field_docs, field_help

__all__ = ["Option", "add_options", "config_from_args", "given_values", "ms_to_s", "option"]

T = TypeVar("T")

Parser = argparse.ArgumentParser | argparse._ArgumentGroup


def ms_to_s(value: float) -> float:
    """Milliseconds to seconds (an option given in ms for a field in s)."""
    return value / 1000


@dataclass(frozen=True)
class Option:
    """How a config field is spelled on the command line."""

    flag: str
    """The option, e.g. ``--baud``."""
    lo: float | None = None
    """Smallest value accepted (numbers, and each item of a tuple of numbers; None: no lower
    bound)."""
    hi: float | None = None
    """Largest value accepted (numbers only; None: no upper bound)."""
    lo_open: bool = False
    """``lo`` itself is refused."""
    choices: tuple[str, ...] | None = None
    """The values accepted (None: any)."""
    negate: bool = False
    """For a field that defaults to True: a flag that sets it False (``--no-compare-sim``)."""
    pair: bool = False
    """For a bool field: ``--flag`` sets it True and ``--no-flag`` False."""
    from_flag: Callable[[Any], Any] | None = None
    """Turns the option's value into the field's (a unit, e.g. :func:`ms_to_s`); the field's
    default must then be None."""
    unit: str = ""
    """The unit the option is given in, shown in the help."""
    alias: str | None = None
    """An old spelling that keeps working but is not shown in the help."""
    const: Any = None
    """The value of the flag given without one (None: the flag needs a value)."""
    metavar: str | tuple[str, ...] | None = None
    """The value's name in the help (a tuple: one name per value of a fixed-length tuple)."""
    group: str | None = None
    """Title of the help section the option is listed in (None: the parser's own, or its
    nested config's)."""


def option(flag: str, **spelling: Any) -> dict[str, Option]:
    """A field's ``metadata`` that makes it the option ``flag`` (keywords: :class:`Option`'s)."""
    return {"option": Option(flag, **spelling)}


# ----------------------------------------------------------------------------- the fields
@dataclass(frozen=True)
class _Entry:
    """One option of a config: the field it sets and where that field lives."""

    owner: type
    """The dataclass that declares the field."""
    field: dataclasses.Field[Any]
    hint: Any
    """The field's type, resolved (``typing.get_type_hints``)."""
    opt: Option
    path: tuple[str, ...]
    """Names of the nested configs above the field (empty: a field of the config itself)."""
    group: str | None
    """Help section of a nested config (its path, dotted)."""

    def dest(self, only_given: bool) -> str:
        """The namespace attribute the option is parsed into: the flag's name, or with
        ``only_given`` the field's."""
        return self.field.name if only_given else self.opt.flag.lstrip("-").replace("-", "_")


def _walk(cls: type, every_field: bool, path: tuple[str, ...] = ()) -> Iterator[_Entry]:
    """The options of ``cls`` in the order of its fields, then its nested configs'.

    Raises:
        TypeError: ``cls`` is not a dataclass.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    nested = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if "option" in f.metadata:
            yield _Entry(cls, f, hint, f.metadata["option"], path,
                         ".".join(path) if path else None)
        elif dataclasses.is_dataclass(hint) and isinstance(hint, type):
            if every_field or any(_walk(hint, False)):
                nested.append((f.name, hint))
        elif every_field:
            yield _Entry(cls, f, hint, Option("--" + f.name.replace("_", "-"),
                                              pair=_scalar(hint) is bool), path,
                         ".".join(path) if path else None)
    for name, hint in nested:  # after the config's own fields, as their help sections come
        yield from _walk(hint, every_field, (*path, name))


def _scalar(hint: Any) -> Any:
    """``int`` of ``int | None``; the hint itself otherwise."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


def _optional(hint: Any) -> bool:
    return (typing.get_origin(hint) in (typing.Union, types.UnionType)
            and type(None) in typing.get_args(hint))


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


# ----------------------------------------------------------------------------- the values
def _int(bound: float | None) -> int | None:
    return None if bound is None else int(bound)


def _number_parser(kind: type, opt: Option) -> Callable[[str], Any]:
    """argparse ``type=`` of one number or text of the field (a float is always finite)."""
    if kind is int:
        return bounded_int(_int(opt.lo), _int(opt.hi))
    if kind is float:
        return bounded_float(opt.lo, opt.hi, lo_open=opt.lo_open)
    return str


def _or_none(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """``parse``, or None for ``none`` (an optional number over a base that may hold one)."""
    def parse_or_none(text: str) -> Any:
        return None if text.strip().lower() in ("none", "") else parse(text)
    parse_or_none.__name__ = f"{parse.__name__} or none"
    return parse_or_none


def _comma_list(parse: Callable[[str], Any]) -> Callable[[str], tuple[Any, ...]]:
    """A comma-separated tuple of what ``parse`` reads (empty items skipped: ``""`` is ``()``)."""
    def parse_list(text: str) -> tuple[Any, ...]:
        return tuple(parse(item.strip()) for item in text.split(",") if item.strip())
    parse_list.__name__ = f"comma-separated {parse.__name__}"
    return parse_list


def _json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not JSON ({exc.msg})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"{text!r} is not a JSON object ({{\"key\": value}})")
    return value


def _item_kind(e: _Entry, kinds: tuple[Any, ...]) -> type:
    items = {k for k in kinds if k is not Ellipsis}
    if len(items) != 1 or next(iter(items)) not in (int, float, str):
        raise TypeError(f"{e.owner.__name__}.{e.field.name}: a tuple option needs items of "
                        f"one type, int, float or str (got {kinds!r})")
    return next(iter(items))


def _shown(value: Any, fixed_tuple: bool) -> str:
    if isinstance(value, tuple):
        return "empty" if not value else (" " if fixed_tuple else ",").join(map(str, value))
    if isinstance(value, dict):
        return json.dumps(value)
    return "empty" if value == "" else str(value)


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


def _help(e: _Entry, default: Any, fixed_tuple: bool, only_given: bool) -> str:
    """The option's help: the field's docstring, its range, unit and default."""
    text = field_help(e.owner, e.field.name, None)
    opt = e.opt
    if opt.negate:
        return f"turns off: {text}"
    span = _range(opt)
    notes = [span] if span else []
    if opt.const is not None:
        notes.append(f"{opt.flag} alone: {opt.const}")
    if only_given and _optional(e.hint) and _scalar(e.hint) in (int, float):
        notes.append("none: unset")
    shown = default is not dataclasses.MISSING and default is not None and (
        default is not False or opt.pair)
    # a pair parsed with its default in the namespace gets argparse's own "(default: ...)"
    if shown and not (opt.pair and not only_given):
        notes.append(f"default: {_shown(default, fixed_tuple)}")
    # field_help's text is escaped for argparse already; the notes are escaped here
    return f"{text} ({'; '.join(notes).replace('%', '%%')})" if notes else text


# ----------------------------------------------------------------------------- the parser
def _add(target: Parser, e: _Entry, only_given: bool) -> None:
    """Put the option of one field on ``target``.

    Raises:
        TypeError: the option does not fit the field's type or default.
    """
    opt, f, name = e.opt, e.field, f"{e.owner.__name__}.{e.field.name}"
    kind = _scalar(e.hint)
    default = _default(f)
    origin = typing.get_origin(kind)
    fixed_tuple = origin is tuple and Ellipsis not in typing.get_args(kind)
    kwargs: dict[str, Any] = {"dest": e.dest(only_given),
                              "help": _help(e, default, fixed_tuple, only_given)}
    if only_given:
        kwargs["default"] = argparse.SUPPRESS
    if kind is bool:
        if opt.pair:
            kwargs.setdefault("default", default)
            target.add_argument(opt.flag, action=argparse.BooleanOptionalAction, **kwargs)
            return
        if default is not opt.negate:
            raise TypeError(f"{name}: a flag sets a bool field that defaults to False "
                            f"(negate=True: one that defaults to True; pair=True: both)")
        target.add_argument(opt.flag, action="store_true", **kwargs)
        return
    if opt.negate or opt.pair:
        raise TypeError(f"{name}: negate and pair are for bool fields")
    parse: dict[str, Any] = {}
    if origin is tuple:
        item = _number_parser(_item_kind(e, typing.get_args(kind)), opt)
        if fixed_tuple:
            parse.update(type=item, nargs=len(typing.get_args(kind)))
        else:
            parse["type"] = _comma_list(item)
    elif origin is dict or kind is dict:
        parse["type"] = _json_object
    elif kind in (int, float, str):
        parse["type"] = _number_parser(kind, opt)
        if only_given and _optional(e.hint) and kind in (int, float):
            parse["type"] = _or_none(parse["type"])
    else:
        raise TypeError(f"{name}: no option for a field of type {kind!r}")
    if opt.from_flag is not None and default is not None:
        raise TypeError(f"{name}: an option converted by from_flag needs the default None")
    if opt.choices is not None:
        parse["choices"] = opt.choices
    if opt.const is not None:
        parse.update(nargs="?", const=opt.const)
    if opt.metavar is not None:
        kwargs["metavar"] = opt.metavar
    elif opt.choices is None:  # the flag's name, not the field's: --period-ms PERIOD_MS
        kwargs["metavar"] = opt.flag.lstrip("-").replace("-", "_").upper()
    if default is dataclasses.MISSING and not only_given:
        if opt.alias is not None:  # argparse would still ask for the main spelling
            raise TypeError(f"{name}: a required option has no alias")
        kwargs["required"] = True
    elif not only_given:
        kwargs["default"] = default
    target.add_argument(opt.flag, **parse, **kwargs)
    if opt.alias is not None:
        target.add_argument(opt.alias, dest=e.dest(only_given), default=argparse.SUPPRESS,
                            help=argparse.SUPPRESS, **parse)


def add_options(parser: Parser, cls: type, *, every_field: bool = False,
                only_given: bool = False) -> None:
    """Add an option to ``parser`` for every field of the dataclass ``cls`` that has one
    (``every_field``: every field), in the order of the fields, a nested config's in a help
    section of its own. A field without a default is a required option, unless ``only_given``:
    then an option is in the namespace only when it is given (it overrides a base config).

    Raises:
        TypeError: a field's option does not fit its type or default, or two options share a
            name (a programming error).
        KeyError: a field with an option has no docstring (its help).
    """
    groups: dict[str, Parser] = {}
    seen: dict[str, str] = {}
    for e in _walk(cls, every_field):
        where = f"{e.owner.__name__}.{e.field.name}"
        dest = e.dest(only_given)
        if dest in seen:
            raise TypeError(f"{where}: {e.opt.flag} would be parsed into {dest!r}, "
                            f"which is {seen[dest]}'s (nested fields' names must differ)")
        seen[dest] = where
        title = e.opt.group or e.group
        target = parser
        if title is not None:
            if title not in groups:
                description = _nested_doc(cls, e.path) if e.group == title else None
                groups[title] = parser.add_argument_group(title, description)
            target = groups[title]
        _add(target, e, only_given)


def _nested_doc(cls: type, path: tuple[str, ...]) -> str | None:
    """The docstring of the nested config field at ``path`` (the help section's description)."""
    owner = cls
    for name in path[:-1]:
        owner = typing.get_type_hints(owner)[name]
    return field_docs(owner).get(path[-1])


def _value(e: _Entry, args: argparse.Namespace, only_given: bool) -> Any:
    value = getattr(args, e.dest(only_given))
    if isinstance(value, list):  # the values of a fixed-length tuple (nargs=N)
        value = tuple(value)
    if e.opt.negate:
        return not value
    if e.opt.from_flag is not None and value is not None:
        return e.opt.from_flag(value)
    return value


def given_values(cls: type, args: argparse.Namespace, *, every_field: bool = False,
                 only_given: bool = False) -> dict[str, Any]:
    """``{field name: value}`` of the options of ``cls`` that ``args`` holds (with
    ``only_given``: those given), a nested config's as a dict of its own; ``every_field`` and
    ``only_given`` as :func:`add_options` was given them."""
    values: dict[str, Any] = {}
    for e in _walk(cls, every_field):
        if not hasattr(args, e.dest(only_given)):
            continue
        inner = values
        for name in e.path:
            inner = inner.setdefault(name, {})
        inner[e.field.name] = _value(e, args, only_given)
    return values


def _build(cls: type[T], base: T | None, values: dict[str, Any]) -> T:
    """``base`` (None: the defaults of ``cls``) with ``values`` replaced, nested configs too."""
    hints = typing.get_type_hints(cls)
    nested = {}
    for name, value in values.items():
        if isinstance(value, dict) and dataclasses.is_dataclass(hints[name]):
            inner = getattr(base, name) if base is not None else None
            nested[name] = _build(hints[name], inner, value)
    values = {**values, **nested}
    if base is None:
        return cls(**values)
    return dataclasses.replace(base, **values)


def config_from_args(cls: type[T], args: argparse.Namespace, *, base: T | None = None,
                     every_field: bool = False, only_given: bool = False, **given: Any) -> T:
    """The config ``cls`` from a namespace parsed with :func:`add_options` (the same
    ``every_field`` and ``only_given``): ``base`` (None: the defaults) with the options' values
    in place; ``given`` sets fields directly (those without an option, or ones a command decides
    itself).

    Raises:
        ValueError: the config refuses the values (its own checks).
    """
    values = given_values(cls, args, every_field=every_field, only_given=only_given)
    for name in given:
        values.pop(name, None)
    return _build(cls, base, {**values, **given})
