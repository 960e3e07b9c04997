"""ServoLink against the simulated device in a separate process, over a real pseudo-terminal.

Every test that talks to the device runs against both backends (the ``backend`` fixture of
conftest.py): the Python port of the firmware's logic, and the firmware ELF on a simulated
ATmega328P.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.client import LinkConfig, ServoLink, TelemetrySample
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE, Capability, Fault, State
from ballplate.firmware_protocol.errors import (
    LinkLostError,
    ServoCountMismatchError,
    VersionMismatchError,
)
from ballplate.simulated.device_sim import (
    DeviceSimError,
    DeviceSimHandle,
    FaultConfig,
    start_device_sim,
)

pytestmark = pytest.mark.hil

# Where tripping the watchdog is not the point, a generous one: this 2-core machine is shared,
# and a descheduled test process must not look like a stalled host.
CALM = 500
# The avr backend's servo command is the pulse width measured on the pin: one Timer1 tick
# (0.5 µs = 0.045° on a standard servo) plus the simulator's sub-tick timing jitter.
PULSE_DEG = {"python": 0.0, "avr": 0.06}


@pytest.fixture
def device(backend: str) -> Iterator[DeviceSimHandle]:
    handle = start_device_sim(physics=False, backend=backend)
    yield handle
    handle.stop()


def _stream(link: ServoLink, seconds: float, servo_deg: tuple[float, float] = (10.0, -5.0),
            period_s: float = 0.01) -> list[TelemetrySample]:
    """A 100 Hz control loop: send, then read until the period is over."""
    samples = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = time.monotonic()
        link.send(*servo_deg)
        while time.monotonic() - t < period_s:
            s = link.read()
            if s is not None and s.fresh:
                samples.append(s)
            time.sleep(0.001)
    return samples


def _read_for(link: ServoLink, seconds: float) -> list[TelemetrySample]:
    samples = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        s = link.read()
        if s is not None and s.fresh:
            samples.append(s)
        time.sleep(0.002)
    return samples


def _settled(device: DeviceSimHandle, servo_deg: tuple[float, float],
             timeout_s: float = 0.5) -> dict:
    """The device's status once its servo command is ``servo_deg`` (or after ``timeout_s``):
    on the avr backend the command is the pulse width on the pin, which follows the firmware's
    output one PWM frame (20 ms) later."""
    end = time.monotonic() + timeout_s
    while True:
        status = device.status()
        if status["servo_cmd_deg"] == pytest.approx(list(servo_deg), abs=0.06) or \
                time.monotonic() > end:
            return status
        time.sleep(0.01)


def test_handshake_arm_send_read(device: DeviceSimHandle, backend: str) -> None:
    with ServoLink(device.device_path, config=LinkConfig(watchdog_ms=CALM)) as link:
        assert link.hello is not None and link.hello.proto_major == codec.PROTOCOL_MAJOR
        # the Python model says it is simulated; the real firmware cannot know it
        assert bool(link.hello.capabilities & Capability.SIMULATED) == (backend == "python")
        assert link.hello.capabilities & Capability.TELEMETRY_ON_SETPOINT
        assert link.ping() > 0
        link.arm()
        assert link.send(60.0, -60.0) == (45.0, -45.0)  # clipped to the armed limits
        assert link.send(12.346, -6.789) == (12.35, -6.79)  # 0.01° on the wire
        samples = _stream(link, 0.5)
        last = samples[-1]
        assert last.state == State.ARMED and last.servo_deg == (10.0, -5.0)
        assert last.telemetry.boot_id == link.boot_id
        # round trip includes the wire time of 14 + 34 bytes (10 bits each) at the baud rate
        # (the median: while the avr backend catches up after the harness was descheduled, its
        # simulated time, and with it the wire, runs faster than the wall clock)
        assert len(link.stats.rtt_s) > 20
        assert statistics.median(link.stats.rtt_s) >= 48 * 10 / DEFAULT_BAUDRATE
        # The real firmware's UART streams bytes, and opening the port flushes the host's input
        # (pyserial does): the frame on the wire at that moment can be cut in half, once.
        assert sum(link.drops.values()) <= (0 if backend == "python" else 1), link.drops
    status = device.status()
    assert status["state"] == "idle"  # the context manager disarmed it
    assert status["rejected_setpoints"] == 0


def test_host_silence_trips_the_watchdog_and_levels(device: DeviceSimHandle) -> None:
    level = (3.0, -2.0)
    cfg = LinkConfig(watchdog_ms=100, level_deg=level, level_slew_deg_per_s=200)
    with ServoLink(device.device_path, config=cfg) as link:
        link.arm()
        _stream(link, 0.3, servo_deg=(20.0, 20.0))
        samples = _read_for(link, 0.5)  # the host stops sending
        assert samples[-1].state == State.FAILSAFE
        assert samples[-1].fault_bits & Fault.WATCHDOG
        assert samples[-1].servo_deg == level
        # the ramp to level was bounded: intermediate positions were reported
        assert any(level[0] < s.servo_deg[0] < 20.0 for s in samples)
        # latched: set-points are refused until the host arms again
        _stream(link, 0.2, servo_deg=(20.0, 20.0))
        tel = link.read()
        assert tel is not None and tel.state == State.FAILSAFE
        assert tel.telemetry.rejected_setpoints > 0
        assert tel.telemetry.watchdog_trips >= 1
        link.arm(watchdog_ms=CALM)
        assert _stream(link, 0.3, servo_deg=(20.0, 20.0))[-1].servo_deg == (20.0, 20.0)


def test_device_reset_is_noticed_and_recovered(device: DeviceSimHandle, backend: str) -> None:
    with ServoLink(device.device_path, config=LinkConfig(watchdog_ms=CALM)) as link:
        link.arm()
        _stream(link, 0.2)
        old_boot = link.boot_id
        counter = device.status().get("eeprom_boot_counter")
        device.reset_device()
        samples = _stream(link, 1.0)
        assert link.stats.resets_detected == 1
        status = device.status()
        assert link.boot_id != old_boot and link.boot_id == status["boot_id"]
        if backend == "avr":  # the boot counter in the MCU's EEPROM survived the reset
            assert counter is not None and status["eeprom_boot_counter"] == counter + 1
        assert link.stats.rearms == 1
        assert samples[-1].state == State.ARMED and samples[-1].servo_deg == (10.0, -5.0)
        assert samples[-1].telemetry.boot_id == link.boot_id


def test_version_mismatch_is_a_clear_error() -> None:
    # python backend only: the real firmware cannot pretend to be another version
    # an old-major device: a firmware of protocol 1.0 answers in the 16-byte layout
    handle = start_device_sim(physics=False, protocol_major=1)
    try:
        with pytest.raises(VersionMismatchError, match=r"v1\.0.*v2\.1.*major versions must match"):
            ServoLink(handle.device_path).connect()
    finally:
        handle.stop()


def test_three_servo_device_over_the_pty(backend: str) -> None:
    # moab's device: three servos announced, armed and driven; the wire angles are relative to
    # the middle of the rig's range (125°), so level is about 25° on each arm
    handle = start_device_sim(physics=False, backend=backend, rig="moab")
    level = (25.0, 25.0, 25.0)
    config = LinkConfig(watchdog_ms=CALM, servo_min_deg=(-35.0,) * 3, servo_max_deg=(35.0,) * 3,
                        level_deg=level)
    try:
        with ServoLink(handle.device_path, config=config) as link:
            assert link.hello is not None and link.hello.servo_count == 3
            link.arm()
            samples = _stream(link, 0.6, (20.0, 30.0, 10.5))
            assert samples[-1].state == State.ARMED
            assert samples[-1].servo_deg == pytest.approx((20.0, 30.0, 10.5),
                                                          abs=PULSE_DEG[backend])
            assert link.stats.clipped_setpoints == 0
            status = handle.status()
            assert status["servo_count"] == 3 and len(status["servo_cmd_deg"]) == 3
            with pytest.raises(ValueError, match="takes 3 servo angles"):
                link.send(1.0, 2.0)
    finally:
        handle.stop()


def test_servo_count_mismatch_is_one_line_before_anything_moves() -> None:
    handle = start_device_sim(physics=False, rig="moab")
    try:
        link = ServoLink(handle.device_path)  # a two-servo host
        with pytest.raises(ServoCountMismatchError,
                           match=r"drives 3 servos, this host wants 2 \(the rig's servo count\)"):
            link.connect()
        assert not link.is_connected
        assert handle.status()["state"] == "idle"  # never armed
    finally:
        handle.stop()


def test_link_loss_is_detected(backend: str) -> None:
    handle = start_device_sim(physics=False, backend=backend)
    link = ServoLink(handle.device_path)
    link.connect()
    link.arm()
    handle.process.kill()
    handle.process.wait()
    with pytest.raises(LinkLostError):
        for _ in range(500):
            link.send(1.0, 1.0)
            link.read()
            time.sleep(0.002)
    assert link.link_lost
    link.close()  # no disarm possible, must not raise
    handle.stop()


def test_context_manager_disarms_and_levels_on_error(device: DeviceSimHandle,
                                                    backend: str) -> None:
    level = (4.0, -3.0)
    cfg = LinkConfig(watchdog_ms=CALM, level_deg=level)
    with pytest.raises(RuntimeError, match="controller crashed"), \
            ServoLink(device.device_path, config=cfg) as link:
        link.arm()
        _stream(link, 0.2, servo_deg=(-15.0, 15.0))
        raise RuntimeError("controller crashed")
    status = _settled(device, level)
    assert status["state"] == "idle"
    assert status["servo_cmd_deg"] == pytest.approx(list(level), abs=PULSE_DEG[backend])


def test_noisy_line_keeps_working(backend: str) -> None:
    faults = FaultConfig(drop_rate=0.01, flip_rate=0.01, garbage_period_s=0.25,
                         garbage_bytes=40, seed=3)
    handle = start_device_sim(physics=False, faults=faults, backend=backend)
    try:
        # 20 tries of 0.1 s: on a loaded machine the avr backend's extra process hop can hold
        # an answer back, and 1 % losses each way cost half the tries
        with ServoLink(handle.device_path, config=LinkConfig(
                watchdog_ms=CALM, request_timeout_s=0.1, request_retries=20)) as link:
            link.arm()
            samples = _stream(link, 2.0)
            # 1 % lost + 1 % flipped bytes: a 14-byte set-point and its 34-byte answer both get
            # through about 0.98^48 = 38 % of the time (~75 of 200)
            assert len(samples) > 40
            assert samples[-1].state == State.ARMED and samples[-1].servo_deg == (10.0, -5.0)
            assert sum(link.drops.values()) > 0
            assert samples[-1].telemetry.rx_bad_frames > 0
            # (watchdog_trips may be 1: when the ACK of ARM is lost, the device's watchdog runs
            # out before the host's retry, which arms it again)
    finally:
        handle.stop()


@pytest.mark.parametrize(("watchdog_ms", "trips"), [(CALM, 0), (100, 1)])
def test_device_stall(watchdog_ms: int, trips: int, backend: str) -> None:
    # (avr backend: the line stalls while the firmware's clock and watchdog run on)
    handle = start_device_sim(physics=False, backend=backend)
    cfg = LinkConfig(watchdog_ms=watchdog_ms, rearm_after_failsafe=True)
    try:
        with ServoLink(handle.device_path, config=cfg) as link:
            link.arm()
            _stream(link, 0.2)
            before = link.read()
            assert before is not None
            handle.stall(0.2)
            samples = _stream(link, 1.0)
            times = [before.received_s] + [s.received_s for s in samples]
            # silence during the stall (telemetry already on the wire may still arrive first)
            assert max(b - a for a, b in zip(times, times[1:], strict=False)) > 0.15
            assert samples[-1].state == State.ARMED and samples[-1].servo_deg == (10.0, -5.0)
            # a 200 ms stall outlasts a 100 ms watchdog (failsafe, then re-armed by the link)
            assert (samples[-1].telemetry.watchdog_trips > 0) == (trips > 0)
            assert link.stats.rearms == samples[-1].telemetry.watchdog_trips
    finally:
        handle.stop()


def test_spy_url_takes_the_same_path(device: DeviceSimHandle, tmp_path: Path) -> None:
    log = tmp_path / "spy.txt"
    with ServoLink(f"spy://{device.device_path}?file={log}",
                   config=LinkConfig(watchdog_ms=CALM)) as link:
        link.arm()
        assert _stream(link, 0.2)[-1].state == State.ARMED
    assert "TX" in log.read_text() or "RX" in log.read_text()


def test_ball_drop_world_state_and_fall_off(tmp_path: Path, backend: str) -> None:
    pytest.importorskip("pybullet")
    from ballplate.simulated.world_state import WorldStateReader

    world = tmp_path / "world"
    handle = start_device_sim(physics=True, world_state_path=world, backend=backend)
    try:
        reader = WorldStateReader(world)
        with ServoLink(handle.device_path, config=LinkConfig(watchdog_ms=CALM)) as link:
            link.arm()
            _stream(link, 0.2, servo_deg=(0.0, 0.0))
            assert handle.drop_ball(0.05, -0.03, 0.0, 0.0) == 1
            _stream(link, 0.3, servo_deg=(0.0, 0.0))
            state = reader.read()
            assert state is not None and state.episode == 1 and state.ball_visible
            assert state.ball_position_world_m[0] == pytest.approx(0.05, abs=0.02)
            assert state.ball_position_world_m[1] == pytest.approx(-0.03, abs=0.02)
            assert not state.off_plate
            # tilt the plate hard: the ball rolls off and the device says so
            _stream(link, 1.5, servo_deg=(0.0, 15.0))
            status = handle.status()
            assert status["off_plate"] and status["episode"] == 1
            state = reader.read()
            assert state is not None and state.off_plate
            assert state.tilt_rad[1] == pytest.approx(0.2618, abs=0.01)  # 15° direct drive
    finally:
        handle.stop()


def test_socket_url_through_a_tcp_to_pty_bridge(device: DeviceSimHandle) -> None:
    """``socket://`` works: a ser2net-style bridge forwards TCP to the device's pty."""
    import os
    import select
    import socket
    import threading
    import tty

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    stop = threading.Event()

    def bridge() -> None:
        conn, _ = server.accept()
        fd = os.open(device.device_path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(fd)
        try:
            while not stop.is_set():
                ready, _, _ = select.select([conn, fd], [], [], 0.05)
                if conn in ready:
                    data = conn.recv(4096)
                    if not data:
                        break
                    os.write(fd, data)
                if fd in ready:
                    conn.sendall(os.read(fd, 4096))
        finally:
            os.close(fd)
            conn.close()

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    try:
        with ServoLink(f"socket://127.0.0.1:{port}", config=LinkConfig(watchdog_ms=CALM)) as link:
            link.arm()
            samples = _stream(link, 0.3)
            assert samples[-1].state == State.ARMED and samples[-1].servo_deg == (10.0, -5.0)
    finally:
        stop.set()
        thread.join(2)
        server.close()


def test_link_symlink_and_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import os

    from ballplate.simulated.device_sim import main

    link_path = tmp_path / "ballplate-tty"
    handle = start_device_sim(physics=False, link_path=str(link_path))
    try:
        assert os.path.realpath(link_path) == os.path.realpath(handle.device_path)
        with ServoLink(str(link_path)) as link:
            assert link.hello is not None
    finally:
        handle.stop()
    assert not link_path.exists()  # removed on exit
    assert main(["--no-physics", "--drop-rate", "2"]) == 2
    assert "drop_rate must lie in [0, 1], got 2.0" in capsys.readouterr().err


def test_drop_replays_a_simulator_episode_physics_and_linkage_error(tmp_path: Path,
                                                                   backend: str) -> None:
    """A drop can carry an episode's parameters, so the device runs what the simulator runs."""
    pytest.importorskip("pybullet")
    from ballplate.sim.env import BallPlateEnv
    from ballplate.sim.scenarios import make_scenarios

    scenario = make_scenarios("randomized", 1, seed=4).scenarios[0]
    env = BallPlateEnv()
    try:
        env.reset(seed=scenario.seed, options=scenario.options)
        expected = env.physics.params.to_dict()
    finally:
        env.close()
    params = scenario.options["params"]
    handle = start_device_sim(physics=True, backend=backend)
    try:
        with ServoLink(handle.device_path, config=LinkConfig(watchdog_ms=CALM)) as link:
            link.arm()
            handle.drop_ball(0.0, 0.0, physics=expected, servo_gain=params["servo_gain"],
                             servo_offset_rad=params["servo_offset_rad"])
            _stream(link, 0.3, servo_deg=(2.0, -3.0))
            status = handle.status()
        assert status["physics"] == expected
        # achieved tilt = gain x commanded + trim + mounting offset, as in the simulator
        gain, trim, mount = (params["servo_gain"], params["servo_offset_rad"],
                             expected["mount_offset_rad"])
        for axis, deg in enumerate((2.0, -3.0)):
            want = gain[axis] * math.radians(deg) + trim[axis] + mount[axis]
            assert status["tilt_rad"][axis] == pytest.approx(want, abs=2e-3)
        with pytest.raises(DeviceSimError, match="unknown physics parameter"):
            handle.drop_ball(0.0, 0.0, physics={"gravity": 1.0})
    finally:
        handle.stop()


def test_a_held_ball_waits_at_its_release_point_until_let_go(tmp_path: Path) -> None:
    pytest.importorskip("pybullet")
    from ballplate.simulated.world_state import WorldStateReader

    world = tmp_path / "world"
    handle = start_device_sim(physics=True, world_state_path=world)
    try:
        reader = WorldStateReader(world)
        assert not handle.release_ball()  # nothing held
        handle.drop_ball(0.08, 0.0, 0.3, 0.0, 0.005, hold=True)
        time.sleep(0.3)
        first = reader.read()
        time.sleep(0.2)
        second = reader.read()
        assert first is not None and second is not None and second.t_s > first.t_s
        assert second.ball_visible and handle.status()["held"]
        # the scene stands still, the ball above its release point
        assert second.ball_position_world_m == pytest.approx(first.ball_position_world_m)
        assert second.ball_position_world_m[0] == pytest.approx(0.08, abs=1e-6)
        assert second.ball_position_world_m[2] == pytest.approx(0.025, abs=1e-4)
        assert handle.release_ball()
        time.sleep(0.2)
        moved = reader.read()
        assert moved is not None and not handle.status()["held"]
        assert moved.ball_position_world_m[0] > 0.08 + 0.03  # rolling at 0.3 m/s
    finally:
        handle.stop()


def test_python_device_can_pass_servo_commands_on_once_per_pulse_frame() -> None:
    # the avr backend's servos see a new command with the next 20 ms PWM frame; the python
    # backend models that frame on request (here 2 s long, so the test sees it)
    handle = start_device_sim(physics=False, extra_args=["--servo-frame-ms", "2000"])
    try:
        with ServoLink(handle.device_path, config=LinkConfig(watchdog_ms=5000)) as link:
            link.arm()
            link.send(10.0, -5.0)
            time.sleep(0.1)
            status = handle.status()
            if status["t_s"] < 1.9:  # still in the first frame: held at the boot position
                assert status["servo_cmd_deg"] == [0.0, 0.0]
            while handle.status()["t_s"] < 2.1:
                link.send(10.0, -5.0)
                time.sleep(0.05)
            assert handle.status()["servo_cmd_deg"] == [10.0, -5.0]
    finally:
        handle.stop()
