"""The simulated ball-and-plate world (floor 3, beside ``deploy``).

Holds the PyBullet environment ``ballplate/BallPlate-v0`` (registered on import), its presets and
domain randomisation, the seeded scenario sets, scoring and the evaluation harness. May import the
ground floor (the observation contract, estimator and classical controllers are there); never
``deploy``, ``training`` or the rooms above. PyBullet is imported lazily, when an environment is
built.
"""

from __future__ import annotations

__all__ = ["ENV_ID"]

ENV_ID = "ballplate/BallPlate-v0"


def _register() -> None:
    try:
        import gymnasium as gym
    except ImportError:  # deploy-only install: no gymnasium, nothing to register
        return
    from ballplate.sim.config import EnvConfig

    if ENV_ID not in gym.registry:
        # The horizon of the default presets (10 s at 50 Hz); the environment also truncates at its
        # own config's horizon, so a ``control_hz`` override passes ``max_episode_steps`` as well.
        gym.register(id=ENV_ID, entry_point="ballplate.sim.env:BallPlateEnv",
                     max_episode_steps=EnvConfig().max_episode_steps)


_register()
