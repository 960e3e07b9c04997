"""The simulated device from another process: :func:`start_device_sim` launches
``python -m ballplate.simulated.device_sim`` with the whole :class:`DeviceSimConfig` as
JSON (``--config-json``) and returns a :class:`DeviceSimHandle`, which sends control commands
(ball drops, status, faults) over the device's control socket and stops the process.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.simulated.device_sim.config import (
    DeviceSimConfig,
    DeviceSimError,
    FaultConfig,
)

__all__ = ["DeviceSimHandle", "start_device_sim"]

# The folder that holds the ``ballplate`` import root's packages (the repository's top level).
_ROOT = Path(__file__).resolve().parents[2]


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

    def panel_fault(self, mode: str) -> None:
        """The touch panel: "silent" (no readings until "ok" and the host setting the rate
        again), "unplugged" (readings without a touch) or "ok"."""
        self.command({"cmd": "fault", "panel": mode})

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
                     backend: str = "python", rig: str | None = None) -> DeviceSimHandle:
    """Start ``ballplate-device-sim`` as a child process; returns once the pty is ready.

    The arguments are :class:`DeviceSimConfig` fields (None: the field's default); the child
    gets the config as JSON, and ``extra_args`` (command-line flags) change it on top.
    ``backend`` "avr" runs the firmware ELF on simavr (built on first use, see
    :func:`ballplate.simulated.avr.build_firmware`).

    Raises:
        DeviceSimError: the configuration is invalid, or the process did not start (its error
            output is in the message).
    """
    tmpdir = tempfile.TemporaryDirectory(prefix="ballplate-devsim-")
    given = {"servo_speed_deg_per_s": servo_speed_deg_per_s, "boot_time_s": boot_time_s,
             "protocol_major": protocol_major, "rig": rig}
    try:
        config = DeviceSimConfig(
            baudrate=baudrate, backend=backend, physics=physics,
            calibration_path=os.fspath(calibration_path) if calibration_path else None,
            world_state_path=None if world_state_path is None else os.fspath(world_state_path),
            control_path=os.path.join(tmpdir.name, "control.sock"),
            link_path=os.fspath(link_path) if link_path else None,
            faults=faults or FaultConfig(),
            **{k: v for k, v in given.items() if v is not None})
    except ValueError as exc:
        tmpdir.cleanup()
        raise DeviceSimError(f"the simulated device cannot start: {exc}") from exc
    args = [sys.executable, "-m", "ballplate.simulated.device_sim",
            "--config-json", config.to_json(), *(extra_args or [])]
    env = dict(os.environ)
    root = str(_ROOT)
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
