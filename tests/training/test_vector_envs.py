"""The trainer's gymnasium.vector environments: a finished episode's transition ends at its true
last observation (never across the autoreset), the next one starts from the reset's, and a new
curriculum stage reaches every environment."""

from __future__ import annotations

import numpy as np

from ballplate.training.envs import curriculum_at, make_env
from ballplate.training.train import Trainer
from tests.training.conftest import tiny_config


def test_a_finished_episode_ends_at_its_last_observation_and_the_next_starts_fresh(tmp_path):
    # 0.2 s episodes: 10 steps, so several end within the first 30 vector steps.
    cfg = tiny_config(tmp_path, num_envs=2, env_kwargs={"episode_s": 0.2})
    trainer = Trainer(cfg, tmp_path / "vec")
    for _ in range(30):
        trainer.step_envs()
    assert trainer.episodes >= 4
    b, n = trainer.buffer, cfg.num_envs
    for i in range(n):
        # The same environment alone, from the same seed, with the same actions.
        env = make_env(cfg, 1.0)
        obs, _ = env.reset(seed=cfg.seed * 1000 + i)
        ends = 0
        for k in range(30):
            row = k * n + i
            np.testing.assert_array_equal(b.obs[row].numpy(), obs)
            action = b.actions[row].numpy() * trainer.action_bound
            obs, reward, terminated, truncated, _ = env.step(action)
            np.testing.assert_array_equal(b.next_obs[row].numpy(), obs)
            assert b.rewards[row].item() == np.float32(reward)
            assert b.terminated[row].item() == float(terminated)
            if terminated or truncated:
                ends += 1
                obs, _ = env.reset()
        env.close()
        assert ends >= 2
        np.testing.assert_array_equal(trainer.obs[i], obs)


def test_a_new_curriculum_stage_reaches_every_environment(tmp_path):
    cfg = tiny_config(tmp_path, num_envs=2, curriculum_steps=80, curriculum_start_scale=0.25)
    trainer = Trainer(cfg, tmp_path / "curriculum")
    assert trainer.curriculum == 0.25
    while trainer.curriculum == 0.25:
        trainer.step_envs()
    assert trainer.curriculum == curriculum_at(cfg, trainer.env_step) > 0.25
    assert [c.curriculum for c in trainer.envs.get_attr("config")] == [trainer.curriculum] * 2
    ranges = trainer.envs.get_attr("config")[0].effective_randomization
    assert ranges.edge_start_probability == trainer.curriculum * cfg.edge_start_fraction
    # What the run records stays the configuration it started with.
    assert trainer.env_config.curriculum == 0.25
