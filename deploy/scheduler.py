"""Fixed-rate cycle scheduling that counts deadline misses instead of drifting."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ballplate.validation import require_range

__all__ = ["DeadlineScheduler", "SchedulerStats"]


@dataclass
class SchedulerStats:
    """What the scheduler saw over a run."""

    cycles: int = 0
    """Cycles started."""
    deadline_misses: int = 0
    """Cycles whose work overran into the next period."""
    skipped_periods: int = 0
    """Whole periods dropped to catch up after an overrun."""
    lateness_s: list[float] = field(default_factory=list)
    """How late each cycle started relative to its deadline (seconds, >= 0)."""


class DeadlineScheduler:
    """Wakes at ``t0 + k * period_s`` for k = 1, 2, ...

    The next deadline is computed from the start time, never from "now + period", so sleep
    overshoot does not accumulate into drift. When a cycle overruns, the missed deadlines are
    counted and skipped (the loop resumes on the grid rather than firing a burst of late cycles).
    """

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 spin_s: float = 0.0005) -> None:
        require_range("", "period_s", period_s, lo=0, lo_open=True, unit="s")
        self.period_s = float(period_s)
        self._clock = clock
        self._sleep = sleep
        self._spin_s = spin_s
        self._t0: float | None = None
        self._k = 0
        self.stats = SchedulerStats()

    def start(self) -> float:
        """Set the time grid's origin to now and return it."""
        self._t0 = self._clock()
        self._k = 0
        return self._t0

    @property
    def next_deadline(self) -> float:
        """Absolute time (scheduler clock) of the next cycle start."""
        if self._t0 is None:
            raise RuntimeError("DeadlineScheduler.start() must be called before waiting")
        return self._t0 + (self._k + 1) * self.period_s

    def wait(self) -> float:
        """Sleep until the next deadline; return the time the cycle starts.

        If the deadline has already passed (the previous cycle overran), the cycle counts as a
        miss and starts at once, and the grid moves on to the first deadline still ahead.
        """
        deadline = self.next_deadline
        now = self._clock()
        if now > deadline:
            self.stats.deadline_misses += 1
            assert self._t0 is not None
            k_now = int((now - self._t0) // self.period_s)
            self.stats.skipped_periods += max(0, k_now - (self._k + 1))
            self._k = k_now
            self.stats.cycles += 1
            self.stats.lateness_s.append(now - deadline)
            return now
        # Sleep most of the way, then spin: time.sleep overshoots by ~0.1 ms on Linux.
        remaining = deadline - now
        if remaining > self._spin_s:
            self._sleep(remaining - self._spin_s)
        while self._clock() < deadline:
            pass
        self._k += 1
        start = self._clock()
        self.stats.cycles += 1
        self.stats.lateness_s.append(start - deadline)
        return start
