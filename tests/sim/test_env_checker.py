"""Gymnasium's own checker on every preset, through gym.make."""

from __future__ import annotations

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

from ballplate import sim


@pytest.mark.parametrize("preset", ["rig", "nominal", "seed"])
def test_check_env_passes(preset: str) -> None:
    env = gym.make(sim.ENV_ID, preset=preset)
    try:
        with pytest.warns(RuntimeWarning, match="no display") if _no_display() else _null():
            check_env(env.unwrapped)
    finally:
        env.close()


def test_rgb_array_render_is_an_image() -> None:
    env = gym.make(sim.ENV_ID, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (240, 320, 3) and frame.dtype.name == "uint8"
        assert frame.std() > 0  # something was drawn
    finally:
        env.close()


def _no_display() -> bool:
    from ballplate.sim.physics import display_available

    return not display_available()


def _null():
    import contextlib

    return contextlib.nullcontext()
