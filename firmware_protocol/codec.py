"""Pure codec of the ballplate serial protocol (spec: ``PROTOCOL.md`` next to this file).

A frame on the wire is ``COBS(type | seq | payload | crc16_le) 0x00``. The CRC is
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) over type, seq and
payload. Every message has a fixed payload length; a frame whose length does not match its type
is dropped. Pure functions only: no I/O, no clocks, no state except in :class:`StreamDecoder`.
"""

from __future__ import annotations

import binascii
import struct
from collections import Counter
from dataclasses import dataclass, fields
from typing import ClassVar, NamedTuple

from ballplate.firmware_protocol.errors import EncodeError, FrameError

__all__ = [
    "Ack", "Arm", "ConfigValue", "Disarm", "Frame", "GetConfig", "Hello", "HelloReply", "Message",
    "Nak", "Ping", "Pong", "SetConfig", "Setpoint", "StreamDecoder", "Telemetry", "TouchSample",
    "TouchFlag",
    "cobs_decode", "cobs_encode", "crc16", "decode_frame", "encode_frame", "DROP_REASONS",
    "MESSAGE_TYPES", "PROTOCOL_MAJOR", "PROTOCOL_MINOR", "MAX_PAYLOAD_LEN", "MAX_FRAME_LEN",
    "MAX_ENCODED_LEN", "State", "Fault", "ErrorCode", "ConfigKey", "Capability",
    "DEFAULT_BAUDRATE", "SERVO_COUNTS", "payload_len",
]

PROTOCOL_MAJOR = 2
PROTOCOL_MINOR = 1
"""2.1 added TOUCH_SAMPLE, the TOUCH_PANEL capability and the TOUCH_RATE_HZ key (§6: minor)."""
SERVO_COUNTS = (2, 3)
"""How many servos a device may drive (HELLO_REPLY ``servo_count``; §4 of the spec)."""
MAX_PAYLOAD_LEN = 48
"""Largest payload any message of this major version may carry (bytes)."""
MAX_FRAME_LEN = 2 + MAX_PAYLOAD_LEN + 2
"""type + seq + payload + CRC, before COBS (bytes)."""
MAX_ENCODED_LEN = MAX_FRAME_LEN + 1
"""COBS adds one byte per started 254 bytes; the 0x00 delimiter is not counted."""
MIN_FRAME_LEN = 4
DEFAULT_BAUDRATE = 250000
"""Line speed of the firmware (``BP_DEFAULT_BAUD`` in ``bp_protocol.h``) and the default of every
tool that opens a port: 0 % clock error on a 16 MHz AVR, where 115200 baud is off by
-3.5 %/+2.1 %. Each tool takes ``--baud`` for another firmware build."""

DROP_REASONS = ("cobs", "short", "crc", "unknown_type", "length", "oversize")
"""Why a frame can be dropped: bad COBS, under 4 bytes, CRC mismatch, unknown message type,
payload length wrong for the type, more than MAX_ENCODED_LEN bytes before a delimiter."""


class State:
    """Device states (TELEMETRY ``state``)."""

    BOOT = 0
    IDLE = 1
    ARMED = 2
    FAILSAFE = 3
    NAMES: ClassVar[dict[int, str]] = {0: "boot", 1: "idle", 2: "armed", 3: "failsafe"}


class Fault:
    """TELEMETRY ``fault_bits``."""

    WATCHDOG = 1 << 0
    """The watchdog expired; latched until the next successful ARM."""
    CLAMPED = 1 << 1
    """The last accepted SETPOINT was outside the armed servo limits and was clamped."""
    SLEW_LIMITED = 1 << 2
    """The servo output is still moving towards its target at the slew limit."""
    RX_ERROR = 1 << 3
    """A bad frame arrived since the previous TELEMETRY."""
    LEVELLING = 1 << 4
    """Not armed and the output is still ramping to the level position."""
    VERSION_MISMATCH = 1 << 5
    """The last HELLO asked for another major protocol version."""


