"""How every ``ballplate-*`` command ends: one line on stderr and an exit code, never a traceback
for a user's mistake.

Exit codes (the same for every command):

- ``0`` (:data:`EXIT_OK`): done;
- ``1`` (:data:`EXIT_FAILURE`): the run failed (the device was lost and not recovered, a link
  that never answered, a simulated device that died);
- ``2`` (:data:`EXIT_USAGE`): bad input: an argument, a file, a folder; the line names the
  problem and what to do, and nothing is half-written;
- ``130`` (:data:`EXIT_INTERRUPTED`): Ctrl-C.

A command's ``main`` hands its body to :func:`run_command` with the exception types that mean
"bad input" and "failure" in its package; ``ValueError`` (which includes
:class:`UsageError`, ``json.JSONDecodeError`` and ``UnicodeError``), file-system errors on a path
the user named, ``RecursionError`` (absurdly nested JSON) and ``OverflowError`` (a number too
large for its field) are bad input everywhere. The argparse ``type=`` helpers below refuse
non-numbers, non-finite numbers and numbers out of range at the command line.

Library code raises exceptions; only a command prints.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence

__all__ = ["EXIT_FAILURE", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "USAGE_ERRORS",
           "UsageError", "bounded_float", "bounded_int", "run_command"]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class UsageError(ValueError):
    """A user's mistake that a command reports with exit code 2."""


USAGE_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
    PermissionError, RecursionError, OverflowError)
"""Exception types that are bad input in every command."""


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, RecursionError):
        return "the input is nested too deeply to be a valid file of this kind"
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    return text or type(exc).__name__


def run_command(prog: str, body: Callable[[], int | None], *,
                usage_errors: Sequence[type[BaseException]] = (),
                failures: Sequence[type[BaseException]] = ()) -> int:
    """Run a command's body and turn its exceptions into one stderr line and an exit code.

    ``failures`` (checked first) exit 1, ``usage_errors`` and :data:`USAGE_ERRORS` exit 2,
    ``KeyboardInterrupt`` exits 130; ``SystemExit`` (argparse) passes through. Anything else is
    a bug and keeps its traceback.
    """
    try:
        code = body()
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except tuple(failures) as exc:
        print(f"{prog}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    except (*usage_errors, *USAGE_ERRORS) as exc:
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError:
        print(f"{prog}: error: not enough memory for what was asked (a count or size far too "
              f"large?)", file=sys.stderr)
        return EXIT_USAGE
    return EXIT_OK if code is None else int(code)


def _number(kind: type, text: str) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _range_text(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    return f"<= {hi:g}"


def bounded_int(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """argparse ``type=``: an integer in ``[lo, hi]`` (either end may be open-ended: None)."""
    def parse(text: str) -> int:
        value = int(_number(int, text))
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"{value} is out of range: must be "
                                             f"{_range_text(lo, hi, False)}")
        return value
    parse.__name__ = "integer"
    return parse


def bounded_float(lo: float | None = None, hi: float | None = None,
                  lo_open: bool = False) -> Callable[[str], float]:
    """argparse ``type=``: a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    def parse(text: str) -> float:
        value = float(_number(float, text))
        if ((lo is not None and (value <= lo if lo_open else value < lo))
                or (hi is not None and value > hi)):
            raise argparse.ArgumentTypeError(f"{value:g} is out of range: must be "
                                             f"{_range_text(lo, hi, lo_open)}")
        return value
    parse.__name__ = "number"
    return parse
