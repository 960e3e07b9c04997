"""Protocol 1.1's touch panel: TOUCH_SAMPLE, the TOUCH_PANEL capability and the TOUCH_RATE_HZ
key, in the device logic (DeviceCore) and end to end through ServoLink over a pseudo-terminal
against the simulated device with its simulated panel."""

from __future__ import annotations

import time

import pytest

from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.client import LinkConfig, ServoLink, TouchReading
from ballplate.firmware_protocol.errors import DeviceRejectedError
from ballplate.simulated.device_core import DeviceCore, touch_pressure_min, touch_process
from ballplate.simulated.device_sim import start_device_sim


def _core(touch: bool, readings: list[tuple[int, int, int, int, int]] | None = None
          ) -> tuple[DeviceCore, list[codec.Message]]:
    out: list[codec.Message] = []
    decoder = codec.StreamDecoder()
    it = iter(readings or [])
    core = DeviceCore(7, lambda b: out.extend(f.message for f in decoder.feed(b)),
                      lambda ch, cdeg: None, touch_read=(lambda us: next(it)) if touch else None)
    core.tick(0)
    core.rx_bytes(codec.encode_frame(codec.Hello(1, 1, 9), 0), 10)
    return core, out


def test_a_device_without_a_panel_does_not_know_the_key() -> None:
    core, out = _core(touch=False)
    assert not out[0].capabilities & codec.Capability.TOUCH_PANEL
    core.rx_bytes(codec.encode_frame(codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ, 100), 1), 20)
    assert out[-1] == codec.Nak(codec.SetConfig.TYPE, 1, codec.ErrorCode.UNKNOWN_KEY,
                                codec.State.IDLE)


def test_readings_follow_the_rate_with_pressure_flag_and_filter() -> None:
    full = 1023
    no_touch = (2, 1, 0, full, 800)
    readings = [no_touch, (500, 300, 200, 700, 800), (510, 310, 200, 700, 800), no_touch]
    core, out = _core(touch=True, readings=readings)
    assert out[0].capabilities & codec.Capability.TOUCH_PANEL
    core.rx_bytes(codec.encode_frame(codec.SetConfig(codec.ConfigKey.TOUCH_RATE_HZ, 200), 1), 20)
    assert out[-1] == codec.ConfigValue(codec.ConfigKey.TOUCH_RATE_HZ, 200)
    for t in range(1000, 16000, 1000):  # 1 kHz ticks: 200/s is a reading per 5 ms on the grid
        core.tick(t)                    # of the SET_CONFIG's tick (0)
    samples = [m for m in out if isinstance(m, codec.TouchSample)]
    assert [s.device_time_us for s in samples] == [1000, 5000, 10000, 15000]
    assert [s.sample_seq for s in samples] == [0, 1, 2, 3]
    assert [s.flags for s in samples] == [0, codec.TouchFlag.TOUCH | codec.TouchFlag.FILTER_RESET,
                                          codec.TouchFlag.TOUCH, 0]
    assert samples[1].pressure == touch_process(full, 200, 700) == 523
    assert (samples[1].filtered_x, samples[2].filtered_x, samples[2].filtered_y) == (500, 505, 305)
    assert samples[0].pressure < touch_pressure_min(full) <= samples[1].pressure
    assert touch_process(full, 0, full) == 0 and touch_process(full, 900, 10) == full


@pytest.mark.hil
def test_samples_reach_the_host_with_device_timestamps(backend: str) -> None:
    # avr: the firmware built with the panel (make TOUCH=1), simavr's ADC fed from the panel
    with start_device_sim(backend=backend, extra_args=["--touch-panel", "rig-touch"]) as dev, \
            ServoLink(dev.device_path, config=LinkConfig(touch_rate_hz=200)) as link:
        assert link.hello is not None and link.hello.capabilities & codec.Capability.TOUCH_PANEL
        dev.drop_ball(0.05, -0.03)
        readings = _collect(link, 1.0)
        dev.remove_ball()
        _collect(link, 0.1)
        after = _collect(link, 0.3)
    assert len(readings) >= 100
    # The device reads on a 5 ms grid of its own clock (each reading at the first tick at or
    # after its slot; a device that falls a whole period behind skips slots): the mean spacing
    # is the period, or a little more on a loaded machine, never less.
    seqs = [r.sample.sample_seq for r in readings]
    assert seqs == sorted(seqs) and link.stats.touch_samples_lost == seqs[-1] - seqs[0] + 1 - len(
        seqs)
    span_us = (readings[-1].device_time_s - readings[0].device_time_s) * 1e6
    assert 4950 <= span_us / (seqs[-1] - seqs[0]) <= 7500
    assert all(r.host_time_s <= r.received_s + 1e-9 for r in readings)
    touched = [r for r in readings if r.touched]
    assert len(touched) > 0.8 * len(readings)
    # the ball rests near (0.05, -0.03): x above the panel's middle count, y below it
    assert touched[-1].sample.raw_x > 560 > touched[-1].sample.raw_y
    assert after and not any(r.touched for r in after)


@pytest.mark.hil
def test_the_panel_is_switched_on_again_after_a_device_reset() -> None:
    with start_device_sim(extra_args=["--touch-panel", "rig-touch"]) as dev, \
            ServoLink(dev.device_path, config=LinkConfig(touch_rate_hz=100)) as link:
        _collect(link, 0.2)
        boot = link.boot_id
        dev.reset_device()
        _collect(link, 0.6)
        again = _collect(link, 0.3)
        new_boot = link.boot_id
    assert new_boot != boot
    assert again and {r.boot_id for r in again} == {new_boot}


@pytest.mark.hil
def test_asking_a_panel_of_a_device_without_one_is_one_line() -> None:
    with start_device_sim(physics=False) as dev:
        link = ServoLink(dev.device_path, config=LinkConfig(touch_rate_hz=100))
        with pytest.raises(DeviceRejectedError, match="the device has no touch panel") as info:
            link.connect()
        assert "\n" not in str(info.value)
        link.close()


def _collect(link: ServoLink, seconds: float) -> list[TouchReading]:
    out: list[TouchReading] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.read()
        out += link.touch_readings()
        time.sleep(0.005)
    return out
