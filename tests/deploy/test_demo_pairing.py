"""The demo's bookkeeping of the sim-to-"real" comparison: the device gets each scenario's
physics, and loop and simulation outcomes are paired ball by ball."""

from __future__ import annotations

import pytest

from deploy.demo import DemoConfig, demo_starts, device_episode, paired_outcomes


def test_paired_outcomes_count_each_ball_once() -> None:
    loop = [{"success": s} for s in (True, True, False, False, True)]
    sim = [{"success": s} for s in (True, False, True, False, True)]
    assert paired_outcomes(loop, sim) == {"both": 2, "loop_only": 1, "sim_only": 1,
                                          "neither": 1}
    with pytest.raises(ValueError, match="one simulation result per ball"):
        paired_outcomes(loop, sim[:3])


def test_device_gets_the_physics_the_simulator_runs_for_the_same_start() -> None:
    pytest.importorskip("pybullet")
    from sim.env import BallPlateEnv

    starts = demo_starts(DemoConfig(episodes=2, scenarios="randomized", seed=5))
    env = BallPlateEnv(config=starts.config)
    try:
        for scenario in starts.scenarios:
            env.reset(seed=scenario.seed, options=scenario.options)
            device = device_episode(starts, scenario)
            assert device["physics"] == env.physics.params.to_dict()
            params = env.params
            assert params is not None
            assert device["servo_gain"] == params.servo_gain
            assert device["servo_offset_rad"] == params.servo_offset_rad
    finally:
        env.close()


def test_demo_config_names_a_bad_start() -> None:
    with pytest.raises(ValueError, match="DemoConfig.start"):
        DemoConfig(start="thrown")
    with pytest.raises(ValueError, match="line_latency_ms"):
        DemoConfig(line_latency_ms=-1.0)
