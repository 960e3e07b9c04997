"""SAC learns: after a short run on an easy setting, the deterministic policy centres the ball.

Easy setting: the nominal rig (no randomisation, ideal servos), 3 s episodes, starts at rest
within 4.5 cm of the centre. Doing nothing is not enough (the ball must end within 2 cm and stay
there for the final second); a zero-action controller is measured on the same episodes as the
baseline.
"""

from __future__ import annotations

import numpy as np
import pytest

from ballplate.training.policy import TorchPolicy
from ballplate.training.train import SUCCESS_RADIUS_M, Trainer, make_env
from tests.training.conftest import tiny_config

# Ideal servos too: with the nominal rig's deadband (1.5 mrad) and pulse-width resolution
# (1.1 mrad) this short run learned nothing (0 of 12 after 7000 steps, issue 10).
EASY_ENV = {"episode_s": 3.0, "start_fraction": 0.3, "servo_deadband_rad": (0.0, 0.0),
            "servo_quantum_rad": (0.0, 0.0)}


def _success_rate(controller, cfg, episodes: int = 12, seed: int = 12345) -> float:
    """Harness criterion: not dropped, within 2 cm at every step of the final second."""
    env = make_env(cfg, 1.0)
    period = env.unwrapped.config.control_period_s
    wins = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        controller.reset()
        within, terminated, truncated = 0, False, False
        while not (terminated or truncated):
            obs, _, terminated, truncated, info = env.step(controller.act(obs))
            within = within + 1 if info["distance_m"] < SUCCESS_RADIUS_M else 0
        wins += (not terminated) and within >= round(1.0 / period)
    env.close()
    return wins / episodes


class _Zero:
    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)


@pytest.mark.learning
def test_sac_learns_to_centre_the_ball_on_an_easy_setting(tmp_path):
    cfg = tiny_config(tmp_path, env_kwargs=EASY_ENV, num_envs=4, total_env_steps=7_000,
                      learning_starts=1_000, hidden_sizes=(64, 64), batch_size=128,
                      edge_start_fraction=0.0, start_speed_max_mps=0.0,
                      edge_start_speed_max_mps=0.0, log_interval_steps=1_000,
                      initial_alpha=0.2, seed=1)
    trainer = Trainer(cfg, tmp_path / "learn")
    assert trainer.run() == 0
    baseline = _success_rate(_Zero(), cfg)
    learned = _success_rate(TorchPolicy(trainer.actor), cfg)
    print(f"zero-action success {baseline:.0%}, SAC success {learned:.0%}")
    assert baseline <= 0.35, f"the easy setting is too easy: doing nothing wins {baseline:.0%}"
    assert learned >= 0.8, f"SAC success {learned:.0%} after {trainer.updates} updates " \
                           f"(zero-action baseline {baseline:.0%})"
