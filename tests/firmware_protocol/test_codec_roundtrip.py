"""Codec unit and property tests: CRC check value, COBS, every message round trip, vectors."""

from __future__ import annotations

from dataclasses import fields

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.firmware_protocol import codec, vectors
from ballplate.firmware_protocol.errors import EncodeError, FrameError

_RANGES = {"B": (0, 255), "H": (0, 65535), "I": (0, 2**32 - 1), "h": (-32768, 32767),
           "i": (-(2**31), 2**31 - 1)}


def _message_strategy(cls: type[codec.Message]) -> st.SearchStrategy[codec.Message]:
    codes = cls.FORMAT.lstrip("<") + cls.TAIL
    names = [f.name for f in fields(cls)]
    assert len(codes) == len(names)
    ints = {n: st.integers(*_RANGES[c]) for n, c in zip(names, codes, strict=True)}
    if not cls.TAIL:
        return st.builds(cls, **ints)
    tail = names[len(names) - len(cls.TAIL):]
    # the optional last fields (servo 3, servo_count) are all there or all None
    return st.one_of(st.builds(cls, **ints),
                     st.builds(cls, **{n: v for n, v in ints.items() if n not in tail}))


any_message = st.one_of(*[_message_strategy(c) for c in codec.MESSAGE_TYPES.values()])


def test_crc_check_value() -> None:
    assert codec.crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize(("raw", "encoded"), [
    (b"", b"\x01"), (b"\x00", b"\x01\x01"), (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"), (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
])
def test_cobs_known_examples(raw: bytes, encoded: bytes) -> None:
    assert codec.cobs_encode(raw) == encoded
    assert codec.cobs_decode(encoded) == raw


@given(st.binary(max_size=1200))
def test_cobs_round_trip_has_no_zero(data: bytes) -> None:
    enc = codec.cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert codec.cobs_decode(enc) == data


@settings(max_examples=400)
@given(any_message, st.integers(0, 255))
def test_every_message_round_trips(message: codec.Message, seq: int) -> None:
    wire = codec.encode_frame(message, seq)
    assert wire.endswith(b"\x00") and 0 not in wire[:-1]
    assert len(wire) - 1 <= codec.MAX_ENCODED_LEN
    assert codec.decode_frame(wire[:-1]) == (seq, message)
    assert codec.StreamDecoder().feed(wire) == [(seq, message)]


@given(st.lists(st.tuples(any_message, st.integers(0, 255)), max_size=20),
       st.lists(st.integers(1, 40), max_size=10))
def test_stream_decoder_any_chunking(frames: list, cuts: list[int]) -> None:
    stream = b"".join(codec.encode_frame(m, s) for m, s in frames)
    dec, out, pos = codec.StreamDecoder(), [], 0
    for cut in cuts:
        out += dec.feed(stream[pos:pos + cut])
        pos += cut
    out += dec.feed(stream[pos:])
    assert out == [(s, m) for m, s in frames]
    assert dec.dropped == 0 and dec.frames_ok == len(frames)


def test_out_of_range_field_is_a_clear_encode_error() -> None:
    with pytest.raises(EncodeError, match="Setpoint"):
        codec.encode_frame(codec.Setpoint(40000, 0, 0), 0)
    with pytest.raises(EncodeError):
        codec.encode_frame(codec.Ping(1), 256)


def test_setpoint_is_fourteen_bytes_on_the_wire() -> None:
    assert len(codec.encode_frame(codec.Setpoint(-4500, 4500, 2**32 - 1), 200)) == 14


def test_payload_sizes_match_the_spec() -> None:
    types = {cls.__name__: cls.TYPE for cls in codec.MESSAGE_TYPES.values()}
    two = {name: codec.payload_len(t, 2) for name, t in types.items()}
    three = {name: codec.payload_len(t, 3) for name, t in types.items()}
    assert two == {"Hello": 6, "Arm": 20, "Setpoint": 8, "Disarm": 0, "Ping": 4,
                   "GetConfig": 1, "SetConfig": 5, "HelloReply": 17, "Telemetry": 28,
                   "Ack": 2, "Nak": 4, "Pong": 8, "ConfigValue": 5, "TouchSample": 19}
    assert three == {**two, "Arm": 26, "Setpoint": 10, "Telemetry": 30}
    assert codec.payload_len(0x40) is None


def test_two_servo_frames_keep_their_version_1_bytes() -> None:
    # the third servo's fields are appended: a two-servo SETPOINT is 14 bytes on the wire, as
    # in version 1, and a three-servo one 16
    assert len(codec.encode_frame(codec.Setpoint(-4500, 4500, 2**32 - 1), 200)) == 14
    assert len(codec.encode_frame(codec.Setpoint(-4500, 4500, 2**32 - 1, 100), 200)) == 16
    three = codec.Setpoint(1, 2, 3, 4)
    assert three.servo_cdeg == (1, 2, 4)
    assert codec.decode_frame(codec.encode_frame(three, 0)[:-1]).message == three
    assert codec.Setpoint(1, 2, 3).servo_cdeg == (1, 2)


def test_half_present_optional_fields_are_an_encode_error() -> None:
    arm = codec.Arm(100, 600, -1, 1, -1, 1, 0, 0, 7, -1, 1, None)
    with pytest.raises(EncodeError, match="servo3_min_cdeg, servo3_max_cdeg, level3_cdeg"):
        codec.encode_frame(arm, 0)


def test_a_version_1_hello_reply_still_decodes() -> None:
    # a device of the old major version answers in the 16-byte layout; the host must read it
    # to say which version the device speaks
    reply = codec.HelloReply(1, 0, 1, 0, 0, 52, 6, 42, 7)
    frame = codec.decode_frame(codec.encode_frame(reply, 0)[:-1])
    assert frame.message == reply and frame.message.servo_count is None


def test_vectors_file_is_up_to_date() -> None:
    assert vectors.VECTORS_PATH.read_text() == vectors.generate(), (
        "firmware_protocol/vectors.txt is stale: run python -m ballplate.firmware_protocol.vectors")


def test_python_codec_matches_shared_vectors() -> None:
    v = vectors.parse(vectors.VECTORS_PATH.read_text())
    for data, crc in v["crc"]:
        assert codec.crc16(bytes.fromhex(data) if data != "-" else b"") == int(crc, 16)
    for raw, enc in v["cobs"]:
        raw_b = bytes.fromhex(raw) if raw != "-" else b""
        assert codec.cobs_encode(raw_b).hex() == enc
        assert codec.cobs_decode(bytes.fromhex(enc)) == raw_b
    assert len(v["valid"]) >= 13
    for name, type_hex, seq, payload, wire, field_text in v["valid"]:
        frame = codec.decode_frame(bytes.fromhex(wire)[:-1])
        assert frame.seq == int(seq), name
        assert int(type_hex, 16) == frame.message.TYPE, name
        assert vectors.message_fields(frame.message) == field_text, name
        assert codec.encode_frame(frame.message, frame.seq).hex() == wire, name
        raw = codec.cobs_decode(bytes.fromhex(wire)[:-1])
        assert raw[2:-2].hex() == (payload if payload != "-" else ""), name
    seen = set()
    for name, reason, data in v["corrupt"]:
        with pytest.raises(FrameError) as info:
            codec.decode_frame(bytes.fromhex(data))
        assert info.value.reason == reason, name
        seen.add(reason)
    assert seen == set(codec.DROP_REASONS)
