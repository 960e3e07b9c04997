"""SAC learns: in a short run on an easy setting, it finds a deterministic policy that centres the
ball, from most seeds.

Easy setting: the nominal rig (no randomisation, ideal servos), 3 s episodes, starts at rest
within 4.5 cm of the centre. Doing nothing is not enough (the ball must end within 2 cm and stay
there for the final second); a zero-action controller is measured on the same episodes as the
baseline.

A statement about the algorithm, not about one seed on one CPU's arithmetic: the deterministic
policy of such a short run swings between centring every ball and none from one thousand steps
to the next (seed 1, on an AMD EPYC with AVX2: 100 % at 6k steps, 0 % at 7k, 50 % at 8k, 100 %
at 9k), so the end of the run is a matter of luck, and which seed is lucky depends on the CPU's
rounding. What holds: the run's policy is evaluated every 1000 steps on validation episodes,
the best one (as ``best_model.pth`` is chosen) is scored on separate test episodes, and most
seeds pass.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from ballplate.training.policy import TorchPolicy
from ballplate.training.train import SUCCESS_RADIUS_M, Trainer, make_env
from tests.training.conftest import tiny_config

# Ideal servos too: with the nominal rig's deadband (1.5 mrad) and pulse-width resolution
# (1.1 mrad) this short run learned nothing (0 of 12 after 7000 steps, issue 10).
EASY_ENV = {"episode_s": 3.0, "start_fraction": 0.3, "servo_deadband_rad": (0.0, 0.0),
            "servo_quantum_rad": (0.0, 0.0)}
SEEDS = (0, 1, 2)
MIN_SEEDS_LEARNED = 2
MIN_SUCCESS = 0.75
VALIDATION_SEED, TEST_SEED = 54321, 12345


def _success_rate(controller, cfg, episodes: int = 12, seed: int = TEST_SEED) -> float:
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


def _best_policy_of_a_run(cfg, run_dir, eval_from: int, eval_every: int):
    """Train as ``Trainer.run`` does (one update per environment step after learning_starts);
    every ``eval_every`` steps from ``eval_from`` on, score the deterministic policy on the
    validation episodes and keep the best. Returns (its validation success, its step, the
    actor, the trainer)."""
    trainer = Trainer(cfg, run_dir)
    best = (-1.0, 0, None)
    while trainer.env_step < cfg.total_env_steps:
        trainer.step_envs()
        if trainer.env_step >= cfg.learning_starts:
            for _ in range(round(cfg.utd_ratio * cfg.num_envs)):
                trainer.train_step()
        if trainer.env_step >= eval_from and trainer.env_step % eval_every == 0:
            score = _success_rate(TorchPolicy(trainer.actor), cfg, seed=VALIDATION_SEED)
            if score > best[0]:
                best = (score, trainer.env_step, copy.deepcopy(trainer.actor))
    trainer.envs.close()
    return (*best, trainer)


@pytest.mark.learning
def test_sac_learns_to_centre_the_ball_on_an_easy_setting(tmp_path):
    outcomes = {}
    for seed in SEEDS:
        cfg = tiny_config(tmp_path, env_kwargs=EASY_ENV, num_envs=4, total_env_steps=7_000,
                          learning_starts=1_000, hidden_sizes=(64, 64), batch_size=128,
                          edge_start_fraction=0.0, start_speed_max_mps=0.0,
                          edge_start_speed_max_mps=0.0, log_interval_steps=1_000,
                          initial_alpha=0.2, seed=seed)
        validation, step, actor, trainer = _best_policy_of_a_run(
            cfg, tmp_path / f"learn{seed}", eval_from=3_000, eval_every=1_000)
        outcomes[seed] = (_success_rate(TorchPolicy(actor), cfg), validation, step,
                          trainer.updates)
    baseline = _success_rate(_Zero(), cfg)
    report = ", ".join(f"seed {s}: {test:.0%} (validation {val:.0%} at {step} steps of "
                       f"{updates} updates)" for s, (test, val, step, updates) in outcomes.items())
    print(f"zero-action success {baseline:.0%}; SAC's best policy on the test episodes: {report}")
    assert baseline <= 0.35, f"the easy setting is too easy: doing nothing wins {baseline:.0%}"
    failed = [s for s, (test, *_) in outcomes.items() if test < MIN_SUCCESS]
    assert len(SEEDS) - len(failed) >= MIN_SEEDS_LEARNED, (
        f"SAC's best policy centred fewer than {MIN_SUCCESS:.0%} of the test balls for seeds "
        f"{failed} (needed: {MIN_SEEDS_LEARNED} of {len(SEEDS)} seeds at {MIN_SUCCESS:.0%} or "
        f"more; zero-action baseline {baseline:.0%}); {report}")
