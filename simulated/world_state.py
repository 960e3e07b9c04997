"""World-state side channel: the simulated device publishes the true scene for the synthetic camera.

A small memory-mapped file holds the newest :class:`WorldState`, guarded by a seqlock: the writer
makes the sequence number odd, writes the payload, makes it even again; a reader retries until it
sees the same even number before and after copying the payload. One writer, any number of readers,
no locks, no syscalls on the hot path (a reader stats the path to notice a re-created file).

File layout (little-endian, 128 bytes)::

    0   8s  magic b"BPWORLD1"
    8   Q   sequence number (odd while the writer is mid-update; 0 = nothing written yet)
    16  ... payload, see ``_PAYLOAD``

The file is created atomically (temporary file of the full size, then ``os.replace``), so a reader
never maps a half-created file. A writer replaces only a world-state file: one of this user's that
no other writer holds (a writer keeps a shared ``flock`` on its file while it runs); anything else
at the path (a text file, a symlink, a FIFO, a live writer's file) is refused and left as it is.
"""

from __future__ import annotations

import errno
import fcntl
import mmap
import os
import stat
import struct
import tempfile
import time
from dataclasses import dataclass, field

__all__ = ["WorldState", "WorldStatePathError", "WorldStateReader", "WorldStateWriter",
           "WorldStateError"]

_MAGIC = b"BPWORLD1"
_HEADER = struct.Struct("<8sQ")
# t_s, ball xyz, ball radius, tilt x/y, plate half size, episode, ball_visible, off_plate
_PAYLOAD = struct.Struct("<d3dd2ddqBB")
_FILE_SIZE = 128
_SEQ_OFFSET = 8
_PAYLOAD_OFFSET = _HEADER.size
_SPIN_TRIES = 200
_READ_TIMEOUT_S = 0.1


class WorldStateError(RuntimeError):
    """The world-state file is missing, foreign or damaged."""


class WorldStatePathError(WorldStateError, ValueError):
    """A writer was given a path that holds something it must not replace (a user's mistake)."""


def _check_replaceable(path: str) -> None:
    """Refuse ``path`` unless it is free or holds a world-state file of this user's that no
    running writer holds.

    Raises:
        WorldStatePathError: naming what is there; nothing is changed.
    """
    advice = "it is not replaced: remove it yourself or choose another path"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_NOCTTY)
    except FileNotFoundError:
        return
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise WorldStatePathError(f"world-state path {path} is a symlink; {advice}") from None
        raise WorldStatePathError(f"world-state path {path}: {exc.strerror}; {advice}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise WorldStatePathError(f"world-state path {path} exists and is not a regular "
                                      f"file; {advice}")
        if st.st_uid != os.geteuid():
            raise WorldStatePathError(f"world-state path {path} belongs to another user; "
                                      f"{advice}")
        head = os.read(fd, len(_MAGIC)) if st.st_size == _FILE_SIZE else b""
        if head != _MAGIC:
            raise WorldStatePathError(f"world-state path {path} holds a file that is not a "
                                      f"world-state file ({st.st_size} bytes); {advice}")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise WorldStatePathError(f"world-state path {path} is the live file of another "
                                      f"device sim; stop it or choose another path") from None
    finally:
        os.close(fd)


@dataclass
class WorldState:
    """The true scene at one instant, as the simulated device sees it."""

    t_s: float
    """``time.monotonic()`` of the physics state, in the writer's clock (same host: comparable)."""
    ball_position_world_m: tuple[float, float, float]
    """Ball centre in the world frame (origin at the level plate's top-surface centre, z up)."""
    ball_radius_m: float
    """Ball radius."""
    tilt_rad: tuple[float, float]
    """Measured plate tilt (θx about world x, θy about the tilted y)."""
    plate_half_size_m: float
    """Half the side length of the square plate."""
    ball_visible: bool
    """False when there is no ball in the scene (not dropped yet, or removed after falling off)."""
    episode: int = field(default=0)
    """Number of the current ball drop (0 before the first drop); changes on every drop."""
    off_plate: bool = field(default=False)
    """True once the ball of the current episode has left the plate."""


