"""The servo link as the control loop sees it: never raises in the hot path, reports its health.

:class:`SupervisedLink` wraps a :class:`ballplate.firmware_protocol.client.ServoLink`. A lost port
(the
cable pulled, the device process gone) is caught and turned into ``ok = False`` so the supervisor
can level the plate; the link is then reopened every ``reconnect_interval_s``. The link also
counts as unhealthy while telemetry is overdue (a stalled device), while it re-handshakes after a
device reset, and while the device is not armed.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from ballplate.firmware_protocol.client import LinkConfig, ServoLink, TelemetrySample
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.firmware_protocol.errors import ProtocolError

__all__ = ["LinkStatus", "SupervisedLink"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkStatus:
    """Health of the link after the last read."""

    ok: bool
    """True when set-points are being applied: connected, armed, telemetry fresh."""
    device_state: str
    """The device's state name from the newest telemetry ('' when none)."""
    rtt_ms: float
    """Newest round-trip time from an echoed host timestamp (NaN when unknown)."""
    errors: int
    """Frames dropped by the decoder plus write stalls plus NAKs, since the start."""
    reconnects: int
    """Device resets recovered from plus port reopenings, since the start."""


class SupervisedLink:
    """A :class:`ServoLink` that degrades to "not ok" instead of raising, and reconnects."""

    def __init__(self, port_url: str, baudrate: int = DEFAULT_BAUDRATE,
                 config: LinkConfig | None = None, telemetry_timeout_s: float = 0.1,
                 reconnect_interval_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(telemetry_timeout_s) and telemetry_timeout_s > 0):
            raise ValueError(f"telemetry_timeout_s must be positive, got {telemetry_timeout_s!r}")
        self.port_url = port_url
        self.baudrate = baudrate
        self.config = config or LinkConfig(rearm_after_failsafe=True)
        self.telemetry_timeout_s = telemetry_timeout_s
        self.reconnect_interval_s = reconnect_interval_s
        self.clock = clock
        self.link = ServoLink(port_url, baudrate, self.config)
        self.reopened = 0
        self._errors_before = 0
        self._resets_before = 0
        self._last_try = -math.inf
        self._latest: TelemetrySample | None = None
        self._arm_kwargs: dict[str, int] = {}

    def connect(self, **arm_kwargs: int) -> None:
        """Open, handshake and arm (raises: at start-up a missing device is an error)."""
        self._arm_kwargs = dict(arm_kwargs)
        self.link.connect()
        self.link.arm(**arm_kwargs)

    def _error_count(self, link: ServoLink) -> int:
        return (sum(link.drops.values()) + link.stats.write_stalls + link.stats.naks)

    def _try_reopen(self) -> None:
        now = self.clock()
        if now - self._last_try < self.reconnect_interval_s:
            return
        self._last_try = now
        old = self.link
        self._errors_before += self._error_count(old)
        self._resets_before += old.stats.resets_detected
        with contextlib.suppress(ProtocolError, OSError):
            old.close()
        self.link = ServoLink(self.port_url, self.baudrate, self.config)
        try:
            self.link.connect()
            self.link.arm(**self._arm_kwargs)
            self.reopened += 1
            log.warning("%s: link reopened", self.port_url)
        except (ProtocolError, OSError) as exc:
            log.debug("%s: reopen failed: %s", self.port_url, exc)
            with contextlib.suppress(ProtocolError, OSError):
                self.link.close()

    def send(self, servo1_deg: float, servo2_deg: float) -> tuple[float, float] | None:
        """Send a set-point; returns what was sent, or None while the link is down."""
        if not self.link.is_connected:
            self._try_reopen()
            return None
        try:
            return self.link.send(servo1_deg, servo2_deg)
        except (ProtocolError, OSError):
            return None

    def read(self) -> TelemetrySample | None:
        """Drain telemetry; returns the newest sample (None while down or before the first)."""
        if not self.link.is_connected:
            return None
        try:
            self._latest = self.link.read()
        except (ProtocolError, OSError):
            return None
        return self._latest

    def status(self) -> LinkStatus:
        """Health right now (see :class:`LinkStatus`)."""
        link = self.link
        latest = self._latest
        connected = link.is_connected
        fresh = connected and link.seconds_since_telemetry() <= self.telemetry_timeout_s
        armed = latest is not None and latest.armed
        ok = bool(connected and fresh and armed and not link.recovering)
        rtt = latest.rtt_s if latest is not None and latest.rtt_s is not None else math.nan
        errors = self._errors_before + (self._error_count(link) if connected else 0)
        reconnects = self._resets_before + link.stats.resets_detected + self.reopened
        return LinkStatus(ok, latest.state_name if latest is not None else "",
                          rtt * 1e3, errors, reconnects)

    def close(self) -> None:
        """Disarm and level (the client does that on close), then close the port."""
        try:
            self.link.close()
        except (ProtocolError, OSError) as exc:
            log.warning("%s: close failed: %s", self.port_url, exc)