class ErrorCode:
    """NAK error codes."""

    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    VERSION_MISMATCH = 3
    NO_HELLO = 4
    STALE_BOOT_ID = 5
    BAD_ARGUMENT = 6
    UNKNOWN_KEY = 7
    BAD_STATE = 8
    NAMES: ClassVar[dict[int, str]] = {
        1: "unknown message type", 2: "payload length wrong for the message type",
        3: "major protocol version mismatch", 4: "ARM before a HELLO since boot",
        5: "ARM names another boot id (the device has reset since HELLO)",
        6: "argument out of range", 7: "unknown config key",
        8: "not allowed in the current state"}


class ConfigKey:
    """GET_CONFIG / SET_CONFIG keys (values are int32)."""

    TELEMETRY_PERIOD_MS = 1
    """Period of unsolicited TELEMETRY, 5..1000 ms (default 20)."""
    TELEMETRY_ON_SETPOINT = 2
    """1: send TELEMETRY right after each accepted SETPOINT (default), 0: only periodically."""
    LEVEL_SLEW_DEG_PER_S = 3
    """Rate at which the output ramps to level after watchdog expiry or DISARM, 1..65535 deg/s
    (default 90)."""
    TOUCH_RATE_HZ = 4
    """Touch panel readings per second, each sent as a TOUCH_SAMPLE, 0..400 (0: off, the
    default); only on a device with the TOUCH_PANEL capability (protocol 2.1); the one key
    that may be set while ARMED."""
    RANGES: ClassVar[dict[int, tuple[int, int]]] = {1: (5, 1000), 2: (0, 1), 3: (1, 65535),
                                                    4: (0, 400)}
    DEFAULTS: ClassVar[dict[int, int]] = {1: 20, 2: 1, 3: 90, 4: 0}


class Capability:
    """HELLO_REPLY ``capabilities`` bits."""

    SERVO_FEEDBACK = 1 << 0
    """TELEMETRY servo positions are measured; without it they are the commanded outputs."""
    SIMULATED = 1 << 1
    """The device is the simulated device (``ballplate-device-sim``)."""
    TELEMETRY_ON_SETPOINT = 1 << 2
    """The device can answer each SETPOINT with a TELEMETRY (config key 2)."""
    TOUCH_PANEL = 1 << 3
    """A 4-wire resistive touch panel is wired to the device: it sends TOUCH_SAMPLE at the
    rate of config key TOUCH_RATE_HZ (protocol 2.1)."""


class TouchFlag:
    """TOUCH_SAMPLE ``flags`` bits."""

    TOUCH = 1 << 0
    """The pressure reading says the panel is pressed: the X/Y values are a position."""
    FILTER_RESET = 1 << 1
    """The filter restarted at this sample (the first touch after none)."""


@dataclass(frozen=True)
class Message:
    """Base of all messages; subclasses set TYPE and FORMAT (struct, little-endian)."""

    TYPE: ClassVar[int] = -1
    FORMAT: ClassVar[str] = "<"
    TAIL: ClassVar[str] = ""
    """struct codes of the optional last fields (the third servo's, HELLO_REPLY's servo count):
    a message whose tail fields are all None has the shorter layout ``FORMAT``, one with all of
    them set has ``FORMAT + TAIL``."""


@dataclass(frozen=True)
class Hello(Message):
    """host -> device: start of the handshake."""

    TYPE: ClassVar[int] = 0x01
    FORMAT: ClassVar[str] = "<BBI"
    proto_major: int = PROTOCOL_MAJOR
    proto_minor: int = PROTOCOL_MINOR
    nonce: int = 0
    """Echoed in HELLO_REPLY so the host can tell its reply from a stale or unsolicited one."""


