"""Corrupted and random input: nothing escapes, nothing false is accepted, resync is immediate."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.errors import FrameError

_SAMPLES = [
    codec.Setpoint(1234, -500, 123456), codec.Setpoint(0, 0, 0),
    codec.Hello(codec.PROTOCOL_MAJOR, 0, 99), codec.Setpoint(1234, -500, 123456, 777),
    codec.Arm(100, 600, -2200, 2200, -2200, 2200, 0, 0, 0xDEADBEEF, -2200, 2200, 0),
    codec.Telemetry(2, 7, 4, 0xDEADBEEF, 123, 456, 100, -100, 0, 0, 0, 5, 300),
    codec.Arm(100, 600, -4500, 4500, -4500, 4500, 0, 0, 0xDEADBEEF), codec.Disarm(),
    codec.Telemetry(2, 7, 4, 0xDEADBEEF, 123, 456, 100, -100, 0, 0, 0, 5),
    codec.Ack(2, 3), codec.Nak(2, 3, 5, 1), codec.Pong(1, 2), codec.ConfigValue(1, 20),
    codec.SetConfig(3, 45), codec.GetConfig(1), codec.Ping(7),
    codec.HelloReply(1, 0, 1, 0, 0, 52, 6, 0xDEADBEEF, 42),
]


def _corrupt(rng: random.Random, enc: bytes) -> bytes:
    b = bytearray(enc)
    kind = rng.randrange(6)
    if kind == 0:  # 1-3 bit flips
        for _ in range(rng.randint(1, 3)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    elif kind == 1:  # one byte replaced
        b[rng.randrange(len(b))] = rng.randrange(256)
    elif kind == 2:  # one byte lost
        del b[rng.randrange(len(b))]
    elif kind == 3:  # one byte inserted
        b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
    elif kind == 4:  # truncated
        del b[rng.randrange(1, len(b)):]
    else:  # a burst of 2-8 random bytes
        start = rng.randrange(len(b))
        for i in range(start, min(len(b), start + rng.randint(2, 8))):
            b[i] = rng.randrange(256)
    return bytes(b)


def test_no_false_accept_and_resync_over_100k_corrupted_frames() -> None:
    rng = random.Random(20261212)
    originals = [(codec.Frame(s, m), codec.encode_frame(m, s)[:-1]) for s, m in enumerate(_SAMPLES)]
    n_corrupted = 100_000
    parts: list[bytes] = []
    markers: list[codec.Frame] = []
    corrupted_from: list[codec.Frame] = []
    made = 0
    while made < n_corrupted:
        original, enc = rng.choice(originals)
        bad = _corrupt(rng, enc)
        if bad == enc:
            continue
        made += 1
        marker = codec.Frame(made & 0xFF, codec.Ping(made))
        markers.append(marker)
        corrupted_from.append(original)
        parts += [bad, b"\x00", codec.encode_frame(marker.message, marker.seq)]
    stream = b"".join(parts)
    dec = codec.StreamDecoder()
    got: list[codec.Frame] = []
    pos = 0
    while pos < len(stream):  # arrives in uneven chunks, as from a serial port
        n = rng.randint(1, 300)
        got += dec.feed(stream[pos:pos + n])
        pos += n
    # Every frame accepted is a marker or, where the corruption only added a delimiter before or
    # after it, the intact original: no corrupted frame was accepted as something else. Every
    # marker right after a corrupted frame was received (resynchronised within one frame).
    j, intact, false_accepts = 0, 0, []
    for frame in got:
        if j < len(markers) and frame == markers[j]:
            j += 1
        elif j < len(markers) and frame == corrupted_from[j]:
            intact += 1
        else:
            false_accepts.append(frame)
    assert false_accepts == []
    assert j == len(markers)
    assert intact < n_corrupted * 0.01
    assert dec.dropped >= n_corrupted * 0.95  # a few corruptions split into several drops/empties
    assert set(dec.drops) <= set(codec.DROP_REASONS)


def test_resync_after_garbage_loses_at_most_the_glued_frame() -> None:
    rng = random.Random(5)
    frames = [codec.Frame(i, codec.Setpoint(i, -i, i)) for i in range(20)]
    wire = [codec.encode_frame(f.message, f.seq) for f in frames]
    for trial in range(300):
        garbage = bytes(rng.randrange(256) for _ in range(rng.randint(1, 200)))
        dec = codec.StreamDecoder()
        got = dec.feed(garbage + b"".join(wire))
        assert got == frames[len(frames) - len(got):], trial
        assert len(got) >= len(frames) - 1, trial


def test_oversize_run_without_delimiter_is_dropped_then_resyncs() -> None:
    dec = codec.StreamDecoder()
    assert dec.feed(b"\x07" * 5000) == []
    frame = codec.encode_frame(codec.Ping(5), 1)
    assert dec.feed(b"\x01\x02" + frame + frame) == [(1, codec.Ping(5))]
    assert dec.drops["oversize"] == 1


@settings(max_examples=300)
@given(st.binary(max_size=400))
def test_random_bytes_never_raise_and_never_decode(data: bytes) -> None:
    dec = codec.StreamDecoder()
    for frame in dec.feed(data):
        # accepting random bytes needs a valid COBS block, exact length and a CRC match
        # (about 1 in 65536 x rare); such a frame must at least re-encode to itself.
        assert codec.encode_frame(frame.message, frame.seq)[:-1] in data
    for seg in data.split(b"\x00"):
        try:
            codec.decode_frame(seg)
        except FrameError as exc:
            assert exc.reason in codec.DROP_REASONS
