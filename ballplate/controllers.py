"""Classical baselines: PID per axis and a discrete-time LQR, both through the policy interface.

Both follow the controller protocol of the toolkit: ``reset()`` at the start of an episode and
``act(obs) -> [Δθx, Δθy]`` (radians, within ±``action_bound_rad``) from the 8-value observation of
:mod:`ballplate.observation`. They are pure numpy/scipy (no PyBullet), so the deploy loop
can run them.

Plant model (both): the observation's position and velocity are rotated back into the plate frame
with the commanded tilt, where a ball rolling without slipping obeys, for small tilts,

    ẍ = +k g θy,      ÿ = −k g θx,        k = 1 / (1 + I / (m r²))

(k = 3/5 for a ping-pong ball, 5/7 for a solid one). The action changes the commanded tilt; the
servos reach it about one control step later (command delay plus slew), so the LQR treats the
tilt acting during a step as the command of ``delay_steps`` steps before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ballplate.estimator import EstimatorConfig
from ballplate.observation import (
    GRAVITY_MPS2,
    OBS_DIM,
    ROLLING_FACTOR_HOLLOW,
)
from ballplate.observation import plate_state as _plate_state
from ballplate.validation import require_positive

__all__ = ["SMALL_ANGLE_TILT_RAD", "ControlContract", "Controller", "LQRConfig", "LQRController",
           "PIDConfig", "PIDController", "lqr_gain", "lqr_model", "make_controller", "plate_state",
           "riccati_iteration"]


class Controller:
    """The controller protocol (documentation base class; duck typing is enough)."""

    def reset(self) -> None:
        """Forget the previous episode."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action ``[Δθx, Δθy]`` (radians) for one observation."""
        raise NotImplementedError