@dataclass(frozen=True)
class Arm(Message):
    """host -> device: enter ARMED with these limits (ACK or NAK)."""

    TYPE: ClassVar[int] = 0x02
    FORMAT: ClassVar[str] = "<HHhhhhhhI"
    watchdog_ms: int
    """Longest gap between valid set-points before failsafe, 10..5000 ms."""
    slew_limit_deg_per_s: int
    """Fastest the output may move while armed, 1..65535 °/s per servo."""
    servo1_min_cdeg: int
    servo1_max_cdeg: int
    servo2_min_cdeg: int
    servo2_max_cdeg: int
    level1_cdeg: int
    """Servo 1 angle with the plate level (where failsafe and DISARM ramp to)."""
    level2_cdeg: int
    boot_id: int
    """Boot id from the HELLO_REPLY this ARM is based on (NAK STALE_BOOT_ID after a reset)."""
    servo3_min_cdeg: int | None = None
    """Servo 3 lower limit (a three-servo device only; None on a two-servo link)."""
    servo3_max_cdeg: int | None = None
    level3_cdeg: int | None = None
    TAIL: ClassVar[str] = "hhh"

    @property
    def min_cdeg(self) -> tuple[int, ...]:
        """Lower limit of each servo (2 or 3)."""
        return _present(self.servo1_min_cdeg, self.servo2_min_cdeg, self.servo3_min_cdeg)

    @property
    def max_cdeg(self) -> tuple[int, ...]:
        """Upper limit of each servo (2 or 3)."""
        return _present(self.servo1_max_cdeg, self.servo2_max_cdeg, self.servo3_max_cdeg)

    @property
    def level_cdeg(self) -> tuple[int, ...]:
        """Level position of each servo (2 or 3)."""
        return _present(self.level1_cdeg, self.level2_cdeg, self.level3_cdeg)


@dataclass(frozen=True)
class Setpoint(Message):
    """host -> device: latest-wins servo targets; never acknowledged."""

    TYPE: ClassVar[int] = 0x03
    FORMAT: ClassVar[str] = "<hhI"
    servo1_cdeg: int
    """Servo 1 horn angle relative to its centre, 0.01° units."""
    servo2_cdeg: int
    host_time_us: int
    """Host clock (µs, mod 2^32), echoed in TELEMETRY for round-trip time."""
    servo3_cdeg: int | None = None
    """Servo 3 target (a three-servo device only; None on a two-servo link)."""
    TAIL: ClassVar[str] = "h"

    @property
    def servo_cdeg(self) -> tuple[int, ...]:
        """Target of each servo (2 or 3)."""
        return _present(self.servo1_cdeg, self.servo2_cdeg, self.servo3_cdeg)


@dataclass(frozen=True)
class Disarm(Message):
    """host -> device: leave ARMED/FAILSAFE for IDLE and ramp to level (ACK)."""

    TYPE: ClassVar[int] = 0x04
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class Ping(Message):
    """host -> device: answered with PONG."""

    TYPE: ClassVar[int] = 0x05
    FORMAT: ClassVar[str] = "<I"
    host_time_us: int


@dataclass(frozen=True)
class GetConfig(Message):
    """host -> device: answered with CONFIG_VALUE or NAK UNKNOWN_KEY."""

    TYPE: ClassVar[int] = 0x06
    FORMAT: ClassVar[str] = "<B"
    key: int


@dataclass(frozen=True)
class SetConfig(Message):
    """host -> device: answered with CONFIG_VALUE (the value now in force) or NAK."""

    TYPE: ClassVar[int] = 0x07
    FORMAT: ClassVar[str] = "<Bi"
    key: int
    value: int


@dataclass(frozen=True)
class HelloReply(Message):
    """device -> host: answer to HELLO, also sent unsolicited (nonce 0) once after every boot."""

    TYPE: ClassVar[int] = 0x81
    FORMAT: ClassVar[str] = "<BBBBBBHII"
    proto_major: int
    proto_minor: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    max_frame_len: int
    capabilities: int
    boot_id: int
    """Random, changes on every reset."""
    nonce: int
    servo_count: int | None = None
    """How many servos the device drives (2 or 3); None in the version-1 layout (16 bytes),
    which a device of another major version may send and a host must still read (§6)."""
    TAIL: ClassVar[str] = "B"


