"""The simulated serial line between the host's pty and the device: wire time, latency, per-byte
faults (drops, bit flips, garbage bursts), the bounded RX backlog and the UART's own buffer.

:class:`Line` holds the bytes in flight with the times they arrive; it does no I/O and reads no
clock (every call is given ``now``, seconds since the device sim started), so the device loop in
:mod:`~ballplate.simulated.device_sim.server` decides when bytes move.
"""

from __future__ import annotations

import random
from collections import deque
from collections.abc import Iterator

from ballplate.simulated.device_sim.config import (
    MAX_GARBAGE_BYTES,
    RX_BACKLOG_BYTES,
    FaultConfig,
)

__all__ = ["Line"]


class Line:
    """Bytes on their way host -> device (RX) and device -> host (TX), each with its due time."""

    def __init__(self, faults: FaultConfig, rng: random.Random, byte_time_s: float,
                 uart_rx_buffer_bytes: int, counters: dict[str, int]) -> None:
        """``faults`` is read at every byte (the control socket changes its rates live);
        ``byte_time_s`` is the wire time of one byte (0: the device paces its own bytes);
        ``counters`` is the device's counter table; the line adds to its ``dropped_bytes``,
        ``flipped_bytes``, ``garbage_bytes``, ``rx_overrun_bytes``, ``uart_overflow_bytes`` and
        ``tx_overflow_bytes``."""
        self.faults = faults
        self.byte_time_s = byte_time_s
        self.uart_rx_buffer_bytes = uart_rx_buffer_bytes
        self.counters = counters
        self._rng = rng
        self._rx: deque[tuple[float, int]] = deque()   # (arrival time, byte) host -> device
        # (release time, bytes, garbage?) device -> host
        self._tx: deque[tuple[float, bytes, bool]] = deque()
        self._rx_clock = 0.0
        self._tx_clock = 0.0
        self._uart_buf = bytearray()

    def corrupt(self, data: bytes) -> bytes:
        """``data`` after the per-byte drop and bit-flip faults."""
        f = self.faults
        if not (f.drop_rate or f.flip_rate):
            return data
        out = bytearray()
        rnd = self._rng.random
        for b in data:
            if f.drop_rate and rnd() < f.drop_rate:
                self.counters["dropped_bytes"] += 1
                continue
            if f.flip_rate and rnd() < f.flip_rate:
                b ^= 1 << self._rng.randrange(8)
                self.counters["flipped_bytes"] += 1
            out.append(b)
        return bytes(out)

    # ---------------------------------------------------------------------- device -> host
    def send_to_host(self, data: bytes, now: float) -> None:
        """The device transmits ``data``: it leaves after the bytes before it, one wire time
        per byte, and reaches the host after the latency."""
        start = max(self._tx_clock, now)
        self._tx_clock = start + len(data) * self.byte_time_s
        self._tx.append((self._tx_clock + self.faults.latency_ms / 1000.0, self.corrupt(data),
                         False))

    def due_to_host(self, now: float) -> Iterator[bytes]:
        """The transmitted bytes that have reached the host by ``now``, oldest first."""
        while self._tx and self._tx[0][0] <= now:
            yield self._tx.popleft()[1]

    # ---------------------------------------------------------------------- host -> device
    def receive_from_host(self, data: bytes, now: float) -> None:
        """The host wrote ``data``: what does not fit the RX backlog is lost (an overrun),
        the rest arrives one wire time per byte after the latency."""
        room = RX_BACKLOG_BYTES - len(self._rx)
        if len(data) > room:  # the host writes faster than the line: the UART overruns
            self.counters["rx_overrun_bytes"] += len(data) - max(room, 0)
            data = data[:max(room, 0)]
        data = self.corrupt(data)
        lat = self.faults.latency_ms / 1000.0
        for b in data:
            self._rx_clock = max(self._rx_clock, now + lat) + self.byte_time_s
            self._rx.append((self._rx_clock, b))

    def deliver(self, now: float) -> bytes:
        """What reaches the device's RX pin by ``now``: the UART buffer's bytes first."""
        batch = self._uart_buf
        self._uart_buf = bytearray()
        while self._rx and self._rx[0][0] <= now:
            batch.append(self._rx.popleft()[1])
        return bytes(batch)

    def hold(self, now: float) -> None:
        """While the device stalls, arriving bytes wait in the UART buffer; when it is full, the
        newest are lost (an AVR's Serial buffer holds 64 bytes)."""
        cap = self.uart_rx_buffer_bytes or RX_BACKLOG_BYTES
        while self._rx and self._rx[0][0] <= now:
            byte = self._rx.popleft()[1]
            if cap and len(self._uart_buf) >= cap:
                self.counters["uart_overflow_bytes"] += 1
            else:
                self._uart_buf.append(byte)

    def discard_rx(self) -> None:
        """Nobody listens (the device boots): the bytes in flight to it are lost."""
        self._rx.clear()

    def reset(self) -> None:
        """The device resets: the bytes in flight to it and its UART buffer are lost."""
        self._rx.clear()
        self._uart_buf.clear()

    def garbage(self, n: int, now: float) -> None:
        """``n`` random bytes each way now. Towards the device they share the RX backlog with
        the host's bytes (what does not fit is an overrun, ``rx_overrun_bytes``); towards the
        host at most MAX_GARBAGE_BYTES of garbage wait at any time (the rest is lost as the
        pty would lose it, ``tx_overflow_bytes``), however many bursts come at once.

        Raises:
            ValueError: ``n`` outside 0..MAX_GARBAGE_BYTES.
        """
        if not 0 <= n <= MAX_GARBAGE_BYTES:
            raise ValueError(f"garbage_bytes must lie in 0..{MAX_GARBAGE_BYTES}, got {n!r}")
        self.counters["garbage_bytes"] += 2 * n
        room = max(RX_BACKLOG_BYTES - len(self._rx), 0)
        self.counters["rx_overrun_bytes"] += max(n - room, 0)
        self._rx.extend((now, b) for b in self._rng.randbytes(min(n, room)))
        tx_room = max(MAX_GARBAGE_BYTES - self._tx_garbage_bytes(), 0)
        self.counters["tx_overflow_bytes"] += max(n - tx_room, 0)
        if min(n, tx_room):
            self._tx.append((now, self._rng.randbytes(min(n, tx_room)), True))

    def _tx_garbage_bytes(self) -> int:
        return sum(len(data) for _, data, garbage in self._tx if garbage)

    def wait_s(self, now: float, longest_s: float, stalled: bool) -> float:
        """How long the loop may sleep before a byte is due (at most ``longest_s``; bytes to a
        stalled device are not waited for)."""
        wait = longest_s
        if self._tx:
            wait = min(wait, self._tx[0][0] - now)
        if self._rx and not stalled:
            wait = min(wait, self._rx[0][0] - now)
        return max(0.0, wait)
