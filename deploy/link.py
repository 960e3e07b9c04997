"""The servo link as the control loop sees it: never raises or blocks in the hot path, reports its
health.

:class:`SupervisedLink` wraps a :class:`ballplate.firmware_protocol.client.ServoLink`. A lost port
(the cable pulled, the device process gone) is caught and turned into ``ok = False`` so the
supervisor can level the plate; a background thread then reopens the link every
``reconnect_interval_s`` (handshake and ARM take up to seconds, which must not stall the camera
and the estimator), and the loop's thread only swaps the new link in. The link also counts as
unhealthy while telemetry is overdue (a stalled device), while it re-handshakes after a device
reset, and while the device is not armed.

:func:`link_config_for` turns a calibration into the ARM the device gets: its level pose (the
failsafe and disarm target) and the servo box of the tilt limit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ballplate.firmware_protocol.client import (
    LinkConfig,
    ServoLink,
    TelemetrySample,
    TouchReading,
)
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.firmware_protocol.errors import ProtocolError
from ballplate.validation import require_range

if TYPE_CHECKING:
    from ballplate.calibration.servo import ServoMap

__all__ = ["LinkStatus", "SupervisedLink", "link_config_for"]

log = logging.getLogger(__name__)

_LIMIT_MARGIN_DEG = 0.5
"""Slack of the servo box around the tilt limit's servo angles (rounding, the slew's overshoot)."""


def link_config_for(servo_map: ServoMap, tilt_limit_rad: float, **overrides: object
                    ) -> LinkConfig:
    """The link configuration of a calibrated rig: level pose and servo limits for the device.

    ``level_deg`` is ``servo_map.tilt_to_servo(0, 0)``, so the device's watchdog failsafe and
    DISARM ramp the plate to the calibrated level, not to the servo centres. The servo limits are
    the box of horn angles the tilt box ``±tilt_limit_rad`` needs (corners and edges sampled),
    widened by 0.5° and kept inside the calibration's ``limit_deg`` and the protocol's ±90°.

    Raises:
        CalibrationError: the mechanism cannot reach the tilt limit (ServoRangeError).
    """
    from ballplate.calibration.errors import ServoRangeError

    require_range("", "tilt_limit_rad", tilt_limit_rad, lo=0, lo_open=True)
    level = servo_map.tilt_to_servo(0.0, 0.0)
    # a rig's map (calibration.servo.RigServoMap, 2 or 3 servos) carries its own limit
    limit_deg = getattr(servo_map, "limit_deg", None)
    if limit_deg is None:
        limit_deg = servo_map.calibration.limit_deg
    limit = min(float(limit_deg), 90.0)
    lo, hi = list(level), list(level)
    steps = [tilt_limit_rad * k / 4 for k in range(-4, 5)]
    try:
        for tx in steps:
            for ty in steps:
                for i, v in enumerate(servo_map.tilt_to_servo(tx, ty)):
                    lo[i], hi[i] = min(lo[i], v), max(hi[i], v)
    except ServoRangeError as exc:
        raise ServoRangeError(f"the servo calibration cannot reach the tilt limit "
                              f"{math.degrees(tilt_limit_rad):.1f}° ({exc}); pass a smaller "
                              f"--tilt-limit-deg or re-run `ballplate-calibrate servo`") from exc
    box_min = tuple(max(-limit, v - _LIMIT_MARGIN_DEG) for v in lo)
    box_max = tuple(min(limit, v + _LIMIT_MARGIN_DEG) for v in hi)
    base = overrides.pop("config", None) or LinkConfig(rearm_after_failsafe=True)
    return dataclasses.replace(base, level_deg=tuple(float(v) for v in level),
                               servo_min_deg=box_min, servo_max_deg=box_max, **overrides)


@dataclass(frozen=True)
class LinkStatus:
    """Health of the link after the last read."""

    ok: bool
    """True when set-points are being applied: connected, armed, telemetry fresh."""
    device_state: str
    """The device's state name from the newest telemetry; 'lost' while the port is gone, ''
    before the first telemetry."""
    rtt_ms: float
    """Newest round-trip time from an echoed host timestamp (NaN when unknown)."""
    errors: int
    """Frames dropped by the decoder plus write stalls plus NAKs plus link losses, since the
    start."""
    reconnects: int
    """Device resets recovered from plus port reopenings, since the start."""
    losses: int = 0
    """Times the port was lost (device unplugged, process gone), since the start."""


class SupervisedLink:
    """A :class:`ServoLink` that degrades to "not ok" instead of raising, and reconnects in a
    background thread."""

    def __init__(self, port_url: str, baudrate: int = DEFAULT_BAUDRATE,
                 config: LinkConfig | None = None,
                 telemetry_timeout_s: float = 0.1, reconnect_interval_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic,
                 can_reopen: Callable[[], bool] | None = None) -> None:
        """``can_reopen`` (optional) is asked before every reopening attempt: a pseudo-terminal
        whose device process died can be handed to another process under the same path, which
        must not be armed (the demo passes "is my device process alive")."""
        require_range("", "telemetry_timeout_s", telemetry_timeout_s, lo=0, lo_open=True)
        if isinstance(baudrate, bool) or not isinstance(baudrate, int) or baudrate <= 0:
            raise ValueError(f"the baud rate must be a positive integer (e.g. 115200), "
                             f"got {baudrate!r}")
        self.port_url = port_url
        self.baudrate = baudrate
        self.config = config or LinkConfig(rearm_after_failsafe=True)
        self.telemetry_timeout_s = telemetry_timeout_s
        self.reconnect_interval_s = reconnect_interval_s
        self.clock = clock
        self.can_reopen = can_reopen
        self.link = ServoLink(port_url, baudrate, self.config)
        self.reopened = 0
        self.losses = 0
        self._errors_before = 0
        self._resets_before = 0
        self._latest: TelemetrySample | None = None
        self._arm_kwargs: dict[str, int] = {}
        self._lost = False
        self._stop = threading.Event()
        self._ready: ServoLink | None = None
        self._ready_lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def configure(self, config: LinkConfig) -> None:
        """Use ``config`` (level pose, limits, watchdog) from the next connect on.

        Raises:
            ProtocolError: the link is already connected.
        """
        if self.link.is_connected or self._lost:
            raise ProtocolError(f"{self.port_url}: configure the link before connect()")
        self.config = config
        self.link = ServoLink(self.port_url, self.baudrate, config)

    def connect(self, **arm_kwargs: int) -> None:
        """Open, handshake and arm (raises: at start-up a missing device is an error)."""
        self._arm_kwargs = dict(arm_kwargs)
        self.link.connect()
        self.link.arm(**arm_kwargs)

    @property
    def lost(self) -> bool:
        """True while the port is gone and not yet reopened."""
        return self._lost

    def _error_count(self, link: ServoLink) -> int:
        return (sum(link.drops.values()) + link.stats.write_stalls + link.stats.naks)

    def _on_lost(self) -> None:
        """The port went away: count it, drop the dead link, start reopening in the background."""
        if self._lost:
            return
        self._lost = True
        self.losses += 1
        old = self.link
        self._errors_before += self._error_count(old)
        self._resets_before += old.stats.resets_detected
        with contextlib.suppress(ProtocolError, OSError):
            old.close()
        log.warning("%s: link lost; the device watchdog levels the plate; reopening every "
                    "%.1f s in the background", self.port_url, self.reconnect_interval_s)
        self._stop.clear()
        self._thread = threading.Thread(target=self._reopen_worker, name="ballplate-reconnect",
                                        daemon=True)
        self._thread.start()

    def _reopen_worker(self) -> None:
        while not self._stop.is_set():
            if self.can_reopen is not None and not self.can_reopen():
                self._stop.wait(self.reconnect_interval_s)
                continue
            link = ServoLink(self.port_url, self.baudrate, self.config)
            try:
                link.connect()
                link.arm(**self._arm_kwargs)
            except (ProtocolError, OSError) as exc:
                log.debug("%s: reopen failed: %s", self.port_url, exc)
                with contextlib.suppress(ProtocolError, OSError):
                    link.close()
                self._stop.wait(self.reconnect_interval_s)
                continue
            with self._ready_lock:
                if self._stop.is_set():
                    with contextlib.suppress(ProtocolError, OSError):
                        link.close()
                else:
                    self._ready = link
            return

    def _swap_in(self) -> None:
        with self._ready_lock:
            link, self._ready = self._ready, None
        if link is None:
            return
        self.link = link
        self._lost = False
        self.reopened += 1
        self._latest = None
        log.warning("%s: link reopened and armed", self.port_url)

    def _check(self) -> bool:
        """Swap in a reopened link; True when the current one is usable."""
        if self._lost:
            self._swap_in()
        if not self._lost and not self.link.is_connected:
            self._on_lost()
        return not self._lost

    def send(self, *servo_deg: float) -> tuple[float, ...] | None:
        """Send a set-point (one angle per servo); returns what was sent, or None while the
        link is down. Never blocks for longer than one non-blocking write."""
        if not self._check():
            return None
        try:
            return self.link.send(*servo_deg)
        except (ProtocolError, OSError):
            self._on_lost()
            return None

    def read(self) -> TelemetrySample | None:
        """Drain telemetry; returns the newest sample (None while down or before the first)."""
        if not self._check():
            return None
        try:
            self._latest = self.link.read()
        except (ProtocolError, OSError):
            self._on_lost()
            return None
        return self._latest

    def touch_readings(self) -> list[TouchReading]:
        """The touch panel readings decoded since the last call (none while the link is down);
        :meth:`read` drains the port."""
        if self._lost:
            return []
        return self.link.touch_readings()

    def restart_touch(self) -> None:
        """Ask the device for its panel readings again (nothing while the link is down)."""
        if not self._check():
            return
        try:
            self.link.restart_touch()
        except (ProtocolError, OSError):
            self._on_lost()

    @property
    def touch_samples_lost(self) -> int:
        """Readings the device took that never arrived, on the current link."""
        return self.link.stats.touch_samples_lost

    def status(self) -> LinkStatus:
        """Health right now (see :class:`LinkStatus`)."""
        link = self.link
        latest = self._latest
        connected = not self._lost and link.is_connected
        fresh = connected and link.seconds_since_telemetry() <= self.telemetry_timeout_s
        armed = latest is not None and latest.armed
        ok = bool(connected and fresh and armed and not link.recovering)
        rtt = latest.rtt_s if latest is not None and latest.rtt_s is not None else math.nan
        errors = self._errors_before + self.losses + (self._error_count(link) if connected
                                                      else 0)
        reconnects = (self._resets_before + (link.stats.resets_detected if connected else 0)
                      + self.reopened)
        if not connected:
            state = "lost"
        elif not fresh and latest is not None:
            state = "silent"  # telemetry overdue: a stalled or resetting device
        else:
            state = latest.state_name if latest is not None else ""
        return LinkStatus(ok, state, rtt * 1e3, errors, reconnects, self.losses)

    def close(self) -> None:
        """Stop reopening; disarm and level (the client does that on close), close the port."""
        self._stop.set()
        thread = self._thread
        if thread is not None:
            thread.join(timeout=10.0)
        self._swap_in()
        try:
            self.link.close()
        except (ProtocolError, OSError) as exc:
            log.warning("%s: close failed: %s", self.port_url, exc)
