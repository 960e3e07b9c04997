"""Atomic file writes: a temporary file in the same folder, then ``os.replace``.

A reader (or a crash) never sees half a file: it sees the old one or the new one. The one
implementation for every file the toolkit writes whole: JSON summaries, PNG figures, the
calibration file, checkpoints, ONNX models, MCAP logs, the protocol's vector file. It lives at the
import root so that ``calibration`` and ``firmware_protocol`` use it without importing ``deploy``
(``ballplate.atomic`` re-exports it). The file gets the mode ``open()`` would give it (the
umask's), not ``mkstemp``'s private 0600.

The temporary file is created with ``O_EXCL`` under a random name and ``os.replace`` replaces a
symlink at the destination instead of following it, so nothing is ever written through a link
another user planted. :func:`prepare_output_dir` refuses an output folder that is a file, cannot
be written, belongs to another user (in a shared folder such as ``/tmp`` anybody can create
``runs/`` first), or is reached through another user's symlink; :func:`open_append` appends to a
log without following a symlink.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["OutputPathError", "open_append", "prepare_output_dir", "save_figure_atomic",
           "write_atomic", "write_bytes_atomic", "write_json_atomic", "write_text_atomic"]


def _umask() -> int:
    # os.umask can only be read by setting it, which for a moment changes it for every thread
    # of the process: read it once, at import, before a loop or a camera thread runs.
    umask = os.umask(0o022)
    os.umask(umask)
    return umask


_FILE_MODE = 0o666 & ~_umask()
"""The mode ``open()`` gives a new file (``mkstemp`` makes it private, 0600)."""


class OutputPathError(ValueError):
    """An output path that cannot or must not be written (a user's mistake: exit 2)."""


def _check_links(path: Path, what: str) -> None:
    """Refuse a path that leads through another user's symlink (any component, the last too).

    Raises:
        OutputPathError: a component of ``path`` is a symlink neither this user nor root owns.
    """
    if not hasattr(os, "geteuid"):
        return
    trusted = {os.geteuid(), 0}
    parts = Path(os.path.abspath(path)).parts
    for i in range(1, len(parts)):
        prefix = os.path.join(*parts[: i + 1])
        try:
            st = os.lstat(prefix)
        except FileNotFoundError:
            return  # the rest is created by mkdir: folders, no links
        except OSError:
            return  # not reachable: mkdir or the write probe says why
        if stat.S_ISLNK(st.st_mode) and st.st_uid not in trusted:
            raise OutputPathError(
                f"{what} {path}: {prefix} is a symlink of another user (uid {st.st_uid}) to "
                f"{os.readlink(prefix)}; writing through it lets that user choose where the "
                f"outputs go: give the real folder, or a folder of your own")


def prepare_output_dir(path: str | os.PathLike[str], what: str = "--out") -> Path:
    """Create the output folder ``path`` if needed and check that this user may write there.

    Symlinks: a symlink on the way to the folder (the folder itself or any folder above it) is
    followed only when it is this user's own (or root's, who may write anywhere anyway): a link
    the user made to a bigger disk is the user's choice. A link of another user is refused before
    anything is created, as the kernel's ``fs.protected_symlinks`` would refuse it in a sticky
    folder such as ``/tmp``; that setting is off on some machines and does not cover other
    shared folders. The folder the path leads to must be this user's too.

    Raises:
        OutputPathError: ``path`` is a file, cannot be created or written (``/proc``, a
            read-only disk), is a folder another user made, or leads through a symlink of
            another user.
    """
    path = Path(path)
    _check_links(path, what)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError as exc:
        raise OutputPathError(f"{what} {path} exists and is not a folder; choose a folder") \
            from exc
    except OSError as exc:
        raise OutputPathError(f"{what} {path}: cannot create the folder ({exc.strerror or exc}); "
                              f"choose a folder you can write") from exc
    st = os.stat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"{what} {path} is not a folder; choose a folder")
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        raise OutputPathError(f"{what} {path} is a folder of another user (uid {st.st_uid}); "
                              f"writing there lets that user redirect the outputs: choose a "
                              f"folder of your own")
    try:
        fd, probe = tempfile.mkstemp(dir=path, prefix=".ballplate-probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputPathError(f"{what} {path}: cannot write there ({exc.strerror or exc}); "
                              f"choose a folder you can write") from exc
    return path


def open_append(path: str | os.PathLike[str]) -> Any:
    """Open a log file of ours for appending (text, ``newline=""``), never through a symlink.

    Raises:
        OutputPathError: ``path`` is a symlink, not a regular file, has other hard links, or
            belongs to another user.
    """
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError as exc:
        raise OutputPathError(f"cannot open {path} for appending ({exc.strerror or exc}); is "
                              f"it a symlink? remove it or choose another folder") from exc
    st = os.fstat(fd)
    if (not stat.S_ISREG(st.st_mode) or st.st_nlink > 1
            or (hasattr(os, "geteuid") and st.st_uid != os.geteuid())):
        os.close(fd)
        raise OutputPathError(f"{path} is not a plain file of this user (a hard link or "
                              f"another user's file); remove it or choose another folder")
    return os.fdopen(fd, "a", newline="")


def write_atomic(path: str | os.PathLike[str], write: Callable[[str], None]) -> Path:
    """Call ``write(tmp_path)`` to fill a temporary file in ``path``'s folder, sync it, then move
    it onto ``path`` (a symlink there is replaced, not followed); on any error the temporary
    file is removed and ``path`` is left as it was.

    Raises:
        OSError: the folder cannot be created or written; whatever ``write`` raises.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.fchmod(fd, _FILE_MODE)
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
