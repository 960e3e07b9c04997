"""Presets of the environment and the routing of overrides into the right config.

Presets (:data:`PRESETS`, :func:`make_config`): ``rig`` (default; a 0.30 m hobby rig with a
40 mm ping-pong ball, hobby servos and a USB camera), ``nominal`` (the rig without
randomisation) and ``seed`` (the original report's environment: 0.5 m plate, drop from 0.5 m
above most of the plate, ±45° tilt).

:func:`make_config` routes each override (``gym.make`` keywords, ``SACConfig.env_kwargs`` and
so the sweeps' ``--set env_kwargs.…``, the fitted ranges of ``--env-params``) to the config
that declares it: a field of :class:`~ballplate.sim.config.EnvConfig`, a field of
:class:`~ballplate.sim.randomization.RandomizationConfig`, or, given as a dict, fields of one
of the nested sections (``physics``, ``randomization``, ``reward``, ``estimator``). An unknown
name is a ``ValueError`` that lists the known ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import fields, replace
from typing import Any

from ballplate.controllers import ControlContract, Controller, make_controller
from ballplate.estimator import EstimatorConfig
from ballplate.observation import GRAVITY_MPS2
from ballplate.sim.config import EnvConfig
from ballplate.sim.physics import PhysicsParams
from ballplate.sim.randomization import RandomizationConfig

__all__ = ["PRESETS", "controller_contract", "make_config", "preset_controller"]


def _rig() -> EnvConfig:
    return EnvConfig(preset="rig")


def _nominal() -> EnvConfig:
    return EnvConfig(preset="nominal", randomization=RandomizationConfig().fixed())


def _seed() -> EnvConfig:
    # The original report: a 0.5 m × 0.5 m plate, the ball dropped from 0.5 m above a point of
    # most of the plate, tilt within ±45°, ±0.1 rad per step, velocities clipped to ±1 m/s. It
    # gives no ball, friction or servo values and observes the true state; those below are our
    # choices: a solid 50 mm, 50 g ball, fast joints, a near-perfect 50 Hz sensor.
    physics = PhysicsParams(plate_half_size_m=0.25, plate_thickness_m=0.01, plate_mass_kg=1.0,
                            ball_radius_m=0.025, ball_mass_kg=0.05, ball_hollow=False,
                            lateral_friction=0.5, rolling_friction=0.025 * 0.002,
                            restitution=0.3, joint_max_speed_radps=10.0)
    randomization = RandomizationConfig(
        ball_radius_scale=(1.0, 1.0), ball_mass_scale=(1.0, 1.0), lateral_friction=(0.5, 0.5),
        rolling_resistance=(0.002, 0.002), spinning_friction_m=(1e-4, 1e-4),
        restitution=(0.3, 0.3), mount_offset_rad=(0.0, 0.0), servo_speed_radps=(10.0, 10.0),
        servo_gain=(1.0, 1.0), servo_offset_rad=(0.0, 0.0), action_delay_s=(0.0, 0.0),
        observation_latency_s=(0.0, 0.0), observation_noise_m=(1e-4, 1e-4),
        camera_hz=(50.0, 50.0), dropout_probability=(0.0, 0.0), control_jitter_s=(0.0, 0.0),
        drop_height_m=(0.5, 0.5), start_fraction=0.8, start_speed_mps=(0.0, 0.0),
        servo_deadband_rad=(0.0, 0.0), servo_quantum_rad=(0.0, 0.0))
    return EnvConfig(preset="seed", physics=physics, randomization=randomization,
                     tilt_limit_rad=math.pi / 4, assumed_latency_s=0.0,
                     estimator=EstimatorConfig(position_noise_m=5e-4))


PRESETS: dict[str, Callable[[], EnvConfig]] = {"rig": _rig, "nominal": _nominal, "seed": _seed}
"""The presets by name: each builds its :class:`~ballplate.sim.config.EnvConfig`."""


def make_config(preset: str = "rig", **overrides: Any) -> EnvConfig:
    """The configuration of a preset, with fields of EnvConfig or RandomizationConfig overridden.

    ``make_config("rig", control_hz=100, edge_start_probability=0.3, curriculum=0.5)``. Physics
    fields can be given as ``physics=PhysicsParams(...)`` or as a dict of changes.

    Raises:
        ValueError: an unknown preset or option (the message lists the known ones), or a value
            the config's checks refuse.
    """
    try:
        base = PRESETS[preset]()
    except KeyError:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}") from None
    env_fields = {f.name for f in fields(EnvConfig)}
    rand_fields = {f.name for f in fields(RandomizationConfig)}
    env_changes: dict[str, Any] = {}
    rand_changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in env_fields:
            env_changes[key] = value
        elif key in rand_fields:
            rand_changes[key] = value
        else:
            raise ValueError(f"unknown environment option {key!r}; options are the fields of "
                             f"EnvConfig {sorted(env_fields)} and of RandomizationConfig "
                             f"{sorted(rand_fields)}")
    for name in ("physics", "randomization", "reward", "estimator"):
        if isinstance(env_changes.get(name), dict):
            env_changes[name] = _replace_known(getattr(base, name), name, env_changes[name])
    config = replace(base, **env_changes)
    if rand_changes:
        config = replace(config, randomization=replace(config.randomization, **rand_changes))
    return config


def _replace_known(section: Any, name: str, changes: dict[str, Any]) -> Any:
    """``replace(section, **changes)`` with an unknown key named in a ValueError."""
    known = {f.name for f in fields(section)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise ValueError(f"unknown {name} option(s) {unknown}; options are the fields of "
                         f"{type(section).__name__} {sorted(known)}")
    return replace(section, **changes)


def controller_contract(preset: str = "rig", **overrides: Any) -> ControlContract:
    """The :class:`~ballplate.controllers.ControlContract` of a preset (``make_config``'s
    overrides apply): its rate, limits, ball and observation settings, and, where balls are
    dropped from high up, a start hold for the fall and the bounces.

    Raises:
        ValueError: as :func:`make_config`.
    """
    env = make_config(preset, **overrides)
    ranges = env.randomization
    hold = 0.0
    drop = max(ranges.drop_height_m)
    if drop > 0.05:
        # Fall time plus the bounces: t0 (1 + 2e + 2e² + …) = t0 (1 + e) / (1 − e).
        e = max(ranges.restitution)
        fall = math.sqrt(2 * drop / GRAVITY_MPS2)
        hold = fall * (1 + e) / (1 - e)
    return ControlContract(control_hz=env.control_hz, tilt_limit_rad=env.tilt_limit_rad,
                           action_bound_rad=env.action_bound_rad,
                           rolling_factor=env.physics.rolling_factor, start_hold_s=hold,
                           velocity_limit_mps=env.velocity_limit_mps,
                           assumed_latency_s=env.assumed_latency_s, estimator=env.estimator)


def preset_controller(name: str, preset: str = "rig", **overrides: object) -> Controller:
    """``"pid"`` or ``"lqr"`` configured for a preset (:func:`controller_contract`);
    ``overrides`` are fields of the controller's config.

    Raises:
        ValueError: an unknown preset or controller, or a value a config refuses.
    """
    return make_controller(name, controller_contract(preset), **overrides)

