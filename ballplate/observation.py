"""The observation contract, defined once for the simulator and the deploy loop.

A policy sees ``[x, y, z, vx, vy, vz, θx, θy]`` (float32):

=====  =========  =====  ==========================================================================
index  name       unit   meaning
=====  =========  =====  ==========================================================================
0      x          m      ball centre relative to the plate centre, world x (horizontal)
1      y          m      ball centre relative to the plate centre, world y (horizontal)
2      z          m      ball centre height above the plate centre, world z (up)
3      vx         m/s    ball velocity, world x, clipped to ±``velocity_limit_mps`` (default 1)
4      vy         m/s    ball velocity, world y, clipped likewise
5      vz         m/s    ball velocity, world z, clipped likewise
6      theta_x    rad    commanded plate tilt about the world x axis (right-handed)
7      theta_y    rad    commanded plate tilt about the plate's y axis (right-handed)
=====  =========  =====  ==========================================================================

Frames. The plate frame has its origin at the centre of the plate's top surface, x and y in the
surface, z normal to it. The plate is tilted by two joints in series: the outer one about the
world x axis by θx, the inner one about the (tilted) y axis by θy, so a plate-frame vector ``p``
is ``R @ p`` in the world with ``R = Rx(θx) @ Ry(θy)``. Positive θy lowers the plate's +x edge
and the ball rolls towards +x; positive θx raises the +y edge and the ball rolls towards −y.

How the numbers are made. The camera measures the ball centre in the plate frame (u, v); the
:class:`~ballplate.estimator.BallStateEstimator` filters it into position and velocity in
the plate
frame; :class:`ObservationBuilder` rotates both into the world frame with the commanded tilt, puts
the ball centre one radius above the surface (it rolls on the plate) and clips the velocities.
The simulator feeds the same builder with measured positions (noise, latency and frame rate
applied), so training and deployment see the same thing.
"""

from __future__ import annotations

import math

import numpy as np

from ballplate.estimator import BallStateEstimator, EstimatorConfig, EstimatorState
from ballplate.validation import require_positive, require_range

__all__ = [
    "CONTRACT_V1",
    "CONTRACT_V2",
    "GRAVITY_MPS2",
    "OBS_CONTRACTS",
    "OBS_DIM",
    "OBS_NAMES",
    "OBS_UNITS",
    "OBS2_NAMES",
    "OBS2_UNITS",
    "ObservationBuilder",
    "ObservationMemory",
    "plate_state",
    "observation_bounds",
    "plate_rotation",
    "rolling_acceleration",
    "ROLLING_FACTOR_HOLLOW",
    "ROLLING_FACTOR_SOLID",
]

OBS_NAMES: tuple[str, ...] = ("x", "y", "z", "vx", "vy", "vz", "theta_x", "theta_y")
OBS_UNITS: tuple[str, ...] = ("m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad")
OBS_DIM = len(OBS_NAMES)
OBS2_NAMES: tuple[str, ...] = OBS_NAMES + ("prev_theta_x", "prev_theta_y", "int_x", "int_y")
"""Contract ``ballplate-obs/2``: the 8 values, the commanded tilt one control step earlier, and
the time integral of the ball's plate-frame position (see :class:`ObservationMemory`)."""
OBS2_UNITS: tuple[str, ...] = OBS_UNITS + ("rad", "rad", "m*s", "m*s")
CONTRACT_V1 = "ballplate-obs/1"
CONTRACT_V2 = "ballplate-obs/2"
OBS_CONTRACTS: dict[str, tuple[str, ...]] = {CONTRACT_V1: OBS_NAMES, CONTRACT_V2: OBS2_NAMES}
"""Observation contracts by name (the ONNX metadata ``obs_contract``; absent means v1)."""
GRAVITY_MPS2 = 9.81
# Translational share of gravity for a ball rolling without slipping: 1 / (1 + I / (m r²)).
ROLLING_FACTOR_SOLID = 5.0 / 7.0  # solid sphere, I = 2/5 m r² (steel, glass, rubber)
ROLLING_FACTOR_HOLLOW = 3.0 / 5.0  # thin shell, I = 2/3 m r² (ping-pong ball)


