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
from ballplate.observation import CONTRACT_V1, OBS_DIM, ObservationMemory
from ballplate.training.checkpoint import CheckpointMismatchError, load_checkpoint
from ballplate.training.residual import LQRBase, ResidualSpec
from ballplate.training.sac import Actor

__all__ = ["TorchPolicy", "build_actor", "load_checkpoint_policy", "observation_memory"]


def build_actor(policy: dict[str, Any]) -> Actor:
    """An untrained actor with the architecture a checkpoint's ``policy`` entry describes
    (a residual policy's LQR base included)."""
    residual = policy.get("residual")
    base = LQRBase(ResidualSpec.from_dict(residual)) if residual else None
    blend = bool(residual) and residual.get("mode") == "blend"
    learned_bound = (float(residual["residual_bound_rad"]) if residual and not blend
                     else float(policy.get("learned_bound_rad", policy["action_bound_rad"])))
    return Actor(int(policy["obs_dim"]), int(policy["action_dim"]),
                 tuple(int(h) for h in policy["hidden_sizes"]),
                 torch.tensor(policy["obs_scale"], dtype=torch.float32), learned_bound,
                 mirror_symmetric=bool(policy.get("mirror_symmetric", False)), base=base,
                 output_bound=float(policy["action_bound_rad"]), blend=blend)


def observation_memory(policy: dict[str, Any]) -> ObservationMemory | None:
    """The observation memory of a policy description's contract (None for contract v1)."""
    if policy.get("obs_contract", CONTRACT_V1) == CONTRACT_V1:
        return None
    return ObservationMemory(**policy["obs_memory"])


class TorchPolicy(PredictMixin):
    """The deterministic actor as a controller: takes the 8-value observation, and for
    contract v2 extends it with its :class:`ObservationMemory` (cleared by :meth:`reset`);
    SB3's ``predict()`` comes from :class:`ballplate.deploy.policy.PredictMixin`."""

    def __init__(self, actor: Actor, info: dict[str, Any] | None = None) -> None:
        self.actor = actor.eval()
        self.info = dict(info or {})
        self.memory = observation_memory(self.info)
        if (self.memory is None) != (actor.obs_dim == OBS_DIM):
            raise ValueError(f"an actor of {actor.obs_dim} observation values needs the "
                             f"policy description of its contract (obs_contract, obs_memory)")
        self.obs_dim = OBS_DIM

    def reset(self) -> None:
        """Start an episode: the observation memory (if any) forgets the last one."""
        if self.memory is not None:
            self.memory.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action ``[dθx, dθy]`` (radians, within ±action_bound) for one observation."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (self.obs_dim,):
            raise ValueError(f"observation must have shape ({self.obs_dim},), got {obs.shape}")
        if self.memory is not None:
            obs = self.memory.extend(obs)
        with torch.inference_mode():
            action = self.actor(torch.from_numpy(obs))
            bound = self.actor.output_bound
            return action.clamp(-bound, bound).numpy().astype(np.float32)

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
