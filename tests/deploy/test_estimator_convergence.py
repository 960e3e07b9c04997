"""The ball state estimator: convergence, dropouts, outliers, restart, prediction ahead."""

from __future__ import annotations

import numpy as np
import pytest

from ballplate.estimator import BallStateEstimator, EstimatorConfig
from ballplate.observation import ObservationBuilder, rolling_acceleration


def test_converges_to_the_velocity_of_a_rolling_ball() -> None:
    rng = np.random.default_rng(0)
    est = BallStateEstimator()
    v = np.array([0.12, -0.07])
    for k in range(100):
        t = k * 0.01
        state = est.update(t, np.array([0.02, 0.01]) + v * t + rng.normal(0, 1e-3, 2))
    assert state.velocity_mps == pytest.approx(v, abs=0.02)
    assert state.position_m == pytest.approx(np.array([0.02, 0.01]) + v * 0.99, abs=1.5e-3)
    assert not state.lost and est.accepted == 100


def test_acceleration_input_removes_the_lag_on_a_tilted_plate() -> None:
    tilt = (0.0, 0.1)
    a = rolling_acceleration(*tilt)
    with_input, without = BallStateEstimator(), BallStateEstimator()
    for k in range(60):
        t = k * 0.01
        z = 0.5 * a * t * t
        s1 = with_input.update(t, z, a)
        s2 = without.update(t, z)
    true_v = a * 0.59
    assert np.linalg.norm(s1.velocity_mps - true_v) < 0.2 * np.linalg.norm(s2.velocity_mps
                                                                            - true_v)


def test_dropouts_are_bridged_by_prediction_then_reported_lost() -> None:
    est = BallStateEstimator(EstimatorConfig(max_dropout_s=0.1))
    for k in range(30):
        est.update(k * 0.01, np.array([0.1 * k * 0.01, 0.0]))
    mid = est.update(0.35, None)
    assert not mid.lost and mid.position_m[0] == pytest.approx(0.035, abs=2e-3)
    late = est.update(0.45, None)
    assert late.lost and est.missing == 2
    assert late.position_std_m > mid.position_std_m
    back = est.update(0.46, np.array([0.046, 0.0]))
    assert not back.lost


def test_outliers_are_rejected_and_a_moved_ball_is_reacquired() -> None:
    est = BallStateEstimator(EstimatorConfig(reacquire_after=3))
    for k in range(20):
        est.update(k * 0.01, np.zeros(2))
    spike = est.update(0.20, np.array([0.1, 0.1]))
    assert est.rejected == 1 and np.linalg.norm(spike.position_m) < 1e-3
    est.update(0.21, np.array([0.1, 0.1]))
    moved = est.update(0.22, np.array([0.1, 0.1]))
    assert moved.position_m == pytest.approx([0.1, 0.1])
    assert est.update(0.23, np.array([np.nan, 0.0])).position_m == pytest.approx([0.1, 0.1])


def test_prediction_ahead_by_the_latency() -> None:
    builder = ObservationBuilder(ball_radius_m=0.02)
    v = np.array([0.2, 0.0])
    for k in range(50):
        builder.update(k * 0.01, v * k * 0.01, (0.0, 0.0))
    now = builder.observation(0.49, (0.0, 0.0))
    ahead = builder.observation(0.49 + 0.03, (0.0, 0.0))
    assert ahead[0] - now[0] == pytest.approx(0.2 * 0.03, rel=0.1)
    assert ahead[3] == pytest.approx(0.2, abs=0.02)


def test_time_going_backwards_and_bad_configs_raise() -> None:
    est = BallStateEstimator()
    est.update(1.0, np.zeros(2))
    with pytest.raises(ValueError, match="backwards"):
        est.update(0.5, np.zeros(2))
    with pytest.raises(ValueError, match="gate_sigma"):
        EstimatorConfig(gate_sigma=0.0)
    assert BallStateEstimator().state(1.0).lost
