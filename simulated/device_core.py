"""The device logic of the reference firmware, a line-by-line port of ``bp_device.c``.

Frame receiver, state machine (boot -> idle -> armed -> failsafe), watchdog, clamping and slew
limiting, with the same integer arithmetic as the C code (outputs in 0.001 cdeg, C truncating
division). The simulated device runs this class; the test suite feeds the same event traces to it
and to the compiled C code and requires identical output bytes and servo positions.
"""

from __future__ import annotations

import binascii
from collections.abc import Callable

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.codec import (
    MAX_ENCODED_LEN,
    MAX_FRAME_LEN,
    MIN_FRAME_LEN,
    ConfigKey,
    ErrorCode,
    Fault,
    State,
)

__all__ = ["DeviceCore", "FW_VERSION", "BOOT_SERVO_CDEG", "MAX_TICK_US", "TouchRead",
           "touch_pressure_min", "touch_process"]

FW_VERSION = (2, 0, 0)
BOOT_SERVO_CDEG = (0, 0, 0)
"""Servo position written at boot, before any ARM told the device where level is."""
MAX_TICK_US = 50_000
"""The longest time step the slew limiter integrates at once."""
_U32 = 0xFFFFFFFF

TouchRead = Callable[[int], tuple[int, int, int, int, int]]
"""The touch panel HAL: device time (µs) -> (raw_x, raw_y, z1, z2, xy_offset_us), ADC counts."""


def touch_pressure_min(full_scale: int) -> int:
    """Smallest pressure that counts as a touch: 1/16 of full scale (64 of 1023), as
    ``BP_TOUCH_PRESSURE_MIN`` in ``bp_touch.h``."""
    return (full_scale + 1) >> 4


def touch_process(full_scale: int, z1: int, z2: int) -> int:
    """The pressure of a Z1/Z2 pair, ``full_scale - (z2 - z1)`` clipped to ``[0, full_scale]``
    (``bp_touch_pressure`` in ``bp_touch.c``): 0 with no contact, larger the harder the press."""
    p = full_scale - (z2 - z1)
    return 0 if p < 0 else (full_scale if p > full_scale else p)


_HOST_TYPES = {m.TYPE: m for m in (codec.Hello, codec.Arm, codec.Setpoint, codec.Disarm,
                                  codec.Ping, codec.GetConfig, codec.SetConfig)}


