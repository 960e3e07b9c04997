"""``ballplate-device-sim``: the firmware's device logic on a pseudo-terminal, driving a plate.

The process opens a pty pair in raw mode and prints one JSON line on stdout with the device path
(and the control socket and world-state file). Behind the pty it runs
:class:`~ballplate.simulated.device_core.DeviceCore` (the line-by-line port of the C
firmware's state machine, watchdog, clamping and slew limiting) ticked at 1 kHz, or the firmware
itself on simavr, adds the wire time of the configured baud rate (10 bits per byte), the servos'
own speed limit, and the plate in :class:`ballplate.sim.physics.PlatePhysics` stepped in real
time, tilted by the commanded servo angles mapped back through
:meth:`ballplate.calibration.servo.ServoMap.servo_to_tilt`. The true scene is published through
:mod:`ballplate.simulated.world_state` for the synthetic camera.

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
    {"cmd": "fault", "panel": "silent"}     -> {"ok": true}      (touch panel: "silent" sends
        no readings until "ok" and a host setting TOUCH_RATE_HZ again; "unplugged": readings
        without a touch; "ok")
    {"cmd": "quit"}                         -> {"ok": true}

From Python, :func:`start_device_sim` runs it as a separate process and returns a handle.

The modules, one job each:

- :mod:`~ballplate.simulated.device_sim.config`: :class:`DeviceSimConfig` and
  :class:`FaultConfig`, the one declaration of every option, and their JSON form;
- :mod:`~ballplate.simulated.device_sim.line`: the serial line (wire time, latency, byte
  faults, the RX backlog and the UART buffer);
- :mod:`~ballplate.simulated.device_sim.backend`: what runs behind the line (the Python
  port of the firmware, or the firmware on simavr);
- :mod:`~ballplate.simulated.device_sim.plate`: the plate scene, its physics and the
  ball episodes;
- :mod:`~ballplate.simulated.device_sim.server`: the device process (:class:`DeviceSim`:
  the pty, servos, stalls and resets, the control socket);
- :mod:`~ballplate.simulated.device_sim.handle`: :func:`start_device_sim` and
  :class:`DeviceSimHandle`, the device from another process;
- :mod:`~ballplate.simulated.device_sim.__main__`: the command line;
- :mod:`~ballplate.simulated.device_sim.testing`: a host flooding the line, and the
  device process's memory (for tests and benchmarks).
"""

from __future__ import annotations

from typing import Any

from ballplate.simulated.device_sim.backend import DeviceBackend
from ballplate.simulated.device_sim.config import (
    BACKENDS,
    MAX_GARBAGE_BYTES,
    RX_BACKLOG_BYTES,
    DeviceSimConfig,
    DeviceSimError,
    FaultConfig,
)
from ballplate.simulated.device_sim.handle import DeviceSimHandle, start_device_sim
from ballplate.simulated.device_sim.server import (
    CONTROL_LINE_BYTES,
    CONTROL_OUT_BYTES,
    DeviceSim,
)

__all__ = ["BACKENDS", "CONTROL_LINE_BYTES", "CONTROL_OUT_BYTES", "MAX_GARBAGE_BYTES",
           "RX_BACKLOG_BYTES", "DeviceBackend", "DeviceSim", "DeviceSimConfig", "DeviceSimError",
           "DeviceSimHandle", "FaultConfig", "main", "start_device_sim"]


def __getattr__(name: str) -> Any:
    # The command is imported on first use, not with the package: ``python -m`` runs
    # ``__main__`` itself, and finding it already imported it would warn.
    if name == "main":
        from ballplate.simulated.device_sim.__main__ import main

        return main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
