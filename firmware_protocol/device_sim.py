"""``ballplate-device-sim``: the firmware's device logic on a pseudo-terminal, driving a plate.

The process opens a pty pair in raw mode and prints one JSON line on stdout with the device path
(and the control socket and world-state file). Behind the pty it runs
:class:`~ballplate.firmware_protocol.device_core.DeviceCore` (the line-by-line port of the C
firmware's state
machine, watchdog, clamping and slew limiting) ticked at 1 kHz, adds the wire time of the configured
baud rate (10 bits per byte), the servos' own speed limit, and the plate in
:class:`ballplate.sim.physics.PlatePhysics` stepped in real time, tilted by the commanded servo
angles
mapped back through :meth:`ballplate.calibration.servo.ServoMap.servo_to_tilt`. The true scene is
published
through :mod:`ballplate.firmware_protocol.world_state` for the synthetic camera.

Faults (CLI flags, the control socket, or :class:`DeviceSimHandle` methods): bytes dropped or
bit-flipped with a given probability per byte (both directions), bursts of random bytes, added
one-way latency, a stall (no ticks, no transmission, arriving bytes wait in a 64-byte UART
buffer and the rest are lost; the servos hold), and a reset
(the device is gone for ``boot_time_s``, then boots with a new boot id).

Control socket (``--control PATH``, a Unix stream socket, one JSON object per line each way)::

    {"cmd": "drop", "x_m": 0.05, "y_m": -0.02, "vx_mps": 0.1, "vy_mps": 0.0, "height_m": 0.01}
        -> {"ok": true, "episode": 3}
        optional: "physics": {PhysicsParams field: value} (ball, contact, servo speed from this
        drop on), "servo_gain": [gx, gy], "servo_offset_rad": [ox, oy] (linkage error),
        "hold": true (the scene stands still, the ball at its release point, until "release")
    {"cmd": "release"}                      -> {"ok": true, "released": true}  (let a held ball go)
    {"cmd": "remove"}                       -> {"ok": true}      (no ball in the scene)
    {"cmd": "status"}                       -> {"ok": true, "episode": 3, "off_plate": false, ...}
    {"cmd": "fault", "stall_s": 0.2}        -> {"ok": true}      (stall now)
    {"cmd": "fault", "reset": true}         -> {"ok": true}      (reset now)
    {"cmd": "fault", "garbage_bytes": 64}   -> {"ok": true}      (one burst each way now)
    {"cmd": "fault", "drop_rate": 0.01, "flip_rate": 0.0, "latency_ms": 5}  (set rates)
    {"cmd": "quit"}                         -> {"ok": true}

From Python, :func:`start_device_sim` runs it as a separate process and returns a handle.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import random
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Protocol

from ballplate.firmware_protocol.codec import (
    DEFAULT_BAUDRATE,
    PROTOCOL_MAJOR,
    Capability,
    State,
)
from ballplate.firmware_protocol.device_core import DeviceCore

__all__ = ["BACKENDS", "DeviceBackend", "DeviceSim", "DeviceSimConfig", "DeviceSimError",
           "DeviceSimHandle", "FaultConfig", "main", "start_device_sim"]

_U32 = 0xFFFFFFFF
logger = logging.getLogger(__name__)

RX_BACKLOG_BYTES = 4096
"""Bytes on their way into the device (the host's USB-serial FIFO plus the wire); a host that
writes faster than the baud rate overruns it, and what does not fit is dropped, as a real UART
drops an overrun (``rx_overrun_bytes``)."""
CONTROL_LINE_BYTES = 1 << 16
"""Longest control command line; a client that sends more without a newline is disconnected."""
CONTROL_OUT_BYTES = 1 << 20
"""Replies a control client may leave unread before it is disconnected (the device never
waits for a client)."""
MAX_GARBAGE_BYTES = 65536
"""Largest garbage burst (bytes each way)."""


class DeviceSimError(RuntimeError):
    """The simulated device could not start or does not answer its control socket."""


@dataclass
class FaultConfig:
    """Faults injected on the simulated line and device."""

    drop_rate: float = 0.0
    """Probability that a byte (either direction) is lost."""
    flip_rate: float = 0.0
    """Probability that a byte (either direction) gets one random bit flipped."""
    garbage_period_s: float = 0.0
    """Every this many seconds a burst of random bytes goes each way (0: never)."""
    garbage_bytes: int = 32
    """Length of each garbage burst."""
    latency_ms: float = 0.0
    """Extra one-way delay of every byte, each direction (ms)."""
    stall_at_s: float | None = None
    """Seconds after start when the device stalls (None: never)."""
    stall_for_s: float = 0.2
    """How long a stall lasts."""
    reset_at_s: float | None = None
    """Seconds after start when the device resets (None: never)."""
    seed: int | None = None
    """Seed of the fault random generator (None: from os.urandom)."""

    def __post_init__(self) -> None:
        for name in ("drop_rate", "flip_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"FaultConfig.{name} must lie in [0, 1], got {v!r}")
        for name in ("garbage_period_s", "latency_ms", "stall_for_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"FaultConfig.{name} must be a finite number >= 0, got {v!r}")
        if not 0 <= self.garbage_bytes <= MAX_GARBAGE_BYTES:
            raise ValueError(f"FaultConfig.garbage_bytes must lie in 0..{MAX_GARBAGE_BYTES}, "
                             f"got {self.garbage_bytes!r}")
        for name in ("stall_at_s", "reset_at_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"FaultConfig.{name} must be None or >= 0, got {v!r}")


@dataclass
class DeviceSimConfig:
    """The simulated device, its line and its plate."""

    baudrate: int = DEFAULT_BAUDRATE
    """Line speed whose wire time (10 bits per byte) the simulation adds (the avr backend:
    the baud rate the firmware is built for; its simulated UART paces the bytes)."""
    backend: str = "python"
    """The device behind the pty: "python" (DeviceCore, the port of the firmware's logic) or
    "avr" (the firmware ELF on a simulated ATmega328P, :mod:`~ballplate.firmware_protocol.avr`)."""
    tick_hz: float = 1000.0
    """Device tick rate (the firmware ticks at least every millisecond)."""
    servo_speed_deg_per_s: float = 400.0
    """The servos' own top speed (a hobby servo: 0.15 s per 60° is 400 °/s)."""
    boot_time_s: float = 0.05
    """How long the device is gone during a reset before it boots again."""
    uart_rx_buffer_bytes: int = 64
    """Bytes the UART holds while the device stalls (0: RX_BACKLOG_BYTES); the rest are lost."""
    physics: bool = True
    """Simulate the plate and ball (needs pybullet); False: protocol only."""
    calibration_path: str | None = None
    """Calibration file whose servo map turns servo angles into tilt (None: simulated rig)."""
    world_state_path: str | None = None
    """Where to publish the world state for the synthetic camera (None: not published)."""
    control_path: str | None = None
    """Unix socket for ball drops, status and faults (None: no control socket); a stale socket
    nobody listens on is replaced, anything else there is an error, never deleted."""
    link_path: str | None = None
    """Create a symlink to the pty device here; an existing symlink to a pty (a previous run's)
    is replaced, anything else there is an error, never deleted."""
    initial_ball: tuple[float, float, float, float] | None = None
    """Drop a ball at start: (x_m, y_m, vx_mps, vy_mps), plate frame."""
    faults: FaultConfig = field(default_factory=FaultConfig)
    """Injected faults."""
    protocol_major: int = PROTOCOL_MAJOR
    """Major protocol version the device claims (another value emulates a foreign firmware)."""
    servo_frame_ms: float = 0.0
    """python backend: pass the servo command on only at the start of each frame this long
    (20: a hobby servo's 50 Hz pulse, as the avr backend's Timer1 does); 0: at once."""

    def __post_init__(self) -> None:
        if not 50 <= self.baudrate <= 4_000_000:
            raise ValueError(f"DeviceSimConfig.baudrate must lie in 50..4000000 (e.g. 115200), "
                             f"got {self.baudrate!r}")
        if not 0 <= self.protocol_major <= 255:
            raise ValueError(f"DeviceSimConfig.protocol_major is one byte on the wire: 0..255, "
                             f"got {self.protocol_major!r}")
        if not 0 <= self.uart_rx_buffer_bytes <= RX_BACKLOG_BYTES:
            raise ValueError(f"DeviceSimConfig.uart_rx_buffer_bytes must lie in "
                             f"0..{RX_BACKLOG_BYTES}, got {self.uart_rx_buffer_bytes!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"DeviceSimConfig.backend must be one of {BACKENDS}, "
                             f"got {self.backend!r}")
        if self.backend == "avr" and self.protocol_major != PROTOCOL_MAJOR:
            raise ValueError("DeviceSimConfig.protocol_major: the avr backend runs the real "
                             "firmware, which cannot claim another version; use the python "
                             "backend to emulate a foreign firmware")
        if not (math.isfinite(self.tick_hz) and 50 <= self.tick_hz <= 20000):
            raise ValueError(f"DeviceSimConfig.tick_hz must lie in 50..20000, got "
                             f"{self.tick_hz!r}")
        if not self.servo_speed_deg_per_s > 0:
            raise ValueError("DeviceSimConfig.servo_speed_deg_per_s must be > 0, got "
                             f"{self.servo_speed_deg_per_s!r}")
        if not self.boot_time_s >= 0:
            raise ValueError(f"DeviceSimConfig.boot_time_s must be >= 0, got "
                             f"{self.boot_time_s!r}")


def _direct_servo_to_tilt(servo1_deg: float, servo2_deg: float) -> tuple[float, float]:
    """Fallback mapping when the calibration package is unavailable: a direct-drive gimbal."""
    return math.radians(servo1_deg), math.radians(servo2_deg)


def _load_servo_to_tilt(path: str | None) -> Callable[[float, float], tuple[float, float]]:
    from ballplate.calibration.file import default_calibration, load_calibration

    calibration = load_calibration(path) if path else default_calibration()
    return calibration.servo_map().servo_to_tilt


try:
    from ballplate.calibration.errors import CalibrationError as _CalibrationError

    _RANGE_ERRORS: tuple[type[BaseException], ...] = (ValueError, ArithmeticError,
                                                      _CalibrationError)
except ImportError:
    _RANGE_ERRORS = (ValueError, ArithmeticError)


class _Plate:
    """The physics scene, stepped in real time, and the ball episodes."""

    def __init__(self, servo_to_tilt: Callable[[float, float], tuple[float, float]]) -> None:
        from ballplate.sim.physics import PhysicsParams, PlatePhysics

        self.params = PhysicsParams()
        self.physics = PlatePhysics(self.params)
        self.servo_to_tilt = servo_to_tilt
        self.dt_s = self.physics.dt_s
        self.sim_time_s = 0.0
        self.episode = 0
        self.ball_present = False
        self.off_plate = False
        self.tilt_cmd = (0.0, 0.0)
        self.servo_gain: tuple[float, float] = (1.0, 1.0)
        self.servo_offset_rad: tuple[float, float] = (0.0, 0.0)
        self.held = False
        self._servo_deg: tuple[float, float] | None = None
        self.physics.reset((0.0, 0.0), 0.0)

    def drop(self, x_m: float, y_m: float, vx_mps: float, vy_mps: float, height_m: float,
             physics: dict[str, Any] | None = None,
             servo_gain: tuple[float, float] = (1.0, 1.0),
             servo_offset_rad: tuple[float, float] = (0.0, 0.0), hold: bool = False) -> int:
        """Release a ball; ``physics`` changes PhysicsParams fields from here on (the ball,
        its contact, the servo speed at the plate), ``servo_gain``/``servo_offset_rad`` are
        the linkage's scale and trim error (achieved tilt = gain × commanded + offset), as in
        the simulator's episode parameters. ``hold``: the scene stands still, the ball at its
        release point, until :meth:`release` (a hand letting go once the camera has it)."""
        from ballplate.sim.physics import PhysicsParams

        tilt = self.physics.tilt()
        offset = self.params.mount_offset_rad
        params = self.params
        if physics:
            known = {f.name for f in fields(PhysicsParams)}
            unknown = sorted(set(physics) - known)
            if unknown:
                raise ValueError(f"unknown physics parameter(s) {unknown}; known: {sorted(known)}")
            params = replace(self.params, **{k: tuple(v) if isinstance(v, list) else v
                                             for k, v in physics.items()})
        gain = tuple(float(v) for v in servo_gain)
        trim = tuple(float(v) for v in servo_offset_rad)
        if len(gain) != 2 or len(trim) != 2 or not all(
                math.isfinite(v) for v in gain + trim) or not all(v > 0 for v in gain):
            raise ValueError(f"servo_gain must be two positive numbers and servo_offset_rad two "
                             f"finite angles, got {servo_gain!r}, {servo_offset_rad!r}")
        half = params.plate_half_size_m
        if not (abs(x_m) < half and abs(y_m) < half and height_m >= 0):
            raise ValueError(f"drop point ({x_m}, {y_m}) must lie on the plate (|x|,|y| < {half}) "
                             f"and height_m ({height_m}) must be >= 0")
        if params != self.params:
            self.physics.configure(params)
            self.params = params
            self.dt_s = self.physics.dt_s
        self.servo_gain, self.servo_offset_rad = gain, trim
        self._servo_deg = None  # re-map the held servo angles through the new linkage error
        self.physics.reset((x_m, y_m), height_m, (vx_mps, vy_mps),
                           (tilt[0] - offset[0], tilt[1] - offset[1]))
        self.physics.set_tilt(*self.tilt_cmd)
        self.episode += 1
        self.ball_present = True
        self.off_plate = False
        self.held = bool(hold)
        return self.episode

    def release(self) -> bool:
        """Let a held ball go (its start velocity from now); False when none was held."""
        was_held, self.held = self.held, False
        return was_held

    def set_servos(self, servo_deg: tuple[float, float]) -> None:
        if servo_deg == self._servo_deg:
            return
        self._servo_deg = servo_deg
        try:
            tx, ty = self.servo_to_tilt(*servo_deg)
        except _RANGE_ERRORS:
            return  # out of the mechanism's reach (ServoRangeError): the linkage stops there
        (gx, gy), (ox, oy) = self.servo_gain, self.servo_offset_rad
        self.tilt_cmd = (gx * tx + ox, gy * ty + oy)
        self.physics.set_tilt(*self.tilt_cmd)

    def advance_to(self, t_s: float) -> bool:
        n = int((t_s - self.sim_time_s) / self.dt_s)
        if n <= 0:
            return False
        if self.held:  # the scene waits for release; its state is published as it is
            self.sim_time_s += n * self.dt_s
            return True
        if n > 48:  # more than 0.2 s behind (the process was descheduled): do not catch up
            self.sim_time_s = t_s - 48 * self.dt_s
            n = 48
        self.physics.step(n)
        self.sim_time_s += n * self.dt_s
        if self.ball_present and not self.off_plate and self.physics.ball_state().off_plate:
            self.off_plate = True
        return True

    def snapshot(self) -> dict[str, Any]:
        b = self.physics.ball_state()
        return {"position_world_m": [float(v) for v in b.position_world_m],
                "velocity_world_mps": [float(v) for v in b.velocity_world_mps],
                "position_plate_m": [float(v) for v in b.position_plate_m],
                "velocity_plate_mps": [float(v) for v in b.velocity_plate_mps],
                "tilt_rad": list(self.physics.tilt())}

    def close(self) -> None:
        self.physics.close()


BACKENDS = ("python", "avr")
"""What can run behind the pty: the Python port of the device logic, or the firmware on simavr."""


class DeviceBackend(Protocol):
    """The device behind the simulated line. :class:`DeviceSim` keeps the pty, the faults, the
    servos' own motion, the plate and the control socket, and gives the backend the bytes that
    reached its RX pin; the backend sends bytes through ``write(data)`` and sets what it commands
    the servos through ``servo_write(channel, deg)`` (both given at construction)."""

    models_wire_time: bool
    """True: the backend paces bytes at the baud rate itself (DeviceSim adds no wire time)."""
    up: bool
    """The device runs (False while a reset holds it)."""
    boot_ids: list[int]
    """Boot id of every boot so far."""

    def boot(self, now_s: float) -> None:
        """Power-up, or the end of a reset (``now_s``: seconds since the sim started)."""

    def power_off(self, now_s: float, down_s: float) -> None:
        """A reset starts; :meth:`boot` follows after ``down_s``."""

    def receive(self, data: bytes, now_s: float) -> None:
        """Bytes that arrived at the device's RX pin."""

    def run(self, now_s: float, stalled: bool) -> None:
        """Let the device run up to ``now_s``; ``stalled``: it neither listens nor talks."""

    def status(self) -> dict[str, Any]:
        """State, boot id and the device's own counters (keys as in DeviceSim.status)."""

    def fileno(self) -> int | None:
        """Something to wait on for the device's output, or None."""

    def close(self) -> None:
        """Release the device."""


class _CoreBackend:
    """DeviceCore, the line-by-line Python port of the firmware's logic, ticked by the loop."""

    models_wire_time = False

    def __init__(self, config: DeviceSimConfig, rng: random.Random,
                 write: Callable[[bytes], None],
                 servo_write: Callable[[int, float], None]) -> None:
        self.config = config
        self._rng = rng
        self._write = write
        self._servo_write = servo_write
        self.device: DeviceCore | None = None
        self.boot_ids: list[int] = []
        self._boot_s = 0.0

    @property
    def up(self) -> bool:
        return self.device is not None

    def _now_us(self, now_s: float) -> int:
        # The device clock (micros()) starts again at every boot.
        return int((now_s - self._boot_s) * 1e6) & _U32

    def boot(self, now_s: float) -> None:
        boot_id = self._rng.getrandbits(32)
        while boot_id in self.boot_ids or boot_id == 0:
            boot_id = self._rng.getrandbits(32)
        self.boot_ids.append(boot_id)
        self._boot_s = now_s
        self.device = DeviceCore(boot_id, self._write,
                                 lambda ch, cdeg: self._servo_write(ch, cdeg / 100.0),
                                 Capability.SIMULATED | Capability.TELEMETRY_ON_SETPOINT,
                                 protocol_major=self.config.protocol_major)
        # A leading delimiter ends whatever half frame the host saw before the reset.
        self._write(b"\x00")
        self.device.tick(self._now_us(now_s))

    def power_off(self, now_s: float, down_s: float) -> None:
        self.device = None

    def receive(self, data: bytes, now_s: float) -> None:
        if self.device is not None:
            self.device.rx_bytes(data, self._now_us(now_s))

    def run(self, now_s: float, stalled: bool) -> None:
        if self.device is not None and not stalled:
            self.device.tick(self._now_us(now_s))

    def status(self) -> dict[str, Any]:
        d = self.device
        return {"state": State.NAMES[d.state] if d else "down",
                "boot_id": d.boot_id if d else None,
                "watchdog_trips": d.watchdog_trips if d else 0,
                "rx_bad_frames": d.rx_bad_frames if d else 0,
                "rejected_setpoints": d.rejected_setpoints if d else 0,
                "rx_frames_ok": d.rx_frames_ok if d else 0,
                "servo_min_cdeg": list(d.min_cdeg) if d else None,
                "servo_max_cdeg": list(d.max_cdeg) if d else None,
                "level_cdeg": list(d.level_cdeg) if d else None}

    def fileno(self) -> int | None:
        return None

    def close(self) -> None:
        self.device = None


def _make_backend(config: DeviceSimConfig, rng: random.Random, write: Callable[[bytes], None],
                  servo_write: Callable[[int, float], None]) -> DeviceBackend:
    if config.backend == "avr":
        from ballplate.firmware_protocol.avr_device import AvrBackend

        return AvrBackend(config, write, servo_write)
    return _CoreBackend(config, rng, write, servo_write)


class DeviceSim:
    """The simulated device in this process; :meth:`run` serves it until :meth:`stop`."""

    def __init__(self, config: DeviceSimConfig) -> None:
        self.config = config
        self.faults = config.faults
        self._rng = random.Random(config.faults.seed if config.faults.seed is not None
                                  else int.from_bytes(os.urandom(8), "little"))
        self.master_fd, self.slave_fd = os.openpty()
        # Raw at once: a cooked pty mangles bytes (CR/LF, echo) written before the host opens it.
        tty.setraw(self.slave_fd)
        tty.setraw(self.master_fd)
        os.set_blocking(self.master_fd, False)
        self.device_path = os.ttyname(self.slave_fd)
        self._link_made = False
        if config.link_path:
            _check_link_path(config.link_path)
            tmp = f"{config.link_path}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
            os.symlink(self.device_path, tmp)
            os.replace(tmp, config.link_path)
            self._link_made = True
        self.t0 = time.monotonic()
        self.backend = _make_backend(config, self._rng, self._device_write, self._device_servo)
        # 10 bits per byte, unless the backend's own UART paces the bytes
        self.byte_time_s = 0.0 if self.backend.models_wire_time else 10.0 / config.baudrate
        self._rx: deque[tuple[float, int]] = deque()   # (arrival time, byte) host -> device
        self._tx: deque[tuple[float, bytes]] = deque()  # (release time, bytes) device -> host
        self._rx_clock = 0.0
        self._tx_clock = 0.0
        self._servo_cmd = [0.0, 0.0]   # what the firmware writes (deg)
        self._servo_written = [0.0, 0.0]  # ... before a pulse frame passes it on
        self._servo_frame = -1
        self._servo_pos = [0.0, 0.0]   # where the horns are (deg)
        self._last_servo_s = 0.0
        self._down_until = 0.0          # reset in progress until then
        self._stall_until = 0.0
        self._stall_pending = self.faults.stall_at_s
        self._reset_pending = self.faults.reset_at_s
        self._next_garbage = self.faults.garbage_period_s or math.inf
        self.counters = {"tx_overflow_bytes": 0, "uart_overflow_bytes": 0, "dropped_bytes": 0,
                         "flipped_bytes": 0, "garbage_bytes": 0, "resets": 0, "stalls": 0,
                         "rx_overrun_bytes": 0, "control_clients_dropped": 0}
        self._uart_buf = bytearray()
        self._running = False
        self._boot(0.0)
        self.plate: _Plate | None = None
        if config.physics:
            try:
                servo_to_tilt = _load_servo_to_tilt(config.calibration_path)
            except ImportError:
                servo_to_tilt = _direct_servo_to_tilt
            self.plate = _Plate(servo_to_tilt)
            if config.initial_ball is not None:
                x, y, vx, vy = config.initial_ball
                self.plate.drop(x, y, vx, vy, 0.0)
        self.world = None
        if config.world_state_path:
            from ballplate.firmware_protocol.world_state import WorldStateWriter

            self.world = WorldStateWriter(config.world_state_path)
        self._listener: socket.socket | None = None
        self._listener_inode: tuple[int, int] | None = None
        self._clients: dict[socket.socket, bytearray] = {}
        self._outgoing: dict[socket.socket, bytearray] = {}
        if config.control_path:
            _clear_stale_socket(config.control_path)
            self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self._listener.bind(config.control_path)
            st = os.stat(config.control_path)
            self._listener_inode = (st.st_dev, st.st_ino)
            self._listener.listen(4)
            self._listener.setblocking(False)

    # ---------------------------------------------------------------------------- device
    @property
    def boot_ids(self) -> list[int]:
        """Boot id of every boot so far."""
        return self.backend.boot_ids

    def _boot(self, now: float) -> None:
        self.backend.boot(now)

    def _device_write(self, data: bytes) -> None:
        now = time.monotonic() - self.t0
        start = max(self._tx_clock, now)
        self._tx_clock = start + len(data) * self.byte_time_s
        self._tx.append((self._tx_clock + self.faults.latency_ms / 1000.0, self._corrupt(data)))

    def _device_servo(self, channel: int, deg: float) -> None:
        self._servo_written[channel] = deg
        if not self.config.servo_frame_ms or self.backend.models_wire_time:
            self._servo_cmd[channel] = deg

    def _pulse_frame(self, now: float) -> None:
        frame = int(now * 1000.0 / self.config.servo_frame_ms)
        if frame != self._servo_frame:
            self._servo_frame = frame
            self._servo_cmd = list(self._servo_written)

    def _corrupt(self, data: bytes) -> bytes:
        f = self.faults
        if not (f.drop_rate or f.flip_rate):
            return data
        out = bytearray()
        rnd = self._rng.random
        for b in data:
            if f.drop_rate and rnd() < f.drop_rate:
                self.counters["dropped_bytes"] += 1
                continue
            if f.flip_rate and rnd() < f.flip_rate:
                b ^= 1 << self._rng.randrange(8)
                self.counters["flipped_bytes"] += 1
            out.append(b)
        return bytes(out)

    def stall(self, seconds: float) -> None:
        """Stall the device now for ``seconds`` (no reception, ticks or transmission)."""
        now = time.monotonic() - self.t0
        self._stall_until = max(self._stall_until, now + seconds)
        self.counters["stalls"] += 1

    def reset(self) -> None:
        """Reset the device now: gone for boot_time_s, then a new boot id."""
        now = time.monotonic() - self.t0
        self.backend.power_off(now, self.config.boot_time_s)
        self._rx.clear()
        self._uart_buf.clear()
        self._down_until = now + self.config.boot_time_s
        self.counters["resets"] += 1

    def garbage(self, n: int) -> None:
        """Send ``n`` random bytes each way now (0..MAX_GARBAGE_BYTES)."""
        if not 0 <= n <= MAX_GARBAGE_BYTES:
            raise ValueError(f"garbage_bytes must lie in 0..{MAX_GARBAGE_BYTES}, got {n!r}")
        now = time.monotonic() - self.t0
        self._rx.extend((now, self._rng.randrange(256)) for _ in range(n))
        self._tx.append((now, bytes(self._rng.randrange(256) for _ in range(n))))
        self.counters["garbage_bytes"] += 2 * n

    # ---------------------------------------------------------------------------- loop
    def _read_host(self, now: float) -> None:
        try:
            data = os.read(self.master_fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            return  # no host has the slave open; nothing to read
        room = RX_BACKLOG_BYTES - len(self._rx)
        if len(data) > room:  # the host writes faster than the line: the UART overruns
            self.counters["rx_overrun_bytes"] += len(data) - max(room, 0)
            data = data[:max(room, 0)]
        data = self._corrupt(data)
        lat = self.faults.latency_ms / 1000.0
        for b in data:
            self._rx_clock = max(self._rx_clock, now + lat) + self.byte_time_s
            self._rx.append((self._rx_clock, b))

    def _flush_tx(self, now: float) -> None:
        while self._tx and self._tx[0][0] <= now:
            _, data = self._tx.popleft()
            try:
                os.write(self.master_fd, data)
            except (BlockingIOError, OSError):
                # the host is not reading (pty buffer full): bytes are lost, like a UART's
                self.counters["tx_overflow_bytes"] += len(data)

    def _deliver_rx(self, now: float) -> None:
        if not self.backend.up:
            return
        batch = self._uart_buf
        self._uart_buf = bytearray()
        while self._rx and self._rx[0][0] <= now:
            batch.append(self._rx.popleft()[1])
        if batch:
            self.backend.receive(bytes(batch), now)

    def _move_servos(self, now: float) -> None:
        dt = now - self._last_servo_s
        self._last_servo_s = now
        step = self.config.servo_speed_deg_per_s * dt
        for i in (0, 1):
            d = self._servo_cmd[i] - self._servo_pos[i]
            self._servo_pos[i] += max(-step, min(step, d))

    def _publish(self, now_mono: float) -> None:
        if self.world is None:
            return
        from ballplate.firmware_protocol.world_state import WorldState

        if self.plate is None:
            self.world.write(WorldState(now_mono, (0.0, 0.0, 0.0), 0.02,
                                        tuple(math.radians(v) for v in self._servo_pos), 0.15,
                                        False, 0, False))
            return
        p = self.plate.physics
        b = p.ball_state()
        pos = tuple(float(v) for v in b.position_world_m)
        visible = self.plate.ball_present and pos[2] > -0.2
        self.world.write(WorldState(now_mono, pos, self.plate.params.ball_radius_m, p.tilt(),
                                    self.plate.params.plate_half_size_m, visible,
                                    self.plate.episode, self.plate.off_plate))

    def _scheduled_faults(self, now: float) -> None:
        if self._stall_pending is not None and now >= self._stall_pending:
            self._stall_pending = None
            self.stall(self.faults.stall_for_s)
        if self._reset_pending is not None and now >= self._reset_pending:
            self._reset_pending = None
            self.reset()
        if now >= self._next_garbage:
            self._next_garbage = now + self.faults.garbage_period_s
            self.garbage(self.faults.garbage_bytes)

    def step(self) -> float:
        """One pass of the loop; returns how long to wait for the next one (s)."""
        now = time.monotonic() - self.t0
        self._scheduled_faults(now)
        stalled = now < self._stall_until
        if not self.backend.up and now >= self._down_until:
            self._boot(now)
        self._read_host(now)
        if not self.backend.up:
            self._rx.clear()  # nobody listens while the device boots
        elif stalled:
            self._hold_in_uart_buffer(now)
        else:
            self._deliver_rx(now)
        self.backend.run(now, stalled)
        self._flush_tx(now)
        if self.config.servo_frame_ms and not self.backend.models_wire_time:
            self._pulse_frame(now)
        self._move_servos(now)
        if self.plate is not None:
            self.plate.set_servos((self._servo_pos[0], self._servo_pos[1]))
            if self.plate.advance_to(now):
                self._publish(self.t0 + now)
        elif self.world is not None:
            self._publish(self.t0 + now)
        wait = 1.0 / self.config.tick_hz
        if self._tx:
            wait = min(wait, self._tx[0][0] - now)
        if self._rx and not stalled:
            wait = min(wait, self._rx[0][0] - now)
        return max(0.0, wait)

    def _hold_in_uart_buffer(self, now: float) -> None:
        """While stalled, arriving bytes wait in the UART buffer; when it is full, the newest
        are lost (an AVR's Serial buffer holds 64 bytes)."""
        cap = self.config.uart_rx_buffer_bytes or RX_BACKLOG_BYTES
        while self._rx and self._rx[0][0] <= now:
            byte = self._rx.popleft()[1]
            if cap and len(self._uart_buf) >= cap:
                self.counters["uart_overflow_bytes"] += 1
            else:
                self._uart_buf.append(byte)

    def run(self) -> None:
        """Serve until stop() or a quit command."""
        self._running = True
        while self._running:
            timeout = self.step()
            fds = [self.master_fd]
            device_fd = self.backend.fileno()
            if device_fd is not None:
                fds.append(device_fd)
            if self._listener is not None:
                fds.append(self._listener.fileno())
                fds.extend(s.fileno() for s in self._clients)
            pending = [s.fileno() for s, out in self._outgoing.items() if out]
            readable, writable, _ = select.select(fds, pending, [], timeout)
            if self._listener is not None and readable:
                self._serve_control(readable)
            if writable:
                self._flush_control(writable)
            if device_fd is not None and not self.backend_alive():
                logger.error("the device backend exited; stopping")
                self.stop()

    def backend_alive(self) -> bool:
        """False once a backend with a process of its own (avr) has lost it."""
        return bool(getattr(self.backend, "alive", True))

    def stop(self) -> None:
        """Make run() return."""
        self._running = False

    def close(self) -> None:
        """Release the pty, the socket, the physics and the world-state file."""
        for s in list(self._clients):
            s.close()
        if self._listener is not None:
            self._listener.close()
            path = self.config.control_path
            assert path is not None
            with contextlib.suppress(FileNotFoundError):  # only our own socket, not a newer one
                st = os.lstat(path)
                if (st.st_dev, st.st_ino) == self._listener_inode:
                    os.unlink(path)
        if self._link_made and self.config.link_path:
            with contextlib.suppress(OSError):  # only our own link, not a newer run's
                if os.readlink(self.config.link_path) == self.device_path:
                    os.unlink(self.config.link_path)
        if self.plate is not None:
            self.plate.close()
        if self.world is not None:
            self.world.close()
        self.backend.close()
        for fd in (self.master_fd, self.slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)

    # ---------------------------------------------------------------------------- control
    def _serve_control(self, readable: list[int]) -> None:
        assert self._listener is not None
        if self._listener.fileno() in readable:
            with contextlib.suppress(BlockingIOError):
                conn, _ = self._listener.accept()
                conn.setblocking(False)
                self._clients[conn] = bytearray()
                self._outgoing[conn] = bytearray()
        for conn in [s for s in self._clients if s.fileno() in readable]:
            try:
                data = conn.recv(65536)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if not data:
                self._drop_client(conn)
                continue
            buf = self._clients[conn]
            buf += data
            while b"\n" in buf:
                line, _, rest = bytes(buf).partition(b"\n")
                buf[:] = rest
                self._reply(conn, self.command(line))
            if len(buf) > CONTROL_LINE_BYTES:
                self._reply(conn, {"ok": False, "error": f"command line longer than "
                                                         f"{CONTROL_LINE_BYTES} bytes"})
                self._flush_control([conn.fileno()])
                self._drop_client(conn)

    def _reply(self, conn: socket.socket, reply: dict[str, Any]) -> None:
        """Queue a reply; a client that leaves too much unread is dropped (never waited for)."""
        out = self._outgoing.get(conn)
        if out is None:
            return
        out += json.dumps(reply).encode() + b"\n"
        self._flush_control([conn.fileno()])
        if conn in self._outgoing and len(out) > CONTROL_OUT_BYTES:
            self._drop_client(conn)

    def _flush_control(self, writable: list[int]) -> None:
        for conn, out in list(self._outgoing.items()):
            if not out or conn.fileno() not in writable:
                continue
            try:
                n = conn.send(out)
            except BlockingIOError:
                continue
            except OSError:
                self._drop_client(conn)
                continue
            del out[:n]

    def _drop_client(self, conn: socket.socket) -> None:
        if self._clients.pop(conn, None) is not None:
            self.counters["control_clients_dropped"] += 1
        self._outgoing.pop(conn, None)
        with contextlib.suppress(OSError):
            conn.close()

    def command(self, line: bytes | str | dict) -> dict[str, Any]:
        """Carry out one control command (JSON text or a dict); never raises."""
        try:
            cmd = line if isinstance(line, dict) else json.loads(line)
            name = cmd.get("cmd")
            if name == "drop":
                if self.plate is None:
                    return {"ok": False, "error": "the device runs without physics (--no-physics)"}
                episode = self.plate.drop(float(cmd.get("x_m", 0.0)), float(cmd.get("y_m", 0.0)),
                                          float(cmd.get("vx_mps", 0.0)),
                                          float(cmd.get("vy_mps", 0.0)),
                                          float(cmd.get("height_m", 0.0)),
                                          cmd.get("physics"),
                                          tuple(cmd.get("servo_gain", (1.0, 1.0))),
                                          tuple(cmd.get("servo_offset_rad", (0.0, 0.0))),
                                          bool(cmd.get("hold", False)))
                return {"ok": True, "episode": episode}
            if name == "release":
                if self.plate is None:
                    return {"ok": False, "error": "the device runs without physics (--no-physics)"}
                return {"ok": True, "released": self.plate.release()}
            if name == "remove":
                if self.plate is not None:
                    self.plate.ball_present = False
                    self.plate.held = False
                return {"ok": True}
            if name == "status":
                return {"ok": True, **self.status()}
            if name == "fault":
                if cmd.get("stall_s"):
                    stall_s = float(cmd["stall_s"])
                    if not (math.isfinite(stall_s) and 0 <= stall_s <= 3600):
                        raise ValueError(f"stall_s must lie in 0..3600 s, got {stall_s!r}")
                    self.stall(stall_s)
                if cmd.get("reset"):
                    self.reset()
                if cmd.get("garbage_bytes"):
                    self.garbage(int(cmd["garbage_bytes"]))
                for key in ("drop_rate", "flip_rate", "latency_ms"):
                    if key in cmd:
                        setattr(self.faults, key, float(cmd[key]))
                self.faults.__post_init__()
                return {"ok": True}
            if name == "quit":
                self.stop()
                return {"ok": True}
            return {"ok": False, "error": f"unknown cmd {name!r}; expected drop, release, "
                                          "remove, status, fault or quit"}
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}

    def status(self) -> dict[str, Any]:
        """The device and the scene, for tests and the demo."""
        now = time.monotonic() - self.t0
        out: dict[str, Any] = {
            "t_s": now, "backend": self.config.backend, "device_up": self.backend.up,
            "stalled": now < self._stall_until, "boot_count": len(self.boot_ids),
            **self.backend.status(),
            "servo_cmd_deg": list(self._servo_cmd), "servo_pos_deg": list(self._servo_pos),
            "counters": dict(self.counters), "faults": asdict(self.faults),
        }
        if self.plate is not None:
            out.update({"episode": self.plate.episode, "ball_present": self.plate.ball_present,
                        "off_plate": self.plate.off_plate, **self.plate.snapshot(),
                        "physics": self.plate.params.to_dict(),
                        "servo_gain": list(self.plate.servo_gain),
                        "servo_offset_rad": list(self.plate.servo_offset_rad),
                        "held": self.plate.held})
        return out


def _check_link_path(path: str) -> None:
    """Refuse a --link path holding anything but a symlink to a pty (a previous run's link)."""
    try:
        target = os.readlink(path)
    except FileNotFoundError:
        return
    except OSError:
        raise ValueError(f"--link {path} exists and is not a symlink; it is not deleted: "
                         f"remove it yourself or choose another path") from None
    if not target.startswith("/dev/pts/"):
        raise ValueError(f"--link {path} is a symlink to {target}, not to a pseudo-terminal; "
                         f"it is not replaced: remove it yourself or choose another path")


def _clear_stale_socket(path: str) -> None:
    """Remove a socket at ``path`` that nobody listens on (a previous run's); refuse anything
    else (a file, a live socket)."""
    import stat

    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise ValueError(f"--control {path} exists and is not a socket; it is not deleted: "
                         f"remove it yourself or choose another path")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.connect(path)
    except ConnectionRefusedError:
        os.unlink(path)  # a dead run's socket
        return
    except OSError as exc:
        raise ValueError(f"--control {path}: cannot check the socket there ({exc})") from exc
    finally:
        probe.close()
    raise ValueError(f"--control {path} is the live control socket of another device sim; "
                     f"stop it or choose another path")


# -------------------------------------------------------------------------------- process API
class DeviceSimHandle:
    """A simulated device running in a child process (see :func:`start_device_sim`)."""

    def __init__(self, process: subprocess.Popen, info: dict[str, Any],
                 tmpdir: tempfile.TemporaryDirectory | None) -> None:
        self.process = process
        self.device_path: str = info["device"]
        """The pty path to give ServoLink."""
        self.control_path: str = info["control"]
        self.world_state_path: str | None = info.get("world_state")
        self.link_path: str | None = info.get("link")
        self._tmpdir = tmpdir
        self._sock: socket.socket | None = None
        self._buf = b""
        self._lock = threading.Lock()

    def command(self, cmd: dict[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
        """Send one control command and return the reply (raises DeviceSimError on failure)."""
        with self._lock:
            if self.process.poll() is not None:
                raise DeviceSimError(f"the simulated device exited with code "
                                     f"{self.process.returncode}")
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                self._sock.settimeout(timeout_s)
                self._sock.connect(self.control_path)
            self._sock.sendall(json.dumps(cmd).encode() + b"\n")
            while b"\n" not in self._buf:
                chunk = self._sock.recv(65536)
                if not chunk:
                    raise DeviceSimError("the simulated device closed its control socket")
                self._buf += chunk
            line, _, self._buf = self._buf.partition(b"\n")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise DeviceSimError(f"control command {cmd!r} failed: {reply.get('error')}")
        return reply

    def drop_ball(self, x_m: float, y_m: float, vx_mps: float = 0.0, vy_mps: float = 0.0,
                  height_m: float = 0.0, physics: dict[str, Any] | None = None,
                  servo_gain: tuple[float, float] = (1.0, 1.0),
                  servo_offset_rad: tuple[float, float] = (0.0, 0.0), hold: bool = False) -> int:
        """Release a ball above plate point (x, y) with in-plane velocity; returns the episode.

        ``physics`` (PhysicsParams field names) changes the ball, its contact and the servo
        speed from this drop on; ``servo_gain``/``servo_offset_rad`` give the linkage a scale
        and trim error. Together they replay a simulator episode's parameters on the device.
        ``hold``: the scene stands still, the ball at its release point, until
        :meth:`release_ball`.
        """
        cmd: dict[str, Any] = {"cmd": "drop", "x_m": x_m, "y_m": y_m, "vx_mps": vx_mps,
                               "vy_mps": vy_mps, "height_m": height_m,
                               "servo_gain": list(servo_gain),
                               "servo_offset_rad": list(servo_offset_rad), "hold": hold}
        if physics:
            cmd["physics"] = {k: list(v) if isinstance(v, tuple) else v
                              for k, v in physics.items()}
        return int(self.command(cmd)["episode"])

    def release_ball(self) -> bool:
        """Let a ball held by ``drop_ball(..., hold=True)`` go; False when none was held."""
        return bool(self.command({"cmd": "release"})["released"])

    def remove_ball(self) -> None:
        """Take the ball out of the scene (the camera sees none)."""
        self.command({"cmd": "remove"})

    def status(self) -> dict[str, Any]:
        """Device state, counters, ball and plate (see DeviceSim.status)."""
        return self.command({"cmd": "status"})

    def stall(self, seconds: float) -> None:
        """Stall the device now."""
        self.command({"cmd": "fault", "stall_s": seconds})

    def reset_device(self) -> None:
        """Reset the device now (new boot id after boot_time_s)."""
        self.command({"cmd": "fault", "reset": True})

    def garbage(self, n_bytes: int) -> None:
        """One burst of random bytes each way now."""
        self.command({"cmd": "fault", "garbage_bytes": n_bytes})

    def set_faults(self, drop_rate: float | None = None, flip_rate: float | None = None,
                   latency_ms: float | None = None) -> None:
        """Change the per-byte fault rates and the latency."""
        cmd: dict[str, Any] = {"cmd": "fault"}
        for k, v in (("drop_rate", drop_rate), ("flip_rate", flip_rate),
                     ("latency_ms", latency_ms)):
            if v is not None:
                cmd[k] = v
        self.command(cmd)

    def stop(self, timeout_s: float = 5.0) -> int:
        """Stop the process (quit command, then SIGTERM, then SIGKILL); returns its exit code."""
        if self.process.poll() is None:
            try:
                self.command({"cmd": "quit"}, timeout_s=1.0)
            except (DeviceSimError, OSError, ValueError):
                self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout_s)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self.process.stdout:
            self.process.stdout.close()
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None
        return self.process.returncode

    def __enter__(self) -> DeviceSimHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_device_sim(baudrate: int = DEFAULT_BAUDRATE, physics: bool = True,
                     world_state_path: str | os.PathLike | None = None,
                     faults: FaultConfig | None = None, calibration_path: str | None = None,
                     link_path: str | None = None, servo_speed_deg_per_s: float | None = None,
                     boot_time_s: float | None = None, protocol_major: int | None = None,
                     startup_timeout_s: float = 30.0,
                     extra_args: list[str] | None = None,
                     backend: str = "python") -> DeviceSimHandle:
    """Start ``ballplate-device-sim`` as a child process; returns once the pty is ready.

    ``backend`` "avr" runs the firmware ELF on simavr (built on first use, see
    :func:`ballplate.firmware_protocol.avr.build_firmware`).

    Raises:
        DeviceSimError: the process did not start (its error output is in the message).
    """
    tmpdir = tempfile.TemporaryDirectory(prefix="ballplate-devsim-")
    control = os.path.join(tmpdir.name, "control.sock")
    args = [sys.executable, "-m", "ballplate.firmware_protocol.device_sim", "--baud", str(baudrate),
            "--control", control, "--backend", backend]
    if not physics:
        args.append("--no-physics")
    if world_state_path is not None:
        args += ["--world-state", os.fspath(world_state_path)]
    if calibration_path:
        args += ["--calibration", calibration_path]
    if link_path:
        args += ["--link", link_path]
    if servo_speed_deg_per_s is not None:
        args += ["--servo-speed", str(servo_speed_deg_per_s)]
    if boot_time_s is not None:
        args += ["--boot-time-s", str(boot_time_s)]
    if protocol_major is not None:
        args += ["--protocol-major", str(protocol_major)]
    args += _fault_args(faults or FaultConfig())
    args += extra_args or []
    root = str(Path(__file__).resolve().parent.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, env=env,
                            cwd=root)
    assert proc.stdout is not None
    deadline = time.monotonic() + startup_timeout_s
    line = b""
    while not line.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0 or proc.poll() is not None:
            proc.kill()
            proc.wait()
            tmpdir.cleanup()
            raise DeviceSimError(f"the simulated device did not start within "
                                 f"{startup_timeout_s:.0f} s (exit code {proc.returncode}); "
                                 f"command: {' '.join(args)}")
        ready, _, _ = select.select([proc.stdout], [], [], left)
        if ready:
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                continue
            line += chunk
    info = json.loads(line.decode().splitlines()[0])
    return DeviceSimHandle(proc, info, tmpdir)


def _fault_args(f: FaultConfig) -> list[str]:
    out = ["--drop-rate", repr(f.drop_rate), "--flip-rate", repr(f.flip_rate),
           "--garbage-period-s", repr(f.garbage_period_s), "--garbage-bytes",
           str(f.garbage_bytes), "--latency-ms", repr(f.latency_ms),
           "--stall-for-s", repr(f.stall_for_s)]
    if f.stall_at_s is not None:
        out += ["--stall-at-s", repr(f.stall_at_s)]
    if f.reset_at_s is not None:
        out += ["--reset-at-s", repr(f.reset_at_s)]
    if f.seed is not None:
        out += ["--seed", str(f.seed)]
    return out


# -------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    from ballplate.deploy.fielddoc import field_help

    def sim_help(name: str) -> str:
        return field_help(DeviceSimConfig, name)

    def fault_help(name: str) -> str:
        return field_help(FaultConfig, name)

    p = argparse.ArgumentParser(
        prog="ballplate-device-sim",
        description="Simulated ballplate device on a pseudo-terminal: the firmware's state "
                    "machine and watchdog, servo dynamics, wire time and the plate physics. "
                    "Prints a JSON line with the device path, then serves until killed.")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUDRATE, help=sim_help("baudrate"))
    p.add_argument("--backend", choices=BACKENDS, default="python", help=sim_help("backend"))
    p.add_argument("--link", help=sim_help("link_path"))
    p.add_argument("--world-state", help=sim_help("world_state_path"))
    p.add_argument("--control", help=sim_help("control_path"))
    p.add_argument("--calibration", help=sim_help("calibration_path"))
    p.add_argument("--no-physics", action="store_true", help="protocol only, no plate or ball")
    p.add_argument("--ball", type=float, nargs=4, metavar=("X_M", "Y_M", "VX_MPS", "VY_MPS"),
                   help=sim_help("initial_ball"))
    p.add_argument("--servo-speed", type=float, default=400.0,
                   help=sim_help("servo_speed_deg_per_s"))
    p.add_argument("--boot-time-s", type=float, default=0.05, help=sim_help("boot_time_s"))
    p.add_argument("--tick-hz", type=float, default=1000.0, help=sim_help("tick_hz"))
    p.add_argument("--uart-buffer", type=int, default=64,
                   help=sim_help("uart_rx_buffer_bytes"))
    p.add_argument("--servo-frame-ms", type=float, default=0.0, help=sim_help("servo_frame_ms"))
    p.add_argument("--protocol-major", type=int, default=PROTOCOL_MAJOR,
                   help=sim_help("protocol_major"))
    g = p.add_argument_group("faults")
    g.add_argument("--drop-rate", type=float, default=0.0, help=fault_help("drop_rate"))
    g.add_argument("--flip-rate", type=float, default=0.0, help=fault_help("flip_rate"))
    g.add_argument("--garbage-period-s", type=float, default=0.0,
                   help=fault_help("garbage_period_s"))
    g.add_argument("--garbage-bytes", type=int, default=32, help=fault_help("garbage_bytes"))
    g.add_argument("--latency-ms", type=float, default=0.0, help=fault_help("latency_ms"))
    g.add_argument("--stall-at-s", type=float, help=fault_help("stall_at_s"))
    g.add_argument("--stall-for-s", type=float, default=0.2, help=fault_help("stall_for_s"))
    g.add_argument("--reset-at-s", type=float, help=fault_help("reset_at_s"))
    g.add_argument("--seed", type=int, help=fault_help("seed"))
    return p


def _serve(argv: list[str] | None) -> int:
    a = _parser().parse_args(argv)
    faults = FaultConfig(
        drop_rate=a.drop_rate, flip_rate=a.flip_rate, garbage_period_s=a.garbage_period_s,
        garbage_bytes=a.garbage_bytes, latency_ms=a.latency_ms, stall_at_s=a.stall_at_s,
        stall_for_s=a.stall_for_s, reset_at_s=a.reset_at_s, seed=a.seed)
    config = DeviceSimConfig(
        baudrate=a.baud, backend=a.backend, tick_hz=a.tick_hz,
        servo_speed_deg_per_s=a.servo_speed, boot_time_s=a.boot_time_s,
        uart_rx_buffer_bytes=a.uart_buffer, physics=not a.no_physics,
        calibration_path=a.calibration, world_state_path=a.world_state,
        control_path=a.control, link_path=a.link,
        initial_ball=tuple(a.ball) if a.ball else None, faults=faults,
        protocol_major=a.protocol_major, servo_frame_ms=a.servo_frame_ms)
    sim = DeviceSim(config)
    signal.signal(signal.SIGTERM, lambda *_: sim.stop())
    signal.signal(signal.SIGINT, lambda *_: sim.stop())
    info = {"device": sim.device_path, "link": config.link_path, "control": config.control_path,
            "world_state": config.world_state_path, "baudrate": config.baudrate}
    print(json.dumps(info), flush=True)
    try:
        sim.run()
    finally:
        sim.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point of ``ballplate-device-sim`` (exit codes: 0 stopped, 2 bad input)."""
    from ballplate.firmware_protocol.avr import AvrToolchainError

    from ballplate.command import run_command

    usage: tuple[type[BaseException], ...] = (AvrToolchainError,)
    with contextlib.suppress(ImportError):
        from ballplate.calibration.errors import CalibrationError

        usage = (*usage, CalibrationError)
    return run_command("ballplate-device-sim", lambda: _serve(argv), usage_errors=usage)


if __name__ == "__main__":
    raise SystemExit(main())