def plate_state(obs: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """``(x, y, vx, vy, θx, θy)`` in the plate frame from one 8-value observation
    (:func:`ballplate.observation.plate_state`).

    Raises:
        ValueError: the observation is not 8 finite numbers.
    """
    o = np.asarray(obs, dtype=float).reshape(-1)
    if o.shape[0] != OBS_DIM or not np.all(np.isfinite(o)):
        raise ValueError(f"observation must be {OBS_DIM} finite numbers, got {obs!r}")
    return _plate_state(o)


def _check_hold(owner: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{owner}.start_hold_s must be a finite number >= 0, got {value!r}")


def _level(theta_x: float, theta_y: float, bound: float) -> np.ndarray:
    """The action that moves the commanded tilt towards level, within ``bound``."""
    return np.array([min(max(-theta_x, -bound), bound), min(max(-theta_y, -bound), bound)],
                    dtype=np.float32)


@dataclass(frozen=True)
class PIDConfig:
    """Gains and limits of the per-axis PID (defaults tuned on the ``rig`` preset, see docs)."""

    kp_rad_per_m: float = 2.6
    """Tilt per metre of position error."""
    ki_rad_per_ms: float = 1.0
    """Tilt per metre-second of integrated error (removes level and trim offsets)."""
    kd_rad_per_mps: float = 0.9
    """Tilt per m/s of ball velocity (damping)."""
    integral_limit_rad: float = 0.05
    """The integral term's tilt is clamped to ± this (anti-windup)."""
    integral_zone_m: float = 0.03
    """The integral only grows while the ball is this close to the centre (conditional
    integration: a long recovery from the edge would otherwise wind it up)."""
    control_hz: float = 50.0
    """Control rate the controller is called at."""
    action_bound_rad: float = 0.1
    """Largest tilt change per step (the environment's action bound)."""
    rate_limit_rad: float = 0.04
    """The controller's own largest tilt change per step (0.04 rad at 50 Hz = 2 rad/s): faster
    plate moves fling a ball near the edge (centrifugal ω²r and the jolt when the servo stops)."""
    tilt_limit_rad: float = 0.25
    """Largest commanded tilt (the environment's tilt limit)."""
    start_hold_s: float = 0.0
    """Keep the plate level this long after reset: a ball dropped from high up lands and bounces
    meanwhile, and a tilted plate would throw it sideways (the observation cannot show height)."""

    def __post_init__(self) -> None:
        _check_hold("PIDConfig", self.start_hold_s)
        require_positive("PIDConfig", kp_rad_per_m=self.kp_rad_per_m,
                         integral_zone_m=self.integral_zone_m,
                         kd_rad_per_mps=self.kd_rad_per_mps,
                         integral_limit_rad=self.integral_limit_rad, control_hz=self.control_hz,
                         action_bound_rad=self.action_bound_rad,
                         rate_limit_rad=self.rate_limit_rad,
                         tilt_limit_rad=self.tilt_limit_rad)
        if not (math.isfinite(self.ki_rad_per_ms) and self.ki_rad_per_ms >= 0):
            raise ValueError(f"PIDConfig.ki_rad_per_ms must be >= 0, got {self.ki_rad_per_ms!r}")


class PIDController(Controller):
    """PD on position and velocity plus a clamped integral, per plate axis.

    The desired tilt is ``θy = −(kp x + ki ∫x + kd vx)`` and ``θx = +(kp y + ki ∫y + kd vy)``
    (signs from the plant: +θy rolls the ball to +x, +θx to −y); the action is the step towards
    it, clipped to the action bound. Anti-windup: the integral's contribution is clamped, and it
    does not grow while the desired tilt is beyond the tilt limit in the same direction.
    """

    def __init__(self, config: PIDConfig | None = None) -> None:
        self.config = config or PIDConfig()
        self._dt = 1.0 / self.config.control_hz
        self.reset()

    def reset(self) -> None:
        """Clear the integrators."""
        self._integral = [0.0, 0.0]  # metre-seconds, plate x and y
        self._t = 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One step: action ``[Δθx, Δθy]``."""
        c = self.config
        x, y, vx, vy, theta_x, theta_y = plate_state(obs)
        self._t += self._dt
        if self._t <= c.start_hold_s:
            return _level(theta_x, theta_y, min(c.action_bound_rad, c.rate_limit_rad))
        out = [0.0, 0.0]
        # Axis 0 drives θy from x with sign −1; axis 1 drives θx from y with sign +1.
        for axis, (e, v, current, sign) in enumerate(((x, vx, theta_y, -1.0),
                                                      (y, vy, theta_x, +1.0))):
            i_limit = c.integral_limit_rad / c.ki_rad_per_ms if c.ki_rad_per_ms > 0 else 0.0
            integral = self._integral[axis]
            desired = sign * (c.kp_rad_per_m * e + c.ki_rad_per_ms * integral
                              + c.kd_rad_per_mps * v)
            saturated = abs(desired) >= c.tilt_limit_rad and (desired * sign * e) > 0
            if not saturated and abs(e) < c.integral_zone_m:
                integral = min(max(integral + e * self._dt, -i_limit), i_limit)
                self._integral[axis] = integral
            desired = min(max(desired, -c.tilt_limit_rad), c.tilt_limit_rad)
            bound = min(c.action_bound_rad, c.rate_limit_rad)
            step = min(max(desired - current, -bound), bound)
            out[1 - axis] = step  # axis 0 (x) acts on θy (action index 1)
        return np.array(out, dtype=np.float32)


@dataclass(frozen=True)
class LQRConfig:
    """Weights and model of the LQR (defaults tuned on the ``rig`` preset, see docs)."""

    position_std_m: float = 0.01
    """Bryson's rule: acceptable position error (weight 1/this²)."""
    velocity_std_mps: float = 0.1
    """Acceptable velocity (weight 1/this²)."""
    tilt_std_rad: float = 0.1
    """Acceptable commanded tilt (weight 1/this²)."""
    integral_std_ms: float = 0.02
    """Acceptable integrated position error (metre-seconds); 0 disables integral action."""
    action_std_rad: float = 0.007
    """Acceptable tilt change per step (weight 1/this² on the action)."""
    rolling_factor: float = ROLLING_FACTOR_HOLLOW
    """k in ẍ = k g θ: 3/5 for a ping-pong ball, 5/7 for a solid ball."""
    delay_steps: int = 2
    """Control steps between a command and the tilt acting on the ball (servo delay + slew)."""
    integral_limit_ms: float = 0.05
    """The integral state is clamped to ± this (anti-windup, metre-seconds)."""
    integral_zone_m: float = 0.03
    """The integral only grows while the ball is this close to the centre (see PIDConfig)."""
    control_hz: float = 50.0
    """Control rate the controller is called at."""
    action_bound_rad: float = 0.1
    """Largest tilt change per step (the environment's action bound)."""
    rate_limit_rad: float = 0.04
    """The controller's own largest tilt change per step (see PIDConfig.rate_limit_rad)."""
    tilt_limit_rad: float = 0.25
    """Largest commanded tilt."""
    start_hold_s: float = 0.0
    """Keep the plate level this long after reset (see PIDConfig.start_hold_s)."""

    def __post_init__(self) -> None:
        _check_hold("LQRConfig", self.start_hold_s)
        require_positive("LQRConfig", position_std_m=self.position_std_m,
                         integral_zone_m=self.integral_zone_m,
                         velocity_std_mps=self.velocity_std_mps, tilt_std_rad=self.tilt_std_rad,
                         action_std_rad=self.action_std_rad, rolling_factor=self.rolling_factor,
                         integral_limit_ms=self.integral_limit_ms, control_hz=self.control_hz,
                         action_bound_rad=self.action_bound_rad,
                         rate_limit_rad=self.rate_limit_rad,
                         tilt_limit_rad=self.tilt_limit_rad)
        if not (math.isfinite(self.integral_std_ms) and self.integral_std_ms >= 0):
            raise ValueError(f"LQRConfig.integral_std_ms must be >= 0, "
                             f"got {self.integral_std_ms!r}")
        if not (isinstance(self.delay_steps, int) and 1 <= self.delay_steps <= 10):
            raise ValueError(f"LQRConfig.delay_steps must be an integer in [1, 10], "
                             f"got {self.delay_steps!r}")


def lqr_model(config: LQRConfig) -> tuple[np.ndarray, np.ndarray]:
    """Discrete model of one plate axis with the incremental action and the command delay.

    State ``[p, v, c(k−n), …, c(k−1), ∫p]`` with ``n = delay_steps``: the tilt acting during step
    k is ``c(k−n)``; the action ``a`` makes ``c(k) = c(k−1) + a``. Sign convention: ``p̈ = +k g c``
    (the x axis with c = θy; the y axis uses c = −θx).
    """
    T = 1.0 / config.control_hz
    G = config.rolling_factor * GRAVITY_MPS2
    n = config.delay_steps
    use_i = config.integral_std_ms > 0
    size = 2 + n + (1 if use_i else 0)
    A = np.zeros((size, size))
    B = np.zeros((size, 1))
    A[0, 0], A[0, 1], A[0, 2] = 1.0, T, 0.5 * T * T * G
    A[1, 1], A[1, 2] = 1.0, T * G
    # Command history shifts: c(k−n+1) becomes the acting one, the newest gets the action.
    for j in range(2, 2 + n - 1):
        A[j, j + 1] = 1.0
    A[1 + n, 1 + n] = 1.0
    B[1 + n, 0] = 1.0
    if use_i:
        A[size - 1, size - 1] = 1.0
        A[size - 1, 0] = T
    return A, B


def lqr_gain(config: LQRConfig) -> np.ndarray:
    """The state feedback gain K (``a = −K s``) from the discrete algebraic Riccati equation.

    Solved with ``scipy.linalg.solve_discrete_are``; where SciPy is not installed (a deploy-only
    board) the same equation is solved by iterating the Riccati recursion in numpy.
    """
    A, B = lqr_model(config)
    n = config.delay_steps
    q = [1 / config.position_std_m**2, 1 / config.velocity_std_mps**2]
    q += [1 / config.tilt_std_rad**2] * n
    if config.integral_std_ms > 0:
        q.append(1 / config.integral_std_ms**2)
    Q = np.diag(q)
    R = np.array([[1 / config.action_std_rad**2]])
    try:
        from scipy.linalg import solve_discrete_are
    except ImportError:
        P = riccati_iteration(A, B, Q, R)
    else:
        P = solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def riccati_iteration(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                      tol: float = 1e-10, max_iter: int = 200_000) -> np.ndarray:
    """Solve the discrete algebraic Riccati equation by fixed-point iteration (numpy only)."""
    P = Q.copy()
    for _ in range(max_iter):
        BtP = B.T @ P
        K = np.linalg.solve(R + BtP @ B, BtP @ A)
        P_next = Q + A.T @ P @ (A - B @ K)
        P_next = 0.5 * (P_next + P_next.T)
        if np.max(np.abs(P_next - P)) <= tol * max(1.0, np.max(np.abs(P))):
            return P_next
        P = P_next
    raise RuntimeError("the Riccati iteration did not converge; check the LQR weights")


class LQRController(Controller):
    """Infinite-horizon discrete LQR per plate axis on the incremental-action model.

    The gain comes from :func:`lqr_gain` (``scipy.linalg.solve_discrete_are``). The state the
    gain needs is assembled from the observation (position, velocity, the commanded tilt the
    observation carries) and from the controller's own memory of earlier commands and of the
    integrated position error. Commands beyond the tilt limit are not issued; the integral is
    clamped and frozen while the command saturates.
    """

    def __init__(self, config: LQRConfig | None = None) -> None:
        self.config = config or LQRConfig()
        self.K = lqr_gain(self.config)[0]
        self._dt = 1.0 / self.config.control_hz
        self.reset()

    def reset(self) -> None:
        """Clear the command history and the integrators."""
        n = self.config.delay_steps
        self._history = [[0.0] * n, [0.0] * n]  # per axis: c(k−n) … c(k−1)
        self._integral = [0.0, 0.0]
        self._started = False
        self._t = 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One step: action ``[Δθx, Δθy]``."""
        c, K = self.config, self.K
        x, y, vx, vy, theta_x, theta_y = plate_state(obs)
        self._t += self._dt
        if self._t <= c.start_hold_s:
            return _level(theta_x, theta_y, min(c.action_bound_rad, c.rate_limit_rad))
        n = c.delay_steps
        use_i = c.integral_std_ms > 0
        out = [0.0, 0.0]
        # Axis 0: plate x, command θy. Axis 1: plate y, command −θx (so p̈ = +k g c on both).
        for axis, (p, v, current) in enumerate(((x, vx, theta_y), (y, vy, -theta_x))):
            hist = self._history[axis]
            if not self._started:
                hist[:] = [current] * n
            hist[-1] = current  # the observation carries the latest command
            s = [p, v, *hist]
            if use_i:
                s.append(self._integral[axis])
            a = -float(np.dot(K, s))
            bound = min(c.action_bound_rad, c.rate_limit_rad)
            a = min(max(a, -bound), bound)
            new = min(max(current + a, -c.tilt_limit_rad), c.tilt_limit_rad)
            a = new - current
            if use_i and abs(new) < c.tilt_limit_rad and abs(p) < c.integral_zone_m:
                self._integral[axis] = min(max(self._integral[axis] + p * self._dt,
                                               -c.integral_limit_ms), c.integral_limit_ms)
            hist[:-1] = hist[1:]
            hist[-1] = new
            out[1 - axis] = a if axis == 0 else -a
        self._started = True
        return np.array(out, dtype=np.float32)


SMALL_ANGLE_TILT_RAD = 0.25
"""Beyond about this tilt the small-angle plant model fails and a fast ball hops: the baselines
keep to it even where a rig allows more (the seed preset's ±45°)."""


@dataclass(frozen=True)
class ControlContract:
    """What a classical controller and the loop that runs it agree on.

    The defaults are the ``rig`` preset's (``ballplate.sim.presets.make_config("rig")``, a test
    holds them equal), so the deploy path runs ``--policy pid`` or ``lqr`` without the simulator;
    :func:`ballplate.sim.presets.controller_contract` gives any preset's.
    """

    control_hz: float = 50.0
    """Control rate (Hz)."""
    tilt_limit_rad: float = 0.25
    """Largest commanded tilt of the rig (radians; the controllers keep within
    :data:`SMALL_ANGLE_TILT_RAD` too)."""
    action_bound_rad: float = 0.1
    """Largest tilt change per step (radians)."""
    rolling_factor: float = ROLLING_FACTOR_HOLLOW
    """k in ẍ = k g θ of the rig's ball (3/5 hollow, 5/7 solid)."""
    start_hold_s: float = 0.0
    """Keep the plate level this long after reset (a dropped ball's fall and bounces)."""
    velocity_limit_mps: float = 1.0
    """Velocity clip of the observation (m/s)."""
    assumed_latency_s: float = 0.04
    """Exposure-to-estimator latency the observation builder dates frames back by (seconds)."""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    """Kalman filter settings of the observation builder."""

    def __post_init__(self) -> None:
        _check_hold("ControlContract", self.start_hold_s)
        require_positive("ControlContract", control_hz=self.control_hz,
                         tilt_limit_rad=self.tilt_limit_rad,
                         action_bound_rad=self.action_bound_rad,
                         rolling_factor=self.rolling_factor,
                         velocity_limit_mps=self.velocity_limit_mps)


def make_controller(name: str, contract: ControlContract | None = None,
                    **overrides: object) -> Controller:
    """``"pid"`` or ``"lqr"`` for a contract's rate, limits and ball (default: the ``rig``
    preset's); ``overrides`` are fields of :class:`PIDConfig` or :class:`LQRConfig`.

    Raises:
        ValueError: an unknown name, or a value the controller's config refuses.
    """
    c = ControlContract() if contract is None else contract
    common: dict[str, object] = {"control_hz": c.control_hz,
                                 "action_bound_rad": c.action_bound_rad,
                                 "tilt_limit_rad": min(c.tilt_limit_rad, SMALL_ANGLE_TILT_RAD),
                                 "start_hold_s": c.start_hold_s}
    if name == "pid":
        return PIDController(PIDConfig(**{**common, **overrides}))
    if name == "lqr":
        common["rolling_factor"] = c.rolling_factor
        return LQRController(LQRConfig(**{**common, **overrides}))
    raise ValueError(f"unknown controller {name!r}; choose 'pid' or 'lqr' (or give a policy path)")
