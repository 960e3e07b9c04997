"""Domain randomisation: the ranges each episode is drawn from, and the draw.

* :class:`RandomizationConfig`: declarative ``(min, max)`` ranges from which each episode's
  parameters are drawn (uniformly), plus how the start is drawn (edge-biased starts, speeds);
  :meth:`~RandomizationConfig.scaled` (the curriculum) and :meth:`~RandomizationConfig.fixed`
  (no randomisation).
* :class:`EpisodeParams`: the concrete values of one episode (what was sampled); returned in
  ``info["params"]`` and accepted back through ``reset(options={"params": {...}})``.
* :func:`sample_episode_params` and :func:`sample_start`: the seeded draws. Their order and count
  of random numbers is part of the contract: the scenario sets and every seeded episode depend on
  it.

Where the default ranges come from (``rig``): ITTF ball specification (40 mm, 2.7 g); hobby servo
datasheets (SG90 0.10 s/60°, MG996R 0.17 s/60° at 4.8 V, i.e. 6–10 rad/s at the horn, 3–6 rad/s
at the plate through a typical linkage); the Arduino Servo library's 20 ms refresh (up to 20 ms
from command to pulse); 30–60 fps USB webcams with 20–60 ms from exposure to the host; centroid
noise of 0.5–2 px at about 2 px/mm; and calibration residuals of about half a degree for level
and servo trim. They are meant to bracket real rigs, not to match one.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from ballplate.rigs.schema import RANDOMIZATION_KEYS
from ballplate.sim.physics import PhysicsParams
from ballplate.validation import check_field_types

__all__ = [
    "EpisodeParams",
    "Range",
    "RandomizationConfig",
    "TOUCH_PANEL_RANGES",
    "sample_episode_params",
    "sample_start",
    "stable_digest",
]

Range = tuple[float, float]
"""A ``(min, max)`` pair."""


def stable_digest(data: dict[str, Any]) -> str:
    """A 12-hex-digit SHA-256 digest of plain data (the same values give the same digest
    anywhere: keys sorted, no whitespace); what the ``config_hash()`` methods return."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _check_range(owner: str, name: str, value: Any, lo_bound: float = -math.inf,
                 hi_bound: float = math.inf) -> Range:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a (min, max) pair of numbers, "
                         f"got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    if lo > hi:
        raise ValueError(f"{owner}.{name} has min > max: got ({lo!r}, {hi!r}); "
                         f"give the range as (min, max)")
    if lo < lo_bound or hi > hi_bound:
        raise ValueError(f"{owner}.{name} must lie within [{lo_bound}, {hi_bound}], "
                         f"got ({lo!r}, {hi!r})")
    return lo, hi


