"""Kalman filter for the ball's position and velocity on the plate.

This is the one velocity estimator of the toolkit: the simulator's observation builder and the
deploy loop both run it, so a policy trained in simulation sees velocities with the same lag and
noise as on the rig. It works in the plate frame (metres along the plate's own x and y axes), where
the camera measures.

Model: per axis, a constant-velocity state ``[p, v]`` driven by a known acceleration input (gravity
along the tilted plate, see :func:`deploy.observation.rolling_acceleration`) plus white
acceleration noise. Measurements are positions; one that lies more than ``gate_sigma`` standard
deviations from the prediction is rejected as an outlier, and after ``reacquire_after`` rejections
in a row the filter restarts at the new measurement (the ball really is elsewhere: it was picked up
and dropped again).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["BallStateEstimator", "EstimatorConfig", "EstimatorState"]


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise model and gating of the ball state estimator."""

    position_noise_m: float = 1.5e-3
    """Standard deviation of one position measurement (metres)."""
    accel_noise_mps2: float = 1.0
    """Standard deviation of unmodelled acceleration (m/s²): friction, spin, plate motion."""
    initial_velocity_std_mps: float = 0.3
    """Standard deviation of the velocity when the filter starts (m/s)."""
    gate_sigma: float = 5.0
    """Innovations beyond this many standard deviations are rejected as outliers."""
    reacquire_after: int = 3
    """After this many rejected measurements in a row the filter restarts at the measurement."""
    max_dropout_s: float = 0.25
    """Without an accepted measurement for this long the ball counts as lost (seconds)."""

    def __post_init__(self) -> None:
        for name in ("position_noise_m", "accel_noise_mps2", "initial_velocity_std_mps",
                     "gate_sigma", "max_dropout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EstimatorConfig.{name} must be a positive finite number, "
                                 f"got {value!r}")
        if self.reacquire_after < 1:
            raise ValueError(f"EstimatorConfig.reacquire_after must be >= 1, "
                             f"got {self.reacquire_after!r}")


@dataclass(frozen=True)
class EstimatorState:
    """What the estimator knows at one instant."""

    t_s: float
    """Time of this estimate (seconds, the caller's clock)."""
    position_m: np.ndarray
    """Ball centre in the plate frame, shape (2,), metres."""
    velocity_mps: np.ndarray
    """Ball velocity in the plate frame, shape (2,), m/s."""
    position_std_m: float
    """Largest position standard deviation of the two axes (metres)."""
    lost: bool
    """True when no measurement was accepted for ``max_dropout_s`` (or none ever)."""


