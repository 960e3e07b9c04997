"""Configuration of the ball-and-plate environment: the config classes and their checks.

Frozen dataclasses checked in ``__post_init__``:

* :class:`EnvConfig`: everything fixed for an environment instance (control rate, limits, reward
  weights, the nominal physics of the rig and its randomisation).
* :class:`RewardConfig`: the weights of the reward terms.

The randomisation ranges and the per-episode draw (:class:`RandomizationConfig`,
:class:`EpisodeParams`, :func:`sample_episode_params`, :func:`sample_start`) live in
:mod:`ballplate.sim.randomization`; the presets and the routing of overrides (:data:`PRESETS`,
:func:`make_config`) in :mod:`ballplate.sim.presets`. This module re-exports them, so
``from ballplate.sim.config import make_config`` keeps working.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

from ballplate.estimator import EstimatorConfig
from ballplate.rigs import Rig, ThreeServoMechanism
from ballplate.sim.physics import SQUARE, PhysicsParams, PlateGeometry
from ballplate.sim.randomization import (
    EpisodeParams,
    RandomizationConfig,
    sample_episode_params,
    sample_start,
    stable_digest,
)
from ballplate.validation import check_field_types

if TYPE_CHECKING:
    from ballplate.sim.presets import PRESETS, make_config

__all__ = [
    "PRESETS",
    "EnvConfig",
    "EpisodeParams",
    "RandomizationConfig",
    "RewardConfig",
    "make_config",
    "sample_episode_params",
    "sample_start",
]


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms (the original report's shape; see the env docstring)."""

    distance_weight: float = 1.0
    """Distance term: ``-distance_weight × d / plate_half_size`` (d: ball to centre)."""
    velocity_weight: float = 0.5
    """Velocity term: ``-velocity_weight × |v|`` with |v| in m/s."""
    angle_weight: float = 0.5
    """Angle term: ``-angle_weight × (θx² + θy²)`` (radians; 0.5 in the original)."""
    bonus: float = 1.0
    """Added while the ball is within ``bonus_radius_m`` of the centre (+1 in the original)."""
    bonus_radius_m: float = 0.05
    """Radius of the bonus disc (metres; 5 cm in the original)."""
    precision_bonus: float = 0.0
    """Added, on top of ``bonus``, while the ball is within ``precision_radius_m`` (not in the
    original: 0 keeps its reward). A reward for being inside the success radius, so that the
    policy is paid for settling there quickly rather than anywhere inside the 5 cm disc."""
    precision_radius_m: float = 0.02
    """Radius of the precision disc (metres; 2 cm, the evaluation's success radius)."""
    drop_penalty: float = 0.0
    """Subtracted once when the ball leaves the plate (0 in the original, which removed its
    termination penalty)."""

    def __post_init__(self) -> None:
        check_field_types(self)
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"RewardConfig.{f.name} must be a finite number >= 0, "
                                 f"got {value!r}")


