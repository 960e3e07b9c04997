"""The demo's sim-to-"real" comparison: each ball of the loop scored with the evaluation's
definitions (:mod:`ballplate.sim.scoring`), the same starts run in pure simulation
(``ballplate-eval``'s harness), and the two outcomes paired ball by ball."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ballplate.deploy.runtime import PolicySpec
    from ballplate.sim.scenarios import ScenarioSet

__all__ = ["paired_outcomes", "score_ball", "sim_episodes"]


def score_ball(t_s: np.ndarray, distance_m: np.ndarray, t0_s: float, period_s: float,
               episode_s: float, dropped: bool) -> dict[str, Any]:
    """Score one ball from the true distances sampled at cycle times ``t_s`` with
    :func:`ballplate.sim.scoring.score_episode`, on the simulator's control grid: the distance is
    interpolated at ``t0_s + k · period_s`` (k = 1 … episode_s / period_s), so late or missing
    cycles neither shorten nor lengthen the episode. It counts as complete only when a sample
    reaches the episode's end."""
    from ballplate.sim.scoring import score_episode

    t, dist = np.asarray(t_s, float), np.asarray(distance_m, float)
    grid = t0_s + period_s * np.arange(1, int(round(episode_s / period_s)) + 1)
    d = np.interp(grid[grid <= t[-1] + 1e-9], t, dist) if t.size else np.zeros(0)
    complete = bool(t.size and d.size == grid.size)
    score = score_episode(d, period_s, dropped=dropped, complete=complete)
    return {"dropped": bool(dropped), "success": score.success,
            "settle_2cm_s": score.settle_2cm_s, "settle_5mm_s": score.settle_5mm_s,
            "final_distance_m": float(d[-1]) if d.size else None}


def sim_episodes(policy: PolicySpec, starts: ScenarioSet) -> list[dict[str, Any]]:
    """The same controller on the same starts in pure simulation: one result per ball, in the
    demo's order (``index``, ``edge``, ``dropped``, ``success``, ``settle_2cm_s``)."""
    from ballplate.sim.evaluate import evaluate

    # The same starts at the controller's own rate (a pid/lqr run at --period-ms 10 is 100 Hz).
    config = replace(starts.config, control_hz=1.0 / policy.period_s)
    result = evaluate(policy.controller, replace(starts, config=config), progress=False,
                      check_feasibility=False)
    return [{"index": e.index, "edge": bool(e.edge), "dropped": bool(e.dropped),
             "success": bool(e.success), "settle_2cm_s": e.settle_2cm_s}
            for e in result.episode_results]


def paired_outcomes(loop: list[dict[str, Any]], sim: list[dict[str, Any]]) -> dict[str, int]:
    """Success in the loop against success in simulation, ball by ball (same starts).

    Raises:
        ValueError: the two lists are not of the same length.
    """
    if len(loop) != len(sim):
        raise ValueError(f"paired outcomes need one simulation result per ball: "
                         f"{len(loop)} balls, {len(sim)} simulated")
    pairs = [(a["success"], b["success"]) for a, b in zip(loop, sim, strict=True)]
    return {"both": sum(a and b for a, b in pairs),
            "loop_only": sum(a and not b for a, b in pairs),
            "sim_only": sum(b and not a for a, b in pairs),
            "neither": sum(not (a or b) for a, b in pairs)}
