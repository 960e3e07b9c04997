"""Checks shared by the configuration dataclasses: errors name the field and the bad value."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["check_field_types", "describe", "is_number", "range_text", "require_positive",
           "require_range"]


def is_number(value: Any) -> bool:
    """True for a real number given as a number: ``True``/``False`` (Python ints) and strings
    such as ``"0.5"`` (a quoted number in a config file) are not numbers here."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def describe(value: Any) -> str:
    """``value`` for an error message, with a hint where its type is the likely mistake."""
    if isinstance(value, str):
        return f"{value!r} (a string: write numbers and true/false without quotes)"
    if isinstance(value, bool):
        return f"{value!r} (a boolean, not a number)"
    return repr(value)


def require_positive(owner: str, **values: float) -> None:
    """Raise ``ValueError`` naming ``owner.field`` for any value that is not a finite number > 0."""
    for name, value in values.items():
        require_range(owner, name, value, lo=0, lo_open=True)


def range_text(*, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
               hi_open: bool = False, integer: bool = False, unit: str = "") -> str:
    """What :func:`require_range` asks for, as its messages say it.

    ``"a positive finite number"``, ``"a finite number >= 0"``, ``"a number in (0, 1]"``,
    ``"an integer in [1, 10]"``, ``"a number in [0, 0.1] s"``: the bounds as written in the
    code (``repr``-short, ``{:g}``), open ends in round brackets, the unit after the range.
    """
    kind = "integer" if integer else "number"
    article = "an" if integer else "a"
    finite = "" if integer else "finite "
    tail = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return (f"{article} {kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}"
                f"{')' if hi_open else ']'}{tail}")
    if lo is not None:
        if lo == 0 and lo_open:
            return f"a positive {finite}{kind}{tail}"
        return f"{article} {finite}{kind} {'>' if lo_open else '>='} {lo:g}{tail}"
    if hi is not None:
        return f"{article} {finite}{kind} {'<' if hi_open else '<='} {hi:g}{tail}"
    return f"{article} {finite}{kind}{tail}"


def require_range(owner: str, name: str, value: Any, *, lo: float | None = None,
                  hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
                  integer: bool = False, unit: str = "",
                  error: Callable[[str], Exception] = ValueError) -> None:
    """Raise ``error`` naming ``owner.name`` (``name`` alone for an empty owner) and the bad value
    unless ``value`` is a finite number (an integer with ``integer``) within the bounds.

    ``lo``/``hi`` are inclusive unless ``lo_open``/``hi_open``; ``None`` leaves that side open.
    A boolean or a string is never a number here (:func:`is_number`), NaN and infinities are
    never in range. The message reads ``"PIDConfig.ki_rad_per_ms must be a finite number >= 0,
    got -1.0"`` (:func:`range_text`).

    Raises:
        ValueError: (or ``error``) when ``value`` is out of range or not a number.
    """
    if integer:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    else:
        ok = is_number(value) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        what = range_text(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, integer=integer,
                          unit=unit)
        field = f"{owner}.{name}" if owner else name
        raise error(f"{field} must be {what}, got {describe(value)}")


def check_field_types(obj: Any) -> None:
    """Check every field of the dataclass instance ``obj`` against its annotation.

    Checked: ``bool``, ``int``, ``float``, ``str``, ``X | None``, ``tuple[X, ...]``, fixed tuples
    such as ``tuple[float, float]`` (lists accepted, as a JSON or TOML file gives them) and
    ``dict``; other annotations (nested configs) are left to their own checks. A number is never
    a string or a boolean, an integer field takes no float and a switch only ``True``/``False``.

    Raises:
        ValueError: naming ``Owner.field``, what it must be and what it got.
    """
    owner = type(obj).__name__
    hints = _type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        expected = _mismatch(hints.get(f.name), value)
        if expected is not None:
            raise ValueError(f"{owner}.{f.name} must be {expected}, got {describe(value)}")


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


_SCALARS: dict[Any, tuple[str, Any]] = {
    bool: ("true or false", lambda v: isinstance(v, bool)),
    int: ("an integer", lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool)),
    float: ("a number", is_number),
    str: ("a string", lambda v: isinstance(v, str)),
}


def _mismatch(hint: Any, value: Any) -> str | None:
    """What ``value`` should have been under ``hint``, or None when it fits (or is unchecked)."""
    if hint in _SCALARS:
        text, fits = _SCALARS[hint]
        return None if fits(value) else text
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            inner = _mismatch(options[0], value)
            return None if inner is None else f"{inner} or None"
        return None
    if origin is tuple:
        if not isinstance(value, (tuple, list)):
            return _tuple_text(args)
        if len(args) == 2 and args[1] is Ellipsis:
            ok = all(_mismatch(args[0], v) is None for v in value)
        else:
            ok = len(value) == len(args) and all(
                _mismatch(a, v) is None for a, v in zip(args, value, strict=True))
        return None if ok else _tuple_text(args)
    if origin is dict or hint is dict:
        return None if isinstance(value, Mapping) else "a table (mapping)"
    return None


def _tuple_text(args: tuple[Any, ...]) -> str:
    if len(args) == 2 and args[1] is Ellipsis:
        return f"a list of {_SCALARS.get(args[0], ('values', None))[0].split(' ', 1)[-1]}s"
    if len(args) == 2 and args[0] is args[1] is float:
        return "a (min, max) pair of numbers"
    return f"a list of {len(args)} values"
