"""Seeded scenario sets: identical, fully specified episodes for every controller.

A scenario is a per-episode seed (for the noise, dropout and jitter streams inside the episode)
and a complete ``reset`` options dict (start position and velocity and every episode parameter),
so ``env.reset(seed=s.seed, options=s.options)`` replays it exactly, whoever is in control.

Sets (built on a preset's nominal physics and ranges, ``rig`` by default):

* ``nominal``: no randomisation (every range at its midpoint), ordinary starts.
* ``randomized``: the preset's full randomisation, ordinary starts.
* ``edge``: nominal parameters, every start in the outer quarter of the plate
  (0.75 ≤ max(|x|, |y|) / half size ≤ 0.95) with a speed up to 0.3 m/s in any direction.
* ``hard``: full randomisation, edge starts, and the largest observation latency and noise of
  the ranges.
* ``moab-task``: Project Moab's own domain-randomised task (its Bonsai tutorial 2's last lesson,
  microsoft/moab ``_site/tutorials/2-robustness.md``): the ball anywhere with ``|x|, |y|`` up
  to 0.6 of the plate's radius, up to 0.4 m/s along each axis, the plate pre-tilted up to 0.2
  of the tilt limit about each axis (0.2 of 22° on the Moab), the ball's radius and shell
  (its mass here) ±20 %, the rig's other ranges; the ball is lost beyond 0.9 of the radius.

On a round plate the fractions are of the radius (:func:`~ballplate.sim.randomization.sample_start`:
edge starts in the ring of 0.75 to 0.95 of it); every distance scales with the plate's size.

Some edge starts cannot be saved by any controller: a ball 2 cm from the edge rolling outward at
0.3 m/s crosses it before the plate can tilt back far enough. :func:`brake_feasible` checks a
start with the strongest possible response (an oracle that knows the true state and slews the
plate to the full tilt limit against the outward motion from the first instant); the evaluation
reports how many starts pass it, and the sets are not shrunk to hide the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ballplate.sim.config import EnvConfig
from ballplate.sim.presets import PRESET_RIGS, make_config, resolve_rig
from ballplate.sim.randomization import EpisodeParams, sample_episode_params, sample_start

__all__ = ["MOAB_TASK", "SCENARIO_SETS", "USUAL_SETS", "Scenario", "ScenarioSet",
           "brake_feasible", "first_action_s", "make_scenarios", "moab_task_config"]

SCENARIO_SETS = ("nominal", "randomized", "edge", "hard", "moab-task")
USUAL_SETS = SCENARIO_SETS[:4]
"""The sets every table shows (``ballplate-eval --scenarios all``)."""

MOAB_TASK = {"start_fraction": 0.6, "speed_mps": 0.4, "pre_tilt_fraction": 0.2,
             "ball_scale": (0.8, 1.2), "lost_fraction": 0.9}
"""The ``moab-task`` set's numbers: the lesson's ``initial_x/y`` (±0.6 of the radius),
``initial_vel_x/y`` (±0.4 m/s), ``initial_pitch/roll`` (±0.2 of the tilt limit),
``ball_radius`` and ``ball_shell`` (0.8-1.2 of the ping-pong ball's), and its loss radius."""


@dataclass(frozen=True)
class Scenario:
    """One fully specified episode."""

    index: int
    """Position in its set."""
    seed: int
    """Seed for ``env.reset`` (the in-episode noise, dropout and jitter streams)."""
    options: dict[str, Any]
    """``reset`` options: ball_xy_m, ball_velocity_mps and the full params dict."""
    edge: bool
    """True for an edge start."""


@dataclass(frozen=True)
class ScenarioSet:
    """A named list of scenarios and the environment configuration they are meant for."""

    name: str
    """Set name (one of SCENARIO_SETS)."""
    preset: str
    """Preset of the environment the scenarios run in."""
    seed: int
    """Seed the set was drawn from."""
    config: EnvConfig
    """The environment configuration the scenarios were drawn with."""
    scenarios: tuple[Scenario, ...]
    """The episodes."""

    def __len__(self) -> int:
        return len(self.scenarios)

    def __iter__(self):  # noqa: ANN204 - iterator of Scenario
        return iter(self.scenarios)


def make_scenarios(name: str, episodes: int = 100, seed: int = 0, preset: str = "rig",
                   config: EnvConfig | None = None,
                   nominal_params: dict[str, Any] | None = None) -> ScenarioSet:
    """Draw ``episodes`` scenarios of set ``name`` from ``seed`` for ``preset``.

    The same arguments give the same set on any machine (numpy's PCG64 stream). ``config``
    replaces the preset's configuration (e.g. an identified plate's ranges,
    :mod:`ballplate.identify.fitted`); ``nominal_params`` (episode parameters) replace the ranges'
    centre in the ``nominal`` and ``edge`` sets.
    """
    if name not in SCENARIO_SETS:
        raise ValueError(f"unknown scenario set {name!r}; choose one of {list(SCENARIO_SETS)}")
    if not (isinstance(episodes, int) and episodes >= 1):
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    config = config or make_config(preset)
    if name == "moab-task":
        config = moab_task_config(config)
    ranges = config.randomization
    if name in ("nominal", "edge"):
        ranges = ranges.fixed()
    if name == "hard":
        ranges = replace(ranges,
                         observation_latency_s=(ranges.observation_latency_s[1],) * 2,
                         observation_noise_m=(ranges.observation_noise_m[1],) * 2)
    edge = name in ("edge", "hard")
    # One child stream per set name, so sets of one seed are independent of each other.
    root = np.random.default_rng([seed, SCENARIO_SETS.index(name)])
    episode_seeds = root.integers(0, 2**31 - 1, size=episodes)
    half = config.physics.plate_half_size_m
    shape = config.plate_geometry.shape
    scenarios = []
    for i in range(episodes):
        rng = np.random.default_rng([seed, SCENARIO_SETS.index(name), i])
        params = sample_episode_params(rng, ranges, config.physics)
        if nominal_params and name in ("nominal", "edge"):
            params = params.with_overrides(nominal_params)
        if name == "moab-task":
            task = MOAB_TASK
            extent = task["start_fraction"] * half
            xy = tuple(float(v) for v in rng.uniform(-extent, extent, size=2))
            velocity = tuple(float(v) for v in rng.uniform(-task["speed_mps"],
                                                           task["speed_mps"], size=2))
            tilt = task["pre_tilt_fraction"] * config.tilt_limit_rad
            options = {"ball_xy_m": list(xy), "ball_velocity_mps": list(velocity),
                       "tilt_rad": [float(v) for v in rng.uniform(-tilt, tilt, size=2)],
                       "params": params.to_dict()}
            scenarios.append(Scenario(i, int(episode_seeds[i]), options, False))
            continue
        xy, velocity, is_edge = sample_start(rng, ranges, half, edge=edge, shape=shape)
        options = {"ball_xy_m": list(xy), "ball_velocity_mps": list(velocity),
                   "params": params.to_dict()}
        scenarios.append(Scenario(i, int(episode_seeds[i]), options, is_edge))
    return ScenarioSet(name, preset, seed, config, tuple(scenarios))


def moab_task_config(config: EnvConfig) -> EnvConfig:
    """The ``moab-task`` set's configuration on a rig: the ball's radius and mass (its shell)
    drawn within ±20 %, and the ball lost beyond 0.9 of the plate's radius (half size on a
    square plate); everything else the rig's."""
    rig = config.rig or resolve_rig(PRESET_RIGS.get(config.preset, config.preset))
    assert rig is not None
    task = MOAB_TASK
    plate = replace(rig.plate, ball_lost_beyond_m=task["lost_fraction"] * rig.plate.size_m)
    randomization = replace(config.randomization, ball_radius_scale=task["ball_scale"],
                            ball_mass_scale=task["ball_scale"])
    return replace(config, rig=replace(rig, plate=plate), randomization=randomization)


def first_action_s(scenario: Scenario, config: EnvConfig) -> float:
    """When the plate can first move in a scenario with honest starts: the first control instant
    after the first camera frame reaches the estimator, plus the command delay (seconds)."""
    params = scenario.options["params"]
    period = config.control_period_s
    arrival = params["camera_phase_s"] + params["observation_latency_s"]
    return math.ceil(arrival / period - 1e-9) * period + params["action_delay_s"]


def brake_feasible(scenario: Scenario, config: EnvConfig, horizon_s: float = 1.5,
                   slew_radps: tuple[float, ...] = (1.0, 2.0, 4.0, math.inf),
                   start_delay_s: float = 0.0) -> bool:
    """Whether a strong braking response keeps the ball on the plate (a braking oracle).

    The oracle knows the true state, has no sensor and no command delay, and tilts each axis
    towards the tilt limit against the ball's motion towards the nearer edge until that motion
    has stopped (the start counts as savable then). Slamming the plate over at the servo's full
    speed can itself fling a ball near the edge (centrifugal ω²r, the jolt when the servo stops),
    so the oracle tries several slew rates, each with and without keeping the plate level while
    the ball is in the air (landing on a tilted plate throws it), and the start is savable if any
    of them saves it. A start that fails all of them is, for practical purposes, lost for every
    controller within these limits. ``start_delay_s`` keeps the plate level for that long first
    (e.g. :func:`first_action_s`: an oracle that, like every controller, sees the ball only once
    the camera's first frame has arrived): the evaluation's *savable* starts are this honest
    oracle's, its ``feasible_optimistic`` count uses 0 (the definition before issue 24). Uses
    PyBullet.
    """
    from ballplate.sim.physics import PlatePhysics

    params = EpisodeParams(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in scenario.options["params"].items()})
    physics_params = replace(params.physics(config.physics), mount_offset_rad=(0.0, 0.0))
    # Any rig: its plate's outline and loss radius; a three-servo plate is tilted through its
    # gimbal joints at the level height (the oracle's commands are tilts, not servo angles).
    physics = PlatePhysics(physics_params, geometry=config.plate_geometry)
    try:
        return any(_brake(physics, scenario, params, config.tilt_limit_rad, rate, horizon_s,
                          level_in_air, start_delay_s)
                   for level_in_air in (False, True) for rate in slew_radps)
    finally:
        physics.close()


