"""Mirror augmentation: a mirrored transition is one the simulator really produces."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sim.controllers import make_controller
from sim.env import BallPlateEnv
from training.symmetry import mirror_batch, mirror_signs


def _rollout(env: BallPlateEnv, start: tuple[float, float], velocity: tuple[float, float],
             actions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observations, rewards and actions of 150 steps: the given actions, or the LQR's."""
    controller = make_controller("lqr", preset="nominal")
    obs, _ = env.reset(seed=0, options={"ball_xy_m": start, "ball_velocity_mps": velocity})
    observations, rewards, taken = [obs], [], []
    for k in range(150):
        a = controller.act(obs) if actions is None else actions[k]
        obs, reward, terminated, _, _ = env.step(a)
        assert not terminated
        observations.append(obs)
        rewards.append(reward)
        taken.append(a)
    return np.array(observations), np.array(rewards), np.array(taken)


@pytest.mark.parametrize("flip_x, flip_y", [(True, False), (False, True), (True, True)])
def test_mirrored_episode_is_the_mirror_of_the_episode(flip_x: bool, flip_y: bool) -> None:
    env = BallPlateEnv(preset="nominal", observation_noise_m=(0.0, 0.0))
    try:
        obs_sign, action_sign = (s[0].numpy() for s in mirror_signs(
            torch.tensor([flip_x]), torch.tensor([flip_y])))
        start, velocity = (0.05, -0.03), (0.08, 0.05)
        sx, sy = (-1.0 if flip_x else 1.0), (-1.0 if flip_y else 1.0)
        obs, rewards, actions = _rollout(env, start, velocity)
        obs_m, rewards_m, _ = _rollout(env, (sx * start[0], sy * start[1]),
                                    (sx * velocity[0], sy * velocity[1]), actions * action_sign)
        # PyBullet's contact solver is not bit-exactly mirror-symmetric; micrometres over 3 s.
        np.testing.assert_allclose(obs_m, obs * obs_sign, atol=2e-5)
        np.testing.assert_allclose(rewards_m, rewards, atol=1e-4)
        assert np.abs(obs[:, :2]).max() > 0.02  # the ball really moved
    finally:
        env.close()


def test_mirror_batch_flips_about_a_quarter_of_rows_each_way() -> None:
    n = 4000
    obs = torch.randn(n, 8)
    actions = torch.randn(n, 2)
    rewards, terminated = torch.randn(n), torch.zeros(n)
    next_obs = torch.randn(n, 8)
    m_obs, m_actions, m_rewards, m_next, m_term = mirror_batch(
        (obs, actions, rewards, next_obs, terminated), torch.Generator().manual_seed(0))
    ratio = m_obs / obs
    # Unchanged entries (z, vz) and the reward never flip; x flips with vx and θy and Δθy.
    assert torch.equal(ratio[:, 2], torch.ones(n)) and torch.equal(ratio[:, 5], torch.ones(n))
    assert torch.equal(m_rewards, rewards) and torch.equal(m_term, terminated)
    flipped_x = ratio[:, 0] < 0
    flipped_y = ratio[:, 1] < 0
    for idx in (3, 7):
        assert torch.equal(ratio[:, idx] < 0, flipped_x)
    assert torch.equal(m_actions[:, 1] / actions[:, 1] < 0, flipped_x)
    for idx in (4, 6):
        assert torch.equal(ratio[:, idx] < 0, flipped_y)
    assert torch.equal(m_actions[:, 0] / actions[:, 0] < 0, flipped_y)
    assert torch.equal(m_next / next_obs < 0, ratio < 0)  # the same mirror for s and s'
    for flips in (flipped_x & flipped_y, flipped_x & ~flipped_y, ~flipped_x & flipped_y):
        assert 0.2 < flips.float().mean().item() < 0.3
