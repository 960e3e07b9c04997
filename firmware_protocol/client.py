"""Host side of the servo link: :class:`ServoLink` over any pyserial URL.

``ServoLink("/dev/ttyUSB0")``, a pty path from ``ballplate-device-sim``, ``socket://host:port`` and
``spy://...`` all take the same code path (``serial.serial_for_url``). In the control loop only
:meth:`ServoLink.send` (non-blocking, latest-wins) and :meth:`ServoLink.read` (drains the port,
keeps the newest telemetry) are called; neither blocks nor flushes. A device reset (new boot id)
is noticed and recovered without blocking: the link says HELLO again and, if it was armed, arms
again. On ``close()`` and on leaving the ``with`` block, also after an exception, the device is
disarmed, which ramps the plate to level.

Example::

    with ServoLink(port, config=LinkConfig(level_deg=(0.0, 0.0))) as link:
        link.arm()
        while running:
            sent_deg = link.send(s1_deg, s2_deg)
            sample = link.read()
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import random
import time
from collections import deque
from dataclasses import dataclass, field

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.codec import (
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    ErrorCode,
    Frame,
    State,
    StreamDecoder,
)
from ballplate.firmware_protocol.errors import (
    DeviceNotConnectedError,
    DeviceRejectedError,
    HandshakeError,
    LinkLostError,
    PortOpenError,
    ProtocolError,
    ProtocolTimeoutError,
    ServoCountMismatchError,
    VersionMismatchError,
)
from ballplate.firmware_protocol.ports import PortNotFoundError, open_serial

__all__ = ["HELLO_INTERVAL_S", "LinkConfig", "LinkStats", "ServoLink", "TelemetrySample",
           "TouchReading"]

log = logging.getLogger(__name__)
_U32 = 0xFFFFFFFF
_READ_CHUNK = 65536
_RESET_CODES = (ErrorCode.NO_HELLO, ErrorCode.STALE_BOOT_ID)
"""NAKs of ARM that mean the device reset since the host's HELLO."""
HELLO_INTERVAL_S = (0.01, 0.03)
"""connect() sends HELLO again after a pause drawn from this range (s) until the device answers:
jittered, so the tries cannot stay in step with a periodic disturbance; about 50 a second, the
control loop's rate, so a line that corrupts 10 % of its bytes (a HELLO and its reply both get
through about one try in 30) is still answered within the handshake timeout. A HELLO and its
reply take about 3 ms of wire time at 115200 baud."""


def _host_us() -> int:
    return int(time.monotonic() * 1e6) & _U32


