"""Mirror augmentation: a mirrored transition is one the simulator really produces."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ballplate.sim.env import BallPlateEnv
from ballplate.sim.presets import preset_controller
from ballplate.training.symmetry import mirror_batch, mirror_signs


def _rollout(env: BallPlateEnv, start: tuple[float, float], velocity: tuple[float, float],
             actions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observations, rewards and actions of 150 steps: the given actions, or the LQR's."""
    controller = preset_controller("lqr", preset="nominal")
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


def _symmetric_checkpoint(tiny_run, tmp_path):
    """The tiny run's actor, marked mirror-symmetric, with a sharpened output layer (so that
    actions are not all near zero) and a bias that breaks the network's own symmetry."""
    from ballplate.training.checkpoint import load_checkpoint, save_checkpoint

    payload = load_checkpoint(tiny_run / "best_model.pth")
    last = max(k for k in payload["actor"] if k.endswith(".weight"))
    payload["actor"][last] = payload["actor"][last] * 40.0
    payload["actor"][last.replace("weight", "bias")] += 0.3
    payload["policy"] = dict(payload["policy"], mirror_symmetric=True)
    return save_checkpoint(tmp_path / "symmetric.pth", payload)


def test_symmetric_actor_is_exactly_mirror_equivariant(tiny_run, tmp_path) -> None:
    from ballplate.training.policy import load_checkpoint_policy
    from ballplate.training.symmetry import mirror_group

    policy = load_checkpoint_policy(_symmetric_checkpoint(tiny_run, tmp_path))
    actor = policy.actor
    assert actor.mirror_symmetric
    obs_signs, action_signs = mirror_group()
    obs = torch.randn(64, 8) * torch.tensor([0.1, 0.1, 0.02, 0.3, 0.3, 0.01, 0.1, 0.1])
    with torch.inference_mode():
        actions = actor(obs)
        assert actions.abs().max() > 0.01  # not trivially zero
        for g in range(4):
            torch.testing.assert_close(actor(obs * obs_signs[g]), actions * action_signs[g],
                                       atol=1e-7, rtol=0)
        # The rest point: ball at rest on the level plate's centre (z is the ball's height).
        rest = torch.tensor([[0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0]])
        assert actor(rest).abs().max() < 1e-8
        # The same weights without symmetrisation are biased there.
        plain = type(actor)(actor.obs_dim, actor.action_dim, (32, 32), actor.obs_scale,
                            actor.action_bound)
        plain.load_state_dict(actor.state_dict())
        assert plain(rest).abs().max() > 1e-3


def test_symmetric_actor_exports_with_parity_and_says_so(tiny_run, tmp_path) -> None:
    import onnx

    from ballplate.deploy.policy import OnnxPolicy
    from ballplate.training.export import PARITY_TOLERANCE, export_policy
    from ballplate.training.policy import load_checkpoint_policy

    checkpoint = _symmetric_checkpoint(tiny_run, tmp_path)
    result = export_policy(checkpoint, tmp_path / "symmetric.onnx")
    assert result["parity_max_abs_diff"] <= PARITY_TOLERANCE
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "symmetric.onnx")).metadata_props}
    assert meta["mirror_symmetric"] == "true"
    onnx_policy = OnnxPolicy(tmp_path / "symmetric.onnx")
    torch_policy = load_checkpoint_policy(checkpoint)
    obs = np.array([0.05, -0.02, 0.02, 0.1, 0.05, 0.0, 0.01, -0.02], dtype=np.float32)
    np.testing.assert_allclose(onnx_policy.act(obs), torch_policy.act(obs), atol=1e-6)
