"""Help text from the config dataclasses themselves: the docstring under each field.

Every config of the toolkit documents a field with a string right below it (the convention
CleanRL's ``tyro.cli(Args)`` reads)::

    batch_size: int = 256
    \"\"\"Transitions per gradient update.\"\"\"

Python keeps no such docstring at run time, so :func:`field_docs` reads the class's source with
:mod:`ast`; the command-line parsers take their ``--help`` text from it, and a config field and its
flag are documented once. It lives in the root package, beside :mod:`ballplate.command`, because
the commands of every package use it (``ballplate.fielddoc`` re-exports it).
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import re
import textwrap
from typing import Any

__all__ = ["field_docs", "field_help"]


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """``{field name: docstring}`` of the dataclass ``cls`` and its dataclass bases, each
    docstring on one line. Fields without a docstring are absent.

    Raises:
        TypeError: ``cls`` is not a dataclass.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):  # no source (e.g. a frozen application): no help text
            continue
        body = next(n for n in ast.parse(source).body if isinstance(n, ast.ClassDef)).body
        for node, after in zip(body, body[1:], strict=False):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                    and isinstance(after.value.value, str)):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def field_help(cls: type, name: str, default: Any = dataclasses.MISSING) -> str:
    """``--help`` text of field ``name`` of ``cls``: its docstring and its default, with ``%``
    escaped for argparse.

    Raises:
        KeyError: the field has no docstring (every config field should have one).
    """
    text = field_docs(cls)[name]
    text = re.sub(r":\w+:`~?([^`]*)`", r"\1", text).replace("``", "")
    if default is dataclasses.MISSING:
        f = {f.name: f for f in dataclasses.fields(cls)}[name]
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
    if default is not dataclasses.MISSING and default is not None:
        shown = ",".join(str(v) for v in default) if isinstance(default, tuple) else default
        text = f"{text} (default: {shown!s})" if shown != "" else f"{text} (default: empty)"
    return text.replace("%", "%%")
