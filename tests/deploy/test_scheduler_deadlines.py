"""The deadline scheduler keeps to its time grid and counts overruns instead of drifting."""

from __future__ import annotations

import pytest

from ballplate.deploy.scheduler import DeadlineScheduler


class FakeClock:
    """A clock the test advances; sleep advances it exactly."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += dt


def test_cycles_land_on_the_grid_without_drift() -> None:
    clock = FakeClock()
    sched = DeadlineScheduler(0.01, clock=clock, sleep=clock.sleep, spin_s=0.0)
    t0 = sched.start()
    starts = []
    for _ in range(1000):
        starts.append(sched.wait())
        clock.now += 0.003  # work
    assert starts[-1] == pytest.approx(t0 + 1000 * 0.01, abs=1e-9)
    assert sched.stats.deadline_misses == 0


def test_overrun_is_counted_and_grid_is_kept() -> None:
    clock = FakeClock()
    sched = DeadlineScheduler(0.01, clock=clock, sleep=clock.sleep, spin_s=0.0)
    t0 = sched.start()
    sched.wait()
    clock.now += 0.035  # one cycle's work overruns by 2.5 periods
    late = sched.wait()
    assert sched.stats.deadline_misses == 1
    assert sched.stats.skipped_periods == 2
    assert late == pytest.approx(t0 + 0.045)
    nxt = sched.wait()
    assert nxt == pytest.approx(t0 + 0.05)  # back on the grid


def test_rejects_bad_period() -> None:
    with pytest.raises(ValueError, match="period_s"):
        DeadlineScheduler(0.0)
