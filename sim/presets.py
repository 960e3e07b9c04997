"""Presets of the environment and the routing of overrides into the right config.

Presets (:data:`PRESETS`, :func:`make_config`): ``rig`` (default; a 0.30 m hobby rig with a
40 mm ping-pong ball, hobby servos and a USB camera), ``nominal`` (the rig without
randomisation) and ``seed`` (the original report's environment: 0.5 m plate, drop from 0.5 m
above most of the plate, ±45° tilt).

Rigs (:mod:`ballplate.rigs`): :func:`config_for_rig` builds the configuration of any rig (a
built-in name or a rig file); ``make_config(NAME)`` takes a built-in rig's name or a rig file's
path wherever it takes a preset (a preset's name comes first: ``rig`` and ``seed`` are both),
and ``make_config(rig=...)`` a :class:`~ballplate.rigs.Rig`. :func:`rig_for_preset` is the rig a
preset or name stands for (``nominal``: the ``rig`` rig), what policies are checked against.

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

from ballplate.controllers import (
    CLASSICAL_RATE_LIMIT_RADPS,
    ControlContract,
    Controller,
    make_controller,
)
from ballplate.estimator import EstimatorConfig
from ballplate.observation import GRAVITY_MPS2
from ballplate.rigs import (
    BUILTIN_RIGS,
    DirectMechanism,
    Rig,
    ThreeServoMechanism,
    check_rig,
    load_rig,
)
from ballplate.sim.config import EnvConfig
from ballplate.sim.physics import PhysicsParams
from ballplate.sim.randomization import RandomizationConfig

__all__ = ["PRESETS", "PRESET_RIGS", "config_for_rig", "controller_contract", "make_config",
           "preset_controller", "resolve_rig", "rig_for_preset"]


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

PRESET_RIGS: dict[str, str] = {"rig": "rig", "nominal": "rig", "seed": "seed"}
"""The built-in rig each preset simulates (``nominal`` is the ``rig`` rig without
randomisation)."""


def resolve_rig(rig: Rig | str | None) -> Rig | None:
    """A :class:`Rig` from a rig, a preset name, a built-in rig name or a rig file path (None
    stays None).

    Raises:
        RigError: an unknown name and no such file, or an invalid rig file.
    """
    if rig is None or isinstance(rig, Rig):
        return rig
    return load_rig(PRESET_RIGS.get(rig, rig))


def rig_for_preset(preset: str) -> Rig:
    """The rig a preset, built-in rig name or rig file stands for (what a policy made for it
    is checked against).

    Raises:
        RigError: as :func:`resolve_rig`.
    """
    rig = resolve_rig(preset)
    assert rig is not None
    return rig


def _needs_rig(rig: Rig) -> bool:
    """Whether the simulation needs the rig itself (anything today's square two-servo scene
    with a camera above is not; a touch panel has no mount: the simulator sees it through its
    rate, latency and the rig's randomisation ranges)."""
    return (rig.plate.shape != "square" or rig.plate.ball_lost_beyond_m != rig.plate.size_m
            or rig.servo_count != 2 or getattr(rig.sensor, "mount", "above") != "above")


def config_for_rig(rig: Rig | str) -> EnvConfig:
    """The environment configuration of a rig (a :class:`Rig`, a built-in rig's name or a rig
    file's path).

    From the rig: the plate, ball and contact (:class:`PhysicsParams`), the control rate and
    tilt limit, the camera's latency (``assumed_latency_s``), and the randomisation ranges of its
    ``[randomization]`` table. Ranges the rig leaves out come from what it says about itself
    where it says it: the camera's rate (``camera_hz`` at ``sensor.rate_hz``), its latency (±50 %
    around ``sensor.latency_s``), and for three servos the servo speed (±10 % around
    ``servos.speed_rad_per_s``, at the horn), deadband and resolution (``deadband_deg``,
    ``resolution_deg``, at the servo: whole degrees stay whole); the rest are the simulator's
    defaults. The action bound is what the plate can move in one control period (its top tilt
    speed, ``ballplate-rig check``'s figure), at least 0.1 rad. ``config_for_rig("rig")``
    equals ``make_config("rig")`` (every field, the hash included).

    Raises:
        RigError: an unknown rig or an invalid rig file.
        ValueError: a rig whose values the simulator's configs refuse.
    """
    rig = resolve_rig(rig)
    assert rig is not None
    plate, ball, contact, servos = rig.plate, rig.ball, rig.contact, rig.servos
    three = isinstance(rig.mechanism, ThreeServoMechanism)
    if isinstance(rig.mechanism, DirectMechanism):
        plate_speed = servos.speed_rad_per_s
    else:
        plate_speed = check_rig(rig).plate_speed_rad_per_s
    physics = PhysicsParams(
        plate_half_size_m=plate.size_m, plate_thickness_m=plate.thickness_m,
        plate_mass_kg=plate.mass_kg, ball_radius_m=ball.radius_m, ball_mass_kg=ball.mass_kg,
        ball_hollow=ball.hollow, lateral_friction=contact.lateral_friction,
        rolling_friction=contact.rolling_friction_m,
        spinning_friction=contact.spinning_friction_m, restitution=contact.restitution,
        joint_max_speed_radps=servos.speed_rad_per_s if three else plate_speed)
    sensor = rig.sensor
    derived: dict[str, Any] = {
        "camera_hz": (sensor.rate_hz, sensor.rate_hz),
        "observation_latency_s": (0.5 * sensor.latency_s, 1.5 * sensor.latency_s),
    }
    if three:
        derived.update(
            servo_speed_radps=(0.9 * servos.speed_rad_per_s, 1.1 * servos.speed_rad_per_s),
            servo_deadband_rad=(math.radians(servos.deadband_deg),) * 2,
            servo_quantum_rad=(math.radians(servos.resolution_deg),) * 2)
    ranges = {**derived, **dict(rig.randomization)}
    randomization = RandomizationConfig(**ranges)
    control = rig.control
    bound = max(0.1, plate_speed / control.rate_hz)
    return EnvConfig(preset=rig.name, physics=physics, randomization=randomization,
                     control_hz=control.rate_hz, tilt_limit_rad=control.tilt_limit_rad,
                     action_bound_rad=bound, assumed_latency_s=sensor.latency_s,
                     rig=rig if _needs_rig(rig) else None)


def make_config(preset: str = "rig", rig: Rig | str | None = None,
                **overrides: Any) -> EnvConfig:
    """The configuration of a preset, with fields of EnvConfig or RandomizationConfig overridden.

    ``make_config("rig", control_hz=100, edge_start_probability=0.3, curriculum=0.5)``. Physics
    fields can be given as ``physics=PhysicsParams(...)`` or as a dict of changes. ``preset``
    may also be a built-in rig's name (``"moab"``) or a rig file's path; ``rig`` (a
    :class:`~ballplate.rigs.Rig`, a name or a path) replaces the preset by
    :func:`config_for_rig` of that rig.

    Raises:
        ValueError: an unknown preset or option (the message lists the known ones), or a value
            the config's checks refuse; :class:`~ballplate.rigs.RigError` (a ValueError) for a
            rig file that is not valid.
    """
    if rig is not None:
        base = config_for_rig(rig)
    elif preset in PRESETS:
        base = PRESETS[preset]()
    elif preset in BUILTIN_RIGS or preset.endswith(".toml") or "/" in preset:
        base = config_for_rig(preset)
    else:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}, a "
                         f"built-in rig ({', '.join(BUILTIN_RIGS)}) or a rig file (.toml)")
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


