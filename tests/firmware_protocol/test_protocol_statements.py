"""Issue 16, item 6: what PROTOCOL.md now says about the corners where it used to differ from
the implementations, checked against the Python device (the C device runs the same vectors in
test_firmware_c.py)."""

from __future__ import annotations

import struct

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.codec import ConfigKey, ErrorCode, State
from ballplate.simulated.device_core import DeviceCore


class Bench:
    """A DeviceCore with a clock, a host-side decoder and helpers."""

    def __init__(self) -> None:
        self.out = bytearray()
        self.dev = DeviceCore(0x1234, self.out.extend, lambda ch, cdeg: None)
        self.t = 0
        self.seq = 0
        self.tick()  # BOOT -> IDLE, boot HELLO_REPLY
        self.replies()

    def tick(self, dt_us: int = 1000) -> None:
        self.t += dt_us
        self.dev.tick(self.t)

    def raw(self, raw_frame: bytes) -> None:
        crc = codec.crc16(raw_frame)
        body = raw_frame + bytes((crc & 0xFF, crc >> 8))
        self.dev.rx_bytes(codec.cobs_encode(body) + b"\x00", self.t)

    def send(self, message: codec.Message) -> int:
        seq, self.seq = self.seq, (self.seq + 1) & 0xFF
        self.dev.rx_bytes(codec.encode_frame(message, seq), self.t)
        return seq

    def replies(self) -> list[codec.Message]:
        frames = codec.StreamDecoder().feed(bytes(self.out))
        self.out.clear()
        return [f.message for f in frames]

    def arm(self, **kw: int) -> None:
        args = dict(watchdog_ms=100, slew=600, lo=-4500, hi=4500, l1=0, l2=0)
        args.update(kw)
        self.send(codec.Arm(args["watchdog_ms"], args["slew"], args["lo"], args["hi"],
                            args["lo"], args["hi"], args["l1"], args["l2"], 0x1234))


def test_unknown_type_and_wrong_length_are_received_and_nakked_not_bad_frames() -> None:
    b = Bench()
    ok0, bad0 = b.dev.rx_frames_ok, b.dev.rx_bad_frames
    b.raw(bytes((0x42, 7)))                       # unknown type
    b.raw(bytes((0x05, 8, 1, 2)))                 # PING with 2 instead of 4 bytes
    tel = struct.pack("<BBHIIIhhHHHH", 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    b.raw(bytes((0x82, 9)) + tel)                 # a device -> host type of the right length
    b.raw(bytes((0x82, 10)) + tel[:4])            # ... and of a wrong length
    naks = [m for m in b.replies() if isinstance(m, codec.Nak)]
    assert [(n.acked_seq, n.error) for n in naks] == [
        (7, ErrorCode.UNKNOWN_TYPE), (8, ErrorCode.BAD_LENGTH), (9, ErrorCode.UNKNOWN_TYPE),
        (10, ErrorCode.BAD_LENGTH)]
    assert b.dev.rx_frames_ok == ok0 + 4 and b.dev.rx_bad_frames == bad0


def test_a_reset_device_answers_arm_with_no_hello() -> None:
    b = Bench()  # booted, never said HELLO to
    b.arm()
    (nak,) = b.replies()
    assert isinstance(nak, codec.Nak) and nak.error == ErrorCode.NO_HELLO


def test_nonce_0_is_answered_like_any_hello() -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, codec.PROTOCOL_MINOR, 0))
    (reply,) = b.replies()
    assert isinstance(reply, codec.HelloReply) and reply.nonce == 0


def test_rearm_restarts_the_watchdog_and_holds_the_current_output() -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, codec.PROTOCOL_MINOR, 5))
    b.arm()
    b.send(codec.Setpoint(3000, 0, 1))
    for _ in range(20):
        b.tick()  # moving towards 30° at 600 °/s: 12° after 20 ms
    b.arm()       # re-ARM while ARMED, no set-point since
    out = b.dev.output_cdeg(0)
    assert 0 < out < 3000 and b.dev.target_cdeg[0] == out
    for _ in range(90):
        b.tick()  # 90 ms after the re-ARM (110 ms after the last set-point): still armed
    assert b.dev.state == State.ARMED
    for _ in range(15):
        b.tick()
    assert b.dev.state == State.FAILSAFE


def test_set_config_is_served_in_failsafe_and_refused_only_while_armed() -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, codec.PROTOCOL_MINOR, 5))
    b.arm(l1=600, lo=-4500)
    b.replies()
    b.send(codec.SetConfig(ConfigKey.LEVEL_SLEW_DEG_PER_S, 30))
    (nak,) = b.replies()
    assert isinstance(nak, codec.Nak) and nak.error == ErrorCode.BAD_STATE
    b.send(codec.SetConfig(99, 30))  # UNKNOWN_KEY is checked before BAD_STATE
    (nak,) = b.replies()
    assert nak.error == ErrorCode.UNKNOWN_KEY
    for _ in range(120):
        b.tick()
    assert b.dev.state == State.FAILSAFE and b.dev.target_cdeg == [600, 0]  # level, not centre
    b.replies()
    b.send(codec.SetConfig(ConfigKey.LEVEL_SLEW_DEG_PER_S, 30))
    (value,) = [m for m in b.replies() if not isinstance(m, codec.Telemetry)]
    assert isinstance(value, codec.ConfigValue) and value.value == 30


def test_cobs_follows_a_full_254_byte_block_with_an_empty_piece() -> None:
    data = bytes(range(1, 255))  # 254 non-zero bytes
    enc = codec.cobs_encode(data)
    assert enc[0] == 0xFF and enc[255:] == b"\x01"
    assert codec.cobs_decode(enc) == data
    enc = codec.cobs_encode(data + b"\x00" + b"\x07")
    assert enc[255:] == b"\x01\x02\x07"
    assert codec.cobs_decode(enc) == data + b"\x00\x07"


def test_sequence_numbers_are_not_checked_for_gaps() -> None:
    b = Bench()
    b.seq = 200
    b.send(codec.Ping(1))
    b.seq = 17  # a jump back
    b.send(codec.Ping(2))
    pongs = [m for m in b.replies() if isinstance(m, codec.Pong)]
    assert [p.echo_host_time_us for p in pongs] == [1, 2]