@dataclass(frozen=True)
class RandomizationConfig:
    """Ranges ``(min, max)`` from which each episode's parameters are drawn uniformly."""

    ball_radius_scale: Range = (0.98, 1.02)
    """Ball radius as a multiple of the preset's nominal radius."""
    ball_mass_scale: Range = (0.9, 1.1)
    """Ball mass as a multiple of the preset's nominal mass."""
    lateral_friction: Range = (0.3, 0.8)
    """Coulomb friction coefficient, ball on plate (plastic on acrylic or wood)."""
    rolling_resistance: Range = (0.001, 0.008)
    """Dimensionless rolling resistance c_rr (Bullet's rolling friction is c_rr × radius)."""
    spinning_friction_m: Range = (1e-5, 1e-4)
    """Bullet spinning friction (metres)."""
    restitution: Range = (0.5, 0.85)
    """Coefficient of restitution, ball on plate."""
    mount_offset_rad: Range = (-0.01, 0.01)
    """Plate tilt with the servos at zero, per axis (level error after calibration)."""
    servo_speed_radps: Range = (3.0, 6.0)
    """Largest plate tilt speed the servos reach (rad/s at the plate)."""
    servo_gain: Range = (0.95, 1.05)
    """Achieved / commanded tilt, per axis (linkage and calibration scale error)."""
    servo_offset_rad: Range = (-0.01, 0.01)
    """Servo trim error, per axis (radians at the plate)."""
    action_delay_s: Range = (0.005, 0.025)
    """Time from the policy's command to the servos moving (serial link and 20 ms PWM frame)."""
    observation_latency_s: Range = (0.02, 0.06)
    """Time from the camera exposure to the measurement reaching the estimator."""
    observation_noise_m: Range = (0.0005, 0.002)
    """Standard deviation of one measured ball position, per axis (metres)."""
    camera_hz: Range = (30.0, 60.0)
    """Camera frame rate (frames per second; positions are sampled and held between frames)."""
    dropout_probability: Range = (0.0, 0.05)
    """Probability that a frame yields no ball measurement."""
    control_jitter_s: Range = (0.0, 0.002)
    """Half-width of the uniform jitter of each control period (seconds)."""
    drop_height_m: Range = (0.0, 0.01)
    """Height of the ball's lowest point above the plate surface when released (metres)."""
    servo_deadband_rad: Range = (0.0, 0.003)
    """Servo deadband at the plate (radians): the servo holds its position until the commanded
    position differs from it by at least this much (hobby servos: 4-10 µs of pulse width)."""
    servo_quantum_rad: Range = (0.0002, 0.002)
    """Pulse-width resolution at the plate (radians): commands are rounded to multiples of this
    (1 µs steps of ``writeMicroseconds`` up to whole degrees of ``Servo.write``, via a linkage)."""
    start_fraction: float = 0.8
    """Ordinary starts are uniform in a square of this fraction of the plate's half size."""
    start_speed_mps: Range = (0.0, 0.1)
    """Speed range of ordinary starts (direction uniform)."""
    edge_start_probability: float = 0.0
    """Probability that a start is an edge start instead of an ordinary one."""
    edge_band_fraction: Range = (0.75, 0.95)
    """Edge starts: max(|x|, |y|) lies in this fraction of the half size (outer quarter)."""
    edge_start_speed_mps: Range = (0.0, 0.3)
    """Speed range of edge starts, in any direction (outward included)."""

    def __post_init__(self) -> None:
        check_field_types(self)
        owner = "RandomizationConfig"
        # One table of the ranges' bounds, the rig file's (its [randomization] section takes the
        # same keys); the two scalar keys are checked below.
        bounds = {k: v for k, v in RANDOMIZATION_KEYS.items()
                  if k not in ("start_fraction", "edge_start_probability")}
        for name, (lo, hi) in bounds.items():
            object.__setattr__(self, name, _check_range(owner, name, getattr(self, name), lo, hi))
        for name in ("start_fraction", "edge_start_probability"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"{owner}.{name} must lie in [0, 1], got {value!r}")

    _START_FIELDS = ("start_fraction", "start_speed_mps", "edge_start_probability",
                     "edge_band_fraction", "edge_start_speed_mps")

    def scaled(self, curriculum: float) -> RandomizationConfig:
        """Ranges shrunk towards their midpoints by ``curriculum`` (0: none, 1: unchanged).

        Start speeds and the edge-start probability scale with it too (0: starts at rest, no
        edge starts); the start area and the edge band are left alone.
        """
        if not (math.isfinite(curriculum) and 0.0 <= curriculum <= 1.0):
            raise ValueError(f"curriculum must lie in [0, 1], got {curriculum!r}")
        if curriculum == 1.0:
            return self
        changes: dict[str, Any] = {}
        for f in fields(self):
            if f.name in self._START_FIELDS:
                continue
            lo, hi = getattr(self, f.name)
            mid = 0.5 * (lo + hi)
            changes[f.name] = (mid - curriculum * (mid - lo), mid + curriculum * (hi - mid))
        for name in ("start_speed_mps", "edge_start_speed_mps"):
            lo, hi = getattr(self, name)
            changes[name] = (curriculum * lo, curriculum * hi)
        changes["edge_start_probability"] = curriculum * self.edge_start_probability
        return replace(self, **changes)

    def fixed(self) -> RandomizationConfig:
        """No domain randomisation: every range collapsed to its midpoint (starts unchanged)."""
        changes = {}
        for f in fields(self):
            if f.name in self._START_FIELDS:
                continue
            lo, hi = getattr(self, f.name)
            mid = 0.5 * (lo + hi)
            changes[f.name] = (mid, mid)
        return replace(self, **changes)

    def for_sensor(self, kind: str) -> RandomizationConfig:
        """These ranges with the measurement ranges of a sensor kind: ``"camera"`` unchanged,
        ``"touch"`` with :data:`TOUCH_PANEL_RANGES` in place of the camera's.

        Raises:
            ValueError: an unknown sensor kind.
        """
        if kind == "camera":
            return self
        if kind == "touch":
            return replace(self, **TOUCH_PANEL_RANGES)
        raise ValueError(f"sensor kind {kind!r} is not one of 'camera', 'touch'")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-ready)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def config_hash(self) -> str:
        """A stable 12-hex-digit digest of the ranges (same values give the same hash anywhere)."""
        return stable_digest(self.to_dict())


