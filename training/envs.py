"""The training environments: one ``BallPlate-v0`` with a run's start distribution, the
``gymnasium.vector`` of ``num_envs`` of them, and the curriculum schedule.

The vector is a :class:`gymnasium.vector.SyncVectorEnv` in ``SAME_STEP`` autoreset mode: a
finished episode's true last observation comes back in ``infos["final_obs"]`` (SAC stores that,
never a transition across the reset) and the step's ``obs`` already holds the next episode's
first observation. Synchronous, because the environments step in well under a millisecond: on
this 2-core machine the pipes of an ``AsyncVectorEnv`` cost more than they save
(docs/training.md).

The curriculum grows the randomisation ranges, the edge share and the start speeds from
``curriculum_start_scale`` to their full value over ``curriculum_steps``, in
:data:`CURRICULUM_STAGES` equal steps; a new stage reaches the environments as
``envs.call("set_curriculum", c)`` and each picks it up at its next episode start.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import ballplate.sim  # noqa: F401  (registers ballplate/BallPlate-v0)
from ballplate.training.config import SACConfig

__all__ = ["CURRICULUM_STAGES", "curriculum_at", "env_rng_states", "make_env", "make_vector_env",
           "set_env_rng_states"]

CURRICULUM_STAGES = 8
"""The curriculum scale moves in this many equal steps."""


def curriculum_at(cfg: SACConfig, env_step: int) -> float:
    """Curriculum scale at ``env_step``: from ``curriculum_start_scale`` to 1, in stages."""
    if cfg.curriculum_steps == 0:
        return 1.0
    progress = min(env_step / cfg.curriculum_steps, 1.0)
    stage = math.floor(progress * CURRICULUM_STAGES) / CURRICULUM_STAGES
    return cfg.curriculum_start_scale + (1.0 - cfg.curriculum_start_scale) * stage


def make_env(cfg: SACConfig, curriculum: float) -> gym.Env:
    """One training environment with the run's start distribution and curriculum scale.

    Raises:
        ValueError: ``cfg.env_kwargs`` sets ``normalize_actions`` (the trainer scales the
            actor's actions itself) or an option the environment does not know.
    """
    if "normalize_actions" in cfg.env_kwargs:
        raise ValueError("SACConfig.env_kwargs must not set normalize_actions: the trainer "
                         "scales the actor's [-1, 1] actions by action_bound_rad itself")
    kwargs: dict[str, Any] = {
        "preset": cfg.env_preset,
        "edge_start_probability": cfg.edge_start_fraction,
        "start_speed_mps": (0.0, cfg.start_speed_max_mps),
        "edge_start_speed_mps": (0.0, cfg.edge_start_speed_max_mps),
        "curriculum": curriculum,
        **cfg.env_kwargs,
    }
    return gym.make(cfg.env_id, disable_env_checker=True, **kwargs)


def make_vector_env(cfg: SACConfig, curriculum: float) -> SyncVectorEnv:
    """``cfg.num_envs`` training environments stepped together, autoreset in the same step.

    Raises:
        ValueError: as :func:`make_env`.
    """
    return SyncVectorEnv([functools.partial(make_env, cfg, curriculum)] * cfg.num_envs,
                         autoreset_mode=AutoresetMode.SAME_STEP)


def env_rng_states(envs: gym.vector.VectorEnv) -> list[dict[str, Any]]:
    """The bit-generator state of each environment's ``np_random`` (plain data, for JSON)."""
    return [rng.bit_generator.state for rng in envs.get_attr("np_random")]


def set_env_rng_states(envs: gym.vector.VectorEnv, states: list[dict[str, Any]]) -> None:
    """Give the environments generators in the ``states`` that :func:`env_rng_states` returned;
    their next unseeded ``reset`` draws from there. Extra states, or missing ones, are ignored
    (a run resumed with another ``num_envs``).

    Raises:
        ValueError: a state is not one of a ``PCG64`` generator (what Gymnasium seeds).
    """
    rngs = list(envs.get_attr("np_random"))
    for i, state in enumerate(states[: len(rngs)]):
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = state
        rngs[i] = rng
    envs.set_attr("np_random", rngs)
