"""Evaluation harness: run a controller on a seeded scenario set and measure it.

Library use (the trainer's periodic held-out evaluation calls this)::

    from ballplate.sim.evaluate import evaluate
    result = evaluate(controller, "edge", episodes=100, seed=0, preset="rig")
    print(result.table())

The command ``ballplate-eval`` (:mod:`ballplate.training.evaluate`, which also loads the policy
files) prints a table of these results and writes them with :func:`save_figures`.

Metrics, per episode, from the true ball state (d = distance of the ball centre from the plate
centre, sampled at every control step); the first four are :mod:`ballplate.sim.scoring`'s, which
``ballplate-demo`` scores its balls with too:

* dropped: the ball left the plate (the episode terminated).
* settle time to r: the earliest time after which d < r holds at every step up to the end of the
  episode; undefined when dropped or when d ≥ r at the end.
* success: not dropped, and d < 2 cm at every step of the final second.
* steady-state RMS error: RMS of d over the final 2 s (episodes that were not dropped).
* control effort: mean tilt rate commanded, Σ(|Δθx| + |Δθy|) / episode time (rad/s).
* return: sum of rewards.

Set figures: success and drop rate over all episodes; median settle times over the episodes where
they are defined (with the fraction that settled); mean steady-state RMS; mean effort; return mean
and standard deviation. For the ``edge`` and ``hard`` sets the harness also counts the starts a
braking oracle can save (:func:`ballplate.sim.scenarios.brake_feasible`) and the success rate on
those: a start is *savable* when the honest oracle saves it, one that waits like every controller
for the first camera frame (:func:`ballplate.sim.scenarios.first_action_s`); the optimistic
oracle's count (acting from t = 0, the definition before issue 24) is kept beside it as
``feasible_optimistic``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ballplate.atomic import save_figure_atomic
from ballplate.sim.config import EnvConfig
from ballplate.sim.scenarios import (
    Scenario,
    ScenarioSet,
    brake_feasible,
    first_action_s,
    make_scenarios,
)
from ballplate.sim.scoring import (
    FINE_RADIUS_M,
    STEADY_WINDOW_S,
    SUCCESS_RADIUS_M,
    SUCCESS_WINDOW_S,
    score_episode,
    settle_time,
)

__all__ = ["FINE_RADIUS_M", "STEADY_WINDOW_S", "SUCCESS_RADIUS_M", "SUCCESS_WINDOW_S",
           "EpisodeResult", "EvalResult", "EvaluationError", "aggregate", "evaluate",
           "format_table", "result_stem", "run_episodes", "save_figures", "settle_time", "slug"]


class EvaluationError(RuntimeError):
    """A controller could not be loaded or an evaluation could not run."""


@dataclass
class EpisodeResult:
    """What one episode measured."""

    index: int
    """Scenario index in its set."""
    seed: int
    """Scenario seed."""
    edge: bool
    """Edge start."""
    feasible: bool | None
    """The honest braking oracle saves this start: it waits, like every controller, for the
    first camera frame (:func:`~ballplate.sim.scenarios.first_action_s`) (None: not checked)."""
    steps: int
    """Control steps run."""
    dropped: bool
    """The ball left the plate."""
    success: bool
    """Not dropped and within 2 cm over the final second."""
    settle_2cm_s: float | None
    """Settle time to 2 cm (s), None when undefined."""
    settle_5mm_s: float | None
    """Settle time to 5 mm (s), None when undefined."""
    steady_rms_m: float | None
    """RMS distance over the final 2 s (m), None when dropped."""
    effort_radps: float
    """Mean commanded tilt rate (rad/s)."""
    episode_return: float
    """Sum of rewards."""
    feasible_optimistic: bool | None = None
    """The optimistic braking oracle (acting from t = 0, before any frame) saves this start: the
    definition of "savable" before issue 24, kept for comparison (None: not checked)."""


@dataclass
class EvalResult:
    """A controller's figures on one scenario set."""

    controller: str
    """Controller name or policy path."""
    scenario_set: str
    """Scenario set name."""
    preset: str
    """Environment preset."""
    seed: int
    """Scenario seed."""
    episodes: int
    """Episodes run."""
    success_rate: float
    """Fraction of successful episodes."""
    drop_rate: float
    """Fraction of dropped episodes."""
    median_settle_2cm_s: float | None
    """Median settle time to 2 cm over the episodes that settled (s)."""
    settled_2cm_rate: float
    """Fraction of episodes that settled to 2 cm."""
    median_settle_5mm_s: float | None
    """Median settle time to 5 mm over the episodes that settled (s)."""
    settled_5mm_rate: float
    """Fraction of episodes that settled to 5 mm."""
    steady_rms_m: float | None
    """Mean steady-state RMS error over the episodes not dropped (m)."""
    effort_radps: float
    """Mean commanded tilt rate (rad/s)."""
    return_mean: float
    """Mean return."""
    return_std: float
    """Standard deviation of the return."""
    feasible: int | None
    """Savable starts: those the honest braking oracle saves, waiting like every controller for
    the first camera frame (None: not checked)."""
    success_rate_feasible: float | None
    """Success rate on the savable starts."""
    feasible_optimistic: int | None = None
    """Starts the optimistic oracle (acting from t = 0) saves: the old definition of savable."""
    success_rate_feasible_optimistic: float | None = None
    """Success rate on those starts (the old ``success_rate_feasible``)."""
    episode_results: list[EpisodeResult] = field(default_factory=list, repr=False)
    """Per-episode figures."""
    trajectories: list[dict[str, list[float]]] = field(default_factory=list, repr=False)
    """True plate-frame paths of the first episodes: t_s, x_m, y_m, d_m."""

    def summary(self) -> dict[str, Any]:
        """The set figures without per-episode data."""
        out = asdict(self)
        out.pop("episode_results")
        out.pop("trajectories")
        return out

    def to_dict(self) -> dict[str, Any]:
        """Everything, JSON-ready."""
        out = self.summary()
        out["episode_results"] = [asdict(e) for e in self.episode_results]
        out["trajectories"] = self.trajectories
        out["definitions"] = {
            "success": f"not dropped and d < {SUCCESS_RADIUS_M} m at every step of the final "
                       f"{SUCCESS_WINDOW_S} s",
            "settle_time": "earliest time after which d < r at every step to the episode end",
            "steady_rms_m": f"RMS of d over the final {STEADY_WINDOW_S} s, episodes not dropped",
            "effort_radps": "sum of |dtheta_x| + |dtheta_y| over the episode / episode time",
        }
        return out

    def table(self) -> str:
        """A one-set table (see :func:`format_table` for several)."""
        return format_table([self])