def observation_bounds(position_limit_m: float = 1.0, velocity_limit_mps: float = 1.0,
                       tilt_limit_rad: float = math.pi / 4) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the observation vector (float32), in the order of OBS_NAMES."""
    high = np.array([position_limit_m] * 3 + [velocity_limit_mps] * 3 + [tilt_limit_rad] * 2,
                    dtype=np.float32)
    return -high, high


def plate_rotation(theta_x: float, theta_y: float) -> np.ndarray:
    """Rotation from the plate frame to the world frame, ``Rx(θx) @ Ry(θy)``."""
    cx, sx = math.cos(theta_x), math.sin(theta_x)
    cy, sy = math.cos(theta_y), math.sin(theta_y)
    return np.array([
        [cy, 0.0, sy],
        [sx * sy, cx, -sx * cy],
        [-cx * sy, sx, cx * cy],
    ])


def rolling_acceleration(theta_x: float, theta_y: float,
                         rolling_factor: float = ROLLING_FACTOR_SOLID) -> np.ndarray:
    """In-plane acceleration (plate frame, m/s²) of a ball rolling on the tilted plate."""
    return np.array(_rolling_acceleration(theta_x, theta_y, rolling_factor))


def _rolling_acceleration(theta_x: float, theta_y: float,
                          rolling_factor: float) -> tuple[float, float]:
    # Gravity in the plate frame is R^T (0, 0, -g) = -g (R[2, 0], R[2, 1], R[2, 2]).
    g = rolling_factor * GRAVITY_MPS2
    return g * math.cos(theta_x) * math.sin(theta_y), -g * math.sin(theta_x)


class ObservationBuilder:
    """Turns measured ball positions (plate frame) and the commanded tilt into observations.

    One instance per episode or deploy session; call :meth:`reset` between episodes. The
    estimator's configuration is part of the observation contract and is stored with an exported
    policy.
    """

    def __init__(self, ball_radius_m: float, estimator_config: EstimatorConfig | None = None,
                 velocity_limit_mps: float = 1.0,
                 rolling_factor: float = ROLLING_FACTOR_SOLID) -> None:
        require_range("", "ball_radius_m", ball_radius_m, lo=0, lo_open=True)
        require_range("", "velocity_limit_mps", velocity_limit_mps, lo=0, lo_open=True)
        self.ball_radius_m = float(ball_radius_m)
        self.velocity_limit_mps = float(velocity_limit_mps)
        self.rolling_factor = float(rolling_factor)
        self.estimator = BallStateEstimator(estimator_config)
        self._tilt = (0.0, 0.0)

    def reset(self) -> None:
        """Start a new episode: the estimator forgets the ball."""
        self.estimator.reset()
        self._tilt = (0.0, 0.0)

    def update(self, t_s: float, measured_uv_m: np.ndarray | None,
               tilt_rad: tuple[float, float]) -> EstimatorState:
        """Fuse one camera measurement taken at ``t_s`` (plate frame metres, or None if unseen).

        ``tilt_rad`` is the commanded tilt (θx, θy) that held during the interval before ``t_s``;
        it gives the estimator its acceleration input.
        """
        if measured_uv_m is None:
            self.update_xy(t_s, None, 0.0, tilt_rad)
        else:
            self.update_xy(t_s, float(measured_uv_m[0]), float(measured_uv_m[1]), tilt_rad)
        return self.estimator.state(t_s)

    def update_xy(self, t_s: float, u: float | None, v: float,
                  tilt_rad: tuple[float, float]) -> None:
        """:meth:`update` on plain floats (``u`` None: unseen), returning nothing."""
        a0, a1 = self._accel()
        self._tilt = (float(tilt_rad[0]), float(tilt_rad[1]))
        self.estimator.update_xy(t_s, u, v, a0, a1)

    def _accel(self) -> tuple[float, float]:
        """:func:`rolling_acceleration` of the held tilt, as two floats."""
        return _rolling_acceleration(self._tilt[0], self._tilt[1], self.rolling_factor)

    def observation(self, t_s: float, tilt_rad: tuple[float, float]) -> np.ndarray:
        """The observation at ``t_s`` (predicted ahead from the last measurement)."""
        u, v, a, b = self.estimator.predict_xy(t_s, *self._accel())
        return self._compose(u, v, a, b, float(tilt_rad[0]), float(tilt_rad[1]))

    def compose(self, position_uv_m: np.ndarray, velocity_uv_mps: np.ndarray,
                tilt_rad: tuple[float, float]) -> np.ndarray:
        """Observation vector from a plate-frame position and velocity and the commanded tilt."""
        return self._compose(float(position_uv_m[0]), float(position_uv_m[1]),
                             float(velocity_uv_mps[0]), float(velocity_uv_mps[1]),
                             float(tilt_rad[0]), float(tilt_rad[1]))

    def _compose(self, u: float, v: float, a: float, b: float, theta_x: float,
                 theta_y: float) -> np.ndarray:
        # R @ (u, v, r) and R @ (u', v', 0) with R = plate_rotation(θx, θy), written out: this
        # runs every control step and numpy on 3-vectors costs more than the arithmetic.
        cx, sx = math.cos(theta_x), math.sin(theta_x)
        cy, sy = math.cos(theta_y), math.sin(theta_y)
        r = self.ball_radius_m
        lim = self.velocity_limit_mps
        vx = cy * a
        vy = sx * sy * a + cx * b
        vz = -cx * sy * a + sx * b
        vx = lim if vx > lim else (-lim if vx < -lim else vx)
        vy = lim if vy > lim else (-lim if vy < -lim else vy)
        vz = lim if vz > lim else (-lim if vz < -lim else vz)
        return np.array((cy * u + sy * r, sx * sy * u + cx * v - sx * cy * r,
                         -cx * sy * u + sx * v + cx * cy * r, vx, vy, vz, theta_x, theta_y),
                        dtype=np.float32)


def plate_state(obs: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """``(x, y, vx, vy, θx, θy)`` in the plate frame from one observation (v1 or v2).

    The observation holds world-frame vectors; the commanded tilt it carries is the rotation the
    observation builder used, so rotating back (``R^T``) recovers the estimator's plate-frame
    values.

    Raises:
        ValueError: the observation is shorter than 8 values or not finite.
    """
    o = np.asarray(obs, dtype=float).reshape(-1)
    if o.shape[0] < OBS_DIM or not np.all(np.isfinite(o)):
        raise ValueError(f"observation must be at least {OBS_DIM} finite numbers, got {obs!r}")
    theta_x, theta_y = float(o[6]), float(o[7])
    cx, sx = math.cos(theta_x), math.sin(theta_x)
    cy, sy = math.cos(theta_y), math.sin(theta_y)
    # R^T rows of R = Rx(θx) Ry(θy): (cy, sx sy, −cx sy) and (0, cx, sx).
    x = cy * o[0] + sx * sy * o[1] - cx * sy * o[2]
    y = cx * o[1] + sx * o[2]
    vx = cy * o[3] + sx * sy * o[4] - cx * sy * o[5]
    vy = cx * o[4] + sx * o[5]
    return float(x), float(y), float(vx), float(vy), theta_x, theta_y


class ObservationMemory:
    """Builds contract ``ballplate-obs/2`` from the 8-value observations of one episode.

    Appends to each observation the commanded tilt of the step before (``prev_theta_x``,
    ``prev_theta_y``; at the first step the current one) and the integral over time of the
    ball's plate-frame position (``int_x``, ``int_y``, metre-seconds), integrated as the LQR of
    ``ballplate.controllers`` integrates it: a step's position counts (times the control
    period) only while the ball is within ``integral_zone_m`` of the centre on that axis and the
    command that followed it is inside the tilt limit, and the integral is clamped to
    ``±integral_limit_ms``. The integral of step k holds the positions of steps before k, so
    a policy reading it acts on what the LQR would. Call :meth:`reset` at each episode start.
    """

    def __init__(self, period_s: float, integral_zone_m: float = 0.03,
                 integral_limit_ms: float = 0.05, tilt_limit_rad: float = 0.25) -> None:
        require_positive("ObservationMemory", period_s=period_s, integral_zone_m=integral_zone_m,
                         integral_limit_ms=integral_limit_ms, tilt_limit_rad=tilt_limit_rad)
        self.period_s = float(period_s)
        self.integral_zone_m = float(integral_zone_m)
        self.integral_limit_ms = float(integral_limit_ms)
        self.tilt_limit_rad = float(tilt_limit_rad)
        self.reset()

    def reset(self) -> None:
        """Forget the episode: no previous command, integrals at zero."""
        self._prev: tuple[float, float, float, float] | None = None  # x, y, θx, θy
        self._int = [0.0, 0.0]

    @property
    def settings(self) -> dict[str, float]:
        """The values that define this contract's extra entries (stored in ONNX metadata)."""
        return {"period_s": self.period_s, "integral_zone_m": self.integral_zone_m,
                "integral_limit_ms": self.integral_limit_ms,
                "tilt_limit_rad": self.tilt_limit_rad}

    def extend(self, obs: np.ndarray) -> np.ndarray:
        """The 12-value observation (float32) for the next 8-value one of the episode."""
        o = np.asarray(obs, dtype=np.float32).reshape(-1)
        if o.shape[0] != OBS_DIM:
            raise ValueError(f"ObservationMemory.extend takes the {OBS_DIM}-value observation, "
                             f"got shape {o.shape}")
        x, y, _, _, theta_x, theta_y = plate_state(o)
        prev = self._prev
        if prev is None:
            prev_tx, prev_ty = theta_x, theta_y
        else:
            px, py, prev_tx, prev_ty = prev
            lim, zone, cap, dt = (self.tilt_limit_rad, self.integral_zone_m,
                                  self.integral_limit_ms, self.period_s)
            # Axis x is driven by θy, axis y by θx: the command that followed the previous step
            # is the tilt this observation carries.
            for i, (p, command) in enumerate(((px, theta_y), (py, theta_x))):
                if abs(command) < lim and abs(p) < zone:
                    self._int[i] = min(max(self._int[i] + p * dt, -cap), cap)
        self._prev = (x, y, theta_x, theta_y)
        out = np.empty(len(OBS2_NAMES), dtype=np.float32)
        out[:OBS_DIM] = o
        out[OBS_DIM:] = (prev_tx, prev_ty, self._int[0], self._int[1])
        return out