def controller_contract(preset: str = "rig", rig: Rig | str | None = None,
                        **overrides: Any) -> ControlContract:
    """The :class:`~ballplate.controllers.ControlContract` of a preset or rig (``make_config``'s
    overrides apply): its rate, limits, ball and observation settings, where balls are
    dropped from high up a start hold for the fall and the bounces, and the rig's name and
    hash (a controller made from it is refused on another rig).

    Raises:
        ValueError: as :func:`make_config`.
    """
    env = make_config(preset, rig=rig, **overrides)
    made_for = resolve_rig(rig) if rig is not None else rig_for_preset(preset)
    assert made_for is not None
    ranges = env.randomization
    hold = 0.0
    drop = max(ranges.drop_height_m)
    if drop > 0.05:
        # Fall time plus the bounces: t0 (1 + 2e + 2e² + …) = t0 (1 + e) / (1 − e).
        e = max(ranges.restitution)
        fall = math.sqrt(2 * drop / GRAVITY_MPS2)
        hold = fall * (1 + e) / (1 - e)
    speed = env.action_bound_rad * env.control_hz  # the plate's speed (at least 0.1 a step)
    return ControlContract(control_hz=env.control_hz, tilt_limit_rad=env.tilt_limit_rad,
                           action_bound_rad=env.action_bound_rad,
                           rate_limit_radps=min(CLASSICAL_RATE_LIMIT_RADPS, speed),
                           rolling_factor=env.physics.rolling_factor, start_hold_s=hold,
                           velocity_limit_mps=env.velocity_limit_mps,
                           assumed_latency_s=env.assumed_latency_s, estimator=env.estimator,
                           rig_name=made_for.name, rig_hash=made_for.content_hash())


def preset_controller(name: str, preset: str = "rig", rig: Rig | str | None = None,
                      **overrides: object) -> Controller:
    """``"pid"``, ``"lqr"`` or ``"moab-pid"`` configured for a preset or rig
    (:func:`controller_contract`); ``overrides`` are fields of the controller's config.

    Raises:
        ValueError: an unknown preset or controller, or a value a config refuses.
    """
    return make_controller(name, controller_contract(preset, rig=rig), **overrides)