def _fmt(value: float | None, scale: float = 1.0, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value * scale:.{digits}f}"


def format_table(results: list[EvalResult]) -> str:
    """A Markdown table, one row per result.

    "savable" counts the starts the honest braking oracle saves (it waits for the first camera
    frame, as every controller does); the last column is the optimistic oracle's (acting from
    t = 0), the definition before issue 24, for comparison."""
    head = ("| controller | set | success | drop | settle 2 cm (s) | settle 5 mm (s) | "
            "steady RMS (mm) | effort (rad/s) | return mean ± std | savable: success | "
            "optimistic-oracle savable: success |")
    rule = "|" + "---|" * 11
    rows = [head, rule]

    def savable(count: int | None, rate: float | None, episodes: int) -> str:
        return "—" if count is None else f"{count}/{episodes}: {_fmt(rate, 100, 0)} %"

    for r in results:
        feasible = (savable(r.feasible, r.success_rate_feasible, r.episodes) + " | "
                    + savable(r.feasible_optimistic, r.success_rate_feasible_optimistic,
                              r.episodes))
        rows.append(
            f"| {r.controller} | {r.scenario_set} | {r.success_rate * 100:.0f} % | "
            f"{r.drop_rate * 100:.0f} % | {_fmt(r.median_settle_2cm_s)} "
            f"({r.settled_2cm_rate * 100:.0f} %) | {_fmt(r.median_settle_5mm_s)} "
            f"({r.settled_5mm_rate * 100:.0f} %) | {_fmt(r.steady_rms_m, 1000)} | "
            f"{r.effort_radps:.3f} | {r.return_mean:.1f} ± {r.return_std:.1f} | {feasible} |")
    return "\n".join(rows)