class WorldStateWriter:
    """Publishes :class:`WorldState` into a memory-mapped file (one writer per file)."""

    def __init__(self, path: str | os.PathLike) -> None:
        """Create (atomically, replacing an old world-state file) and map the world-state file
        at ``path``; the file is held (a shared ``flock``) until :meth:`close`.

        Raises:
            WorldStatePathError: something else is at ``path`` (see :func:`_check_replaceable`).
            OSError: the folder cannot be written.
        """
        self.path = os.fspath(path)
        _check_replaceable(self.path)
        directory = os.path.dirname(os.path.abspath(self.path))
        fd, tmp = tempfile.mkstemp(prefix=".world_state.", dir=directory)
        try:
            os.write(fd, _HEADER.pack(_MAGIC, 0) + bytes(_FILE_SIZE - _HEADER.size))
            os.fsync(fd)
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            self._mm = mmap.mmap(fd, _FILE_SIZE)
            os.replace(tmp, self.path)
        except BaseException:
            os.close(fd)
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        # A file object, not the bare descriptor: a writer dropped without close() (or a crashed
        # process) releases the lock with it.
        self._file = os.fdopen(fd, "r+b", buffering=0)
        self._seq = 0

    def write(self, state: WorldState) -> None:
        """Publish ``state``; readers see either the previous or this one, never a mix."""
        payload = _PAYLOAD.pack(
            state.t_s, *state.ball_position_world_m, state.ball_radius_m, *state.tilt_rad,
            state.plate_half_size_m, state.episode, bool(state.ball_visible),
            bool(state.off_plate))
        mm = self._mm
        self._seq += 1
        mm[_SEQ_OFFSET:_SEQ_OFFSET + 8] = self._seq.to_bytes(8, "little")
        mm[_PAYLOAD_OFFSET:_PAYLOAD_OFFSET + _PAYLOAD.size] = payload
        self._seq += 1
        mm[_SEQ_OFFSET:_SEQ_OFFSET + 8] = self._seq.to_bytes(8, "little")

    def close(self) -> None:
        """Unmap and release the file (it stays on disk so late readers still see the last
        state)."""
        if not self._mm.closed:
            self._mm.close()
        self._file.close()

    def __enter__(self) -> WorldStateWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class WorldStateReader:
    """Reads the newest :class:`WorldState`; cheap enough to call once per camera frame."""

    def __init__(self, path: str | os.PathLike) -> None:
        """Remember ``path``; the file may appear later (``read`` returns None until it does)."""
        self.path = os.fspath(path)
        self._mm: mmap.mmap | None = None
        self._inode: tuple[int, int] | None = None

    def _ensure_mapped(self) -> bool:
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            self._unmap()
            return False
        inode = (st.st_dev, st.st_ino)
        if self._mm is not None and inode == self._inode:
            return True
        self._unmap()
        if st.st_size < _FILE_SIZE:
            raise WorldStateError(
                f"{self.path}: expected a {_FILE_SIZE}-byte world-state file, found "
                f"{st.st_size} bytes; is another program writing there?")
        with open(self.path, "rb") as f:
            self._mm = mmap.mmap(f.fileno(), _FILE_SIZE, access=mmap.ACCESS_READ)
        if self._mm[:8] != _MAGIC:
            found = bytes(self._mm[:8])
            self._unmap()
            raise WorldStateError(
                f"{self.path}: expected magic {_MAGIC!r}, found {found!r}; not a world-state file")
        self._inode = inode
        return True

    def _unmap(self) -> None:
        if self._mm is not None:
            self._mm.close()
        self._mm = None
        self._inode = None

    def read(self) -> WorldState | None:
        """The newest published state, or None if the file does not exist or holds nothing yet."""
        if not self._ensure_mapped():
            return None
        mm = self._mm
        assert mm is not None
        deadline = None
        tries = 0
        while True:
            tries += 1
            if tries > _SPIN_TRIES:
                # The writer was descheduled mid-update: let it run instead of spinning.
                now = time.monotonic()
                deadline = deadline or now + _READ_TIMEOUT_S
                if now > deadline:
                    break
                time.sleep(0)
            seq1 = int.from_bytes(mm[_SEQ_OFFSET:_SEQ_OFFSET + 8], "little")
            if seq1 == 0:
                return None
            if seq1 & 1:
                continue
            payload = mm[_PAYLOAD_OFFSET:_PAYLOAD_OFFSET + _PAYLOAD.size]
            seq2 = int.from_bytes(mm[_SEQ_OFFSET:_SEQ_OFFSET + 8], "little")
            if seq1 == seq2:
                (t, px, py, pz, r, tx, ty, half, episode, visible,
                 off) = _PAYLOAD.unpack(payload)
                return WorldState(t_s=t, ball_position_world_m=(px, py, pz), ball_radius_m=r,
                                  tilt_rad=(tx, ty), plate_half_size_m=half,
                                  ball_visible=bool(visible), episode=episode,
                                  off_plate=bool(off))
        raise WorldStateError(
            f"{self.path}: the writer kept the seqlock busy for {_READ_TIMEOUT_S} s; "
            "is more than one process writing this file, or did a writer die mid-update?")

    def close(self) -> None:
        """Unmap the file."""
        self._unmap()

    def __enter__(self) -> WorldStateReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
