"""Kalman filter for the ball's position and velocity on the plate.

This is the one velocity estimator of the toolkit: the simulator's observation builder and the
deploy loop both run it, so a policy trained in simulation sees velocities with the same lag and
noise as on the rig. It works in the plate frame (metres along the plate's own x and y axes), where
the camera measures.

Model: per axis, a constant-velocity state ``[p, v]`` driven by a known acceleration input (gravity
along the tilted plate, see :func:`ballplate.observation.rolling_acceleration`) plus white
acceleration noise. Measurements are positions; one that lies more than ``gate_sigma`` standard
deviations from the prediction is rejected as an outlier, and after ``reacquire_after`` rejections
in a row the filter restarts at the new measurement (the ball really is elsewhere: it was picked up
and dropped again).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.validation import check_field_types, require_positive, require_range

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
        check_field_types(self)
        require_positive("EstimatorConfig", position_noise_m=self.position_noise_m,
                         accel_noise_mps2=self.accel_noise_mps2,
                         initial_velocity_std_mps=self.initial_velocity_std_mps,
                         gate_sigma=self.gate_sigma, max_dropout_s=self.max_dropout_s)
        require_range("EstimatorConfig", "reacquire_after", self.reacquire_after, lo=1,
                      integer=True)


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

    The two axes are independent and share one structure, so the state is kept as plain floats
    (position and velocity per axis, and the three distinct entries of each axis's 2×2
    covariance): numpy calls on arrays of two cost more than the arithmetic itself, and this runs
    every control step in training.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next measurement starts the filter."""
        self._t: float | None = None
        self._x = [0.0, 0.0, 0.0, 0.0]  # p0, v0, p1, v1
        self._P = [0.0] * 6  # per axis: var(p), cov(p, v), var(v)
        self._last_accept_t = 0.0
        self._rejected_in_row = 0
        self.accepted = 0
        self.rejected = 0
        self.missing = 0

    @property
    def initialized(self) -> bool:
        """True once a first measurement has started the filter."""
        return self._t is not None

    def _start(self, t_s: float, z0: float, z1: float) -> None:
        cfg = self.config
        r = cfg.position_noise_m**2
        v = cfg.initial_velocity_std_mps**2
        self._t = t_s
        self._x = [z0, 0.0, z1, 0.0]
        self._P = [r, 0.0, v, r, 0.0, v]
        self._last_accept_t = t_s
        self._rejected_in_row = 0

    @staticmethod
    def _propagate(x: list[float], P: list[float], dt: float, a0: float, a1: float,
                   q: float) -> tuple[list[float], list[float]]:
        # x' = F x + B a and P' = F P F^T + Q, F = [[1, dt], [0, 1]], white-acceleration Q;
        # written out per axis (this runs every camera frame of every training step).
        xn = BallStateEstimator._predict(x, dt, a0, a1)
        dt2 = dt * dt
        q4, q3, q2 = q * dt2 * dt2 / 4, q * dt2 * dt / 2, q * dt2
        p00, p01, p11, r00, r01, r11 = P
        Pn = [p00 + 2 * dt * p01 + dt2 * p11 + q4, p01 + dt * p11 + q3, p11 + q2,
              r00 + 2 * dt * r01 + dt2 * r11 + q4, r01 + dt * r11 + q3, r11 + q2]
        return xn, Pn

    @staticmethod
    def _predict(x: list[float], dt: float, a0: float, a1: float) -> list[float]:
        """The state ``[p0, v0, p1, v1]`` ``dt`` later under the acceleration input."""
        dt2 = dt * dt
        return [x[0] + x[1] * dt + 0.5 * a0 * dt2, x[1] + a0 * dt,
                x[2] + x[3] * dt + 0.5 * a1 * dt2, x[3] + a1 * dt]

    @staticmethod
    def _accel(accel_mps2: np.ndarray | None) -> tuple[float, float]:
        if accel_mps2 is None:
            return 0.0, 0.0
        return float(accel_mps2[0]), float(accel_mps2[1])

    def update(self, t_s: float, position_m: np.ndarray | None,
               accel_mps2: np.ndarray | None = None) -> EstimatorState:
        """Advance the filter to ``t_s`` and fuse a measurement taken at that time.

        ``position_m`` is the measured ball centre in the plate frame (shape (2,)) or ``None`` when
        the tracker found no ball. ``accel_mps2`` is the known acceleration input over the last
        interval (from the plate tilt); zero when omitted. Times must not go backwards.
        """
        a0, a1 = self._accel(accel_mps2)
        if position_m is None:
            self.update_xy(t_s, None, 0.0, a0, a1)
        else:
            self.update_xy(t_s, float(position_m[0]), float(position_m[1]), a0, a1)
        return self.state(t_s)

    def update_xy(self, t_s: float, z0: float | None, z1: float, a0: float = 0.0,
                  a1: float = 0.0) -> None:
        """:meth:`update` on plain floats, returning nothing (the simulator's per-step path).

        ``z0`` is ``None`` when no ball was seen; ``a0``, ``a1`` the acceleration input.
        """
        cfg = self.config
        seen = z0 is not None and math.isfinite(z0) and math.isfinite(z1)
        if self._t is None:
            if not seen:
                self.missing += 1
            else:
                self._start(t_s, z0, z1)
                self.accepted += 1
            return
        dt = t_s - self._t
        if dt < -1e-9:
            raise ValueError(f"estimator time went backwards: last {self._t:.6f} s, "
                             f"now {t_s:.6f} s")
        self._x, self._P = self._propagate(self._x, self._P, max(dt, 0.0), a0, a1,
                                           cfg.accel_noise_mps2**2)
        self._t = t_s
        if not seen:
            self.missing += 1
            return
        x, P = self._x, self._P
        r = cfg.position_noise_m**2
        i0, i1 = z0 - x[0], z1 - x[2]
        s0, s1 = P[0] + r, P[3] + r
        gate = cfg.gate_sigma**2
        if i0 * i0 > gate * s0 or i1 * i1 > gate * s1:
            self.rejected += 1
            self._rejected_in_row += 1
            if self._rejected_in_row >= cfg.reacquire_after:
                self._start(t_s, z0, z1)
            return
        # Per axis: gain K = P[:, 0] / s, x += K · innovation, P = (I − K H) P.
        p00, p01, p11, r00, r01, r11 = P
        k0, k1 = p00 / s0, p01 / s0
        x[0] += k0 * i0
        x[1] += k1 * i0
        P[0], P[1], P[2] = (1 - k0) * p00, (1 - k0) * p01, p11 - k1 * p01
        k0, k1 = r00 / s1, r01 / s1
        x[2] += k0 * i1
        x[3] += k1 * i1
        P[3], P[4], P[5] = (1 - k0) * r00, (1 - k0) * r01, r11 - k1 * r01
        self._last_accept_t = t_s
        self._rejected_in_row = 0
        self.accepted += 1

    def state(self, t_s: float | None = None, accel_mps2: np.ndarray | None = None
              ) -> EstimatorState:
        """The estimate at ``t_s`` (predicted ahead when later than the last update)."""
        if self._t is None:
            t = 0.0 if t_s is None else t_s
            return EstimatorState(t, np.zeros(2), np.zeros(2), math.inf, True)
        t = self._t if t_s is None else t_s
        x, P = self._x, self._P
        if t > self._t:
            a0, a1 = self._accel(accel_mps2)
            x, P = self._propagate(x, P, t - self._t, a0, a1, self.config.accel_noise_mps2**2)
        lost = (t - self._last_accept_t) > self.config.max_dropout_s
        return EstimatorState(t, np.array((x[0], x[2])), np.array((x[1], x[3])),
                              math.sqrt(max(P[0], P[3])), lost)

    def predict_xy(self, t_s: float, a0: float = 0.0, a1: float = 0.0
                   ) -> tuple[float, float, float, float]:
        """Position and velocity ``(p0, p1, v0, v1)`` at ``t_s`` as plain floats (zeros before
        the first measurement): the numbers of :meth:`state` without building arrays."""
        if self._t is None:
            return 0.0, 0.0, 0.0, 0.0
        x = self._predict(self._x, t_s - self._t, a0, a1) if t_s > self._t else self._x
        return x[0], x[2], x[1], x[3]