def evaluate(controller: Any, scenario_set: str | ScenarioSet, episodes: int = 100,
             seed: int = 0, preset: str = "rig", progress: bool = True,
             name: str | None = None, check_feasibility: bool | None = None,
             keep_trajectories: int = 10) -> EvalResult:
    """Run ``controller`` (``reset()`` / ``act(obs)``) on every scenario of a set.

    ``scenario_set`` is a set name (drawn with ``episodes``, ``seed``, ``preset``) or a ready
    :class:`~ballplate.sim.scenarios.ScenarioSet`. ``check_feasibility`` runs the braking oracle on
    each
    start (default: for the ``edge`` and ``hard`` sets).
    """
    if isinstance(scenario_set, str):
        scenario_set = make_scenarios(scenario_set, episodes, seed, preset)
    _check_rig(controller, scenario_set)
    if check_feasibility is None:
        check_feasibility = default_feasibility(scenario_set)
    label = name or getattr(controller, "name", None) or type(controller).__name__
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(scenario_set), desc=f"{label} on {scenario_set.name}", unit="ep",
                   file=sys.stderr)
    try:
        results, trajectories = run_episodes(
            controller, scenario_set.config, scenario_set.scenarios,
            check_feasibility=check_feasibility, keep_trajectories=keep_trajectories,
            on_episode=None if bar is None else lambda: bar.update(1))
    finally:
        if bar is not None:
            bar.close()
    return aggregate(label, scenario_set, results, trajectories)


def _check_rig(controller: Any, scenario_set: ScenarioSet) -> None:
    """Refuse a classical controller made for another rig than the set's (an LQR's gain is the
    rig's rate, ball and limits).

    Raises:
        EvaluationError: one line naming both rigs.
    """
    from ballplate.controllers import RigMismatchError, check_controller_rig
    from ballplate.rigs import RigError
    from ballplate.sim.presets import PRESET_RIGS, resolve_rig

    config = scenario_set.config
    try:
        rig = config.rig or resolve_rig(PRESET_RIGS.get(config.preset, config.preset))
    except RigError:
        return  # a square two-servo rig file's config keeps no rig: nothing to compare
    if rig is None:
        return
    # The moab-task set loses the ball nearer the centre than the rig does: the same rig.
    plate = rig.plate
    if scenario_set.name == "moab-task":
        from dataclasses import replace

        rig = replace(rig, plate=replace(plate, ball_lost_beyond_m=plate.size_m))
    try:
        check_controller_rig(controller, rig.name, rig.content_hash())
    except RigMismatchError as exc:
        raise EvaluationError(str(exc)) from exc


def default_feasibility(scenario_set: ScenarioSet) -> bool:
    """Whether an evaluation checks its starts with the braking oracle by default."""
    return scenario_set.name in ("edge", "hard")


