"""Torch policies from checkpoints, as controllers (``reset()`` / ``act(obs)``).

``load_checkpoint_policy(path)`` is what ``ballplate-eval`` uses for a ``.pth`` file; the ONNX
file made by ``ballplate-export`` runs the same deterministic actor through
:class:`ballplate.deploy.policy.OnnxPolicy`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from ballplate.deploy.policy import PredictMixin
from ballplate.training.checkpoint import CheckpointMismatchError, load_checkpoint
from ballplate.training.sac import Actor

__all__ = ["TorchPolicy", "build_actor", "load_checkpoint_policy"]


def build_actor(policy: dict[str, Any]) -> Actor:
    """An untrained actor with the architecture a checkpoint's ``policy`` entry describes."""
    return Actor(int(policy["obs_dim"]), int(policy["action_dim"]),
                 tuple(int(h) for h in policy["hidden_sizes"]),
                 torch.tensor(policy["obs_scale"], dtype=torch.float32),
                 float(policy["action_bound_rad"]),
                 mirror_symmetric=bool(policy.get("mirror_symmetric", False)))


class TorchPolicy(PredictMixin):
    """The deterministic actor ``tanh(mean) · bound`` as a controller (stateless); SB3's
    ``predict()`` comes from :class:`ballplate.deploy.policy.PredictMixin`."""

    def __init__(self, actor: Actor, info: dict[str, Any] | None = None) -> None:
        self.actor = actor.eval()
        self.info = dict(info or {})
        self.obs_dim = actor.obs_dim

    def reset(self) -> None:
        """Nothing to forget: the actor has no memory."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action ``[dθx, dθy]`` (radians, within ±action_bound) for one observation."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (self.obs_dim,):
            raise ValueError(f"observation must have shape ({self.obs_dim},), got {obs.shape}")
        with torch.inference_mode():
            return self.actor(torch.from_numpy(obs)).numpy().astype(np.float32)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions (float32 [n, 2]) for observations of shape (n, obs_dim)."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observations must have shape (n, {self.obs_dim}), "
                             f"got {obs.shape}")
        with torch.inference_mode():
            return self.actor(torch.from_numpy(obs)).numpy().astype(np.float32)


def load_checkpoint_policy(path: str | Path) -> TorchPolicy:
    """Deterministic controller from a ``ballplate-train`` checkpoint (``.pth``).

    Raises ``CheckpointNotFoundError``, ``CheckpointCorruptError`` or ``CheckpointMismatchError``
    (all ``CheckpointError``) with what was expected and found.
    """
    payload = load_checkpoint(path)
    policy = payload["policy"]
    try:
        actor = build_actor(policy)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointMismatchError(f"{path}: the checkpoint's policy description is "
                                      f"incomplete or invalid ({exc!r})") from exc
    try:
        actor.load_state_dict(payload["actor"])
    except RuntimeError as exc:
        raise CheckpointMismatchError(
            f"{path}: the actor weights do not fit the architecture the checkpoint describes "
            f"(obs_dim {policy['obs_dim']}, action_dim {policy['action_dim']}, hidden "
            f"{list(policy['hidden_sizes'])}): {exc}") from exc
    return TorchPolicy(actor, info=policy)
