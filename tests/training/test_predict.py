"""The torch policy of a checkpoint through SB3's ``predict()`` and ``evaluate_policy``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from ballplate import sim
from ballplate.training.policy import load_checkpoint_policy


def test_evaluate_policy_runs_a_checkpoint(tiny_run) -> None:
    policy = load_checkpoint_policy(tiny_run / "best_model.pth")
    vec = DummyVecEnv([lambda: Monitor(gym.make(sim.ENV_ID, preset="nominal"))])
    vec.seed(5)
    returns, lengths = evaluate_policy(policy, vec, n_eval_episodes=1,
                                       return_episode_rewards=True)
    vec.close()
    env = gym.make(sim.ENV_ID, preset="nominal")
    obs, _ = env.reset(seed=5)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    env.close()
    assert lengths == [steps]
    assert returns[0] == pytest.approx(total, rel=1e-5)


def test_predict_batches_like_act(tiny_run) -> None:
    policy = load_checkpoint_policy(tiny_run / "best_model.pth")
    obs = np.random.default_rng(0).uniform(-0.1, 0.1, (4, 8)).astype(np.float32)
    actions, state = policy.predict(obs)
    assert actions.shape == (4, 2) and state is None
    for row, action in zip(obs, actions, strict=True):
        np.testing.assert_allclose(action, policy.act(row), atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        policy.predict(np.zeros((2, 5), np.float32))