def run_episodes(controller: Any, config: EnvConfig, scenarios: Sequence[Scenario], *,
                 check_feasibility: bool, keep_trajectories: int = 10,
                 on_episode: Callable[[], None] | None = None,
                 ) -> tuple[list[EpisodeResult], list[dict[str, Any]]]:
    """Run ``controller`` on ``scenarios`` in one environment built from ``config``.

    Each episode depends only on its scenario (``env.reset(seed, options)`` and
    ``controller.reset()`` before it), never on the episodes before it, so any split of a set
    into parts gives the same per-episode results: ``ballplate.training.distributed`` runs the parts
    on Ray workers. Trajectories are kept for scenarios whose ``index`` is below
    ``keep_trajectories``; ``on_episode`` is called after each episode (a progress bar).
    """
    from ballplate.sim.env import BallPlateEnv

    env = BallPlateEnv(config=config)
    period = config.control_period_s
    max_steps = config.max_episode_steps
    results: list[EpisodeResult] = []
    trajectories: list[dict[str, Any]] = []
    try:
        for sc in scenarios:
            feasible = _feasible(sc, config, honest=True) if check_feasibility else None
            optimistic = _feasible(sc, config, honest=False) if check_feasibility else None
            obs, info = env.reset(seed=sc.seed, options=sc.options)
            controller.reset()
            d = np.empty(max_steps)
            keep = sc.index < keep_trajectories
            xs: list[float] = []
            ys: list[float] = []
            total, effort, n = 0.0, 0.0, 0
            terminated = False
            for n in range(1, max_steps + 1):  # noqa: B007 - n is read after the loop
                action = np.asarray(controller.act(obs), dtype=np.float64).reshape(2)
                obs, reward, terminated, truncated, info = env.step(action)
                total += reward
                effort += abs(action[0]) + abs(action[1])
                d[n - 1] = info["distance_m"]
                if keep:
                    xs.append(float(info["position_plate_m"][0]))
                    ys.append(float(info["position_plate_m"][1]))
                if terminated or truncated:
                    break
            d = d[:n]
            dropped = bool(terminated)
            score = score_episode(d, period, dropped=dropped, complete=n >= max_steps)
            results.append(EpisodeResult(
                index=sc.index, seed=sc.seed, edge=sc.edge, feasible=feasible, steps=n,
                dropped=dropped, success=score.success, settle_2cm_s=score.settle_2cm_s,
                settle_5mm_s=score.settle_5mm_s, steady_rms_m=score.steady_rms_m,
                effort_radps=effort / (n * period), episode_return=float(total),
                feasible_optimistic=optimistic))
            if keep:
                t = (np.arange(1, n + 1) * period).round(4).tolist()
                trajectories.append({"index": sc.index, "t_s": t, "x_m": xs, "y_m": ys,
                                     "d_m": d.tolist(), "dropped": dropped})
            if on_episode is not None:
                on_episode()
    finally:
        env.close()
    return results, trajectories


_FEASIBLE_CACHE: dict[tuple[str, str, bool], bool] = {}


def _feasible(scenario: Scenario, config: EnvConfig, honest: bool) -> bool:
    """brake_feasible, honest (waiting for the first frame, :func:`first_action_s`) or
    optimistic (from t = 0), remembered per configuration and start (repeated evaluations reuse
    it)."""
    key = (config.config_hash(), json.dumps(scenario.options, sort_keys=True), honest)
    if key not in _FEASIBLE_CACHE:
        delay = first_action_s(scenario, config) if honest else 0.0
        _FEASIBLE_CACHE[key] = brake_feasible(scenario, config, start_delay_s=delay)
    return _FEASIBLE_CACHE[key]