@dataclass(frozen=True)
class Telemetry(Message):
    """device -> host: state report after each accepted SETPOINT and every telemetry period."""

    TYPE: ClassVar[int] = 0x82
    FORMAT: ClassVar[str] = "<BBHIIIhhHHHH"
    state: int
    last_seq: int
    """Sequence number of the last accepted SETPOINT."""
    fault_bits: int
    boot_id: int
    echo_host_time_us: int
    """host_time_us of the last accepted SETPOINT."""
    device_time_us: int
    servo1_cdeg: int
    """Servo 1 output (after clamp and slew) or measured position (SERVO_FEEDBACK)."""
    servo2_cdeg: int
    rx_bad_frames: int
    """Frames dropped by the device since boot (mod 2^16)."""
    rejected_setpoints: int
    """Well-formed SETPOINTs refused because not ARMED (mod 2^16)."""
    watchdog_trips: int
    """Watchdog expiries since boot (mod 2^16)."""
    rx_frames_ok: int
    """Good frames received since boot (mod 2^16)."""
    servo3_cdeg: int | None = None
    """Servo 3 output (a three-servo device only; None on a two-servo link)."""
    TAIL: ClassVar[str] = "h"

    @property
    def servo_cdeg(self) -> tuple[int, ...]:
        """Output of each servo (2 or 3)."""
        return _present(self.servo1_cdeg, self.servo2_cdeg, self.servo3_cdeg)


@dataclass(frozen=True)
class Ack(Message):
    """device -> host: the command was carried out."""

    TYPE: ClassVar[int] = 0x83
    FORMAT: ClassVar[str] = "<BB"
    acked_type: int
    acked_seq: int


@dataclass(frozen=True)
class Nak(Message):
    """device -> host: the command was refused; ``error`` is an ErrorCode."""

    TYPE: ClassVar[int] = 0x84
    FORMAT: ClassVar[str] = "<BBBB"
    acked_type: int
    acked_seq: int
    error: int
    state: int
    """Device state when it refused."""


@dataclass(frozen=True)
class Pong(Message):
    """device -> host: answer to PING."""

    TYPE: ClassVar[int] = 0x85
    FORMAT: ClassVar[str] = "<II"
    echo_host_time_us: int
    device_time_us: int


@dataclass(frozen=True)
class ConfigValue(Message):
    """device -> host: answer to GET_CONFIG and SET_CONFIG."""

    TYPE: ClassVar[int] = 0x86
    FORMAT: ClassVar[str] = "<Bi"
    key: int
    value: int


@dataclass(frozen=True)
class TouchSample(Message):
    """device -> host: one touch panel reading (protocol 2.1, TOUCH_PANEL devices only)."""

    TYPE: ClassVar[int] = 0x87
    FORMAT: ClassVar[str] = "<IHHHHHHHB"
    device_time_us: int
    """Device clock when the X layer was sampled (µs since boot, mod 2^32)."""
    sample_seq: int
    """Readings taken since boot (mod 2^16), sent or not: a gap is a lost frame."""
    raw_x: int
    """X layer voltage, ADC counts (0..2^adc_bits - 1)."""
    raw_y: int
    """Y layer voltage, ADC counts, sampled ``xy_offset_us`` after X."""
    pressure: int
    """Contact pressure, ADC counts: ``full_scale - (Z2 - Z1)``; 0 with no contact."""
    filtered_x: int
    """X after the firmware's filter (the mean of the newest two touched readings)."""
    filtered_y: int
    """Y after the firmware's filter."""
    xy_offset_us: int
    """Time from the X sample to the Y sample of this reading (µs)."""
    flags: int
    """``TouchFlag`` bits."""


