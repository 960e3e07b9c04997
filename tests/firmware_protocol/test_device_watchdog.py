"""Device logic (the Python port of the firmware): watchdog, failsafe latch, limits, handshake."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.codec import ErrorCode, Fault, State
from ballplate.simulated.device_core import DeviceCore

BOOT_ID = 0xABCD1234
LEVEL = (150, -250)


class Bench:
    """A DeviceCore with its output decoded and a host-side sequence counter."""

    def __init__(self) -> None:
        self.rx = codec.StreamDecoder()
        self.frames: list[codec.Frame] = []
        self.servo = [None, None]
        self.dev = DeviceCore(BOOT_ID, self._write, self._servo)
        self.t_us = 1000
        self.seq = 0
        self.dev.tick(self.t_us)

    def _write(self, data: bytes) -> None:
        self.frames += self.rx.feed(data)

    def _servo(self, ch: int, cdeg: int) -> None:
        self.servo[ch] = cdeg

    def send(self, message: codec.Message) -> list[codec.Message]:
        self.frames.clear()
        self.seq = (self.seq + 1) & 0xFF
        self.dev.rx_bytes(codec.encode_frame(message, self.seq), self.t_us)
        return [f.message for f in self.frames]

    def run(self, ms: int) -> None:
        for _ in range(ms):
            self.t_us += 1000
            self.dev.tick(self.t_us)

    def arm(self, watchdog_ms: int = 100, slew: int = 600) -> list[codec.Message]:
        return self.send(codec.Arm(watchdog_ms, slew, -3000, 3000, -3000, 3000, *LEVEL, BOOT_ID))


def test_boot_announces_and_goes_idle() -> None:
    b = Bench()
    assert b.dev.state == State.IDLE
    assert isinstance(b.frames[0].message, codec.HelloReply)
    assert b.frames[0].message.boot_id == BOOT_ID and b.frames[0].message.nonce == 0


def test_watchdog_expiry_levels_the_plate_and_latches_failsafe() -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, 0, 5))
    assert b.arm() == [codec.Ack(codec.Arm.TYPE, b.seq)]
    for _ in range(30):
        b.send(codec.Setpoint(2500, -2500, 1))
        b.run(10)
    assert b.servo == [2500, -2500] and b.dev.state == State.ARMED
    b.run(100)  # last set-point 10 ms before this: 110 ms without one
    assert b.dev.state == State.FAILSAFE
    assert b.dev.fault_bits & Fault.WATCHDOG and b.dev.watchdog_trips == 1
    # ramps at the level slew rate (90 deg/s = 9 cdeg per ms), not in one jump
    first = b.servo[0]
    b.run(1)
    assert first - b.servo[0] == 9
    # set-points are refused while latched, and do not restart control
    b.send(codec.Setpoint(2500, -2500, 2))
    assert b.dev.rejected_setpoints == 1
    b.run(1000)
    assert b.servo == list(LEVEL)
    assert b.dev.state == State.FAILSAFE
    b.run(20)
    telemetry = [f.message for f in b.frames if isinstance(f.message, codec.Telemetry)]
    assert telemetry and telemetry[-1].state == State.FAILSAFE
    assert telemetry[-1].fault_bits & Fault.WATCHDOG
    # only a new ARM clears the latch
    assert b.arm() == [codec.Ack(codec.Arm.TYPE, b.seq)]
    assert b.dev.state == State.ARMED and not b.dev.fault_bits & Fault.WATCHDOG


def test_a_late_setpoint_does_not_revive_an_expired_watchdog() -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, 0, 5))
    b.arm(watchdog_ms=50)
    b.t_us += 51_000  # no tick in between: the check happens on the set-point itself
    b.send(codec.Setpoint(100, 100, 1))
    assert b.dev.state == State.FAILSAFE and b.dev.rejected_setpoints == 1


def test_only_valid_setpoints_feed_the_watchdog() -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, 0, 5))
    b.arm(watchdog_ms=50)
    for _ in range(10):  # corrupted set-points and pings arrive, but no valid set-point
        wire = bytearray(codec.encode_frame(codec.Setpoint(1, 1, 1), 9))
        wire[3] ^= 0x40
        b.dev.rx_bytes(bytes(wire), b.t_us)
        b.send(codec.Ping(1))
        b.run(6)
    assert b.dev.state == State.FAILSAFE and b.dev.rx_bad_frames == 10


def test_version_mismatch_refuses_to_arm() -> None:
    b = Bench()
    replies = b.send(codec.Hello(codec.PROTOCOL_MAJOR + 1, 0, 77))
    assert replies[0].proto_major == codec.PROTOCOL_MAJOR and replies[0].nonce == 77
    nak = b.arm()[0]
    assert isinstance(nak, codec.Nak) and nak.error == ErrorCode.VERSION_MISMATCH
    assert b.dev.state == State.IDLE


def test_arm_needs_hello_and_the_current_boot_id() -> None:
    b = Bench()
    assert b.arm()[0].error == ErrorCode.NO_HELLO
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, 0, 1))
    stale = b.send(codec.Arm(100, 600, -3000, 3000, -3000, 3000, 0, 0, BOOT_ID ^ 1))[0]
    assert stale.error == ErrorCode.STALE_BOOT_ID
    bad = b.send(codec.Arm(100, 600, 3000, -3000, -3000, 3000, 0, 0, BOOT_ID))[0]
    assert bad.error == ErrorCode.BAD_ARGUMENT
    assert b.dev.state == State.IDLE


def test_unknown_type_and_bad_length_are_nakked() -> None:
    b = Bench()
    body = bytes([0x55, 3, 1, 2])
    b.dev.rx_bytes(codec.cobs_encode(body + codec.crc16(body).to_bytes(2, "little")) + b"\0",
                   b.t_us)
    assert b.frames[-1].message == codec.Nak(0x55, 3, ErrorCode.UNKNOWN_TYPE, State.IDLE)
    body = bytes([codec.Setpoint.TYPE, 4, 1, 2, 3])
    b.dev.rx_bytes(codec.cobs_encode(body + codec.crc16(body).to_bytes(2, "little")) + b"\0",
                   b.t_us)
    assert b.frames[-1].message == codec.Nak(codec.Setpoint.TYPE, 4, ErrorCode.BAD_LENGTH,
                                             State.IDLE)


def test_config_cannot_change_while_armed() -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, 0, 1))
    assert b.send(codec.SetConfig(1, 50)) == [codec.ConfigValue(1, 50)]
    b.arm()
    assert b.send(codec.SetConfig(1, 20))[0].error == ErrorCode.BAD_STATE
    assert b.send(codec.GetConfig(1)) == [codec.ConfigValue(1, 50)]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(-9000, 9000), st.integers(-9000, 9000),
                          st.integers(1, 30)), min_size=1, max_size=40),
       st.integers(1, 2000))
def test_output_stays_within_limits_and_slew(points: list[tuple[int, int, int]],
                                             slew: int) -> None:
    b = Bench()
    b.send(codec.Hello(codec.PROTOCOL_MAJOR, 0, 1))
    b.send(codec.Arm(5000, slew, -2000, 2500, -1500, 1000, 0, 0, BOOT_ID))
    prev = list(b.servo)
    for s1, s2, ms in points:
        b.send(codec.Setpoint(s1, s2, 0))
        for _ in range(ms):
            b.run(1)
            assert -2000 <= b.servo[0] <= 2500 and -1500 <= b.servo[1] <= 1000
            # at most slew deg/s * 1 ms = slew/10 cdeg per tick (+1 for truncation)
            assert abs(b.servo[0] - prev[0]) <= slew // 10 + 1
            assert abs(b.servo[1] - prev[1]) <= slew // 10 + 1
            prev = list(b.servo)