def _out_cdeg(mcdeg: int) -> int:
    """C99 integer division by 1000 (truncates towards zero)."""
    return -((-mcdeg) // 1000) if mcdeg < 0 else mcdeg // 1000


def _clamp(v: int, lo: int, hi: int) -> int:
    return lo if v < lo else (hi if v > hi else v)


class DeviceCore:
    """One device: feed it received bytes and ticks with the device clock (µs, wraps at 2^32).

    ``write(data)`` is called with each outgoing frame, ``servo_write(channel, cdeg)`` on every
    tick for every servo, exactly where the C firmware calls its HAL.
    """

    def __init__(self, boot_id: int, write: Callable[[bytes], None],
                 servo_write: Callable[[int, int], None], capabilities: int = 0,
                 protocol_major: int = codec.PROTOCOL_MAJOR, servo_count: int = 2,
                 touch_read: TouchRead | None = None, touch_full_scale: int = 1023) -> None:
        """``protocol_major`` other than this codec's emulates a firmware of another major
        version (for testing the host's version check); ``servo_count`` is the firmware's
        ``BP_SERVO_COUNT`` (2 or 3). ``touch_read``: a touch panel is wired (the TOUCH_PANEL
        capability, TOUCH_SAMPLE at TOUCH_RATE_HZ), read through it.

        Raises:
            ValueError: ``servo_count`` is not 2 or 3.
        """
        if servo_count not in codec.SERVO_COUNTS:
            raise ValueError(f"servo_count must be one of {codec.SERVO_COUNTS}, got "
                             f"{servo_count!r}")
        self.protocol_major = protocol_major
        self.servo_count = servo_count
        n = servo_count
        self.touch_read = touch_read
        self.touch_full_scale = touch_full_scale
        if touch_read is not None:
            capabilities |= codec.Capability.TOUCH_PANEL
        self.write = write
        self.servo_write = servo_write
        self.state = State.BOOT
        self.boot_id = boot_id & _U32
        self.capabilities = capabilities
        self.hello_ok = False
        self.version_mismatch = False
        self.watchdog_ms = 0
        self.slew_deg_per_s = 0
        self.min_cdeg = [0] * n
        self.max_cdeg = [0] * n
        self.level_cdeg = list(BOOT_SERVO_CDEG[:n])
        self.out_mcdeg = [c * 1000 for c in BOOT_SERVO_CDEG[:n]]
        self.target_cdeg = list(BOOT_SERVO_CDEG[:n])
        self.last_feed_us = 0
        self.last_tick_us = 0
        self.last_telemetry_us = 0
        self.tx_seq = 0
        self.last_setpoint_seq = 0
        self.echo_host_time_us = 0
        self.fault_bits = 0
        self.rx_bad_frames = 0
        self.rejected_setpoints = 0
        self.watchdog_trips = 0
        self.rx_frames_ok = 0
        self.telemetry_period_ms = ConfigKey.DEFAULTS[ConfigKey.TELEMETRY_PERIOD_MS]
        self.telemetry_on_setpoint = ConfigKey.DEFAULTS[ConfigKey.TELEMETRY_ON_SETPOINT]
        self.level_slew_deg_per_s = ConfigKey.DEFAULTS[ConfigKey.LEVEL_SLEW_DEG_PER_S]
        self.touch_rate_hz = ConfigKey.DEFAULTS[ConfigKey.TOUCH_RATE_HZ]
        self.touch_next_us = 0
        self.touch_seq = 0
        self.touch_last = (0, 0)
        self.touch_was_touched = False
        self._rx = bytearray()
        self._rx_discarding = False

    # --- output -----------------------------------------------------------------------------
    def output_cdeg(self, channel: int) -> int:
        """Servo output in 0.01°, as last written to the servos."""
        return _out_cdeg(self.out_mcdeg[channel])

    def _send(self, message: codec.Message) -> None:
        wire = codec.encode_frame(message, self.tx_seq)
        self.tx_seq = (self.tx_seq + 1) & 0xFF
        self.write(wire)

    def _send_hello_reply(self, nonce: int, hello_major: int = codec.PROTOCOL_MAJOR) -> None:
        # A host of major version 1 reads only the 16-byte version-1 layout: answer it in that
        # layout, so that it can report the mismatch instead of timing out (§6).
        v1_layout = self.protocol_major < 2 or hello_major < 2
        # an emulated firmware of another major version is that version's .0
        minor = codec.PROTOCOL_MINOR if self.protocol_major == codec.PROTOCOL_MAJOR else 0
        self._send(codec.HelloReply(self.protocol_major, minor, *FW_VERSION,
                                    MAX_FRAME_LEN, self.capabilities, self.boot_id, nonce,
                                    None if v1_layout else self.servo_count))

    def _send_telemetry(self, now_us: int) -> None:
        out = self.out_mcdeg
        self._send(codec.Telemetry(
            self.state, self.last_setpoint_seq, self.fault_bits, self.boot_id,
            self.echo_host_time_us, now_us, _out_cdeg(out[0]), _out_cdeg(out[1]),
            self.rx_bad_frames, self.rejected_setpoints, self.watchdog_trips, self.rx_frames_ok,
            _out_cdeg(out[2]) if self.servo_count == 3 else None))
        self.fault_bits &= ~Fault.RX_ERROR
        self.last_telemetry_us = now_us

    def _nak(self, type_: int, seq: int, error: int) -> None:
        self._send(codec.Nak(type_, seq, error, self.state))

    # --- state machine ----------------------------------------------------------------------
    def _check_watchdog(self, now_us: int) -> bool:
        if (self.state == State.ARMED
                and ((now_us - self.last_feed_us) & _U32) > self.watchdog_ms * 1000):
            self.state = State.FAILSAFE
            self.fault_bits |= Fault.WATCHDOG
            self.watchdog_trips = (self.watchdog_trips + 1) & 0xFFFF
            self.target_cdeg = list(self.level_cdeg)
            return True
        return False

    @staticmethod
    def _arm_args_ok(a: codec.Arm) -> bool:
        if not (10 <= a.watchdog_ms <= 5000) or a.slew_limit_deg_per_s < 1:
            return False
        for lo, hi, level in zip(a.min_cdeg, a.max_cdeg, a.level_cdeg, strict=True):
            if lo < -9000 or hi > 9000 or lo >= hi or not lo <= level <= hi:
                return False
        return True

    def _handle_arm(self, a: codec.Arm, seq: int, now_us: int) -> None:
        if self.version_mismatch:
            return self._nak(a.TYPE, seq, ErrorCode.VERSION_MISMATCH)
        if not self.hello_ok:
            return self._nak(a.TYPE, seq, ErrorCode.NO_HELLO)
        if a.boot_id != self.boot_id:
            return self._nak(a.TYPE, seq, ErrorCode.STALE_BOOT_ID)
        if not self._arm_args_ok(a):
            return self._nak(a.TYPE, seq, ErrorCode.BAD_ARGUMENT)
        self.watchdog_ms = a.watchdog_ms
        self.slew_deg_per_s = a.slew_limit_deg_per_s
        self.min_cdeg = list(a.min_cdeg)
        self.max_cdeg = list(a.max_cdeg)
        self.level_cdeg = list(a.level_cdeg)
        self.target_cdeg = [_clamp(_out_cdeg(out), lo, hi) for out, lo, hi in
                            zip(self.out_mcdeg, self.min_cdeg, self.max_cdeg, strict=True)]
        self.state = State.ARMED
        self.fault_bits &= ~(Fault.WATCHDOG | Fault.CLAMPED)
        self.last_feed_us = now_us
        self._send(codec.Ack(a.TYPE, seq))

    def _handle_setpoint(self, s: codec.Setpoint, seq: int, now_us: int) -> None:
        self._check_watchdog(now_us)
        if self.state != State.ARMED:
            self.rejected_setpoints = (self.rejected_setpoints + 1) & 0xFFFF
            return
        wanted = s.servo_cdeg
        target = [_clamp(v, lo, hi) for v, lo, hi in
                  zip(wanted, self.min_cdeg, self.max_cdeg, strict=True)]
        if target != list(wanted):
            self.fault_bits |= Fault.CLAMPED
        else:
            self.fault_bits &= ~Fault.CLAMPED
        self.target_cdeg = target
        self.last_feed_us = now_us
        self.last_setpoint_seq = seq
        self.echo_host_time_us = s.host_time_us
        if self.telemetry_on_setpoint:
            self._send_telemetry(now_us)

    def _config_get(self, key: int) -> int | None:
        if key == ConfigKey.TOUCH_RATE_HZ:
            return self.touch_rate_hz if self.touch_read is not None else None
        return {ConfigKey.TELEMETRY_PERIOD_MS: self.telemetry_period_ms,
                ConfigKey.TELEMETRY_ON_SETPOINT: self.telemetry_on_setpoint,
                ConfigKey.LEVEL_SLEW_DEG_PER_S: self.level_slew_deg_per_s}.get(key)

    def _handle_set_config(self, c: codec.SetConfig, seq: int) -> None:
        if self._config_get(c.key) is None:
            return self._nak(c.TYPE, seq, ErrorCode.UNKNOWN_KEY)
        if self.state == State.ARMED and c.key != ConfigKey.TOUCH_RATE_HZ:
            return self._nak(c.TYPE, seq, ErrorCode.BAD_STATE)
        lo, hi = ConfigKey.RANGES[c.key]
        if not lo <= c.value <= hi:
            return self._nak(c.TYPE, seq, ErrorCode.BAD_ARGUMENT)
        if c.key == ConfigKey.TELEMETRY_PERIOD_MS:
            self.telemetry_period_ms = c.value
        elif c.key == ConfigKey.TELEMETRY_ON_SETPOINT:
            self.telemetry_on_setpoint = c.value
        elif c.key == ConfigKey.TOUCH_RATE_HZ:
            self.touch_rate_hz = c.value
            self.touch_next_us = self.last_tick_us
        else:
            self.level_slew_deg_per_s = c.value
        self._send(codec.ConfigValue(c.key, c.value))

    def _handle_frame(self, type_: int, seq: int, m: codec.Message, now_us: int) -> None:
        self.rx_frames_ok = (self.rx_frames_ok + 1) & 0xFFFF
        if isinstance(m, codec.Hello):
            self.hello_ok = m.proto_major == self.protocol_major
            self.version_mismatch = not self.hello_ok
            if self.version_mismatch:
                self.fault_bits |= Fault.VERSION_MISMATCH
            else:
                self.fault_bits &= ~Fault.VERSION_MISMATCH
            self._send_hello_reply(m.nonce, m.proto_major)
        elif isinstance(m, codec.Arm):
            self._handle_arm(m, seq, now_us)
        elif isinstance(m, codec.Setpoint):
            self._handle_setpoint(m, seq, now_us)
        elif isinstance(m, codec.Disarm):
            if self.state in (State.ARMED, State.FAILSAFE):
                self.state = State.IDLE
                self.target_cdeg = list(self.level_cdeg)
            self._send(codec.Ack(type_, seq))
        elif isinstance(m, codec.Ping):
            self._send(codec.Pong(m.host_time_us, now_us))
        elif isinstance(m, codec.GetConfig):
            value = self._config_get(m.key)
            if value is None:
                self._nak(type_, seq, ErrorCode.UNKNOWN_KEY)
            else:
                self._send(codec.ConfigValue(m.key, value))
        elif isinstance(m, codec.SetConfig):
            self._handle_set_config(m, seq)

    def _rx_bad(self) -> None:
        self.rx_bad_frames = (self.rx_bad_frames + 1) & 0xFFFF
        self.fault_bits |= Fault.RX_ERROR

    def _rx_frame(self, enc: bytes, now_us: int) -> None:
        raw = codec._cobs_decode(enc)
        if self.state == State.BOOT:
            return
        if raw is None or len(raw) < MIN_FRAME_LEN or (
                binascii.crc_hqx(raw[:-2], 0xFFFF) != raw[-2] | (raw[-1] << 8)):
            return self._rx_bad()
        type_, seq = raw[0], raw[1]
        cls = codec.MESSAGE_TYPES.get(type_)
        if cls is None:
            self.rx_frames_ok = (self.rx_frames_ok + 1) & 0xFFFF
            return self._nak(type_, seq, ErrorCode.UNKNOWN_TYPE)
        length = len(raw) - 4
        if length != codec.payload_len(type_, self.servo_count):
            self.rx_frames_ok = (self.rx_frames_ok + 1) & 0xFFFF
            return self._nak(type_, seq, ErrorCode.BAD_LENGTH)
        if type_ not in _HOST_TYPES:
            self.rx_frames_ok = (self.rx_frames_ok + 1) & 0xFFFF
            return self._nak(type_, seq, ErrorCode.UNKNOWN_TYPE)
        message = cls(*codec._LAYOUTS[type_][length].struct.unpack_from(raw, 2))
        self._handle_frame(type_, seq, message, now_us)

    # --- the two entry points, as in the C firmware -------------------------------------------
    def rx_bytes(self, data: bytes, now_us: int) -> None:
        """Bytes received from the host; a frame is handled when its delimiter arrives."""
        now_us &= _U32
        for byte in data:
            if byte:
                if self._rx_discarding:
                    continue
                if len(self._rx) >= MAX_ENCODED_LEN:
                    self._rx_bad()
                    self._rx_discarding = True
                    self._rx.clear()
                    continue
                self._rx.append(byte)
                continue
            if self._rx_discarding:
                self._rx_discarding = False
                continue
            if not self._rx:
                continue
            enc = bytes(self._rx)
            self._rx.clear()
            self._rx_frame(enc, now_us)

    def tick(self, now_us: int) -> None:
        """Boot, watchdog, slew limiter, servo writes, periodic telemetry; call every ≤1 ms."""
        now_us &= _U32
        if self.state == State.BOOT:
            for ch in range(self.servo_count):
                self.servo_write(ch, _out_cdeg(self.out_mcdeg[ch]))
            self.state = State.IDLE
            self.last_tick_us = now_us
            self.last_telemetry_us = now_us
            self._send_hello_reply(0)
            return
        dt = (now_us - self.last_tick_us) & _U32
        self.last_tick_us = now_us
        dt = min(dt, MAX_TICK_US)
        self._check_watchdog(now_us)
        rate = self.slew_deg_per_s if self.state == State.ARMED else self.level_slew_deg_per_s
        step = rate * dt // 10
        limited = False
        for ch in range(self.servo_count):
            goal = self.target_cdeg[ch] * 1000
            diff = goal - self.out_mcdeg[ch]
            if diff > step:
                self.out_mcdeg[ch] += step
                limited = True
            elif diff < -step:
                self.out_mcdeg[ch] -= step
                limited = True
            else:
                self.out_mcdeg[ch] = goal
            self.servo_write(ch, _out_cdeg(self.out_mcdeg[ch]))
        self.fault_bits &= ~(Fault.SLEW_LIMITED | Fault.LEVELLING)
        if limited:
            self.fault_bits |= (Fault.SLEW_LIMITED if self.state == State.ARMED
                                else Fault.LEVELLING)
        if ((now_us - self.last_telemetry_us) & _U32) >= self.telemetry_period_ms * 1000:
            self._send_telemetry(now_us)
        if self.touch_read is not None and self.touch_rate_hz:
            self._touch_tick(now_us)

    # --- the touch panel (bp_touch.c, called from bp_device_tick) ------------------------------
    def _touch_tick(self, now_us: int) -> None:
        if ((now_us - self.touch_next_us) & _U32) >= 0x80000000:
            return  # not due yet
        period_us = 1_000_000 // self.touch_rate_hz
        self.touch_next_us = (self.touch_next_us + period_us) & _U32
        if ((now_us - self.touch_next_us) & _U32) < 0x80000000:
            self.touch_next_us = (now_us + period_us) & _U32  # a period behind: skip ahead
        assert self.touch_read is not None
        raw_x, raw_y, z1, z2, xy_us = self.touch_read(now_us)
        full = self.touch_full_scale
        pressure = touch_process(full, z1, z2)
        flags = 0
        fx = fy = 0
        if pressure >= touch_pressure_min(full):
            flags |= codec.TouchFlag.TOUCH
            if self.touch_was_touched:
                fx = (self.touch_last[0] + raw_x + 1) >> 1
                fy = (self.touch_last[1] + raw_y + 1) >> 1
            else:
                fx, fy = raw_x, raw_y
                flags |= codec.TouchFlag.FILTER_RESET
            self.touch_last = (raw_x, raw_y)
            self.touch_was_touched = True
        else:
            self.touch_was_touched = False
        self._send(codec.TouchSample(now_us, self.touch_seq, raw_x, raw_y, pressure, fx, fy,
                                     min(xy_us, 0xFFFF), flags))
        self.touch_seq = (self.touch_seq + 1) & 0xFFFF
