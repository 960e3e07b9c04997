"""Shared wire vectors: one text file that the Python codec and the C firmware are both checked
against (``vectors.txt`` next to this file; regenerate: ``python -m
ballplate.firmware_protocol.vectors``).

Line formats (whitespace-separated, ``#`` starts a comment line)::

    crc     <data hex>  <crc16 as 4 hex digits>
    cobs    <raw hex | -> <encoded hex>
    valid   <name> <type hex> <seq> <payload hex | -> <wire hex, delimiter included> <fields>
    corrupt <name> <drop reason> <bytes between delimiters, hex>

``fields`` is ``name=value`` pairs joined by commas in dataclass field order (``-`` if none);
an optional field a message lacks (the third servo's on a two-servo link, HELLO_REPLY's
``servo_count`` in the version-1 layout) is left out.
A test fails if the file differs from what :func:`generate` produces, so a codec change that
alters the wire format cannot go unnoticed.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from ballplate.atomic import write_text_atomic
from ballplate.firmware_protocol import codec

__all__ = ["VECTORS_PATH", "generate", "main", "message_fields", "parse"]

VECTORS_PATH = Path(__file__).with_name("vectors.txt")

_EXAMPLES: list[tuple[str, codec.Message, int]] = [
    ("hello", codec.Hello(2, 0, 0x12345678), 0),
    ("hello_major1", codec.Hello(1, 0, 1), 1),
    ("arm_default", codec.Arm(100, 300, -4500, 4500, -4500, 4500, 0, 0, 0xC0FFEE01), 2),
    ("arm_offset_level", codec.Arm(250, 120, -3000, 2000, -2500, 3500, -150, 220, 7), 3),
    ("arm_three_servos", codec.Arm(100, 600, -2200, 2200, -2000, 2400, -3000, 1500, 0xC0FFEE01,
                                   -1800, 2600, 400), 11),
    ("setpoint", codec.Setpoint(1234, -500, 123456), 4),
    ("setpoint_zero", codec.Setpoint(0, 0, 0), 5),
    ("setpoint_extremes", codec.Setpoint(-32768, 32767, 0xFFFFFFFF), 255),
    ("setpoint_three_servos", codec.Setpoint(1234, -500, 123456, 777), 12),
    ("setpoint_three_extremes", codec.Setpoint(-32768, 32767, 0xFFFFFFFF, -32768), 254),
    ("disarm", codec.Disarm(), 6),
    ("ping", codec.Ping(987654321), 7),
    ("get_config", codec.GetConfig(codec.ConfigKey.TELEMETRY_PERIOD_MS), 8),
    ("set_config", codec.SetConfig(codec.ConfigKey.LEVEL_SLEW_DEG_PER_S, 45), 9),
    ("set_config_negative", codec.SetConfig(200, -123456789), 10),
    ("hello_reply", codec.HelloReply(2, 0, 2, 0, 0, codec.MAX_FRAME_LEN, 0b110, 0xDEADBEEF,
                                     0x12345678, 2), 0),
    ("hello_reply_announce", codec.HelloReply(2, 0, 2, 0, 0, codec.MAX_FRAME_LEN, 0, 42, 0, 2),
     1),
    ("hello_reply_three_servos", codec.HelloReply(2, 0, 2, 0, 0, codec.MAX_FRAME_LEN, 0b110,
                                                  0xDEADBEEF, 0x12345678, 3), 8),
    ("hello_reply_v1_device", codec.HelloReply(1, 0, 1, 0, 0, codec.MAX_FRAME_LEN, 0b110,
                                               0xDEADBEEF, 0x12345678), 9),
    ("telemetry_armed", codec.Telemetry(codec.State.ARMED, 4, codec.Fault.SLEW_LIMITED,
                                        0xDEADBEEF, 123456, 5_000_000, 1234, -500, 1, 2, 0,
                                        40), 2),
    ("telemetry_failsafe", codec.Telemetry(codec.State.FAILSAFE, 200,
                                           codec.Fault.WATCHDOG | codec.Fault.LEVELLING,
                                           1, 0, 0xFFFFFFFF, -9000, 9000, 65535, 65535, 3,
                                           65535), 3),
    ("telemetry_three_servos", codec.Telemetry(codec.State.ARMED, 12, 0, 0xDEADBEEF, 123456,
                                               5_000_000, 1234, -500, 0, 0, 0, 7, 777), 10),
    ("ack", codec.Ack(codec.Arm.TYPE, 2), 4),
    ("nak", codec.Nak(codec.Arm.TYPE, 3, codec.ErrorCode.STALE_BOOT_ID, codec.State.IDLE), 5),
    ("pong", codec.Pong(987654321, 42), 6),
    ("config_value", codec.ConfigValue(codec.ConfigKey.TELEMETRY_PERIOD_MS, 20), 7),
    ("set_config_touch_rate", codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ, 200), 11),
    ("touch_sample", codec.TouchSample(5_001_250, 1001, 512, 300, 880, 511, 301, 800,
                                       codec.TouchFlag.TOUCH), 8),
    ("touch_sample_none", codec.TouchSample(0xFFFFFFF0, 65535, 3, 1020, 0, 0, 0, 800, 0), 9),
    ("touch_sample_first", codec.TouchSample(42, 0, 1023, 0, 1023, 1023, 0, 65535,
                                             codec.TouchFlag.TOUCH
                                             | codec.TouchFlag.FILTER_RESET), 10),
]
_TELEMETRY_EXAMPLE = 19
"""Index of telemetry_armed in _EXAMPLES (the truncated-frame vector cuts it)."""

_CRC = [b"123456789", b"", b"\x00", b"\xff" * 8, bytes(range(32))]
_COBS = [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", b"\x11\x22\x33\x44",
         b"\x11\x00\x00\x00", bytes(range(1, 255)), bytes(range(0, 255)),
         bytes(range(1, 256)), bytes(range(2, 256)) + b"\x00"]


def message_fields(message: codec.Message) -> str:
    """``name=value`` pairs of a message in field order, comma-joined (``-`` when empty)."""
    pairs = [f"{f.name}={getattr(message, f.name)}" for f in fields(message)
             if getattr(message, f.name) is not None]
    return ",".join(pairs) if pairs else "-"


def _raw_frame(type_: int, seq: int, payload: bytes) -> bytes:
    body = bytes([type_, seq]) + payload
    return body + codec.crc16(body).to_bytes(2, "little")


def _corrupt_vectors() -> list[tuple[str, str, bytes]]:
    sp = codec.encode_frame(codec.Setpoint(1234, -500, 123456), 4)[:-1]
    raw = codec.cobs_decode(sp)
    flipped = bytearray(raw)
    flipped[3] ^= 0x10
    swapped = bytearray(raw)
    swapped[-1], swapped[-2] = swapped[-2], swapped[-1]
    tel = codec.encode_frame(_EXAMPLES[_TELEMETRY_EXAMPLE][1], 2)[:-1]
    return [
        ("crc_payload_bitflip", "crc", codec.cobs_encode(bytes(flipped))),
        ("crc_bytes_swapped", "crc", codec.cobs_encode(bytes(swapped))),
        ("crc_type_changed", "crc", codec.cobs_encode(bytes([0x04]) + raw[1:])),
        ("cobs_code_past_end", "cobs", bytes([sp[0] + 9]) + sp[1:]),
        ("cobs_code_points_short", "cobs", b"\x05\x11\x22"),
        ("truncated_telemetry", "cobs", tel[:10]),
        ("truncated_setpoint_tail", "cobs", sp[:-1]),
        ("short_two_bytes", "short", codec.cobs_encode(b"\x03\x01")),
        ("short_three_zero_bytes", "short", b"\x01\x01\x01"),
        ("unknown_type", "unknown_type", codec.cobs_encode(_raw_frame(0x40, 1, b"\x01\x02"))),
        ("setpoint_payload_short", "length",
         codec.cobs_encode(_raw_frame(codec.Setpoint.TYPE, 1, bytes(7)))),
        ("setpoint_payload_long", "length",
         codec.cobs_encode(_raw_frame(codec.Setpoint.TYPE, 1, bytes(range(1, 12))))),
        ("setpoint_payload_between", "length",
         codec.cobs_encode(_raw_frame(codec.Setpoint.TYPE, 1, bytes(range(1, 10))))),
        ("setpoint_payload_four_servos", "length",
         codec.cobs_encode(_raw_frame(codec.Setpoint.TYPE, 1, bytes(range(1, 13))))),
        ("hello_reply_payload_short", "length",
         codec.cobs_encode(_raw_frame(codec.HelloReply.TYPE, 1, bytes(range(1, 16))))),
        ("disarm_with_payload", "length",
         codec.cobs_encode(_raw_frame(codec.Disarm.TYPE, 1, b"\x01"))),
        ("oversize_run", "oversize", b"\x01" * (codec.MAX_ENCODED_LEN + 1)),
    ]


def generate() -> str:
    """The text of the vectors file."""
    lines = ["# ballplate protocol v2 wire vectors (generated by firmware_protocol/vectors.py;",
             "# the format is described there). Checked by the Python and the C test suites."]
    for data in _CRC:
        lines.append(f"crc {data.hex() or '-'} {codec.crc16(data):04x}")
    for data in _COBS:
        lines.append(f"cobs {data.hex() or '-'} {codec.cobs_encode(data).hex()}")
    for name, message, seq in _EXAMPLES:
        wire = codec.encode_frame(message, seq)
        payload = codec.cobs_decode(wire[:-1])[2:-2]
        lines.append(f"valid {name} {message.TYPE:02x} {seq} {payload.hex() or '-'} "
                     f"{wire.hex()} {message_fields(message)}")
    for name, reason, data in _corrupt_vectors():
        lines.append(f"corrupt {name} {reason} {data.hex()}")
    return "\n".join(lines) + "\n"


def parse(text: str) -> dict[str, list[list[str]]]:
    """Split a vectors file into its line kinds: ``{"crc": [[data, crc], ...], ...}``."""
    out: dict[str, list[list[str]]] = {"crc": [], "cobs": [], "valid": [], "corrupt": []}
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        kind, *rest = line.split()
        out[kind].append(rest)
    return out


def main(argv: list[str] | None = None) -> int:
    """Rewrite ``vectors.txt`` atomically (or to the path given as the only argument; exit
    codes: 0 written, 2 bad input, 130 interrupted: :mod:`ballplate.command`)."""
    from ballplate.command import run_command

    return run_command("python -m ballplate.firmware_protocol.vectors", lambda: _run(argv))


def _run(argv: list[str] | None) -> int:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m ballplate.firmware_protocol.vectors",
        description="Rewrite the shared wire vectors (the file the Python codec and the C "
                    "firmware are checked against) from the codec.")
    parser.add_argument("path", nargs="?", type=Path, default=VECTORS_PATH,
                        help=f"file to write (default: {VECTORS_PATH.name} beside the codec)")
    path = parser.parse_args(argv).path
    write_text_atomic(path, generate())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
