"""The demo's bookkeeping of the sim-to-"real" comparison: the device gets each scenario's
physics, and loop and simulation outcomes are paired ball by ball."""

from __future__ import annotations

import numpy as np
import pytest

from ballplate.simulated.demo import (
    DemoConfig,
    demo_starts,
    device_episode,
    paired_outcomes,
    score_ball,
)


def test_paired_outcomes_count_each_ball_once() -> None:
    loop = [{"success": s} for s in (True, True, False, False, True)]
    sim = [{"success": s} for s in (True, False, True, False, True)]
    assert paired_outcomes(loop, sim) == {"both": 2, "loop_only": 1, "sim_only": 1,
                                          "neither": 1}
    with pytest.raises(ValueError, match="one simulation result per ball"):
        paired_outcomes(loop, sim[:3])


def test_device_gets_the_physics_the_simulator_runs_for_the_same_start() -> None:
    pytest.importorskip("pybullet")
    from ballplate.sim.env import BallPlateEnv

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


def _cycles(t0: float, end_s: float, gap_at_s: float | None = None) -> np.ndarray:
    """Cycle times every 20 ms after t0 up to end_s, with one 100 ms stall at gap_at_s."""
    t = t0 + 0.02 * np.arange(1, int(round(end_s / 0.02)) + 1)
    if gap_at_s is not None:
        t = t[(t - t0 <= gap_at_s) | (t - t0 >= gap_at_s + 0.1 - 1e-9)]
    return t


def test_a_stall_over_the_last_cycles_does_not_fail_a_settled_ball() -> None:
    t0 = 1000.0
    t = _cycles(t0, 10.02, gap_at_s=9.92)  # a stall from 9.92 s to 10.02 s
    dist = np.full(t.size, 0.008)
    scored = score_ball(t, dist, t0, 0.02, 10.0, dropped=False)
    assert scored["success"] and scored["settle_2cm_s"] == 0.0
    # ... but an episode whose samples stop short of its end is not complete
    short = t <= t0 + 9.92
    assert not score_ball(t[short], dist[short], t0, 0.02, 10.0, dropped=False)["success"]


def test_scoring_uses_the_final_second_on_the_control_grid() -> None:
    t0 = 5.0
    t = _cycles(t0, 10.0, gap_at_s=4.0)
    dist = np.where(t - t0 < 9.5, 0.01, 0.03)  # leaves the 2 cm disc half a second before the end
    scored = score_ball(t, dist, t0, 0.02, 10.0, dropped=False)
    assert not scored["success"] and scored["settle_2cm_s"] is None
    assert scored["final_distance_m"] == pytest.approx(0.03)
    assert not score_ball(t, np.full(t.size, 0.01), t0, 0.02, 10.0, dropped=True)["success"]


def test_a_ball_scores_as_the_evaluation_scores_the_same_distances() -> None:
    """The demo's score of a distance series on the control grid is ``ballplate-eval``'s."""
    pytest.importorskip("pybullet")
    from ballplate.controllers import make_controller
    from ballplate.sim.evaluate import evaluate

    starts = demo_starts(DemoConfig(episodes=6, scenarios="edge", seed=3))
    result = evaluate(make_controller("lqr"), starts, progress=False, check_feasibility=False)
    period, episode_s = starts.config.control_period_s, starts.config.episode_s
    outcomes = set()
    for e, path in zip(result.episode_results, result.trajectories, strict=True):
        t0 = 50.0
        t = t0 + period * np.arange(1, len(path["d_m"]) + 1)
        scored = score_ball(t, np.asarray(path["d_m"]), t0, period, episode_s, e.dropped)
        assert (scored["success"], scored["settle_2cm_s"], scored["settle_5mm_s"]) == (
            e.success, e.settle_2cm_s, e.settle_5mm_s)
        outcomes.add((e.success, e.dropped))
    assert len(outcomes) > 1  # the set has balls of more than one kind
