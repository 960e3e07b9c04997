"""How an episode is scored: the evaluation's definitions, from the ball's distance series.

``d`` is the distance of the ball centre from the plate centre, one sample per control period,
the first one period after the episode's start. From it:

* settle time to r: the earliest time after which d < r holds at every sample up to the end;
  undefined (None) when d ≥ r at the end;
* success: not dropped, the episode ran to its end, and d < 2 cm at every sample of the final
  second;
* steady-state RMS error: RMS of d over the final 2 s.

``ballplate-eval`` (:func:`ballplate.sim.evaluate.run_episodes`) scores the simulator's episodes
with it, and ``ballplate-demo`` the balls of the deploy loop, so a success means the same in both.
Pure numpy: importable without pybullet or gymnasium.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FINE_RADIUS_M", "STEADY_WINDOW_S", "SUCCESS_RADIUS_M", "SUCCESS_WINDOW_S",
           "EpisodeScore", "score_episode", "settle_time", "steady_rms", "window_steps"]

SUCCESS_RADIUS_M = 0.02
"""A successful ball stays within this distance of the centre over the final second (m)."""
FINE_RADIUS_M = 0.005
"""The radius of the fine settle time (m)."""
SUCCESS_WINDOW_S = 1.0
"""The final stretch of an episode that success is judged over (s)."""
STEADY_WINDOW_S = 2.0
"""The final stretch of an episode that the steady-state RMS error is taken over (s)."""


@dataclass(frozen=True)
class EpisodeScore:
    """An episode's figures from its distance series."""

    success: bool
    """Not dropped, complete, and within 2 cm over the final second."""
    settle_2cm_s: float | None
    """Settle time to 2 cm (s); None when dropped or not settled."""
    settle_5mm_s: float | None
    """Settle time to 5 mm (s); None when dropped or not settled."""
    steady_rms_m: float | None
    """RMS distance over the final 2 s (m); None when dropped or there is no sample."""


def window_steps(window_s: float, period_s: float) -> int:
    """Control steps in a final window of ``window_s`` seconds at ``period_s``."""
    return int(round(window_s / period_s))


def settle_time(d: np.ndarray, radius: float, period_s: float) -> float | None:
    """Time after which ``d`` (one distance per period) stays below ``radius``; None if never."""
    outside = np.flatnonzero(d >= radius)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == d.size - 1:
        return None
    return (last + 1) * period_s


def steady_rms(d: np.ndarray, period_s: float) -> float | None:
    """RMS of ``d`` over the final :data:`STEADY_WINDOW_S`; None for an empty series."""
    if d.size == 0:
        return None
    return float(np.sqrt(np.mean(d[-window_steps(STEADY_WINDOW_S, period_s):] ** 2)))


def score_episode(d: np.ndarray, period_s: float, *, dropped: bool,
                  complete: bool) -> EpisodeScore:
    """Score one episode from its distance series ``d`` (one sample per ``period_s``).

    ``dropped``: the ball left the plate; ``complete``: ``d`` reaches the episode's end (an
    episode cut short cannot succeed).
    """
    d = np.asarray(d, dtype=float)
    final = d[-window_steps(SUCCESS_WINDOW_S, period_s):]
    success = bool(not dropped and complete and np.all(final < SUCCESS_RADIUS_M))
    if dropped:
        return EpisodeScore(success, None, None, None)
    return EpisodeScore(success, settle_time(d, SUCCESS_RADIUS_M, period_s),
                        settle_time(d, FINE_RADIUS_M, period_s), steady_rms(d, period_s))
