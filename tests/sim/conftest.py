"""Shared fixtures for the simulator tests."""

from __future__ import annotations

import pytest

from ballplate.sim.env import BallPlateEnv


@pytest.fixture
def nominal_env():
    """A noise-free-ish nominal environment, closed after the test."""
    env = BallPlateEnv(preset="nominal")
    yield env
    env.close()
