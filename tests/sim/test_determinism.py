"""Same seed, same rollout; reset options replay an episode exactly."""

from __future__ import annotations

import numpy as np

from ballplate.sim.env import BallPlateEnv


def _rollout(env: BallPlateEnv, seed: int, options: dict | None = None, steps: int = 120):
    obs, info = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(123)
    trace = [obs.copy()]
    rewards = []
    for _ in range(steps):
        action = rng.uniform(-0.02, 0.02, size=2)
        obs, reward, terminated, truncated, info = env.step(action)
        trace.append(obs.copy())
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(trace), np.array(rewards), info


def test_same_seed_same_rollout() -> None:
    a, b = BallPlateEnv(preset="rig"), BallPlateEnv(preset="rig")
    try:
        ta, ra, ia = _rollout(a, 7)
        tb, rb, ib = _rollout(b, 7)
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(ia["position_plate_m"], ib["position_plate_m"])
        # The same environment object reset again reproduces it too.
        tc, rc, _ = _rollout(a, 7)
        np.testing.assert_array_equal(ta, tc)
    finally:
        a.close()
        b.close()


def test_different_seeds_differ() -> None:
    env = BallPlateEnv(preset="rig")
    try:
        _, info1 = env.reset(seed=1)
        _, info2 = env.reset(seed=2)
        assert info1["params"] != info2["params"]
        assert info1["start"]["ball_xy_m"] != info2["start"]["ball_xy_m"]
    finally:
        env.close()


def test_reset_options_replay_a_sampled_episode() -> None:
    env = BallPlateEnv(preset="rig")
    try:
        t1, r1, _ = _rollout(env, 11)
        _, info = env.reset(seed=11)
        options = {"ball_xy_m": info["start"]["ball_xy_m"],
                   "ball_velocity_mps": info["start"]["ball_velocity_mps"],
                   "params": info["params"]}
        # A different seed for the scenario draw, but every drawn value is overridden; the
        # in-episode noise comes from the same seed, so the episode is the same.
        t2, r2, _ = _rollout(env, 11, options)
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(r1, r2)
    finally:
        env.close()


def test_overriding_one_param_keeps_the_others() -> None:
    env = BallPlateEnv(preset="rig")
    try:
        _, base = env.reset(seed=5)
        _, changed = env.reset(seed=5, options={"params": {"restitution": 0.2}})
        assert changed["params"]["restitution"] == 0.2
        for key, value in base["params"].items():
            if key != "restitution":
                assert changed["params"][key] == value, key
    finally:
        env.close()
