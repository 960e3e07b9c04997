"""Invalid configuration and input raise errors that name the field and the value."""

from __future__ import annotations

import numpy as np
import pytest

from ballplate.sim.config import RandomizationConfig, make_config
from ballplate.sim.env import BallPlateEnv
from ballplate.sim.physics import PhysicsParams
from ballplate.sim.scenarios import make_scenarios


def test_negative_mass() -> None:
    with pytest.raises(ValueError, match=r"ball_mass_kg.*-0\.1"):
        PhysicsParams(ball_mass_kg=-0.1)


def test_range_with_min_above_max() -> None:
    with pytest.raises(ValueError, match=r"restitution.*min > max.*0\.9.*0\.5"):
        RandomizationConfig(restitution=(0.9, 0.5))


def test_range_outside_physical_bounds() -> None:
    with pytest.raises(ValueError, match=r"dropout_probability"):
        RandomizationConfig(dropout_probability=(0.0, 1.5))


def test_unknown_preset() -> None:
    with pytest.raises(ValueError, match=r"unknown preset 'moon'"):
        make_config("moon")
    with pytest.raises(ValueError, match=r"unknown preset 'moon'"):
        BallPlateEnv(preset="moon")


def test_unknown_option() -> None:
    with pytest.raises(ValueError, match=r"unknown environment option 'gravity'"):
        make_config("rig", gravity=3.0)


def test_unknown_scenario_set() -> None:
    with pytest.raises(ValueError, match=r"unknown scenario set 'easy'"):
        make_scenarios("easy", 3)


def test_bad_env_config_value() -> None:
    with pytest.raises(ValueError, match=r"control_hz.*-5"):
        make_config("rig", control_hz=-5)
    with pytest.raises(ValueError, match=r"curriculum.*1\.5"):
        make_config("rig", curriculum=1.5)


@pytest.mark.parametrize("action", [[np.nan, 0.0], [0.0, np.inf]])
def test_nan_action(nominal_env: BallPlateEnv, action: list[float]) -> None:
    nominal_env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be finite.*(nan|inf)"):
        nominal_env.step(np.array(action))


def test_wrong_action_shape(nominal_env: BallPlateEnv) -> None:
    nominal_env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be a pair"):
        nominal_env.step(np.zeros(3))


def test_bad_reset_options(nominal_env: BallPlateEnv) -> None:
    with pytest.raises(ValueError, match=r"unknown reset option.*'speed'"):
        nominal_env.reset(seed=0, options={"speed": 1})
    with pytest.raises(ValueError, match=r"outside the plate"):
        nominal_env.reset(seed=0, options={"ball_xy_m": (0.2, 0.0)})
    with pytest.raises(ValueError, match=r"unknown episode parameter.*'mass'"):
        nominal_env.reset(seed=0, options={"params": {"mass": 1.0}})
    with pytest.raises(ValueError, match=r"ball_mass_kg.*-1"):
        nominal_env.reset(seed=0, options={"params": {"ball_mass_kg": -1.0}})


def test_actions_are_clipped_and_tilt_limited(nominal_env: BallPlateEnv) -> None:
    env = nominal_env
    env.reset(seed=0, options={"ball_xy_m": (0.0, 0.0), "ball_velocity_mps": (0.0, 0.0)})
    obs, *_ = env.step(np.array([5.0, -5.0]))
    np.testing.assert_allclose(obs[6:], [0.1, -0.1], atol=1e-7)
    for _ in range(4):
        obs, *_ = env.step(np.array([0.1, -0.1]))
    limit = env.config.tilt_limit_rad
    np.testing.assert_allclose(obs[6:], [limit, -limit], atol=1e-7)


@pytest.mark.parametrize(("overrides", "message"), [
    ({"reward": {"distance_weight": True}},
     r"RewardConfig\.distance_weight must be a number, got True \(a boolean"),
    ({"control_hz": "50"}, r"EnvConfig\.control_hz must be a number, got '50' \(a string"),
    ({"lateral_friction": ("0.3", 0.8)},
     r"RandomizationConfig\.lateral_friction must be a \(min, max\) pair of numbers"),
    ({"edge_start_probability": True},
     r"RandomizationConfig\.edge_start_probability must be a number"),
    ({"physics": {"ball_mass_kg": "0.0027"}}, r"PhysicsParams\.ball_mass_kg must be a number"),
    ({"physics": {"solver_iterations": 50.5}},
     r"PhysicsParams\.solver_iterations must be an integer"),
    ({"physics": {"gravity": 9.81}}, r"unknown physics option.*'gravity'.*PhysicsParams"),
    ({"reward": {"weight": 1.0}}, r"unknown reward option.*'weight'"),
])
def test_config_values_of_the_wrong_type_are_refused_by_name(overrides: dict,
                                                             message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_config("rig", **overrides)


def test_lists_from_a_config_file_are_accepted_as_ranges() -> None:
    cfg = make_config("rig", lateral_friction=[0.4, 0.6], reward={"distance_weight": 2})
    assert cfg.randomization.lateral_friction == (0.4, 0.6)
    assert cfg.reward.distance_weight == 2
