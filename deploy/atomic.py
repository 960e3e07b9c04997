"""Atomic file writes: a temporary file in the same folder, then ``os.replace``.

A reader (or a crash) never sees half a file: it sees the old one or the new one. Used for every
JSON summary and PNG figure the toolkit writes outside the calibration file and the protocol's
own files (which keep their own writers so those packages stay independent of ``deploy``).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["save_figure_atomic", "write_atomic", "write_bytes_atomic", "write_json_atomic",
           "write_text_atomic"]


def write_atomic(path: str | os.PathLike[str], write: Callable[[str], None]) -> Path:
    """Call ``write(tmp_path)`` to fill a temporary file, then move it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)  # the data is on disk before the name points at it
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return write_atomic(path, lambda tmp: Path(tmp).write_bytes(data))


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return write_atomic(path, lambda tmp: Path(tmp).write_text(text))


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically."""
    return write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def save_figure_atomic(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Save a matplotlib figure (a ``matplotlib.figure.Figure``, not one of pyplot's) to
    ``path`` atomically.

    Figures are made with ``Figure()`` rather than pyplot, so nothing here touches matplotlib's
    global state (backend, current figure): a user's own plots and backend stay as they were.
    """
    return write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=dpi))
