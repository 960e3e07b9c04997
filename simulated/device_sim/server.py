"""The device process: :class:`DeviceSim` owns the pseudo-terminal, runs the device backend behind
the simulated :class:`~ballplate.simulated.device_sim.line.Line`, adds the servos' own
speed limit (and the python backend's servo pulse frame), stalls and resets the device on cue,
steps the :class:`~ballplate.simulated.device_sim.plate.Plate`, publishes the world state
and serves the control socket (one JSON object per line each way; the commands are listed in
:mod:`ballplate.simulated.device_sim`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import json
import logging
import math
import os
import random
import select
import socket
import stat
import sys
import time
import tty
from dataclasses import asdict
from typing import Any

from ballplate.simulated.device_sim.backend import make_backend
from ballplate.simulated.device_sim.config import MAX_GARBAGE_BYTES, DeviceSimConfig
from ballplate.simulated.device_sim.line import Line
from ballplate.simulated.device_sim.plate import (
    Plate,
    direct_servo_to_tilt,
    load_servo_to_tilt,
)
from ballplate.simulated.device_sim.rig import RigDevice

__all__ = ["CONTROL_LINE_BYTES", "CONTROL_OUT_BYTES", "DeviceSim"]

logger = logging.getLogger(__name__)

CONTROL_LINE_BYTES = 1 << 16
"""Longest control command line; a client that sends more without a newline is disconnected."""
CONTROL_OUT_BYTES = 1 << 20
"""Replies a control client may leave unread before it is disconnected (the device never
waits for a client)."""

_SUN_PATH_BYTES = 107 if sys.platform.startswith("linux") else 103
"""Longest Unix socket path (``sizeof(sun_path)`` less the terminating NUL: 108 on Linux, 104
on macOS and the BSDs)."""
_FAULT_RATES = ("drop_rate", "flip_rate", "latency_ms")
"""The rates a ``fault`` command may change (FaultConfig fields)."""
_FAULT_KEYS = ("stall_s", "reset", "garbage_bytes", "panel", *_FAULT_RATES)
"""What a ``fault`` command may hold besides ``cmd``."""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class DeviceSim:
    """The simulated device in this process; :meth:`run` serves it until :meth:`stop`."""

    def __init__(self, config: DeviceSimConfig) -> None:
        """Open the pty and everything ``config`` asks for; on failure nothing made is left.

        Raises:
            ValueError: ``--link`` or ``--control`` holds something that is not ours to
                replace, or the control path is too long for a Unix socket.
            WorldStatePathError: so does ``--world-state`` (a ValueError too).
            CalibrationError: the calibration's servo map cannot be read.
        """
        self.config = config
        self.faults = config.faults
        self._rng = random.Random(config.faults.seed if config.faults.seed is not None
                                  else int.from_bytes(os.urandom(8), "little"))
        self._link_claim: socket.socket | None = None
        self._link_made = False
        self._listener: socket.socket | None = None
        self._listener_inode: tuple[int, int] | None = None
        self._clients: dict[socket.socket, bytearray] = {}
        self._outgoing: dict[socket.socket, bytearray] = {}
        self.plate: Plate | None = None
        self.world = None
        self.backend = None
        self.master_fd = self.slave_fd = -1
        try:
            # Every path checked before anything is made: a refused one leaves nothing behind.
            if config.link_path:
                _check_link_path(config.link_path)
                self._link_claim = _claim_link(config.link_path)
            if config.control_path:
                _check_socket_path(config.control_path)
                _clear_stale_socket(config.control_path)
            self.master_fd, self.slave_fd = os.openpty()
            self._open(config)
        except BaseException:
            self.close()
            raise

    def _open(self, config: DeviceSimConfig) -> None:
        # Raw at once: a cooked pty mangles bytes (CR/LF, echo) written before the host opens it.
        tty.setraw(self.slave_fd)
        tty.setraw(self.master_fd)
        os.set_blocking(self.master_fd, False)
        self.device_path = os.ttyname(self.slave_fd)
        self.t0 = time.monotonic()
        self.panel = None
        self._panel_unplugged = False
        self._panel_silent = False
        touch_read = None
        sensor = config.touch_sensor()
        if sensor is not None:
            from ballplate.simulated.touch import PanelModel

            # Its own stream: the panel's noise does not shift the line faults' draws.
            self.panel = PanelModel(sensor, random.Random(self._rng.getrandbits(64)))
            touch_read = self._touch_read
        self.rig = RigDevice(config.rig) if config.rig else None
        n = self.rig.servo_count if self.rig else 2
        self.backend = make_backend(config, self._rng, self._device_write, self._device_servo, n,
                                    touch_read, sensor.full_scale if sensor else 1023)
        self.counters = {"tx_overflow_bytes": 0, "uart_overflow_bytes": 0, "dropped_bytes": 0,
                         "flipped_bytes": 0, "garbage_bytes": 0, "resets": 0, "stalls": 0,
                         "rx_overrun_bytes": 0, "control_clients_dropped": 0}
        # 10 bits per byte, unless the backend's own UART paces the bytes
        self.line = Line(self.faults, self._rng,
                         0.0 if self.backend.models_wire_time else 10.0 / config.baudrate,
                         config.uart_rx_buffer_bytes, self.counters)
        self._servo_cmd = [0.0] * n   # what the firmware writes (deg, the wire's convention)
        self._servo_written = [0.0] * n  # ... before a pulse frame passes it on
        self._servo_frame = -1
        # where the horns are (deg; with a rig in the rig's own convention)
        self._servo_pos = list(self.rig.advance(0.0)) if self.rig else [0.0] * n
        self._last_servo_s = 0.0
        self._down_until = 0.0          # reset in progress until then
        self._stall_until = 0.0
        self._stall_pending = self.faults.stall_at_s
        self._reset_pending = self.faults.reset_at_s
        self._next_garbage = self.faults.garbage_period_s or math.inf
        self._running = False
        self._boot(0.0)
        self.plate = None
        if config.physics and self.rig is not None:
            kinematics = self.rig.kinematics
            self.plate = Plate(lambda *deg: kinematics.plate_pose(list(deg)).tilt_rad,
                               self.rig.physics_overrides(), self.rig.lost)
            if config.initial_ball is not None:
                x, y, vx, vy = config.initial_ball
                self.plate.drop(x, y, vx, vy, 0.0)
        elif config.physics:
            try:
                servo_to_tilt = load_servo_to_tilt(config.calibration_path)
            except ImportError:
                servo_to_tilt = direct_servo_to_tilt
            self.plate = Plate(servo_to_tilt)
            if config.initial_ball is not None:
                x, y, vx, vy = config.initial_ball
                self.plate.drop(x, y, vx, vy, 0.0)
        if config.world_state_path:
            from ballplate.simulated.world_state import WorldStateWriter

            self.world = WorldStateWriter(config.world_state_path)
        if config.link_path:
            tmp = f"{config.link_path}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
            os.symlink(self.device_path, tmp)
            os.replace(tmp, config.link_path)
            self._link_made = True
        if config.control_path:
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
        self.line.send_to_host(data, time.monotonic() - self.t0)

    def _touch_read(self, _device_us: int) -> tuple[int, int, int, int, int]:
        """The panel's ADC values for where the ball is now (no ball, or one in the air or
        pressing too lightly: no touch)."""
        assert self.panel is not None
        plate = self.plate
        if (plate is None or not plate.ball_present or plate.off_plate
                or self._panel_unplugged):
            r = self.panel.read(0.0, 0.0, 0.0, 0.0, 0.0)
        else:
            from ballplate.simulated.touch import contact_force_n

            b = plate.physics.ball_state()
            (x, y, _), (vx, vy, _) = b.position_plate_m, b.velocity_plate_mps
            r = self.panel.read(float(x), float(y), float(vx), float(vy),
                                contact_force_n(plate.physics))
        return r.raw_x, r.raw_y, r.z1, r.z2, r.xy_offset_us

    def _panel_fault(self, mode: str) -> None:
        """"silent": the firmware's panel reading stops (no TOUCH_SAMPLE, whatever the host
        sets) until "ok", when the panel is off until a host sets its rate again (as after a
        reset); "unplugged": the panel's cable is cut (the readings go on, the pull-downs read
        no touch); "ok": back to normal."""
        if self.panel is None:
            raise ValueError("the device has no touch panel (--touch-panel RIG)")
        if mode not in ("ok", "silent", "unplugged"):
            raise ValueError(f"panel must be 'ok', 'silent' or 'unplugged', got {mode!r}")
        self._panel_unplugged = mode == "unplugged"
        self._panel_silent = mode == "silent"
        self._silence_panel()

    def _silence_panel(self) -> None:
        device = getattr(self.backend, "device", None)
        if self._panel_silent and device is not None:
            device.touch_rate_hz = 0

    def _device_servo(self, channel: int, deg: float) -> None:
        self._servo_written[channel] = deg
        if not self.config.servo_frame_ms or self.backend.models_wire_time:
            self._servo_cmd[channel] = deg

    def _pulse_frame(self, now: float) -> None:
        frame = int(now * 1000.0 / self.config.servo_frame_ms)
        if frame != self._servo_frame:
            self._servo_frame = frame
            self._servo_cmd = list(self._servo_written)

    def stall(self, seconds: float) -> None:
        """Stall the device now for ``seconds`` (no reception, ticks or transmission)."""
        now = time.monotonic() - self.t0
        self._stall_until = max(self._stall_until, now + seconds)
        self.counters["stalls"] += 1

    def reset(self) -> None:
        """Reset the device now: gone for boot_time_s, then a new boot id."""
        now = time.monotonic() - self.t0
        self.backend.power_off(now, self.config.boot_time_s)
        self.line.reset()
        self._down_until = now + self.config.boot_time_s
        self.counters["resets"] += 1

    def garbage(self, n: int) -> None:
        """Send ``n`` random bytes each way now.

        Raises:
            ValueError: ``n`` outside 0..MAX_GARBAGE_BYTES.
        """
        self.line.garbage(n, time.monotonic() - self.t0)

    # ---------------------------------------------------------------------------- loop
    def _read_host(self, now: float) -> None:
        try:
            data = os.read(self.master_fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            return  # no host has the slave open; nothing to read
        self.line.receive_from_host(data, now)

    def _flush_tx(self, now: float) -> None:
        for data in self.line.due_to_host(now):
            try:
                os.write(self.master_fd, data)
            except (BlockingIOError, OSError):
                # the host is not reading (pty buffer full): bytes are lost, like a UART's
                self.counters["tx_overflow_bytes"] += len(data)

    def _deliver_rx(self, now: float) -> None:
        if not self.backend.up:
            return
        batch = self.line.deliver(now)
        if batch:
            self.backend.receive(batch, now)

    def _move_servos(self, now: float) -> None:
        dt = now - self._last_servo_s
        self._last_servo_s = now
        if self.rig is not None:
            for i, deg in enumerate(self._servo_cmd):
                self.rig.command(i, deg)
            self._servo_pos = list(self.rig.advance(dt))
            return
        step = self.config.servo_speed_deg_per_s * dt
        for i in (0, 1):
            d = self._servo_cmd[i] - self._servo_pos[i]
            self._servo_pos[i] += max(-step, min(step, d))

    def _publish(self, now_mono: float) -> None:
        if self.world is None:
            return
        from ballplate.simulated.world_state import WorldState

        if self.plate is None:
            tilt = ((self.rig.tilt(tuple(self._servo_pos)) or (0.0, 0.0)) if self.rig
                    else tuple(math.radians(v) for v in self._servo_pos))
            self.world.write(WorldState(now_mono, (0.0, 0.0, 0.0), 0.02, tilt, 0.15,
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
            self.line.discard_rx()  # nobody listens while the device boots
        elif stalled:
            self.line.hold(now)
        else:
            self._deliver_rx(now)
        self._silence_panel()
        self.backend.run(now, stalled)
        self._flush_tx(now)
        if self.config.servo_frame_ms and not self.backend.models_wire_time:
            self._pulse_frame(now)
        self._move_servos(now)
        if self.plate is not None:
            self.plate.set_servos(tuple(self._servo_pos))
            if self.plate.advance_to(now):
                self._publish(self.t0 + now)
        elif self.world is not None:
            self._publish(self.t0 + now)
        return self.line.wait_s(now, 1.0 / self.config.tick_hz, stalled)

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
        """Release the pty, the socket, the physics and the world-state file; remove the link
        and the socket this process made (only those: never a newer run's)."""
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
        if self._link_claim is not None:
            self._link_claim.close()
        if self.plate is not None:
            self.plate.close()
        if self.world is not None:
            self.world.close()
        if self.backend is not None:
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
                    self.plate.remove()
                return {"ok": True}
            if name == "status":
                return {"ok": True, **self.status()}
            if name == "fault":
                return self._fault(cmd)
            if name == "quit":
                self.stop()
                return {"ok": True}
            return {"ok": False, "error": f"unknown cmd {name!r}; expected drop, release, "
                                          "remove, status, fault or quit"}
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as exc:
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        except RecursionError:
            return {"ok": False, "error": "the command is nested too deeply to be a command"}
        except Exception as exc:  # noqa: BLE001 - a bad line must never stop the device
            logger.exception("control command %.200r failed", line)
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}

    def _fault(self, cmd: dict[str, Any]) -> dict[str, Any]:
        """A ``fault`` command, checked whole before any of it takes effect.

        Raises:
            ValueError: an unknown key, or a value of the wrong type or out of range (named);
                nothing has changed then.
        """
        unknown = sorted(set(cmd) - {"cmd", *_FAULT_KEYS})
        if unknown:
            raise ValueError(f"unknown fault key(s) {unknown}; known: {list(_FAULT_KEYS)}")
        stall_s = cmd.get("stall_s", 0.0)
        if not (_is_number(stall_s) and math.isfinite(stall_s) and 0 <= stall_s <= 3600):
            raise ValueError(f"stall_s must be a number in 0..3600 s, got {stall_s!r}")
        reset = cmd.get("reset", False)
        if not isinstance(reset, bool):
            raise ValueError(f"reset must be true or false, got {reset!r}")
        garbage = cmd.get("garbage_bytes", 0)
        if (isinstance(garbage, bool) or not isinstance(garbage, int)
                or not 0 <= garbage <= MAX_GARBAGE_BYTES):
            raise ValueError(f"garbage_bytes must be an integer in 0..{MAX_GARBAGE_BYTES}, "
                             f"got {garbage!r}")
        panel = cmd.get("panel")
        if panel is not None:
            if self.panel is None:
                raise ValueError("the device has no touch panel (--touch-panel RIG)")
            if panel not in ("ok", "silent", "unplugged"):
                raise ValueError(f"panel must be 'ok', 'silent' or 'unplugged', got {panel!r}")
        # FaultConfig checks the rates; the line reads this very object, so the checked values
        # are copied into it only once all of them passed.
        rates = dataclasses.replace(self.faults, **{k: cmd[k] for k in _FAULT_RATES if k in cmd})
        if stall_s:
            self.stall(float(stall_s))
        if reset:
            self.reset()
        if garbage:
            self.garbage(garbage)
        if panel is not None:
            self._panel_fault(panel)
        for key in _FAULT_RATES:
            setattr(self.faults, key, getattr(rates, key))
        return {"ok": True}

    def status(self) -> dict[str, Any]:
        """The device and the scene, for tests and the demo."""
        now = time.monotonic() - self.t0
        out: dict[str, Any] = {
            "t_s": now, "backend": self.config.backend, "device_up": self.backend.up,
            "stalled": now < self._stall_until, "boot_count": len(self.boot_ids),
            **self.backend.status(),
            "servo_cmd_deg": list(self._servo_cmd), "servo_pos_deg": list(self._servo_pos),
            "servo_count": len(self._servo_cmd), "rig": self.rig.rig.name if self.rig else None,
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
    """Refuse a --link path holding anything but a stale symlink to a pty (a previous run's,
    whose pty is gone): a file, a link elsewhere, or the live link of a running device sim."""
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
    if not sys.platform.startswith("linux") and os.path.exists(target):
        # Without _claim_link's names: a pty that is still open is taken for a running sim's.
        raise ValueError(f"--link {path} points to {target}, a pseudo-terminal that is open "
                         f"(another device sim's?); it is not replaced: stop that one, or "
                         f"remove the link yourself if it is stale, or choose another path")


def _claim_link(path: str) -> socket.socket | None:
    """Claim ``path`` for this process's link: a socket bound to a name in Linux's abstract
    Unix namespace derived from the link's full path, which the kernel frees when the process
    ends however it ends. A pty number tells nothing (a dead run's is soon handed to another
    program), so this is how a running device sim's link is told from a stale one. None
    elsewhere than Linux (there _check_link_path asks whether the pty is open).

    Raises:
        ValueError: another running device sim holds ``path``.
    """
    if not sys.platform.startswith("linux"):
        return None
    where = os.path.join(os.path.realpath(os.path.dirname(os.path.abspath(path))),
                         os.path.basename(path))
    name = b"\0ballplate-device-sim-link:" + hashlib.sha256(os.fsencode(where)).hexdigest(
        ).encode()[:40]
    claim = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        claim.bind(name)
    except OSError as exc:
        claim.close()
        if exc.errno != errno.EADDRINUSE:
            raise
        raise ValueError(f"--link {path} is the link of a running device sim; it is not taken "
                         f"over: stop that one or choose another path") from None
    return claim


def _check_socket_path(path: str) -> None:
    """Refuse a --control path longer than a Unix socket address holds (``sun_path``).

    Raises:
        ValueError: naming the length and the limit.
    """
    size = len(os.fsencode(path))
    if size > _SUN_PATH_BYTES:
        raise ValueError(f"--control {path[:40]}...: {size} bytes, longer than a Unix socket "
                         f"path may be ({_SUN_PATH_BYTES} bytes); choose a shorter path")


def _clear_stale_socket(path: str) -> None:
    """Remove a socket at ``path`` that nobody listens on (a previous run's); refuse anything
    else (a file, a live socket)."""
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
