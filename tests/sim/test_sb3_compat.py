"""Stable-Baselines3 habits: its env checker on the normalised action space, and its
``evaluate_policy`` running ballplate policies through ``predict()``."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from ballplate import sim
from ballplate.deploy.policy import OnnxPolicy, default_policy_path


def _checker_warnings(**kwargs) -> list[str]:
    env = gym.make(sim.ENV_ID, preset="nominal", **kwargs).unwrapped
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, warn=True)
    finally:
        env.close()
    return [str(w.message) for w in caught if "display" not in str(w.message)]


def test_sb3_checker_is_silent_on_the_normalised_action_space() -> None:
    assert _checker_warnings(normalize_actions=True) == []
    # The default radian space is what the checker objects to (hence the option).
    assert any("action space" in w for w in _checker_warnings())


def test_normalised_actions_are_the_same_steps_scaled() -> None:
    plain = gym.make(sim.ENV_ID, preset="nominal")
    scaled = gym.make(sim.ENV_ID, preset="nominal", normalize_actions=True)
    try:
        bound = plain.unwrapped.config.action_bound_rad
        assert scaled.action_space.low.tolist() == [-1, -1]
        assert scaled.action_space.high.tolist() == [1, 1]
        a, _ = plain.reset(seed=4)
        b, _ = scaled.reset(seed=4)
        rng = np.random.default_rng(0)
        for _ in range(20):
            u = rng.uniform(-1.2, 1.2, 2).astype(np.float32)  # out of range: clipped alike
            a, ra, *_ = plain.step(u * bound)
            b, rb, *_ = scaled.step(u)
            np.testing.assert_allclose(a, b, atol=1e-6)
            assert ra == pytest.approx(rb, abs=1e-6)  # u * bound rounded in float32
    finally:
        plain.close()
        scaled.close()
    with pytest.raises(ValueError, match="normalize_actions must be true or false"):
        gym.make(sim.ENV_ID, normalize_actions="yes")


def _own_returns(policy, seed: int, episodes: int) -> list[float]:
    """The same episodes stepped by hand with ``act()`` (DummyVecEnv: seed the first reset)."""
    env = gym.make(sim.ENV_ID, preset="nominal")
    returns = []
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(episodes):
            policy.reset()  # a contract-v2 policy's memory starts each episode afresh
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
            obs, _ = env.reset()
    finally:
        env.close()
    return returns


def test_evaluate_policy_runs_the_shipped_onnx_policy() -> None:
    policy = OnnxPolicy(default_policy_path())
    vec = DummyVecEnv([lambda: Monitor(gym.make(sim.ENV_ID, preset="nominal"))])
    vec.seed(11)
    returns, lengths = evaluate_policy(policy, vec, n_eval_episodes=2,
                                       return_episode_rewards=True)
    vec.close()
    assert lengths == [500, 500]  # balanced for the whole 10 s horizon
    assert returns == pytest.approx(_own_returns(policy, 11, 2), rel=1e-4)
    assert min(returns) > 300  # a balancing policy (a level plate scores far less)


def test_predict_follows_sb3s_signature() -> None:
    policy = OnnxPolicy(default_policy_path())
    obs = np.zeros((3, 8), np.float32)
    obs[:, 0] = [0.05, 0.0, -0.05]
    actions, state = policy.predict(obs, state=None, episode_start=np.ones(3, bool))
    assert actions.shape == (3, 2) and state is None
    np.testing.assert_allclose(actions[1], policy.act(obs[1]), atol=1e-6)
    single, _ = policy.predict(obs[0])
    assert single.shape == (2,)
    with pytest.raises(ValueError, match="deterministic=True"):
        policy.predict(obs, deterministic=False)