def _brake(physics: Any, scenario: Scenario, params: EpisodeParams, limit: float,
           slew_radps: float, horizon_s: float, level_in_air: bool,
           start_delay_s: float = 0.0) -> bool:
    physics.reset(scenario.options["ball_xy_m"], params.drop_height_m,
                  scenario.options["ball_velocity_mps"])
    step = slew_radps * physics.dt_s
    command = [0.0, 0.0]
    wait_steps = int(round(start_delay_s / physics.dt_s))
    if wait_steps > 0:
        physics.step(wait_steps)
    state = physics.ball_state()
    (px, py, _), (vx, vy, _) = state.position_plate_m, state.velocity_plate_mps
    stopped = [vx * px <= 0.0, vy * py <= 0.0]  # no motion towards the nearer edge
    for _ in range(int(horizon_s / physics.dt_s)):
        state = physics.ball_state()
        if state.off_plate:
            return False
        (px, py, _), (vx, vy, _) = state.position_plate_m, state.velocity_plate_mps
        stopped[0] = stopped[0] or vx * px <= 0.0
        stopped[1] = stopped[1] or vy * py <= 0.0
        if all(stopped):
            # At rest or moving inwards, away from the edge: a controller takes it from here.
            return True
        # x axis: +θy accelerates towards +x; y axis: +θx accelerates towards −y. While the
        # ball is in the air the plate stays level: landing on a tilted plate throws it.
        airborne = level_in_air and state.position_plate_m[2] > params.ball_radius_m + 1e-3
        goal = (0.0 if stopped[1] or airborne else math.copysign(limit, vy),
                0.0 if stopped[0] or airborne else -math.copysign(limit, vx))
        for i in (0, 1):
            command[i] += min(max(goal[i] - command[i], -step), step)
        physics.set_tilt(command[0], command[1])
        physics.step(1)
    return not physics.ball_state().off_plate