MESSAGE_TYPES: dict[int, type[Message]] = {
    cls.TYPE: cls for cls in (Hello, Arm, Setpoint, Disarm, Ping, GetConfig, SetConfig,
                              HelloReply, Telemetry, Ack, Nak, Pong, ConfigValue, TouchSample)}


def _present(*values: int | None) -> tuple[int, ...]:
    return tuple(v for v in values if v is not None)


class _Layout(NamedTuple):
    struct: struct.Struct
    names: tuple[str, ...]
    absent: tuple[str, ...]
    """Tail fields this layout lacks (None in the decoded message)."""


def _layouts(cls: type[Message]) -> dict[int, _Layout]:
    names = tuple(f.name for f in fields(cls))
    n_tail = len(cls.TAIL)
    n_short = len(names) - n_tail
    short = _Layout(struct.Struct(cls.FORMAT), names[:n_short], names[n_short:])
    if not n_tail:
        return {short.struct.size: short}
    full = _Layout(struct.Struct(cls.FORMAT + cls.TAIL), names, ())
    return {short.struct.size: short, full.struct.size: full}


_LAYOUTS: dict[int, dict[int, _Layout]] = {t: _layouts(c) for t, c in MESSAGE_TYPES.items()}
_ENCODE: dict[int, tuple[_Layout, _Layout]] = {
    t: (min(v.items())[1], max(v.items())[1]) for t, v in _LAYOUTS.items()}
_SERVO3_TYPES = (Arm.TYPE, Setpoint.TYPE, Telemetry.TYPE)
assert max(max(v) for v in _LAYOUTS.values()) <= MAX_PAYLOAD_LEN


def payload_len(type_: int, servo_count: int = 2) -> int | None:
    """Payload length of a message type in this major version on a link of ``servo_count``
    servos (HELLO_REPLY: its version-2 length), None for an unknown type: what a device checks
    a received frame against."""
    layouts = _LAYOUTS.get(type_)
    if layouts is None:
        return None
    if type_ in _SERVO3_TYPES:
        return (min if servo_count == 2 else max)(layouts)
    return max(layouts)


