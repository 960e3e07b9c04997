"""The simulated ball-and-plate world.

Holds the PyBullet environment ``BallPlate-v0`` (registered on import), its presets and domain
randomisation, the seeded scenario sets, and the classical PID and LQR baselines with the
evaluation harness. May import ``deploy.observation`` and ``deploy.estimator`` (the shared
observation contract), never ``training``. PyBullet is imported lazily, when an environment is
built.
"""

from __future__ import annotations

__all__ = ["ENV_ID"]

ENV_ID = "BallPlate-v0"


def _register() -> None:
    try:
        import gymnasium as gym
    except ImportError:  # deploy-only install: no gymnasium, nothing to register
        return
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="sim.env:BallPlateEnv", max_episode_steps=None)


_register()