@dataclass(frozen=True)
class EnvConfig:
    """Everything fixed for one environment instance."""

    preset: str = "rig"
    """Name of the preset these values came from (informational)."""
    physics: PhysicsParams = field(default_factory=PhysicsParams)
    """Nominal physics of the rig; randomisation scales or replaces some of it per episode."""
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    """Ranges of the per-episode parameters."""
    curriculum: float = 1.0
    """Scales the randomisation ranges (0: none, 1: full); see RandomizationConfig.scaled."""
    control_hz: float = 50.0
    """Control steps per second."""
    episode_s: float = 10.0
    """Episode time limit (seconds); the episode is truncated after it."""
    action_bound_rad: float = 0.1
    """Largest tilt change per control step, per axis (radians)."""
    tilt_limit_rad: float = 0.25
    """Largest commanded tilt, per axis (radians)."""
    velocity_limit_mps: float = 1.0
    """Observed velocities are clipped to ± this (m/s), as in the original."""
    assumed_latency_s: float = 0.04
    """Latency the observation builder assumes: a frame arriving at t is stamped t - this."""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    """Kalman filter settings of the observation builder (part of the observation contract)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Reward weights."""
    rig: Rig | None = None
    """The rig, where the simulation needs more of it than a square plate on two servos with
    the camera above (a round plate, three servos, a camera below, a ball lost elsewhere than at
    the edge): :func:`ballplate.sim.presets.config_for_rig` sets it then, and leaves it None
    for a rig that today's simulation already is (so ``config_for_rig(load_rig("rig"))``
    equals ``make_config("rig")``, hash included). Left out of :meth:`to_dict` when None."""

    def __post_init__(self) -> None:
        check_field_types(self)
        if self.rig is not None and not isinstance(self.rig, Rig):
            raise ValueError(f"EnvConfig.rig must be a ballplate.rigs.Rig or None, "
                             f"got {type(self.rig).__name__}")
        for name in ("control_hz", "episode_s", "action_bound_rad", "tilt_limit_rad",
                     "velocity_limit_mps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"EnvConfig.{name} must be a positive finite number, "
                                 f"got {value!r}")
        if self.tilt_limit_rad > math.pi / 4:
            raise ValueError(f"EnvConfig.tilt_limit_rad must be at most pi/4, "
                             f"got {self.tilt_limit_rad!r}")
        if self.control_hz > self.physics.physics_hz:
            raise ValueError(f"EnvConfig.control_hz ({self.control_hz!r}) must not exceed the "
                             f"physics rate ({self.physics.physics_hz!r})")
        if not (math.isfinite(self.assumed_latency_s) and 0 <= self.assumed_latency_s < 1):
            raise ValueError(f"EnvConfig.assumed_latency_s must lie in [0, 1) s, "
                             f"got {self.assumed_latency_s!r}")
        if not (isinstance(self.curriculum, (int, float)) and 0 <= self.curriculum <= 1):
            raise ValueError(f"EnvConfig.curriculum must lie in [0, 1], got {self.curriculum!r}")

    @property
    def control_period_s(self) -> float:
        """Nominal control period (seconds)."""
        return 1.0 / self.control_hz

    @property
    def max_episode_steps(self) -> int:
        """Control steps in a full-length episode."""
        return int(round(self.episode_s * self.control_hz))

    @property
    def effective_randomization(self) -> RandomizationConfig:
        """The ranges actually sampled from (curriculum applied)."""
        if self.curriculum == 1.0:
            return self.randomization
        return self.randomization.scaled(self.curriculum)

    @property
    def three_servo(self) -> bool:
        """True when the rig's three servos drive the plate (:mod:`ballplate.sim.mechanism`)."""
        return self.rig is not None and isinstance(self.rig.mechanism, ThreeServoMechanism)

    @property
    def plate_geometry(self) -> PlateGeometry:
        """The plate's outline, where the ball is lost and whether it lifts (the physics')."""
        if self.rig is None:
            return SQUARE
        plate, mech = self.rig.plate, self.rig.mechanism
        three = isinstance(mech, ThreeServoMechanism)
        return PlateGeometry(shape=plate.shape, lost_beyond_m=plate.ball_lost_beyond_m,
                             lifts=three,
                             pivot_below_surface_m=mech.surface_above_joints_m if three else 0.0)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-ready)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "rig" and value is None:
                continue  # today's configurations keep their hash
            out[f.name] = value.to_dict() if hasattr(value, "to_dict") else (
                asdict(value) if hasattr(value, "__dataclass_fields__") else value)
        return out

    def config_hash(self) -> str:
        """A stable 12-hex-digit digest of the whole configuration."""
        return stable_digest(self.to_dict())


def __getattr__(name: str) -> Any:
    # The presets build EnvConfigs, so ballplate.sim.presets imports this module; its names are
    # re-exported on first use instead of at import time (no import cycle).
    if name in ("PRESETS", "make_config"):
        from ballplate.sim import presets

        return getattr(presets, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
