"""The simulated 4-wire panel (simulated/touch.py): the divider of one unit, the edge
non-linearity, noise, settling between the axes, the X-to-Y time offset, and contact lost while
the ball bounces or presses too lightly."""

from __future__ import annotations

import dataclasses
import random
import statistics

import pytest

from ballplate.rigs import load_rig
from ballplate.simulated.device_core import touch_pressure_min, touch_process
from ballplate.simulated.touch import PanelModel, contact_force_n

SENSOR = load_rig("rig-touch").sensor
QUIET = dataclasses.replace(SENSOR, noise_counts=0.0)
FULL = SENSOR.full_scale
WEIGHT_N = 0.0027 * 9.80665


def _pressure(r: object) -> int:
    return touch_process(FULL, r.z1, r.z2)  # type: ignore[attr-defined]


def test_the_divider_of_one_unit_and_its_edge_non_linearity() -> None:
    panel = PanelModel(QUIET, random.Random(0))
    cx, cy = panel.ideal_counts(0.0, 0.0)
    assert cx == pytest.approx(FULL * (0.07 + 0.86 * 0.5))  # the bend is 0 at the centre
    assert cy == pytest.approx(FULL * (0.08 + 0.84 * 0.5))
    sx, _ = panel.share(0.15, 0.0)
    assert sx == pytest.approx(1.0 + SENSOR.edge_nonlinearity)  # largest at the edge: 3 mm
    sx_mid, _ = panel.share(0.075, 0.0)
    assert abs(sx_mid - 0.75) < SENSOR.edge_nonlinearity / 4
    # the cross term: the same x reads differently near the top edge (pincushion)
    assert panel.share(0.1, 0.15)[0] != pytest.approx(panel.share(0.1, 0.0)[0], abs=1e-4)


def test_noise_is_the_rigs_and_values_stay_in_the_adcs_range() -> None:
    panel = PanelModel(SENSOR, random.Random(1))
    xs = [panel.read(0.02, 0.0, 0.0, 0.0, WEIGHT_N).raw_x for _ in range(3000)]
    assert statistics.pstdev(xs) == pytest.approx(SENSOR.noise_counts, rel=0.15)
    edge = [panel.read(0.5, -0.5, 0.0, 0.0, WEIGHT_N) for _ in range(50)]
    assert all(0 <= r.raw_x <= FULL and 0 <= r.raw_y <= FULL for r in edge)


def test_a_short_settling_time_leaves_the_other_axis_on_the_input() -> None:
    long = PanelModel(dataclasses.replace(QUIET, settle_s=0.001, xy_offset_s=0.001),
                      random.Random(2))
    short = PanelModel(dataclasses.replace(QUIET, settle_s=0.00002), random.Random(2))
    for panel in (long, short):  # the Y then Z2 samples of a first reading charge the input
        panel.read(0.1, -0.1, 0.0, 0.0, WEIGHT_N)
    settled = long.read(0.1, -0.1, 0.0, 0.0, WEIGHT_N)
    dragged = short.read(0.1, -0.1, 0.0, 0.0, WEIGHT_N)
    assert settled.raw_x == round(long.ideal_counts(0.1, -0.1)[0])
    # Y is sampled with a share of X's voltage still on the input (and X with Z2's)
    carry = short.carry_over
    assert 0.5 < carry < 0.9 and long.carry_over < 1e-6
    assert dragged.raw_y == pytest.approx(
        settled.raw_y + (settled.raw_x - settled.raw_y) * carry, abs=1.0)
    assert abs(dragged.raw_x - settled.raw_x) > 20


def test_y_is_sampled_later_than_x_where_the_ball_has_moved_on() -> None:
    panel = PanelModel(QUIET, random.Random(3))
    panel.read(0.0, 0.0, 0.0, 0.0, WEIGHT_N)  # the same input charge before both
    still = panel.read(0.0, 0.0, 0.0, 0.0, WEIGHT_N)
    moving = panel.read(0.0, 0.0, 0.0, 2.0, WEIGHT_N)  # 2 m/s along y: 0.84 mm in 0.42 ms
    per_m = FULL * SENSOR.gain[1] / SENSOR.size_m[1]
    assert moving.raw_y - still.raw_y == pytest.approx(per_m * 2.0 * SENSOR.xy_offset_s, abs=1.0)
    assert moving.raw_x == still.raw_x
    assert moving.xy_offset_us == round(SENSOR.xy_offset_s * 1e6) == 420


def test_too_light_a_press_is_no_touch() -> None:
    panel = PanelModel(SENSOR, random.Random(4))
    light = panel.read(0.0, 0.0, 0.0, 0.0, SENSOR.min_force_n * 0.9)
    assert not light.touched and _pressure(light) < touch_pressure_min(FULL)
    assert light.raw_x < 10 and light.raw_y < 10  # the pull-downs
    for force in (SENSOR.min_force_n * 1.01, WEIGHT_N, 1.0):
        for x, y in ((0.0, 0.0), (-0.15, 0.15), (0.15, -0.15)):  # the corners: least pressure
            r = panel.read(x, y, 0.0, 0.0, force)
            assert r.touched and _pressure(r) >= touch_pressure_min(FULL), (force, x, y)


def test_a_dropped_ball_is_not_seen_while_it_bounces() -> None:
    from ballplate.sim.physics import PhysicsParams, PlatePhysics

    panel = PanelModel(SENSOR, random.Random(5))
    seen = []
    with PlatePhysics(PhysicsParams()) as physics:
        physics.reset((0.03, 0.02), 0.02)  # 2 cm above the plate
        for _ in range(240):  # one second
            physics.step(1)
            b = physics.ball_state()
            r = panel.read(b.position_plate_m[0], b.position_plate_m[1],
                           b.velocity_plate_mps[0], b.velocity_plate_mps[1],
                           contact_force_n(physics))
            seen.append(_pressure(r) >= touch_pressure_min(FULL))
    first = seen.index(True)
    assert first > 10  # falling: no contact
    assert not all(seen[first:first + 60])  # bouncing: lost again after the first contact
    assert all(seen[-60:])  # at rest on the plate: pressed