class BallStateEstimator:
    """Constant-velocity Kalman filter with outlier gating, dropouts and prediction ahead.

    Both axes share one covariance structure, so the filter keeps a 2×2 covariance per axis and
    updates the two axes with the same vectorised arithmetic.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next measurement starts the filter."""
        self._t: float | None = None
        self._x = np.zeros((2, 2))  # rows: axis; columns: position, velocity
        self._P = np.zeros((2, 2, 2))  # per axis 2x2 covariance
        self._last_accept_t: float | None = None
        self._rejected_in_row = 0
        self.accepted = 0
        self.rejected = 0
        self.missing = 0

    @property
    def initialized(self) -> bool:
        """True once a first measurement has started the filter."""
        return self._t is not None

    def _start(self, t_s: float, z: np.ndarray) -> None:
        cfg = self.config
        self._t = t_s
        self._x[:, 0] = z
        self._x[:, 1] = 0.0
        self._P[:] = 0.0
        self._P[:, 0, 0] = cfg.position_noise_m**2
        self._P[:, 1, 1] = cfg.initial_velocity_std_mps**2
        self._last_accept_t = t_s
        self._rejected_in_row = 0

    @staticmethod
    def _propagate(x: np.ndarray, P: np.ndarray, dt: float, accel: np.ndarray,
                   q: float) -> tuple[np.ndarray, np.ndarray]:
        x = x.copy()
        x[:, 0] += x[:, 1] * dt + 0.5 * accel * dt * dt
        x[:, 1] += accel * dt
        # P' = F P F^T + Q with F = [[1, dt], [0, 1]] and the white-acceleration Q.
        p00, p01, p11 = P[:, 0, 0], P[:, 0, 1], P[:, 1, 1]
        n00 = p00 + 2 * dt * p01 + dt * dt * p11 + q * dt**4 / 4
        n01 = p01 + dt * p11 + q * dt**3 / 2
        n11 = p11 + q * dt * dt
        Pn = np.empty_like(P)
        Pn[:, 0, 0], Pn[:, 0, 1], Pn[:, 1, 0], Pn[:, 1, 1] = n00, n01, n01, n11
        return x, Pn

    def update(self, t_s: float, position_m: np.ndarray | None,
               accel_mps2: np.ndarray | None = None) -> EstimatorState:
        """Advance the filter to ``t_s`` and fuse a measurement taken at that time.

        ``position_m`` is the measured ball centre in the plate frame (shape (2,)) or ``None`` when
        the tracker found no ball. ``accel_mps2`` is the known acceleration input over the last
        interval (from the plate tilt); zero when omitted. Times must not go backwards.
        """
        cfg = self.config
        if position_m is not None:
            z = np.asarray(position_m, dtype=float).reshape(2)
            if not np.all(np.isfinite(z)):
                position_m = None
        if self._t is None:
            if position_m is None:
                self.missing += 1
                return self.state(t_s)
            self._start(t_s, z)
            self.accepted += 1
            return self.state(t_s)
        dt = t_s - self._t
        if dt < -1e-9:
            raise ValueError(f"estimator time went backwards: last {self._t:.6f} s, "
                             f"now {t_s:.6f} s")
        accel = np.zeros(2) if accel_mps2 is None else np.asarray(accel_mps2, dtype=float)
        self._x, self._P = self._propagate(self._x, self._P, max(dt, 0.0), accel,
                                           cfg.accel_noise_mps2**2)
        self._t = t_s
        if position_m is None:
            self.missing += 1
            return self.state(t_s)
        r = cfg.position_noise_m**2
        innovation = z - self._x[:, 0]
        s = self._P[:, 0, 0] + r
        if np.any(innovation**2 > cfg.gate_sigma**2 * s):
            self.rejected += 1
            self._rejected_in_row += 1
            if self._rejected_in_row >= cfg.reacquire_after:
                self._start(t_s, z)
            return self.state(t_s)
        k0 = self._P[:, 0, 0] / s
        k1 = self._P[:, 0, 1] / s
        self._x[:, 0] += k0 * innovation
        self._x[:, 1] += k1 * innovation
        p00, p01, p11 = self._P[:, 0, 0].copy(), self._P[:, 0, 1].copy(), self._P[:, 1, 1].copy()
        self._P[:, 0, 0] = (1 - k0) * p00
        self._P[:, 0, 1] = self._P[:, 1, 0] = (1 - k0) * p01
        self._P[:, 1, 1] = p11 - k1 * p01
        self._last_accept_t = t_s
        self._rejected_in_row = 0
        self.accepted += 1
        return self.state(t_s)

    def state(self, t_s: float | None = None, accel_mps2: np.ndarray | None = None
              ) -> EstimatorState:
        """The estimate at ``t_s`` (predicted ahead when later than the last update)."""
        if self._t is None:
            t = 0.0 if t_s is None else t_s
            return EstimatorState(t, np.zeros(2), np.zeros(2), math.inf, True)
        t = self._t if t_s is None else t_s
        x, P = self._x, self._P
        if t > self._t:
            accel = np.zeros(2) if accel_mps2 is None else np.asarray(accel_mps2, dtype=float)
            x, P = self._propagate(x, P, t - self._t, accel, self.config.accel_noise_mps2**2)
        assert self._last_accept_t is not None
        lost = (t - self._last_accept_t) > self.config.max_dropout_s
        return EstimatorState(t, x[:, 0].copy(), x[:, 1].copy(),
                              float(np.sqrt(P[:, 0, 0].max())), lost)
