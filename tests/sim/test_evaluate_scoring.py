"""The evaluation's scoring (``ballplate.sim.scoring``): its definitions on hand-made distance
series, and that it imports without the simulator."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ballplate.sim.scoring import (
    FINE_RADIUS_M,
    SUCCESS_RADIUS_M,
    score_episode,
    steady_rms,
)


def test_success_needs_the_whole_final_second_inside_2cm() -> None:
    period = 0.02
    d = np.full(500, 0.01)
    assert score_episode(d, period, dropped=False, complete=True).success
    d[-50] = SUCCESS_RADIUS_M  # the first sample of the final second, on the radius
    assert not score_episode(d, period, dropped=False, complete=True).success
    d[-50], d[-51] = 0.01, 0.03  # just before the final second: still a success
    score = score_episode(d, period, dropped=False, complete=True)
    assert score.success and score.settle_2cm_s == pytest.approx(450 * period)


def test_an_incomplete_or_dropped_episode_is_no_success() -> None:
    d = np.full(100, 0.001)
    assert not score_episode(d, 0.02, dropped=False, complete=False).success
    dropped = score_episode(d, 0.02, dropped=True, complete=True)
    assert dropped == type(dropped)(False, None, None, None)


def test_settle_times_and_steady_rms() -> None:
    period = 0.1
    d = np.array([0.05, 0.03, 0.01, 0.004, 0.003, 0.003])
    score = score_episode(d, period, dropped=False, complete=True)
    assert score.settle_2cm_s == pytest.approx(0.2)
    assert score.settle_5mm_s == pytest.approx(0.3)
    assert score.steady_rms_m == pytest.approx(np.sqrt(np.mean(d[-20:] ** 2)))
    assert score_episode(np.append(d, FINE_RADIUS_M), period, dropped=False,
                         complete=True).settle_5mm_s is None
    assert steady_rms(np.zeros(0), period) is None


def test_scoring_imports_without_the_simulator() -> None:
    code = ("import sys; sys.modules['pybullet'] = None; sys.modules['gymnasium'] = None\n"
            "import ballplate.sim.scoring\n"
            "bad = [m for m in ('pybullet', 'gymnasium', 'torch') if sys.modules.get(m)]\n"
            "sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr


def test_savable_starts_are_the_honest_oracles_and_the_optimistic_count_is_kept() -> None:
    # Issue 24: a start is savable when the braking oracle that waits for the first camera frame
    # saves it; the old (optimistic, from t = 0) count stays beside it. No controller keeps a
    # ball the honest oracle calls lost, and the table shows both columns.
    from ballplate.controllers import make_controller
    from ballplate.sim.evaluate import evaluate

    result = evaluate(make_controller("lqr"), "edge", episodes=8, seed=3, progress=False)
    assert result.feasible is not None and result.feasible_optimistic is not None
    assert result.feasible <= result.feasible_optimistic
    for episode in result.episode_results:
        assert episode.feasible is not None and episode.feasible_optimistic is not None
        if episode.success:
            assert episode.feasible, f"edge start {episode.index} kept but called lost"
    table = result.table()
    assert "| savable: success | optimistic-oracle savable: success |" in table
    assert f"{result.feasible}/8:" in table and f"{result.feasible_optimistic}/8:" in table
