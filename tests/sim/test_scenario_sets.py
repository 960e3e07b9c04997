"""Scenario sets are deterministic and match their definitions."""

from __future__ import annotations

import math

import pytest

from ballplate.sim.scenarios import SCENARIO_SETS, brake_feasible, make_scenarios


@pytest.mark.parametrize("name", SCENARIO_SETS)
def test_same_seed_same_set(name: str) -> None:
    a = make_scenarios(name, 20, seed=3)
    b = make_scenarios(name, 20, seed=3)
    assert [s.options for s in a] == [s.options for s in b]
    assert [s.seed for s in a] == [s.seed for s in b]
    c = make_scenarios(name, 20, seed=4)
    assert [s.options for s in a] != [s.options for s in c]


def test_prefix_is_stable() -> None:
    short, long = make_scenarios("randomized", 5, seed=0), make_scenarios("randomized", 50, 0)
    assert [s.options for s in short] == [s.options for s in long][:5]


@pytest.mark.parametrize("name", ["edge", "hard"])
def test_edge_starts_in_the_outer_quarter(name: str) -> None:
    s = make_scenarios(name, 200, seed=0)
    half = s.config.physics.plate_half_size_m
    speeds = []
    outward = 0
    for sc in s:
        x, y = sc.options["ball_xy_m"]
        vx, vy = sc.options["ball_velocity_mps"]
        assert sc.edge
        assert 0.75 * half <= max(abs(x), abs(y)) <= 0.95 * half
        speeds.append(math.hypot(vx, vy))
        outward += (x * vx + y * vy) > 0
    assert max(speeds) <= 0.3 + 1e-12 and max(speeds) > 0.25
    assert 60 < outward < 140  # directions uniform: about half point outwards


def test_nominal_has_no_randomisation_and_randomized_has() -> None:
    nominal = make_scenarios("nominal", 10, seed=0)
    keys = ("restitution", "servo_speed_radps", "observation_latency_s", "ball_mass_kg")
    for key in keys:
        assert len({sc.options["params"][key] for sc in nominal}) == 1
        randomized = make_scenarios("randomized", 10, seed=0)
        assert len({sc.options["params"][key] for sc in randomized}) == 10


def test_hard_uses_the_largest_latency_and_noise() -> None:
    hard = make_scenarios("hard", 10, seed=0)
    r = hard.config.randomization
    for sc in hard:
        assert sc.options["params"]["observation_latency_s"] == r.observation_latency_s[1]
        assert sc.options["params"]["observation_noise_m"] == r.observation_noise_m[1]
    assert len({sc.options["params"]["restitution"] for sc in hard}) == 10


def test_braking_oracle_tells_easy_from_hopeless() -> None:
    s = make_scenarios("edge", 1, seed=0)
    sc = s.scenarios[0]
    half = s.config.physics.plate_half_size_m
    easy = type(sc)(0, 0, {**sc.options, "ball_xy_m": [0.8 * half, 0.0],
                           "ball_velocity_mps": [-0.1, 0.0]}, True)
    hopeless = type(sc)(0, 0, {**sc.options, "ball_xy_m": [0.95 * half, 0.0],
                               "ball_velocity_mps": [0.3, 0.0]}, True)
    assert brake_feasible(easy, s.config)
    assert not brake_feasible(hopeless, s.config)