def aggregate(label: str, scenario_set: ScenarioSet, results: list[EpisodeResult],
              trajectories: list[dict[str, Any]]) -> EvalResult:
    """The set figures of ``results`` (episodes of ``scenario_set``, in any order)."""
    results = sorted(results, key=lambda r: r.index)
    trajectories = sorted(trajectories, key=lambda t: t["index"])
    n = len(results)
    returns = np.array([r.episode_return for r in results])

    def median(values: list[float | None]) -> float | None:
        defined = [v for v in values if v is not None]
        return float(np.median(defined)) if defined else None

    s2 = [r.settle_2cm_s for r in results]
    s5 = [r.settle_5mm_s for r in results]
    rms = [r.steady_rms_m for r in results if r.steady_rms_m is not None]
    checked = [r for r in results if r.feasible is not None]
    feasible = [r for r in checked if r.feasible]
    optimistic = [r for r in results if r.feasible_optimistic]
    return EvalResult(
        controller=label, scenario_set=scenario_set.name, preset=scenario_set.preset,
        seed=scenario_set.seed, episodes=n,
        success_rate=sum(r.success for r in results) / n,
        drop_rate=sum(r.dropped for r in results) / n,
        median_settle_2cm_s=median(s2), settled_2cm_rate=sum(v is not None for v in s2) / n,
        median_settle_5mm_s=median(s5), settled_5mm_rate=sum(v is not None for v in s5) / n,
        steady_rms_m=float(np.mean(rms)) if rms else None,
        effort_radps=float(np.mean([r.effort_radps for r in results])),
        return_mean=float(returns.mean()), return_std=float(returns.std()),
        feasible=len(feasible) if checked else None,
        success_rate_feasible=(sum(r.success for r in feasible) / len(feasible)
                               if feasible else None),
        feasible_optimistic=len(optimistic) if checked else None,
        success_rate_feasible_optimistic=(sum(r.success for r in optimistic) / len(optimistic)
                                          if optimistic else None),
        episode_results=results, trajectories=trajectories)


# ------------------------------------------------------------------------------- output files
def save_figures(result: EvalResult, out_dir: Path, half_size_m: float) -> list[Path]:
    """Return histogram and trajectory figures as PNGs (written atomically)."""
    from matplotlib.figure import Figure

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = result_stem(result)
    paths = []

    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    returns = [e.episode_return for e in result.episode_results]
    ax.hist(returns, bins=20, color="tab:blue", edgecolor="white")
    ax.axvline(result.return_mean, color="k", linestyle="--",
               label=f"mean {result.return_mean:.1f}")
    ax.set_xlabel("episode return")
    ax.set_ylabel("episodes")
    ax.set_title(f"{result.controller} on '{result.scenario_set}' ({result.episodes} episodes, "
                 f"seed {result.seed})")
    ax.legend()
    fig.tight_layout()
    paths.append(save_figure_atomic(fig, out_dir / f"{stem}_returns.png"))

    fig = Figure(figsize=(11, 4.5))
    ax1, ax2 = fig.subplots(1, 2)
    for tr in result.trajectories:
        style = "--" if tr["dropped"] else "-"
        ax1.plot(tr["x_m"], tr["y_m"], style, linewidth=1)
        ax1.plot(tr["x_m"][:1], tr["y_m"][:1], "o", markersize=3, color="k")
        ax2.plot(tr["t_s"], np.asarray(tr["d_m"]) * 1000, style, linewidth=1)
    h = half_size_m
    ax1.plot([-h, h, h, -h, -h], [-h, -h, h, h, -h], "k-", linewidth=1.5)
    ax1.set_aspect("equal")
    ax1.set_xlabel("x on plate (m)")
    ax1.set_ylabel("y on plate (m)")
    ax1.set_title("ball paths (dots: starts, dashed: dropped)")
    ax2.axhline(SUCCESS_RADIUS_M * 1000, color="k", linestyle=":", label="2 cm")
    ax2.set_yscale("log")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("distance from centre (mm)")
    ax2.set_title(f"{result.controller} on '{result.scenario_set}'")
    ax2.legend()
    fig.tight_layout()
    paths.append(save_figure_atomic(fig, out_dir / f"{stem}_trajectories.png"))
    return paths


def result_stem(result: EvalResult) -> str:
    """File stem of a result: controller, preset and set, so that no two collide."""
    return f"{slug(result.controller)}_{result.preset}_{result.scenario_set}"


def slug(text: str) -> str:
    """A file-name-safe stem of a controller name or policy path."""
    base = Path(text).stem if ("/" in text or "." in text) else text
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in base)