TOUCH_PANEL_RANGES: dict[str, Range] = {
    "camera_hz": (150.0, 250.0),
    "observation_latency_s": (0.002, 0.01),
    "observation_noise_m": (0.0003, 0.0015),
    "dropout_probability": (0.0, 0.15),
}
"""The measurement ranges of a 4-wire resistive touch panel read by the firmware (the
``rig-touch`` rig's ``[randomization]``): 100-200 readings/s at 150-250 here; a reading reaches
the estimator 2-10 ms after it was taken (the frame on the wire, the device tick, the loop's
period); 1-4 ADC counts of noise plus the calibration's residual, 0.3-1.5 mm on a 0.30 m panel
with a 10-bit ADC; and readings lost while the ball bounces or presses too lightly, up to 15 %
(the simulated panel, :mod:`ballplate.simulated.touch`, loses 0-10 % on the demo's balls)."""


@dataclass(frozen=True)
class EpisodeParams:
    """The concrete parameters of one episode (sampled, or given through reset options)."""

    ball_radius_m: float
    """Ball radius (metres)."""
    ball_mass_kg: float
    """Ball mass (kg)."""
    ball_hollow: bool
    """Thin shell (True) or solid sphere."""
    lateral_friction: float
    """Coulomb friction coefficient."""
    rolling_resistance: float
    """Dimensionless rolling resistance c_rr."""
    spinning_friction_m: float
    """Bullet spinning friction (metres)."""
    restitution: float
    """Coefficient of restitution."""
    mount_offset_rad: tuple[float, float]
    """Plate tilt with the servos at zero (θx, θy)."""
    servo_speed_radps: float
    """Largest plate tilt speed (rad/s)."""
    servo_gain: tuple[float, float]
    """Achieved / commanded tilt per axis."""
    servo_offset_rad: tuple[float, float]
    """Servo trim error per axis (radians)."""
    action_delay_s: float
    """Command-to-servo delay (seconds)."""
    observation_latency_s: float
    """Exposure-to-estimator latency (seconds)."""
    observation_noise_m: float
    """Position noise standard deviation (metres)."""
    camera_hz: float
    """Camera frame rate."""
    camera_phase_s: float
    """Time of the first camera frame after the episode start (seconds)."""
    dropout_probability: float
    """Probability that a frame has no measurement."""
    control_jitter_s: float
    """Half-width of the control period jitter (seconds)."""
    drop_height_m: float
    """Release height above the surface (metres)."""
    servo_deadband_rad: float = 0.0
    """Servo deadband at the plate (radians; 0: none)."""
    servo_quantum_rad: float = 0.0
    """Pulse-width resolution of the servo commands at the plate (radians; 0: continuous)."""

    def __post_init__(self) -> None:
        check_field_types(self)
        owner = "EpisodeParams"
        for name in ("ball_radius_m", "ball_mass_kg", "servo_speed_radps", "camera_hz"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{owner}.{name} must be a positive finite number, "
                                 f"got {value!r}")
        for name in ("lateral_friction", "rolling_resistance", "spinning_friction_m",
                     "action_delay_s", "observation_latency_s", "observation_noise_m",
                     "camera_phase_s", "control_jitter_s", "drop_height_m",
                     "servo_deadband_rad", "servo_quantum_rad"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")
        for name in ("restitution", "dropout_probability"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"{owner}.{name} must lie in [0, 1], got {value!r}")
        for name in ("mount_offset_rad", "servo_gain", "servo_offset_rad"):
            value = getattr(self, name)
            try:
                pair = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                pair = ()
            if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
                raise ValueError(f"{owner}.{name} must be a pair of finite numbers, "
                                 f"got {value!r}")
            object.__setattr__(self, name, pair)
        object.__setattr__(self, "ball_hollow", bool(self.ball_hollow))

    def physics(self, nominal: PhysicsParams) -> PhysicsParams:
        """The physics of this episode: the nominal rig with this episode's values."""
        return replace(nominal, ball_radius_m=self.ball_radius_m, ball_mass_kg=self.ball_mass_kg,
                       ball_hollow=self.ball_hollow, lateral_friction=self.lateral_friction,
                       rolling_friction=self.rolling_resistance * self.ball_radius_m,
                       spinning_friction=self.spinning_friction_m, restitution=self.restitution,
                       mount_offset_rad=self.mount_offset_rad,
                       joint_max_speed_radps=self.servo_speed_radps)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-ready; pairs become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def with_overrides(self, overrides: dict[str, Any]) -> EpisodeParams:
        """A copy with some values replaced; unknown names raise ValueError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown episode parameter(s) {unknown}; known: {sorted(known)}")
        return replace(self, **{k: tuple(v) if isinstance(v, list) else v
                                for k, v in overrides.items()})


# ---------------------------------------------------------------------------------- sampling
def sample_episode_params(rng: np.random.Generator, ranges: RandomizationConfig,
                          nominal: PhysicsParams) -> EpisodeParams:
    """Draw one episode's parameters (always the same number of draws, in the same order).

    The servo deadband and pulse-width resolution (added later) come from a jumped copy of the
    stream, which leaves ``rng`` where it was: every other value, and the start drawn after
    them, is the same as before they existed, so the seeded scenario sets keep their episodes.
    """
    u = rng.uniform
    r = ranges
    servo = np.random.Generator(rng.bit_generator.jumped())

    def pair(bounds: Range) -> tuple[float, float]:
        return (float(u(*bounds)), float(u(*bounds)))

    camera_hz = float(u(*r.camera_hz))
    return EpisodeParams(
        ball_radius_m=nominal.ball_radius_m * float(u(*r.ball_radius_scale)),
        ball_mass_kg=nominal.ball_mass_kg * float(u(*r.ball_mass_scale)),
        ball_hollow=nominal.ball_hollow,
        lateral_friction=float(u(*r.lateral_friction)),
        rolling_resistance=float(u(*r.rolling_resistance)),
        spinning_friction_m=float(u(*r.spinning_friction_m)),
        restitution=float(u(*r.restitution)),
        mount_offset_rad=pair(r.mount_offset_rad),
        servo_speed_radps=float(u(*r.servo_speed_radps)),
        servo_gain=pair(r.servo_gain),
        servo_offset_rad=pair(r.servo_offset_rad),
        action_delay_s=float(u(*r.action_delay_s)),
        observation_latency_s=float(u(*r.observation_latency_s)),
        observation_noise_m=float(u(*r.observation_noise_m)),
        camera_hz=camera_hz,
        camera_phase_s=float(u(0.0, 1.0 / camera_hz)),
        dropout_probability=float(u(*r.dropout_probability)),
        control_jitter_s=float(u(*r.control_jitter_s)),
        drop_height_m=float(u(*r.drop_height_m)),
        servo_deadband_rad=float(servo.uniform(*r.servo_deadband_rad)),
        servo_quantum_rad=float(servo.uniform(*r.servo_quantum_rad)),
    )


def sample_start(rng: np.random.Generator, ranges: RandomizationConfig, half_size_m: float,
                 edge: bool | None = None, shape: str = "square"
                 ) -> tuple[tuple[float, float], tuple[float, float], bool]:
    """Draw a start ``(xy_m, velocity_mps, is_edge)`` on the plate (plate frame).

    ``edge=None`` draws whether it is an edge start from ``edge_start_probability`` (the draw is
    made either way, so forcing it keeps the rest of the stream unchanged). On a round plate
    (``shape="round"``, ``half_size_m`` its radius) the fractions are of the radius: ordinary
    starts are uniform over the disc of ``start_fraction`` of it, edge starts over the ring
    ``edge_band_fraction`` of it (the outer quarter by default).
    """
    r = ranges
    coin = bool(rng.random() < r.edge_start_probability)
    edge = coin if edge is None else edge
    if shape == "round":
        if edge:
            lo, hi = r.edge_band_fraction[0] * half_size_m, r.edge_band_fraction[1] * half_size_m
            speeds = r.edge_start_speed_mps
        else:
            lo, hi = 0.0, r.start_fraction * half_size_m
            speeds = r.start_speed_mps
        # Uniform over the ring (or disc) lo <= |(x, y)| <= hi, by rejection from its square.
        while True:
            x, y = rng.uniform(-hi, hi, size=2)
            if lo * lo <= x * x + y * y <= hi * hi:
                break
        speed = rng.uniform(*speeds)
        heading = rng.uniform(-math.pi, math.pi)
        velocity = (float(speed * math.cos(heading)), float(speed * math.sin(heading)))
        return (float(x), float(y)), velocity, edge
    if edge:
        lo, hi = r.edge_band_fraction[0] * half_size_m, r.edge_band_fraction[1] * half_size_m
        # Uniform over the square ring lo <= max(|x|, |y|) <= hi, by rejection.
        while True:
            x, y = rng.uniform(-hi, hi, size=2)
            if max(abs(x), abs(y)) >= lo:
                break
        speed = rng.uniform(*r.edge_start_speed_mps)
    else:
        extent = r.start_fraction * half_size_m
        x, y = rng.uniform(-extent, extent, size=2)
        speed = rng.uniform(*r.start_speed_mps)
    heading = rng.uniform(-math.pi, math.pi)
    velocity = (float(speed * math.cos(heading)), float(speed * math.sin(heading)))
    return (float(x), float(y)), velocity, edge