class Frame(NamedTuple):
    """A decoded frame: the sender's sequence number and the message."""

    seq: int
    message: Message


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` without any 0x00 (delimiter not appended)."""
    chunks = bytes(data).split(b"\x00")
    if len(data) < 254:  # every frame of this protocol: no chunk can reach 254 bytes
        return b"".join([_CODE[len(c) + 1] + c for c in chunks])
    out = bytearray()
    for chunk in chunks:
        while len(chunk) >= 254:
            out.append(0xFF)
            out += chunk[:254]
            chunk = chunk[254:]
        out.append(len(chunk) + 1)
        out += chunk
    return bytes(out)


_CODE = [bytes((i,)) for i in range(256)]


def _cobs_decode(enc: bytes) -> bytes | None:
    # Neither a code nor a data byte may be 0x00, so one scan rejects them all.
    if 0 in enc:
        return None
    if 0xFF not in enc:  # no 254-byte block (every frame of this protocol): blocks end in 0x00
        parts = []
        i, n = 0, len(enc)
        while i < n:
            j = i + enc[i]
            if j > n:
                return None
            parts.append(enc[i + 1:j])
            i = j
        return b"\x00".join(parts)
    out = bytearray()
    i, n = 0, len(enc)
    while i < n:
        code = enc[i]
        j = i + code
        if j > n:
            return None
        out += enc[i + 1:j]
        if code != 0xFF and j < n:
            out.append(0)
        i = j
    return bytes(out)


def cobs_decode(enc: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises FrameError("cobs") on malformed input."""
    out = _cobs_decode(enc)
    if out is None:
        raise FrameError("cobs", f"malformed COBS block in {bytes(enc).hex()}")
    return out


def encode_frame(message: Message, seq: int) -> bytes:
    """Wire bytes of ``message`` with sequence number ``seq`` (0..255), delimiter included."""
    try:
        layout, full = _ENCODE[message.TYPE]
        absent = layout.absent
        if absent:
            if getattr(message, absent[0]) is not None:
                layout = full  # struct refuses a None among the others
            elif any(getattr(message, name) is not None for name in absent[1:]):
                raise struct.error(f"{', '.join(absent)} must be all set or all None")
        body = struct.pack("<BB", message.TYPE, seq) + layout.struct.pack(
            *[getattr(message, name) for name in layout.names])
    except (struct.error, KeyError, TypeError) as exc:
        reason = str(exc)
        absent = _ENCODE[message.TYPE][0].absent if message.TYPE in _ENCODE else ()
        if absent and None in [getattr(message, name, None) for name in absent]:
            reason = f"{', '.join(absent)} must be all set or all None"
        raise EncodeError(f"cannot encode {message!r} with seq {seq}: {reason}") from None
    body += crc16(body).to_bytes(2, "little")
    return cobs_encode(body) + b"\x00"


def _decode(enc: bytes) -> tuple[Frame | None, str]:
    if len(enc) > MAX_ENCODED_LEN:
        return None, "oversize"
    raw = _cobs_decode(enc)
    if raw is None:
        return None, "cobs"
    if len(raw) < MIN_FRAME_LEN:
        return None, "short"
    if binascii.crc_hqx(raw[:-2], 0xFFFF) != raw[-2] | (raw[-1] << 8):
        return None, "crc"
    cls = MESSAGE_TYPES.get(raw[0])
    if cls is None:
        return None, "unknown_type"
    layout = _LAYOUTS[raw[0]].get(len(raw) - 4)
    if layout is None:
        return None, "length"
    # The fields come straight from struct and need no checks: skip the frozen dataclass's
    # __init__, which costs more than the whole rest of decoding.
    message = object.__new__(cls)
    message.__dict__.update(zip(layout.names, layout.struct.unpack_from(raw, 2), strict=True))
    for name in layout.absent:
        message.__dict__[name] = None
    return Frame(raw[1], message), ""


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame (the bytes between two delimiters); raises FrameError with a reason."""
    frame, reason = _decode(bytes(encoded))
    if frame is None:
        raise FrameError(reason, f"frame dropped ({reason}): {bytes(encoded).hex()}")
    return frame


class StreamDecoder:
    """Incremental decoder: feed it bytes as they arrive, get whole frames back.

    Never raises on bad input. Bytes up to the next 0x00 after garbage are lost, so after a
    garbage burst at most the one frame that was glued to the garbage is dropped. Drops are
    counted by reason in ``drops`` (keys: ``DROP_REASONS``); good frames in ``frames_ok``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.drops: Counter[str] = Counter()
        self.frames_ok = 0

    def feed(self, data: bytes) -> list[Frame]:
        """Add ``data`` and return every frame it completed, oldest first."""
        out: list[Frame] = []
        buf = self._buf
        buf += data
        start = 0
        while True:
            end = buf.find(0, start)
            if end < 0:
                break
            seg = bytes(buf[start:end])
            start = end + 1
            if self._discarding:
                self._discarding = False
                continue
            if not seg:
                continue
            frame, reason = _decode(seg)
            if frame is None:
                self.drops[reason] += 1
            else:
                self.frames_ok += 1
                out.append(frame)
        if start:
            del buf[:start]
        if len(buf) > MAX_ENCODED_LEN:
            # No delimiter for longer than any frame can be: drop, skip to the next delimiter.
            self.drops["oversize"] += 1
            buf.clear()
            self._discarding = True
        return out

    @property
    def dropped(self) -> int:
        """Total frames dropped, all reasons."""
        return sum(self.drops.values())

    def reset(self) -> None:
        """Forget buffered bytes (counters are kept)."""
        self._buf.clear()
        self._discarding = False
