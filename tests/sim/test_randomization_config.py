"""Randomisation ranges: curriculum scaling, edge-biased starts, stable hashes."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from ballplate.sim.config import (
    RandomizationConfig,
    make_config,
    sample_episode_params,
    sample_start,
)
from ballplate.sim.env import BallPlateEnv


def test_curriculum_zero_means_no_randomisation_and_starts_at_rest() -> None:
    env = BallPlateEnv(preset="rig", curriculum=0.0, edge_start_probability=1.0)
    try:
        mid = RandomizationConfig().fixed()
        for seed in range(3):
            _, info = env.reset(seed=seed)
            p = info["params"]
            assert p["restitution"] == mid.restitution[0]
            assert p["observation_latency_s"] == mid.observation_latency_s[0]
            assert info["start"]["ball_velocity_mps"] == [0.0, 0.0]
            assert not info["start"]["edge"]
    finally:
        env.close()


def test_curriculum_shrinks_ranges_towards_the_midpoint() -> None:
    r = RandomizationConfig()
    half = r.scaled(0.5)
    lo, hi = r.servo_speed_radps
    mid = 0.5 * (lo + hi)
    assert half.servo_speed_radps == (mid - 0.25 * (hi - lo), mid + 0.25 * (hi - lo))
    assert r.scaled(1.0) == r


def test_edge_start_probability_biases_the_starts() -> None:
    r = RandomizationConfig(edge_start_probability=0.5)
    rng = np.random.default_rng(0)
    half = 0.15
    starts = [sample_start(rng, r, half) for _ in range(400)]
    edges = [s for s in starts if s[2]]
    assert 150 < len(edges) < 250
    for (x, y), _, _ in edges:
        assert 0.75 * half <= max(abs(x), abs(y)) <= 0.95 * half


def test_samples_lie_in_their_ranges() -> None:
    r = RandomizationConfig()
    nominal = make_config("rig").physics
    rng = np.random.default_rng(1)
    for _ in range(200):
        p = sample_episode_params(rng, r, nominal)
        assert r.restitution[0] <= p.restitution <= r.restitution[1]
        assert r.action_delay_s[0] <= p.action_delay_s <= r.action_delay_s[1]
        assert 0.0 <= p.camera_phase_s <= 1.0 / p.camera_hz
        for g in p.servo_gain:
            assert r.servo_gain[0] <= g <= r.servo_gain[1]


def test_config_hash_is_stable_and_sensitive() -> None:
    a, b = RandomizationConfig(), RandomizationConfig()
    assert a.config_hash() == b.config_hash()
    assert a.config_hash() != RandomizationConfig(restitution=(0.5, 0.8)).config_hash()
    assert make_config("rig").config_hash() != make_config("rig", control_hz=100).config_hash()
    code = "from sim.config import RandomizationConfig as R; print(R().config_hash())"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout.strip()
    assert other == a.config_hash()