@dataclass
class LinkConfig:
    """How the host talks to the device and what it arms it with."""

    baudrate: int = codec.DEFAULT_BAUDRATE
    """Serial baud rate (ignored by ptys and sockets); the firmware's default."""
    watchdog_ms: int = 100
    """Device watchdog: longest gap between set-points before it levels the plate (10..5000)."""
    slew_limit_deg_per_s: int = 600
    """Fastest the device may move a servo while armed (°/s, 1..65535)."""
    servo_min_deg: tuple[float, ...] = (-45.0, -45.0)
    """Lowest horn angle per servo (°, relative to the servo centre); set-points are clipped.
    Two or three angles: their number is the link's servo count, which the device must drive."""
    servo_max_deg: tuple[float, ...] = (45.0, 45.0)
    """Highest horn angle per servo (°)."""
    level_deg: tuple[float, ...] = (0.0, 0.0)
    """Horn angles that put the plate level (``ServoMap.tilt_to_servo(0, 0)``)."""
    level_slew_deg_per_s: int | None = None
    """Rate of the ramp to level after failsafe/DISARM (°/s); None keeps the device's value."""
    telemetry_period_ms: int | None = None
    """Period of unsolicited telemetry (5..1000 ms); None keeps the device's value (20)."""
    handshake_timeout_s: float = 3.0
    """How long connect() waits for HELLO_REPLY (a real Arduino boots ~1.5 s after opening).
    HELLO is sent again every 0.01-0.03 s (HELLO_INTERVAL_S, jittered) until then, so a noisy
    line gets about 150 tries (a reply to any of them counts: they share the nonce)."""
    open_delay_s: float = 0.0
    """Wait this long after opening the port before the first HELLO: boards that reset when the
    port opens (Uno, Nano) run their bootloader first, and some bootloaders hang on early bytes
    (2.0 is safe for those)."""
    request_timeout_s: float = 0.02
    """How long a command waits for its reply before it is sent again: the control loop's
    period, as set-points are resent (a round trip is a few ms; every command is safe to repeat,
    and a late reply to an earlier try still counts)."""
    request_retries: int = 250
    """How many times a command is sent before ProtocolTimeoutError (with the defaults: after
    5 s). With 10 % of the bytes corrupted an ARM and its ACK both get through about one try in
    50 (0.9^37), so 250 tries all fail about once in 160 commands (at 5 %: never seen); on a
    clean line the first try answers."""
    write_timeout_s: float = 0.005
    """Longest a write may block on ports other than a plain POSIX device/pty (``socket://``,
    ``spy://``); on those a write never blocks. A set-point that does not fit is dropped."""
    auto_recover: bool = True
    """After a device reset, say HELLO again and re-arm if the host had armed."""
    rearm_after_failsafe: bool = False
    """Re-arm automatically when the device reports FAILSAFE while the host wants it armed."""
    disarm_wait_s: float = 1.0
    """On close, how long to wait for the servos to reach level (0: do not wait)."""
    touch_rate_hz: int | None = None
    """Touch panel readings per second the device is asked for at connect and after a
    reset (1..400; needs the TOUCH_PANEL capability); None leaves the panel off."""

    def __post_init__(self) -> None:
        for name in ("baudrate", "watchdog_ms", "slew_limit_deg_per_s", "request_retries",
                     "level_slew_deg_per_s", "telemetry_period_ms"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
                raise ValueError(f"LinkConfig.{name} must be an integer, got {value!r}")
        if self.baudrate <= 0:
            raise ValueError(f"LinkConfig.baudrate must be a positive integer (e.g. 115200), "
                             f"got {self.baudrate!r}")
        if not 10 <= self.watchdog_ms <= 5000:
            raise ValueError(f"LinkConfig.watchdog_ms must lie in 10..5000, got "
                             f"{self.watchdog_ms!r}")
        if not 1 <= self.slew_limit_deg_per_s <= 65535:
            raise ValueError("LinkConfig.slew_limit_deg_per_s must lie in 1..65535, got "
                             f"{self.slew_limit_deg_per_s!r}")
        for name in ("servo_min_deg", "servo_max_deg", "level_deg"):
            value = tuple(float(v) for v in getattr(self, name))
            if (len(value) not in codec.SERVO_COUNTS
                    or not all(math.isfinite(v) and -90 <= v <= 90 for v in value)):
                raise ValueError(f"LinkConfig.{name} must be two or three angles within ±90°, "
                                 f"got {getattr(self, name)!r}")
            setattr(self, name, value)
        if not len(self.servo_min_deg) == len(self.servo_max_deg) == len(self.level_deg):
            raise ValueError(
                "LinkConfig.servo_min_deg, servo_max_deg and level_deg must name the same number "
                f"of servos, got {len(self.servo_min_deg)}, {len(self.servo_max_deg)} and "
                f"{len(self.level_deg)}")
        for i in range(self.servo_count):
            lo, hi, lv = self.servo_min_deg[i], self.servo_max_deg[i], self.level_deg[i]
            if not lo < hi:
                raise ValueError(f"LinkConfig.servo_min_deg[{i}] ({lo}) must be below "
                                 f"servo_max_deg[{i}] ({hi})")
            if not lo <= lv <= hi:
                raise ValueError(f"LinkConfig.level_deg[{i}] ({lv}) must lie within "
                                 f"[{lo}, {hi}]")
        if self.telemetry_period_ms is not None and not 5 <= self.telemetry_period_ms <= 1000:
            raise ValueError("LinkConfig.telemetry_period_ms must be None or in 5..1000, got "
                             f"{self.telemetry_period_ms!r}")
        if self.level_slew_deg_per_s is not None and not 1 <= self.level_slew_deg_per_s <= 65535:
            raise ValueError("LinkConfig.level_slew_deg_per_s must be None or in 1..65535, got "
                             f"{self.level_slew_deg_per_s!r}")
        for name in ("handshake_timeout_s", "request_timeout_s", "write_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LinkConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.request_retries < 1:
            raise ValueError(f"LinkConfig.request_retries must be >= 1, got "
                             f"{self.request_retries!r}")
        if self.touch_rate_hz is not None and (
                isinstance(self.touch_rate_hz, bool) or not isinstance(self.touch_rate_hz, int)
                or not 1 <= self.touch_rate_hz <= 400):
            raise ValueError("LinkConfig.touch_rate_hz must be None or an integer in 1..400, "
                             f"got {self.touch_rate_hz!r}")
        if not self.open_delay_s >= 0:
            raise ValueError(f"LinkConfig.open_delay_s must be >= 0, got {self.open_delay_s!r}")
        if self.disarm_wait_s < 0:
            raise ValueError(f"LinkConfig.disarm_wait_s must be >= 0, got {self.disarm_wait_s!r}")

    @property
    def servo_count(self) -> int:
        """How many servos the link drives (2 or 3): the device must announce as many."""
        return len(self.level_deg)


@dataclass(frozen=True)
class TelemetrySample:
    """The newest TELEMETRY and what the host made of it."""

    state: int
    """Device state (``codec.State``)."""
    servo_deg: tuple[float, ...]
    """Servo outputs after clamp and slew (or measured, with SERVO_FEEDBACK), degrees; one per
    servo (2 or 3)."""
    fault_bits: int
    """``codec.Fault`` bits."""
    received_s: float
    """``time.monotonic()`` when the host decoded it."""
    rtt_s: float | None
    """Set-point to telemetry round trip if this telemetry answered a new set-point, else None."""
    fresh: bool
    """True if it arrived during the ``read()`` call that returned it."""
    telemetry: codec.Telemetry
    """The raw message (counters, device time, boot id, sequence numbers)."""

    @property
    def state_name(self) -> str:
        """``"boot"``, ``"idle"``, ``"armed"`` or ``"failsafe"``."""
        return State.NAMES.get(self.state, f"unknown({self.state})")

    @property
    def armed(self) -> bool:
        """True while the device accepts set-points."""
        return self.state == State.ARMED


@dataclass(frozen=True)
class TouchReading:
    """One TOUCH_SAMPLE and when it was taken, in the device's clock and mapped to the host's."""

    device_time_s: float
    """Device clock when X was sampled, seconds since the device booted (unwrapped: it keeps
    counting past the 71.6 min wrap of the µs field)."""
    host_time_s: float
    """The same instant on ``time.monotonic()``: the device time plus the smallest offset
    ``received - device time`` seen in the recent samples (the least delayed ones)."""
    received_s: float
    """``time.monotonic()`` when the host decoded it."""
    boot_id: int
    """The device session it came from."""
    sample: codec.TouchSample
    """The raw message: raw and filtered X/Y, pressure, flags, sequence number, X-Y offset."""

    @property
    def touched(self) -> bool:
        """True when the panel reported a touch (the X/Y values are a position)."""
        return bool(self.sample.flags & codec.TouchFlag.TOUCH)


@dataclass
class LinkStats:
    """Counters of one link session."""

    setpoints_sent: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    telemetry_received: int = 0
    write_stalls: int = 0
    """Set-points dropped because the OS buffer stayed full for write_timeout_s."""
    nonfinite_setpoints: int = 0
    """Set-points that were NaN/inf and were replaced by the level position."""
    clipped_setpoints: int = 0
    """Set-points outside [servo_min_deg, servo_max_deg] that were clipped to the limits."""
    resets_detected: int = 0
    rearms: int = 0
    naks: int = 0
    rtt_s: deque[float] = field(default_factory=lambda: deque(maxlen=10000))
    """Recent round-trip times (seconds)."""
    touch_samples_received: int = 0
    touch_samples_lost: int = 0
    """TOUCH_SAMPLEs the device took but the host never decoded (gaps in ``sample_seq``)."""


class ServoLink:
    """A servo link to a ballplate device (real or simulated) over a pyserial URL."""

    def __init__(self, port_url: str, baudrate: int | None = None,
                 config: LinkConfig | None = None) -> None:
        """Remember where the device is; nothing is opened until :meth:`connect`."""
        self.port_url = port_url
        self.config = config or LinkConfig()
        if baudrate is not None:
            self.config = dataclasses.replace(self.config, baudrate=baudrate)
        self.stats = LinkStats()
        self.hello: codec.HelloReply | None = None
        self.link_lost = False
        self._ser = None
        self._decoder = StreamDecoder()
        self._tx_seq = 0
        self._want_armed = False
        self._last_setpoint_seq: int | None = None
        self._latest: TelemetrySample | None = None
        self._last_tel_seq: int | None = None
        self._pending_nonce: int | None = None
        self._recover_sent_s = 0.0
        self._rearm_sent_s = 0.0
        self._pending_arm_seq: int | None = None
        self._prefix_delimiter = True
        self._fd: int | None = None
        self._touch = _TouchClock()

    # ---------------------------------------------------------------------------- properties
    @property
    def is_connected(self) -> bool:
        """True between a successful connect() and close()."""
        return self._ser is not None and self.hello is not None and not self.link_lost

    @property
    def boot_id(self) -> int | None:
        """Boot id of the device session the link is talking to."""
        return self.hello.boot_id if self.hello else None

    @property
    def last_setpoint_seq(self) -> int | None:
        """Sequence number of the newest set-point sent (TELEMETRY.last_seq echoes it)."""
        return self._last_setpoint_seq

    @property
    def drops(self) -> dict[str, int]:
        """Frames from the device the host dropped, by reason (``codec.DROP_REASONS``)."""
        return dict(self._decoder.drops)

    @property
    def recovering(self) -> bool:
        """True while the link is re-handshaking or re-arming after a device reset."""
        return self._pending_nonce is not None or self._pending_arm_seq is not None

    def seconds_since_telemetry(self) -> float:
        """Time since the last TELEMETRY arrived (inf if none yet): a stall or cut detector."""
        if self._latest is None:
            return math.inf
        return time.monotonic() - self._latest.received_s

    # ---------------------------------------------------------------------------- lifecycle
    def connect(self) -> codec.HelloReply:
        """Open the port and handshake.

        Raises:
            PortNotFoundError: ``auto`` found no board, or several.
            PortOpenError: the port cannot be opened (no such device, no permission, busy).
            HandshakeError: no HELLO_REPLY within ``handshake_timeout_s``.
            VersionMismatchError: the device speaks another major protocol version.
        """
        import serial  # pyserial; imported here so the codec stays importable without it

        if self._ser is not None:
            raise ProtocolError(f"{self.port_url}: already connected; call close() first")
        try:
            # Exclusive open, ``auto`` resolved, FTDI latency timer lowered (ports.open_serial).
            self._ser = open_serial(self.port_url, baudrate=self.config.baudrate, timeout=0,
                                    write_timeout=self.config.write_timeout_s)
        except PortNotFoundError:
            raise
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortOpenError(f"cannot open {self.port_url!r}: {exc}; is the device "
                                "plugged in / the simulated device running? (list the ports "
                                "with ballplate-ports)") from exc
        self.link_lost = False
        self._fd = _plain_posix_fd(self._ser)
        try:
            if self.config.open_delay_s:
                time.sleep(self.config.open_delay_s)
            self.hello = self._handshake(self.config.handshake_timeout_s)
            cfg = self.config
            if cfg.telemetry_period_ms is not None:
                self.set_config(codec.ConfigKey.TELEMETRY_PERIOD_MS, cfg.telemetry_period_ms)
            if cfg.level_slew_deg_per_s is not None:
                self.set_config(codec.ConfigKey.LEVEL_SLEW_DEG_PER_S, cfg.level_slew_deg_per_s)
            if cfg.touch_rate_hz is not None:
                self._start_touch()
        except BaseException:
            self._close_port()
            raise
        return self.hello

    def _handshake(self, timeout_s: float) -> codec.HelloReply:
        nonce = int.from_bytes(os.urandom(4), "little") | 1
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                self._write_frame(codec.Hello(PROTOCOL_MAJOR, PROTOCOL_MINOR, nonce))
                next_send = time.monotonic() + random.uniform(*HELLO_INTERVAL_S)
            for frame in self._poll_frames():
                m = frame.message
                if isinstance(m, codec.HelloReply) and m.nonce == nonce:
                    if m.proto_major != PROTOCOL_MAJOR:
                        raise VersionMismatchError(
                            f"{self.port_url}: the device speaks protocol "
                            f"v{m.proto_major}.{m.proto_minor} (firmware "
                            f"{m.fw_major}.{m.fw_minor}.{m.fw_patch}), this host speaks "
                            f"v{PROTOCOL_MAJOR}.{PROTOCOL_MINOR}; major versions must match. "
                            "Flash the firmware from this ballplate release or install the "
                            "ballplate version that matches the firmware.")
                    self._check_servo_count(m)
                    return m
            time.sleep(0.002)
        raise HandshakeError(
            f"{self.port_url}: no HELLO_REPLY within {timeout_s:.1f} s (sent HELLO every "
            f"{HELLO_INTERVAL_S[0]:.2f}-{HELLO_INTERVAL_S[1]:.2f} s; decoder drops: "
            f"{dict(self._decoder.drops)}). Check the baud rate "
            f"({self.config.baudrate}), the cable and that the ballplate firmware is flashed.")

    def _start_touch(self) -> None:
        assert self.hello is not None and self.config.touch_rate_hz is not None
        if not self.hello.capabilities & codec.Capability.TOUCH_PANEL:
            raise DeviceRejectedError(
                ErrorCode.UNKNOWN_KEY, f"{self.port_url}: the device has no touch panel (protocol "
                f"v{self.hello.proto_major}.{self.hello.proto_minor}, capabilities "
                f"{self.hello.capabilities:#06x} lack TOUCH_PANEL); build the firmware with "
                f"make TOUCH=1 and wire the panel (docs/hardware.md), or use the camera")
        self.set_config(codec.ConfigKey.TOUCH_RATE_HZ, self.config.touch_rate_hz)

    def restart_touch(self) -> None:
        """Ask the device for its panel readings again (SET_CONFIG TOUCH_RATE_HZ, allowed while
        armed), without waiting for the answer: for a panel found silent."""
        self._check_connected()
        if self.config.touch_rate_hz is not None:
            self._write_frame(codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ,
                                              self.config.touch_rate_hz))

    def touch_readings(self) -> list[TouchReading]:
        """The touch panel readings decoded since the last call, oldest first (at most the
        newest 1024). :meth:`read` drains the port; this only hands over what it found."""
        out = list(self._touch.queue)
        self._touch.queue.clear()
        return out

    def _check_servo_count(self, reply: codec.HelloReply) -> None:
        want = self.config.servo_count
        if reply.servo_count != want:
            raise ServoCountMismatchError(
                f"{self.port_url}: the device drives {reply.servo_count} servos, this host "
                f"wants {want} (the rig's servo count); flash the firmware built for this rig "
                "(firmware/Makefile RIG=...) or run with the rig the device was built for.")

    def close(self) -> None:
        """Disarm (the device ramps to level), wait for level, close the port. Idempotent."""
        if self._ser is None:
            return
        try:
            if not self.link_lost and self.hello is not None:
                self.disarm(wait_level_s=self.config.disarm_wait_s)
        except ProtocolError as exc:
            log.warning("%s: could not disarm on close: %s", self.port_url, exc)
        finally:
            self._close_port()

    def _close_port(self) -> None:
        ser, self._ser = self._ser, None
        self._fd = None
        self.hello = None
        self._want_armed = False
        if ser is not None:
            try:
                ser.close()
            except Exception as exc:  # noqa: BLE001 - closing a dead port may raise anything
                log.debug("closing %s: %s", self.port_url, exc)

    def __enter__(self) -> ServoLink:
        if self._ser is None:
            self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------------------- commands
    def arm(self, watchdog_ms: int | None = None, slew_limit_deg_per_s: int | None = None
            ) -> None:
        """Arm with the configured limits (optionally overriding watchdog and slew limit)."""
        cfg = self.config
        if watchdog_ms is not None or slew_limit_deg_per_s is not None:
            self.config = dataclasses.replace(
                cfg, watchdog_ms=cfg.watchdog_ms if watchdog_ms is None else watchdog_ms,
                slew_limit_deg_per_s=(cfg.slew_limit_deg_per_s if slew_limit_deg_per_s is None
                                      else slew_limit_deg_per_s))
        self._want_armed = True
        for attempt in range(3):
            try:
                self._request(self._arm_message(), (codec.Ack,))
                return
            except DeviceRejectedError as exc:
                # A device that reset since our HELLO answers NO_HELLO (it forgot the HELLO)
                # or STALE_BOOT_ID (it heard a HELLO, not ours): say HELLO again, then ARM.
                if exc.code in _RESET_CODES and attempt < 2:
                    self._pending_nonce = None
                    self.hello = self._handshake(self.config.handshake_timeout_s)
                    continue
                self._want_armed = False
                raise

    def _arm_message(self) -> codec.Arm:
        cfg = self.config
        assert self.hello is not None
        lo, hi, level = ([_cdeg(v) for v in values] for values in
                         (cfg.servo_min_deg, cfg.servo_max_deg, cfg.level_deg))
        third = (lo[2], hi[2], level[2]) if cfg.servo_count == 3 else ()
        return codec.Arm(cfg.watchdog_ms, cfg.slew_limit_deg_per_s, lo[0], hi[0], lo[1], hi[1],
                         level[0], level[1], self.hello.boot_id, *third)

    def disarm(self, wait_level_s: float = 0.0) -> None:
        """DISARM (the device ramps to level); optionally wait until telemetry shows level."""
        self._want_armed = False
        self._request(codec.Disarm(), (codec.Ack,))
        if wait_level_s <= 0:
            return
        level = self.config.level_deg
        deadline = time.monotonic() + wait_level_s
        while time.monotonic() < deadline:
            sample = self.read()
            if (sample is not None and sample.fresh and sample.state != State.ARMED
                    and all(abs(s - lv) < 0.02 for s, lv in zip(sample.servo_deg, level,
                                                                 strict=True))):
                return
            time.sleep(0.005)

    def ping(self) -> float:
        """Round trip of a PING (seconds)."""
        t = _host_us()
        self._request(codec.Ping(t), (codec.Pong,))
        return ((_host_us() - t) & _U32) / 1e6

    def get_config(self, key: int) -> int:
        """Read a device config value (``codec.ConfigKey``)."""
        reply = self._request(codec.GetConfig(key), (codec.ConfigValue,))
        return reply.value  # type: ignore[attr-defined]

    def set_config(self, key: int, value: int) -> int:
        """Set a device config value (not while armed); returns the value now in force."""
        reply = self._request(codec.SetConfig(key, value), (codec.ConfigValue,))
        return reply.value  # type: ignore[attr-defined]

    def _request(self, message: codec.Message, expect: tuple[type, ...]) -> codec.Message:
        self._check_connected()
        seqs: set[int] = set()  # a late reply to an earlier try answers the command too
        for _ in range(self.config.request_retries):
            seqs.add(self._write_frame(message))
            deadline = time.monotonic() + self.config.request_timeout_s
            while time.monotonic() < deadline:
                for frame in self._poll_frames():
                    reply = self._match(frame, message, seqs, expect)
                    if reply is not None:
                        return reply
                time.sleep(0.001)
        raise ProtocolTimeoutError(
            f"{self.port_url}: no answer to {type(message).__name__} after "
            f"{self.config.request_retries} tries of {self.config.request_timeout_s:.2f} s; "
            "the device may be stalled or the link broken")

    def _match(self, frame: Frame, sent: codec.Message, seqs: set[int],
               expect: tuple[type, ...]) -> codec.Message | None:
        m = frame.message
        if isinstance(m, codec.Nak) and m.acked_seq in seqs and m.acked_type == sent.TYPE:
            self.stats.naks += 1
            raise DeviceRejectedError(
                m.error, f"{self.port_url}: the device refused {type(sent).__name__}: "
                f"{ErrorCode.NAMES.get(m.error, m.error)} (code {m.error}, device state "
                f"{State.NAMES.get(m.state, m.state)})")
        if not isinstance(m, expect):
            return None
        if isinstance(m, codec.Ack):
            return m if (m.acked_seq in seqs and m.acked_type == sent.TYPE) else None
        if isinstance(m, codec.Pong):
            return m if m.echo_host_time_us == sent.host_time_us else None  # type: ignore
        if isinstance(m, codec.ConfigValue):
            return m if m.key == sent.key else None  # type: ignore[attr-defined]
        return m

    # ---------------------------------------------------------------------------- hot path
    def send(self, *servo_deg: float) -> tuple[float, ...]:
        """Send a latest-wins set-point, one angle per servo (°, 2 or 3 as the link's
        ``servo_count``); returns the angles actually sent (clipped, 0.01°).

        Never blocks for longer than ``write_timeout_s`` and never flushes. Non-finite angles
        are replaced by the level position.

        Raises:
            LinkLostError: the port has gone.
            ValueError: not one angle per servo.
        """
        self._check_connected()
        cfg = self.config
        if len(servo_deg) != cfg.servo_count:
            raise ValueError(f"send() takes {cfg.servo_count} servo angles on this link, got "
                             f"{len(servo_deg)}")
        out = []
        for i, value in enumerate(servo_deg):
            if not math.isfinite(value):
                self.stats.nonfinite_setpoints += 1
                value = cfg.level_deg[i]
            if not cfg.servo_min_deg[i] <= value <= cfg.servo_max_deg[i]:
                if not self.stats.clipped_setpoints:
                    log.warning("%s: servo %d set-point %.2f° lies outside the limits [%.2f, "
                                "%.2f]°: clipped (counted in stats.clipped_setpoints)",
                                self.port_url, i + 1, value, cfg.servo_min_deg[i],
                                cfg.servo_max_deg[i])
                self.stats.clipped_setpoints += 1
                value = min(max(value, cfg.servo_min_deg[i]), cfg.servo_max_deg[i])
            out.append(_cdeg(value))
        self._last_setpoint_seq = self._write_frame(
            codec.Setpoint(out[0], out[1], _host_us(), *out[2:]))
        self.stats.setpoints_sent += 1
        return tuple(v / 100.0 for v in out)

    def send_level(self) -> tuple[float, ...]:
        """Send the level position as a set-point."""
        return self.send(*self.config.level_deg)

    def read(self) -> TelemetrySample | None:
        """Drain the port, handle every frame, return the newest telemetry (None until one)."""
        self._check_connected()
        if self._latest is not None and self._latest.fresh:
            self._latest = _replace_fresh(self._latest, False)
        self._poll_frames()
        self._maybe_recover()
        return self._latest

    # ---------------------------------------------------------------------------- internals
    def _check_connected(self) -> None:
        if self.link_lost:
            raise LinkLostError(f"{self.port_url}: the link was lost; close() and connect() "
                                "again once the device is back")
        if self._ser is None:
            raise DeviceNotConnectedError(f"{self.port_url}: not connected; call connect() "
                                          "or use the link as a context manager")

    def _lost(self, exc: BaseException) -> LinkLostError:
        self.link_lost = True
        return LinkLostError(f"{self.port_url}: link lost ({exc}); the device watchdog will "
                             "level the plate")

    def _write_frame(self, message: codec.Message) -> int:
        import serial

        seq = self._tx_seq
        self._tx_seq = (seq + 1) & 0xFF
        wire = codec.encode_frame(message, seq)
        if self._prefix_delimiter or not isinstance(message, codec.Setpoint):
            # A leading delimiter ends any half frame or line garbage before this frame, so a
            # command is not lost to it. Set-points skip it (one byte in 14) unless the previous
            # write was cut short.
            wire = b"\x00" + wire
            self._prefix_delimiter = False
        assert self._ser is not None
        try:
            if self._fd is not None:
                # A plain POSIX port (device, pty): one non-blocking write(2), which says exactly
                # how much went out; pyserial's timed write can report a write that completed
                # as timed out when the process was descheduled.
                try:
                    n = os.write(self._fd, wire)
                except BlockingIOError:
                    n = 0
            else:
                n = self._ser.write(wire)
        except serial.SerialTimeoutException:
            self.stats.write_stalls += 1
            self._prefix_delimiter = True
            return seq
        except (serial.SerialException, OSError) as exc:
            raise self._lost(exc) from exc
        if n is not None and n < len(wire):
            self.stats.write_stalls += 1
            self._prefix_delimiter = True
        self.stats.bytes_sent += len(wire) if n is None else n
        return seq

    def _poll_frames(self) -> list[Frame]:
        import serial

        assert self._ser is not None
        frames: list[Frame] = []
        for _ in range(64):  # until the port is empty (a pty hands out ~4 KB per read)
            try:
                data = self._ser.read(_READ_CHUNK)
            except (serial.SerialException, OSError) as exc:
                raise self._lost(exc) from exc
            if not data:
                break
            self.stats.bytes_received += len(data)
            frames += self._decoder.feed(data)
        now = time.monotonic()
        for frame in frames:
            self._handle(frame, now)
        return frames

    def _handle(self, frame: Frame, now: float) -> None:
        m = frame.message
        if isinstance(m, codec.Telemetry):
            self.stats.telemetry_received += 1
            if self.hello is not None and m.boot_id != self.hello.boot_id:
                self._device_reset(m.boot_id)
            rtt = None
            if (self._last_tel_seq is not None and m.last_seq != self._last_tel_seq
                    and m.state == State.ARMED and m.echo_host_time_us):
                rtt = ((_host_us() - m.echo_host_time_us) & _U32) / 1e6
                if rtt < 10.0:
                    self.stats.rtt_s.append(rtt)
                else:
                    rtt = None
            self._last_tel_seq = m.last_seq
            self._latest = TelemetrySample(
                m.state, tuple(v / 100.0 for v in m.servo_cdeg), m.fault_bits, now, rtt, True, m)
        elif isinstance(m, codec.TouchSample):
            self._touch.add(m, now, self)
        elif isinstance(m, codec.HelloReply):
            if self._pending_nonce is not None and m.nonce == self._pending_nonce:
                self._pending_nonce = None
                self.hello = m
                if self.config.touch_rate_hz is not None:
                    # Configuration is volatile: the reset device's panel is off again. Sent
                    # before the ARM (SET_CONFIG is refused while armed); not waited for.
                    self._write_frame(codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ,
                                                      self.config.touch_rate_hz))
                if self._want_armed:
                    self._pending_arm_seq = self._write_frame(self._arm_message())
                    self._rearm_sent_s = now
            elif self.hello is not None and m.boot_id != self.hello.boot_id:
                self._device_reset(m.boot_id)
        elif isinstance(m, codec.Ack):
            if self._pending_arm_seq is not None and m.acked_seq == self._pending_arm_seq:
                self._pending_arm_seq = None
                self.stats.rearms += 1
        elif (isinstance(m, codec.Nak) and self._pending_arm_seq is not None
              and m.acked_seq == self._pending_arm_seq):
            self._pending_arm_seq = None
            self.stats.naks += 1
            if m.error in _RESET_CODES and self._pending_nonce is None:
                # The device reset and we missed both its boot announcement and a telemetry
                # with the new boot id: it says NO_HELLO. Handshake again, then re-arm.
                self.stats.resets_detected += 1
                log.warning("%s: re-arm refused with %s: the device reset; saying HELLO again",
                            self.port_url, ErrorCode.NAMES.get(m.error, m.error))
                self._last_tel_seq = None
                self._start_recovery()
            else:
                log.warning("%s: re-arm refused: %s", self.port_url,
                            ErrorCode.NAMES.get(m.error, m.error))

    def _device_reset(self, new_boot_id: int) -> None:
        if self._pending_nonce is not None:
            return
        self.stats.resets_detected += 1
        log.warning("%s: device reset detected (boot id %08x -> %08x)", self.port_url,
                    self.boot_id or 0, new_boot_id)
        self._last_tel_seq = None
        if self.config.auto_recover:
            self._start_recovery()

    def _start_recovery(self) -> None:
        self._pending_nonce = int.from_bytes(os.urandom(4), "little") | 1
        self._recover_sent_s = time.monotonic()
        self._write_frame(codec.Hello(PROTOCOL_MAJOR, PROTOCOL_MINOR, self._pending_nonce))

    def _maybe_recover(self) -> None:
        now = time.monotonic()
        if self._pending_nonce is not None and now - self._recover_sent_s > 0.25:
            self._recover_sent_s = now
            self._write_frame(codec.Hello(PROTOCOL_MAJOR, PROTOCOL_MINOR, self._pending_nonce))
        if self._pending_arm_seq is not None and now - self._rearm_sent_s > 0.25:
            self._pending_arm_seq = self._write_frame(self._arm_message())
            self._rearm_sent_s = now
        latest = self._latest
        if (self.config.rearm_after_failsafe and self._want_armed and latest is not None
                and latest.fresh and latest.state == State.FAILSAFE and not self.recovering
                and self.hello is not None and latest.telemetry.boot_id == self.hello.boot_id
                and now - self._rearm_sent_s > 0.1):  # telemetry sent before the ARM landed
            self._pending_arm_seq = self._write_frame(self._arm_message())
            self._rearm_sent_s = now
        if (self._want_armed and latest is not None and latest.fresh and not self.recovering
                and latest.state == State.IDLE and self.hello is not None
                and latest.telemetry.boot_id == self.hello.boot_id and self.config.auto_recover
                and now - self._rearm_sent_s > 0.25):
            # The device is idle although we armed it (e.g. the ARM was lost after a reset).
            self._pending_arm_seq = self._write_frame(self._arm_message())
            self._rearm_sent_s = now


