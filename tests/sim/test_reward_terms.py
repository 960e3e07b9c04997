"""Reward terms are in info and add up to the reward."""

from __future__ import annotations

import math

import numpy as np

from ballplate.sim.env import BallPlateEnv

TERMS = ("reward_distance", "reward_velocity", "reward_angle", "reward_bonus", "reward_precision")


def test_terms_add_up_and_follow_their_definitions(nominal_env: BallPlateEnv) -> None:
    env = nominal_env
    env.reset(seed=0, options={"ball_xy_m": (0.02, 0.01), "ball_velocity_mps": (0.0, 0.0)})
    half = env.config.physics.plate_half_size_m
    for k in range(40):
        action = np.array([0.002, -0.001]) if k < 5 else np.zeros(2)
        _, reward, terminated, _, info = env.step(action)
        assert math.isclose(reward, sum(info[t] for t in TERMS), rel_tol=1e-12, abs_tol=1e-12)
        d = math.hypot(*info["position_plate_m"][:2])
        speed = math.hypot(*info["velocity_plate_mps"][:2])
        tx, ty = info["commanded_tilt_rad"]
        assert math.isclose(info["reward_distance"], -d / half, rel_tol=1e-9)
        assert math.isclose(info["reward_velocity"], -0.5 * speed, rel_tol=1e-9)
        assert math.isclose(info["reward_angle"], -0.5 * (tx * tx + ty * ty), rel_tol=1e-9)
        assert info["reward_bonus"] == (1.0 if d < 0.05 else 0.0)
        assert info["reward_precision"] == 0.0  # off by default: the original's reward
        assert not terminated


def test_precision_bonus_pays_inside_its_radius_only() -> None:
    env = BallPlateEnv(preset="nominal",
                       reward={"precision_bonus": 2.0, "precision_radius_m": 0.02})
    try:
        for start, inside in (((0.005, 0.0), True), ((0.035, 0.0), False)):
            env.reset(seed=0, options={"ball_xy_m": start, "ball_velocity_mps": (0.0, 0.0)})
            _, reward, _, _, info = env.step(np.zeros(2))
            assert (info["distance_m"] < 0.02) == inside
            assert info["reward_precision"] == (2.0 if inside else 0.0)
            assert info["reward_bonus"] == 1.0
            assert math.isclose(reward, sum(info[t] for t in TERMS), rel_tol=1e-12)
    finally:
        env.close()


def test_bonus_is_off_far_from_centre(nominal_env: BallPlateEnv) -> None:
    env = nominal_env
    env.reset(seed=0, options={"ball_xy_m": (0.1, 0.0), "ball_velocity_mps": (0.0, 0.0)})
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["reward_bonus"] == 0.0
    assert info["reward_distance"] < -0.6


def test_leaving_the_plate_terminates_without_penalty(nominal_env: BallPlateEnv) -> None:
    env = nominal_env
    env.reset(seed=0, options={"ball_xy_m": (0.12, 0.0), "ball_velocity_mps": (0.5, 0.0)})
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(np.zeros(2))
        if terminated:
            break
    assert terminated and not truncated and info["off_plate"]
    assert math.isclose(reward, sum(info[t] for t in TERMS))


def test_truncates_at_the_time_limit() -> None:
    env = BallPlateEnv(preset="nominal", episode_s=0.5, control_hz=40,
                       control_jitter_s=(0.0, 0.0))
    try:
        _, start = env.reset(seed=0, options={"ball_xy_m": (0.0, 0.0),
                                              "ball_velocity_mps": (0.0, 0.0)})
        steps = 0
        while True:
            _, _, terminated, truncated, info = env.step(np.zeros(2))
            steps += 1
            if terminated or truncated:
                break
        # The episode's steps start once the first camera frame has arrived (start_wait_s).
        assert truncated and not terminated and steps == 20
        assert start["start_wait_s"] > 0
        assert math.isclose(info["t_s"], start["start_wait_s"] + 0.5, abs_tol=1e-9)
    finally:
        env.close()
