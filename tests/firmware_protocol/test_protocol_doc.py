"""The hex examples in PROTOCOL.md are real frames of the codec."""

from __future__ import annotations

import re
from pathlib import Path

from ballplate.firmware_protocol import codec

DOC = Path(__file__).resolve().parents[2] / "firmware_protocol" / "PROTOCOL.md"
EXAMPLE = re.compile(r"^(\w+\(.*\)), seq (\d+)\n\s+frame: ([0-9a-f ]+)\n\s+wire:\s+([0-9a-f ]+)$",
                     re.MULTILINE)


def test_every_hex_example_is_what_the_codec_produces() -> None:
    examples = EXAMPLE.findall(DOC.read_text())
    assert len(examples) >= 12
    names = {cls.__name__: cls for cls in codec.MESSAGE_TYPES.values()}
    for text, seq, frame_hex, wire_hex in examples:
        message = eval(text, {"__builtins__": {}}, names)  # noqa: S307 - our own document
        wire = codec.encode_frame(message, int(seq))
        assert wire.hex(" ") == wire_hex.strip(), text
        assert codec.cobs_decode(wire[:-1]).hex(" ") == frame_hex.strip(), text
        assert codec.decode_frame(wire[:-1]) == (int(seq), message)


def test_documented_sizes_match_the_codec() -> None:
    text = DOC.read_text()
    assert f"largest payload is {codec.MAX_PAYLOAD_LEN} bytes" in text
    assert f"largest encoded frame is {codec.MAX_ENCODED_LEN} bytes" in text
    for cls in codec.MESSAGE_TYPES.values():
        two, three = codec.payload_len(cls.TYPE, 2), codec.payload_len(cls.TYPE, 3)
        size = str(two) if two == three else f"{two} \\({three} with three servos\\)"
        assert re.search(rf"\| 0x{cls.TYPE:02x} \| \w+ +\| {size} ", text), cls.__name__
