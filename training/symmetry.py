"""The ball-and-plate's mirror symmetries, for data augmentation.

Mirroring the world through the plane x = 0 maps the ball's x, vx to −x, −vx and the plate's
tilt about y to −θy (a rotation about y changes sense in a mirror; one about x does not), and
the action's Δθy to −Δθy; everything else, the reward included, stays. Mirroring through y = 0
likewise flips y, vy, θx and Δθx. Gravity, contact and friction are mirror-symmetric, the
reward depends only on distances, speeds and squared tilts, and the randomisation ranges
(mounting offsets, servo trims, start positions and velocities) are symmetric about zero, so a
mirrored transition is one the environment produces with the same probability as the original.
``tests/training/test_symmetry.py`` checks it against the simulator.

Observation order: ``[x, y, z, vx, vy, vz, θx, θy]`` (contract v2 appends the previous
command ``[θx', θy']``, which mirrors as the command does, and the position integrals
``[∫x, ∫y]``, which mirror as x and y do); action order ``[Δθx, Δθy]``.
"""

from __future__ import annotations

import torch

__all__ = ["MIRROR_X", "MIRROR_Y", "mirror_batch", "mirror_group", "mirror_signs"]

MIRROR_X = ((1, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0), (0, 1))
"""(observation, action) entries whose sign flips in the mirror x → −x (contract v2's 12 values;
the first 8 are contract v1's)."""
MIRROR_Y = ((0, 1, 0, 0, 1, 0, 1, 0, 1, 0, 0, 1), (1, 0))
"""(observation, action) entries whose sign flips in the mirror y → −y."""
_MASKS = tuple(tuple(torch.tensor(m, dtype=torch.float32) for m in mirror)
               for mirror in (MIRROR_X, MIRROR_Y))


def mirror_signs(flip_x: torch.Tensor, flip_y: torch.Tensor, obs_dim: int = 8
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-row sign vectors ``(obs_sign [n, obs_dim], action_sign [n, 2])`` for boolean flips
    [n]; ``obs_dim`` 8 (contract v1) or 12 (v2)."""
    def signs(mask: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
        return 1.0 - 2.0 * mask * flip.to(torch.float32).unsqueeze(-1)

    if obs_dim not in (8, 12):
        raise ValueError(f"mirror images exist for 8 or 12 observation values, got {obs_dim}")
    (x_obs, x_action), (y_obs, y_action) = _MASKS
    x_obs, y_obs = x_obs[:obs_dim], y_obs[:obs_dim]
    return (signs(x_obs, flip_x) * signs(y_obs, flip_y),
            signs(x_action, flip_x) * signs(y_action, flip_y))


def mirror_batch(batch: tuple[torch.Tensor, ...], generator: torch.Generator
                 ) -> tuple[torch.Tensor, ...]:
    """``(obs, actions, rewards, next_obs, terminated)`` with each row mirrored at random:
    through x = 0 with probability ½ and, independently, through y = 0 with probability ½."""
    obs, actions, rewards, next_obs, terminated = batch
    flips = torch.randint(0, 2, (2, obs.shape[0]), generator=generator, dtype=torch.bool,
                          device=obs.device)
    obs_sign, action_sign = mirror_signs(flips[0], flips[1], obs.shape[-1])
    obs_sign, action_sign = obs_sign.to(obs.device), action_sign.to(obs.device)
    return obs * obs_sign, actions * action_sign, rewards, next_obs * obs_sign, terminated


def mirror_group(obs_dim: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    """Sign matrices of the four mirror images (identity, x, y, both): ``[4, obs_dim]`` for the
    observation and ``[4, 2]`` for the action. Each is its own inverse."""
    flip_x = torch.tensor([False, True, False, True])
    flip_y = torch.tensor([False, False, True, True])
    return mirror_signs(flip_x, flip_y, obs_dim)
