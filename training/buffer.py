"""Preallocated replay buffer of transitions, as torch tensors.

All storage is allocated once at the full capacity (a ring); adding a step of several
environments is one slice assignment per field, and a batch is one ``index_select`` per field
with indices from the buffer's own seeded generator, so sampling never touches Python lists.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["ReplayBuffer"]

_FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")


class ReplayBuffer:
    """Ring buffer of ``(obs, action, reward, next_obs, terminated)``; actions in (-1, 1)."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, seed: int = 0,
                 device: str = "cpu") -> None:
        if capacity < 1:
            raise ValueError(f"ReplayBuffer capacity must be >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self.device = device
        kw = {"dtype": torch.float32, "device": device}
        self.obs = torch.zeros((capacity, obs_dim), **kw)
        self.actions = torch.zeros((capacity, action_dim), **kw)
        self.rewards = torch.zeros(capacity, **kw)
        self.next_obs = torch.zeros((capacity, obs_dim), **kw)
        self.terminated = torch.zeros(capacity, **kw)
        self.pos = 0
        self.size = 0
        self.generator = torch.Generator(device=device).manual_seed(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
            next_obs: np.ndarray, terminated: np.ndarray) -> None:
        """Append one step of ``n`` environments (arrays with leading dimension ``n``)."""
        n = len(obs)
        idx = (self.pos + torch.arange(n, device=self.device)) % self.capacity
        for name, value in zip(_FIELDS, (obs, actions, rewards, next_obs, terminated),
                               strict=True):
            getattr(self, name)[idx] = torch.as_tensor(np.asarray(value, dtype=np.float32),
                                                       device=self.device)
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> tuple[torch.Tensor, ...]:
        """A uniform batch ``(obs, actions, rewards, next_obs, terminated)``."""
        if self.size == 0:
            raise RuntimeError("ReplayBuffer.sample: the buffer is empty; add transitions first")
        idx = torch.randint(self.size, (batch_size,), generator=self.generator,
                            device=self.device)
        return tuple(getattr(self, name).index_select(0, idx) for name in _FIELDS)

    def state_dict(self) -> dict[str, Any]:
        """The filled part and the sampling state (for checkpoints)."""
        d: dict[str, Any] = {name: getattr(self, name)[: self.size].clone() for name in _FIELDS}
        d.update(pos=self.pos, size=self.size, capacity=self.capacity,
                 generator=self.generator.get_state())
        return d

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (into a buffer of the same capacity)."""
        if d["capacity"] != self.capacity:
            raise ValueError(f"replay buffer capacity mismatch: checkpoint has {d['capacity']}, "
                             f"this run has {self.capacity}")
        size = int(d["size"])
        for name in _FIELDS:
            getattr(self, name)[:size] = d[name]
        self.pos, self.size = int(d["pos"]), size
        self.generator.set_state(d["generator"])