def _plain_posix_fd(ser: object) -> int | None:
    """The file descriptor of a pyserial POSIX port whose write() is not overridden (spy://
    overrides it to log), else None."""
    try:
        from serial import serialposix
    except ImportError:  # Windows
        return None
    if isinstance(ser, serialposix.Serial) and type(ser).write is serialposix.Serial.write:
        return ser.fd
    return None


def _cdeg(deg: float) -> int:
    return int(round(deg * 100.0))


def _replace_fresh(sample: TelemetrySample, fresh: bool) -> TelemetrySample:
    return TelemetrySample(sample.state, sample.servo_deg, sample.fault_bits, sample.received_s,
                           sample.rtt_s, fresh, sample.telemetry)


class _TouchClock:
    """The touch readings on their way to the caller, and the device-to-host clock mapping."""

    WINDOW = 256
    """Samples the offset's minimum is taken over (about 1.3 s at 200/s: long enough to catch
    an undelayed sample, short enough to follow the two clocks' drift)."""

    def __init__(self) -> None:
        self.queue: deque[TouchReading] = deque(maxlen=1024)
        self._offsets: deque[float] = deque(maxlen=self.WINDOW)
        self._boot_id: int | None = None
        self._last_us = 0
        self._wraps = 0
        self._last_seq: int | None = None

    def add(self, m: codec.TouchSample, now: float, link: ServoLink) -> None:
        boot_id = link.boot_id if link.boot_id is not None else 0
        if boot_id != self._boot_id:  # a new device session: its clock starts again
            self._boot_id, self._wraps, self._last_seq = boot_id, 0, None
            self._last_us = m.device_time_us
            self._offsets.clear()
        if m.device_time_us < self._last_us and self._last_us - m.device_time_us > 1 << 31:
            self._wraps += 1
        self._last_us = m.device_time_us
        stats = link.stats
        stats.touch_samples_received += 1
        if self._last_seq is not None:
            stats.touch_samples_lost += (m.sample_seq - self._last_seq - 1) & 0xFFFF
        self._last_seq = m.sample_seq
        device_s = (self._wraps * (1 << 32) + m.device_time_us) / 1e6
        self._offsets.append(now - device_s)
        self.queue.append(TouchReading(device_s, device_s + min(self._offsets), now, boot_id,
                                       m))
