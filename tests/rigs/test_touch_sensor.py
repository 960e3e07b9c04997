"""The ``[sensor] kind = "touch"`` section: defaults, one-line errors naming the key, the
``rig-touch`` built-in (today's rig with a panel) and its panel preset of the randomisation."""

from __future__ import annotations

import pytest

from ballplate.rigs import RigError, TouchSensor, check_rig, load_rig, parse_rig

TOUCH = """
schema = 1
[plate]
shape = "square"
size_m = 0.15
[ball]
radius_m = 0.02
mass_kg = 0.0027
[mechanism]
kind = "two-servo-direct"
[servos]
speed_rad_per_s = 4.0
range_deg = [-80, 80]
[control]
rate_hz = 50
tilt_limit_rad = 0.25
[sensor]
kind = "touch"
rate_hz = 200
"""


def test_a_touch_section_fills_the_panel_defaults() -> None:
    rig = parse_rig(TOUCH)
    sen = rig.sensor
    assert isinstance(sen, TouchSensor)
    assert sen.size_m == (0.30, 0.30) and sen.adc_bits == 10 and sen.full_scale == 1023
    assert "touch panel 300x300 mm, 200 readings/s" in check_rig(rig).summary(rig)


@pytest.mark.parametrize(("change", "message"), [
    ("rate_hz = 200\ngain = [0.95, 0.9]\noffset = [0.1, 0.05]",
     r"sensor.offset\[0\] \+ sensor.gain\[0\] = 1.05 puts the \+x edge beyond"),
    ("rate_hz = 200\nadc_bits = 10.5", "sensor.adc_bits = 10.5 must be an integer in 8..16"),
    ("rate_hz = 200\nsettle_s = 0.002\nxy_offset_s = 0.001",
     "sensor.xy_offset_s = 0.001 is shorter than sensor.settle_s = 0.002"),
    ("rate_hz = 900\nsettle_s = 0.001\nxy_offset_s = 0.001",
     "sensor.rate_hz = 900 leaves 1.11111 ms per reading, less than one reading takes"),
    ("rate_hz = 200\nmin_force_n = 0.5", "ball.mass_kg = 0.0027 weighs 0.02648 N, not more "
     "than the panel's sensor.min_force_n = 0.5 N: the ball cannot press the panel"),
    ("rate_hz = 200\nresolution_px = [640, 480]", "sensor.resolution_px is not a known key"),
    ("rate_hz = 200\nnoise_counts = -1", r"sensor.noise_counts = -1 is out of range"),
])
def test_bad_panel_values_are_one_line_errors(change: str, message: str) -> None:
    with pytest.raises(RigError, match=message) as info:
        parse_rig(TOUCH.replace("rate_hz = 200", change))
    assert "\n" not in str(info.value)


def test_a_panel_smaller_than_the_plate_is_refused_by_the_check() -> None:
    rig = parse_rig(TOUCH.replace("rate_hz = 200", "rate_hz = 200\nsize_m = [0.30, 0.25]"))
    with pytest.raises(RigError, match=r"the panel spans y = \[-0.125, 0.125\] m, but the ball "
                                       r"is in play out to \+-0.15 m"):
        check_rig(rig)


def test_rig_touch_is_todays_rig_with_a_panel() -> None:
    from ballplate.sim.randomization import TOUCH_PANEL_RANGES, RandomizationConfig

    rig, touch = load_rig("rig"), load_rig("rig-touch")
    for section in ("plate", "ball", "contact", "mechanism", "servos", "control"):
        assert getattr(touch, section) == getattr(rig, section), section
    assert isinstance(touch.sensor, TouchSensor)
    expected = RandomizationConfig(**rig.randomization).for_sensor("touch")
    assert RandomizationConfig(**touch.randomization) == expected
    assert {k: tuple(v) for k, v in touch.randomization.items()
            if k in TOUCH_PANEL_RANGES} == TOUCH_PANEL_RANGES
    assert touch.content_hash() != rig.content_hash()


def test_the_panel_preset_changes_only_the_measurement_ranges() -> None:
    from ballplate.sim.randomization import RandomizationConfig

    base = RandomizationConfig()
    touch = base.for_sensor("touch")
    changed = {k for k, v in touch.to_dict().items() if base.to_dict()[k] != v}
    assert changed == {"camera_hz", "observation_latency_s", "observation_noise_m",
                       "dropout_probability"}
    assert base.for_sensor("camera") is base
    with pytest.raises(ValueError, match="sensor kind 'sonar'"):
        base.for_sensor("sonar")
