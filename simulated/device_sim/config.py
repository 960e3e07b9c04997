"""The one declaration of the simulated device's configuration: :class:`DeviceSimConfig` and its
:class:`FaultConfig`, their limits, and their JSON form (how a child process receives them).

Each field's docstring is its ``--help`` text; a field whose flag is not its name says how it
is spelled in its ``metadata`` (:func:`ballplate.options.option`; see
:mod:`ballplate.simulated.device_sim.__main__`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import typing
from dataclasses import asdict, dataclass, field
from typing import Any

from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE, PROTOCOL_MAJOR
from ballplate.options import option
from ballplate.validation import check_field_types

__all__ = ["BACKENDS", "MAX_GARBAGE_BYTES", "RX_BACKLOG_BYTES", "DeviceSimConfig",
           "DeviceSimError", "FaultConfig"]

BACKENDS = ("python", "avr")
"""What can run behind the pty: the Python port of the device logic, or the firmware on simavr."""
RX_BACKLOG_BYTES = 4096
"""Bytes on their way into the device (the host's USB-serial FIFO plus the wire); a host that
writes faster than the baud rate overruns it, and what does not fit is dropped, as a real UART
drops an overrun (``rx_overrun_bytes``)."""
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
        check_field_types(self)
        _floats_as_float(self)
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

    baudrate: int = field(default=DEFAULT_BAUDRATE, metadata=option("--baud"))
    """Line speed whose wire time (10 bits per byte) the simulation adds (the avr backend:
    the baud rate the firmware is built for; its simulated UART paces the bytes)."""
    backend: str = field(default="python", metadata=option("--backend", choices=BACKENDS))
    """The device behind the pty: "python" (DeviceCore, the port of the firmware's logic) or
    "avr" (the firmware ELF on a simulated ATmega328P, :mod:`~ballplate.simulated.avr`)."""
    tick_hz: float = 1000.0
    """Device tick rate (the firmware ticks at least every millisecond)."""
    servo_speed_deg_per_s: float = field(default=400.0, metadata=option("--servo-speed"))
    """The servos' own top speed (a hobby servo: 0.15 s per 60° is 400 °/s)."""
    boot_time_s: float = 0.05
    """How long the device is gone during a reset before it boots again."""
    uart_rx_buffer_bytes: int = field(default=64, metadata=option("--uart-buffer"))
    """Bytes the UART holds while the device stalls (0: RX_BACKLOG_BYTES); the rest are lost."""
    physics: bool = field(default=True, metadata=option("--no-physics", negate=True))
    """Simulate the plate and ball (needs pybullet); False: protocol only."""
    calibration_path: str | None = field(default=None, metadata=option("--calibration"))
    """Calibration file whose servo map turns servo angles into tilt (None: simulated rig);
    not with --rig."""
    rig: str | None = field(default=None, metadata=option("--rig", metavar="NAME|FILE"))
    """Built-in rig name or rig file: the device drives the rig's servo count (announced at the
    handshake), its servos have the rig's speed, deadband and resolution (--servo-speed is for
    the rig-less device), the plate pose is the rig's forward kinematics, the plate, ball and
    contact are the rig's, and a round plate loses the ball past its rim (None: today's
    two-servo device through --calibration)."""
    world_state_path: str | None = field(default=None, metadata=option("--world-state"))
    """Where to publish the world state for the synthetic camera (None: not published); a
    world-state file of this user's that no running device sim holds is replaced, anything else
    there is an error, never touched."""
    control_path: str | None = field(default=None, metadata=option("--control"))
    """Unix socket for ball drops, status and faults (None: no control socket; at most 107
    bytes, a Unix socket's limit); a stale socket nobody listens on is replaced, anything else
    there is an error, never deleted."""
    link_path: str | None = field(default=None, metadata=option("--link"))
    """Create a symlink to the pty device here (removed at exit); a stale symlink to a pty (a
    run that has ended) is replaced; a running device sim's link, or anything else there, is an
    error, never deleted."""
    initial_ball: tuple[float, float, float, float] | None = field(
        default=None, metadata=option("--ball", metavar=("X_M", "Y_M", "VX_MPS", "VY_MPS")))
    """Drop a ball at start: (x_m, y_m, vx_mps, vy_mps), plate frame."""
    faults: FaultConfig = field(default_factory=FaultConfig)
    """Injected faults."""
    protocol_major: int = PROTOCOL_MAJOR
    """Major protocol version the device claims (another value emulates a foreign firmware)."""
    servo_frame_ms: float = 0.0
    """python backend: pass the servo command on only at the start of each frame this long
    (20: a hobby servo's 50 Hz pulse, as the avr backend's Timer1 does); 0: at once."""
    touch_panel: str | None = field(default=None, metadata=option("--touch-panel",
                                                                   metavar="RIG"))
    """A rig (built-in name or TOML file) whose ``[sensor]`` is a touch panel: the device has
    the panel (TOUCH_PANEL, TOUCH_SAMPLE) and reads it off the simulated ball
    (:mod:`ballplate.simulated.touch`); None: no panel. The avr backend builds the firmware
    with the panel (``make TOUCH=1``) and feeds simavr's ADC from the simulated panel."""

    def __post_init__(self) -> None:
        check_field_types(self)
        _floats_as_float(self)
        if not isinstance(self.faults, FaultConfig):
            raise ValueError(f"DeviceSimConfig.faults must be a FaultConfig, "
                             f"got {self.faults!r}")
        if self.initial_ball is not None:
            self.initial_ball = tuple(float(v) for v in self.initial_ball)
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
        if self.touch_panel is not None:
            self.touch_sensor()
        if not (math.isfinite(self.tick_hz) and 50 <= self.tick_hz <= 20000):
            raise ValueError(f"DeviceSimConfig.tick_hz must lie in 50..20000, got "
                             f"{self.tick_hz!r}")
        if not self.servo_speed_deg_per_s > 0:
            raise ValueError("DeviceSimConfig.servo_speed_deg_per_s must be > 0, got "
                             f"{self.servo_speed_deg_per_s!r}")
        if self.rig is not None:
            if self.calibration_path is not None:
                raise ValueError("DeviceSimConfig.rig and calibration_path exclusive: a rig "
                                 "device maps its servos through the rig's own kinematics")
            from ballplate.rigs import load_rig

            load_rig(self.rig)  # RigError (a ValueError) names the key and the value
        if not self.boot_time_s >= 0:
            raise ValueError(f"DeviceSimConfig.boot_time_s must be >= 0, got "
                             f"{self.boot_time_s!r}")

    def touch_sensor(self) -> Any:
        """The :class:`ballplate.rigs.TouchSensor` of ``touch_panel`` (None without one).

        Raises:
            ValueError: the rig cannot be loaded or its sensor is not a touch panel.
        """
        if self.touch_panel is None:
            return None
        from ballplate.rigs import RigError, TouchSensor, load_rig

        try:
            rig = load_rig(self.touch_panel)
        except RigError as exc:
            raise ValueError(f"DeviceSimConfig.touch_panel: {exc}") from None
        if not isinstance(rig.sensor, TouchSensor):
            raise ValueError(f"DeviceSimConfig.touch_panel: rig {rig.name!r} senses the ball "
                             f"with a {rig.sensor.kind}, not a touch panel (try rig-touch)")
        return rig.sensor

    def to_json(self) -> str:
        """The whole configuration, faults nested, as one line of JSON (:meth:`from_json`)."""
        return json.dumps(asdict(self), default=_plain_number)

    @classmethod
    def from_json(cls, text: str) -> DeviceSimConfig:
        """The configuration :meth:`to_json` wrote; absent fields keep their defaults.

        Raises:
            ValueError: not a JSON object, an unknown field, or a field of the wrong type or
                out of range (named).
        """
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"the device sim config is not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"the device sim config must be a JSON object, got {text[:60]!r}")
        faults = data.get("faults", {})
        if not isinstance(faults, dict):
            raise ValueError(f"DeviceSimConfig.faults must be a JSON object, got {faults!r}")
        return cls(**{**_known_fields(cls, data), "faults": FaultConfig(
            **_known_fields(FaultConfig, faults))})


def _floats_as_float(obj: Any) -> None:
    """Make the ``float`` fields of the dataclass ``obj`` Python floats (a whole number given
    for one stays a float, as the command line's ``type=float`` makes it)."""
    for name, hint in typing.get_type_hints(type(obj)).items():
        value = getattr(obj, name)
        if hint in (float, float | None) and value is not None:
            setattr(obj, name, float(value))


def _plain_number(value: Any) -> int | float:
    """A number of another library (numpy's) as JSON's int or float.

    Raises:
        TypeError: ``value`` is not a number.
    """
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    raise TypeError(f"{value!r} ({type(value).__name__}) cannot be written as JSON")


def _known_fields(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` checked for names that are not fields of the dataclass ``cls``.

    Raises:
        ValueError: naming the unknown fields and the known ones.
    """
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; known: {known}")
    return data
