"""Honest episode starts (first frame after the camera latency, nothing acts before it) and the
servo effects of the randomisation: deadband, pulse-width resolution, and a camera latency that
differs from the one the estimator assumes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ballplate.sim.config import RandomizationConfig, make_config, sample_episode_params
from ballplate.sim.env import BallPlateEnv

QUIET = {"observation_noise_m": 0.0, "dropout_probability": 0.0, "control_jitter_s": 0.0,
         "drop_height_m": 0.0, "mount_offset_rad": [0.0, 0.0], "servo_offset_rad": [0.0, 0.0],
         "servo_gain": [1.0, 1.0], "servo_deadband_rad": 0.0, "servo_quantum_rad": 0.0,
         "rolling_resistance": 0.0, "action_delay_s": 0.0, "servo_speed_radps": 6.0}


@pytest.fixture
def env():
    e = BallPlateEnv(preset="nominal")
    yield e
    e.close()


@pytest.mark.parametrize(("latency", "phase"), [(0.02, 0.0), (0.06, 0.013), (0.045, 0.03)])
def test_the_first_observation_comes_after_the_first_frame_arrives(env, latency, phase):
    params = {**QUIET, "observation_latency_s": latency, "camera_phase_s": phase,
              "camera_hz": 30.0}
    obs, info = env.reset(seed=0, options={"ball_xy_m": (0.05, -0.02),
                                           "ball_velocity_mps": (0.2, 0.0), "params": params})
    period = env.config.control_period_s
    arrival = phase + latency
    # The first control instant at or after the arrival of the first frame.
    expected = math.ceil(arrival / period - 1e-9) * period
    assert info["start_wait_s"] == pytest.approx(expected, abs=1e-9)
    assert env._builder.estimator.initialized
    # The ball rolled meanwhile: the true state is past the release point ...
    assert info["position_plate_m"][0] > 0.05 + 0.2 * expected * 0.8
    # ... and the observation shows where the frame saw it (before the move), not the release
    # point at t = 0 with no latency as before.
    assert obs[0] > 0.05 + 0.2 * phase * 0.5


def test_nothing_acts_before_the_estimator_has_a_measurement(env):
    params = {**QUIET, "observation_latency_s": 0.06, "camera_phase_s": 0.02}
    tilt = (0.03, -0.02)
    _, info = env.reset(seed=0, options={"ball_xy_m": (0.0, 0.0), "tilt_rad": tilt,
                                         "params": params})
    # The plate has held its start tilt for the whole wait; the command is unchanged.
    assert info["commanded_tilt_rad"] == pytest.approx(tilt)
    np.testing.assert_allclose(env.true_tilt(), tilt, atol=2e-3)
    assert info["start_wait_s"] >= 0.08 - 1e-9


def _settle_tilt(env, params, command, steps=20):
    env.reset(seed=0, options={"ball_xy_m": (0.0, 0.0), "params": params})
    env.step(np.array([command[0], command[1]]))
    for _ in range(steps):
        env.step(np.zeros(2))
    return np.array(env.true_tilt())


def test_servo_deadband_ignores_small_command_changes(env):
    params = {**QUIET, "servo_deadband_rad": 0.01}
    small = _settle_tilt(env, params, (0.006, -0.009))
    np.testing.assert_allclose(small, (0.0, 0.0), atol=5e-4)
    large = _settle_tilt(env, params, (0.015, -0.02))
    np.testing.assert_allclose(large, (0.015, -0.02), atol=1e-3)
    # Without a deadband the small change moves the plate.
    free = _settle_tilt(env, {**params, "servo_deadband_rad": 0.0}, (0.006, -0.009))
    np.testing.assert_allclose(free, (0.006, -0.009), atol=5e-4)


def test_pulse_width_quantisation_rounds_commands(env):
    params = {**QUIET, "servo_quantum_rad": 0.004}
    tilt = _settle_tilt(env, params, (0.0051, -0.0069))
    np.testing.assert_allclose(tilt, (0.004, -0.008), atol=4e-4)
    fine = _settle_tilt(env, {**params, "servo_quantum_rad": 0.0}, (0.0051, -0.0069))
    np.testing.assert_allclose(fine, (0.0051, -0.0069), atol=4e-4)


def _position_error(env, latency):
    """Estimated minus true x of a ball rolling at constant speed on the level plate."""
    params = {**QUIET, "observation_latency_s": latency, "camera_phase_s": 0.0,
              "camera_hz": 60.0, "lateral_friction": 0.8}
    obs, info = env.reset(seed=0, options={"ball_xy_m": (-0.08, 0.0),
                                           "ball_velocity_mps": (0.2, 0.0), "params": params})
    errors = []
    for _ in range(25):
        obs, _, _, _, info = env.step(np.zeros(2))
        errors.append(float(obs[0]) - float(info["position_world_m"][0]))
    return float(np.mean(errors[-10:]))


def test_the_estimator_assumes_its_own_latency_not_the_true_one(env):
    assert env.config.assumed_latency_s == pytest.approx(0.04)
    matched = _position_error(env, 0.04)
    late = _position_error(env, 0.06)
    early = _position_error(env, 0.02)
    # Predicting ahead by the assumed 40 ms: exact when the camera's latency is 40 ms, 20 ms of
    # motion short (≈ 4 mm at 0.2 m/s) when it is 60 ms, 20 ms too far when it is 20 ms.
    assert abs(matched) < 1e-3
    assert late == pytest.approx(-0.2 * 0.02, abs=1.5e-3)
    assert early == pytest.approx(+0.2 * 0.02, abs=1.5e-3)


def test_randomised_latency_straddles_the_assumed_one():
    config = make_config("rig")
    lo, hi = config.randomization.observation_latency_s
    assert lo < config.assumed_latency_s < hi


def test_servo_ranges_leave_the_other_draws_unchanged():
    """The servo values come from a jumped stream: every other value, and the generator's state
    after the draw (which the start uses), are the same whatever the servo ranges are."""
    nominal = make_config("rig").physics
    a_rng, b_rng = np.random.default_rng(5), np.random.default_rng(5)
    a = sample_episode_params(a_rng, RandomizationConfig(), nominal)
    b = sample_episode_params(b_rng, replace(RandomizationConfig(), servo_deadband_rad=(0.0, 0.0),
                                             servo_quantum_rad=(0.0, 0.0)), nominal)
    assert a.servo_deadband_rad > 0 and b.servo_deadband_rad == 0
    assert replace(a, servo_deadband_rad=0.0, servo_quantum_rad=0.0) == b
    assert a_rng.random() == b_rng.random()


def test_seed_preset_has_ideal_servos():
    r = make_config("seed").randomization
    assert r.servo_deadband_rad == (0.0, 0.0) and r.servo_quantum_rad == (0.0, 0.0)


def test_an_oracle_that_waits_for_the_first_frame_saves_fewer_starts():
    from ballplate.sim.scenarios import brake_feasible, first_action_s, make_scenarios

    scenarios = make_scenarios("hard", 12, seed=0)
    config = scenarios.config
    for sc in scenarios:
        p = sc.options["params"]
        wait = first_action_s(sc, config)
        assert wait >= p["camera_phase_s"] + p["observation_latency_s"] + p["action_delay_s"]
        assert wait < p["camera_phase_s"] + p["observation_latency_s"] + p["action_delay_s"] + 0.02
    at_once = [brake_feasible(sc, config) for sc in scenarios]
    waiting = [brake_feasible(sc, config, start_delay_s=first_action_s(sc, config))
               for sc in scenarios]
    # Waiting never saves a start that acting at once loses, and loses some it saves.
    assert all(a or not w for a, w in zip(at_once, waiting, strict=True))
    late = [brake_feasible(sc, config, start_delay_s=0.5) for sc in scenarios]
    assert sum(late) < sum(at_once)


def test_drop_penalty_is_paid_once_when_the_ball_leaves():
    env = BallPlateEnv(preset="nominal", reward={"drop_penalty": 5.0})
    try:
        env.reset(seed=0, options={"ball_xy_m": (0.13, 0.0), "ball_velocity_mps": (0.3, 0.0)})
        rewards = []
        for _ in range(100):
            _, reward, terminated, _, info = env.step(np.zeros(2))
            rewards.append(info["reward_drop"])
            if terminated:
                break
        assert terminated and rewards[-1] == -5.0 and all(r == 0.0 for r in rewards[:-1])
    finally:
        env.close()
