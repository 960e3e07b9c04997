"""Helpers for tests and benchmarks of the simulated device: a host that writes into its pty as
fast as it can (:func:`flood_pty`), and a process's resident memory (:func:`rss_kib`)."""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["flood_pty", "rss_kib"]


def flood_pty(device_path: str, seconds: float) -> int:
    """Write into the pty ``device_path`` as fast as it takes bytes for ``seconds``, reading
    (and discarding) whatever comes back; returns the bytes written.

    The bytes hold no frame delimiter: the device sees one endless oversize frame.

    Raises:
        OSError: the pty cannot be opened.
    """
    fd = os.open(device_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        junk = bytes(range(1, 256)) * 64
        t_end = time.monotonic() + seconds
        written = 0
        while time.monotonic() < t_end:
            try:
                written += os.write(fd, junk)
            except BlockingIOError:
                time.sleep(0.0005)
            try:
                while os.read(fd, 65536):
                    pass
            except BlockingIOError:
                pass
    finally:
        os.close(fd)
    return written


def rss_kib(pid: int) -> int:
    """Resident memory of process ``pid`` (KiB, ``VmRSS`` of ``/proc/PID/status``).

    Raises:
        OSError: no such process (or no ``/proc``).
        LookupError: the status file has no ``VmRSS`` line (a zombie).
    """
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise LookupError(f"process {pid} reports no VmRSS (it has exited)")
