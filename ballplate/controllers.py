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

__all__ = ["CLASSICAL_RATE_LIMIT_RADPS", "CONTROLLERS", "LQR_ACTION_STD_RADPS",
           "SMALL_ANGLE_TILT_RAD", "ControlContract", "Controller", "LQRConfig",
           "LQRController", "MoabPIDConfig", "MoabPIDController", "PIDConfig", "PIDController",
           "RigMismatchError", "check_controller_rig", "contract_for_rig", "lqr_gain",
           "lqr_model", "make_controller", "plate_state", "riccati_iteration"]

CONTROLLERS = ("pid", "lqr", "moab-pid")
"""The classical controllers by name (:func:`make_controller`)."""


class RigMismatchError(ValueError):
    """A controller or policy made for one rig, asked to run another."""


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


CLASSICAL_RATE_LIMIT_RADPS = 2.0
"""The baselines' own top tilt speed (rad/s): 0.04 rad a step at the ``rig`` rig's 50 Hz, where
it was tuned (faster plate moves fling a ball near the edge); on another rig's rate it is the
same speed, never more than the plate's own."""

LQR_ACTION_STD_RADPS = 0.35
"""The LQR's acceptable tilt speed (rad/s): 0.007 rad a step at 50 Hz, where it was tuned. The
Riccati cost is summed per step, so the per-step weight that keeps the same trade-off at
another rate is this times the control period."""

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
    rate_limit_radps: float = CLASSICAL_RATE_LIMIT_RADPS
    """The classical controllers' top tilt speed (rad/s; per step it is this over
    ``control_hz``): :data:`CLASSICAL_RATE_LIMIT_RADPS`, or the rig's plate speed if slower."""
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
    rig_name: str = "rig"
    """The rig the contract is for (:mod:`ballplate.rigs`; default: the ``rig`` rig)."""
    rig_hash: str = ""
    """Its :meth:`~ballplate.rigs.Rig.content_hash` ("": the ``rig`` rig's)."""

    def __post_init__(self) -> None:
        _check_hold("ControlContract", self.start_hold_s)
        require_positive("ControlContract", control_hz=self.control_hz,
                         tilt_limit_rad=self.tilt_limit_rad,
                         action_bound_rad=self.action_bound_rad,
                         rate_limit_radps=self.rate_limit_radps,
                         rolling_factor=self.rolling_factor,
                         velocity_limit_mps=self.velocity_limit_mps)


def contract_for_rig(rig: object) -> ControlContract:
    """The contract of a :class:`ballplate.rigs.Rig` without the simulator (deploy on a small
    board): its control rate, tilt limit, ball and camera latency, the baselines' top tilt
    speed (:data:`CLASSICAL_RATE_LIMIT_RADPS`, at most the plate's speed; per second, so a 30 Hz
    rig gets the speed a 50 Hz one has), and its name and hash. The simulator's
    :func:`ballplate.sim.presets.controller_contract` gives the same rate, limits and ball, and
    adds the start hold.
    """
    from ballplate.rigs import Rig, check_rig

    if not isinstance(rig, Rig):
        raise TypeError(f"contract_for_rig needs a ballplate.rigs.Rig, got {type(rig).__name__}")
    shell = 2.0 / 3.0 if rig.ball.hollow else 2.0 / 5.0
    if rig.mechanism.kind == "two-servo-direct":
        speed = rig.servos.speed_rad_per_s
    else:
        speed = check_rig(rig).plate_speed_rad_per_s
    return ControlContract(control_hz=rig.control.rate_hz,
                           tilt_limit_rad=rig.control.tilt_limit_rad,
                           action_bound_rad=max(0.1, speed / rig.control.rate_hz),
                           rate_limit_radps=min(CLASSICAL_RATE_LIMIT_RADPS, speed),
                           rolling_factor=1.0 / (1.0 + shell),
                           assumed_latency_s=rig.sensor.latency_s, rig_name=rig.name,
                           rig_hash=rig.content_hash())


def check_controller_rig(controller: object, rig_name: str, rig_hash: str) -> None:
    """Refuse a classical controller made for another rig (its ``made_for`` attribute, set by
    :func:`make_controller`); a controller without one passes.

    Raises:
        RigMismatchError: one line naming both rigs.
    """
    made_for = getattr(controller, "made_for", None)
    if made_for is None:
        return
    name, digest = made_for
    if digest and rig_hash and digest != rig_hash:
        label = getattr(controller, "name", type(controller).__name__)
        raise RigMismatchError(f"{label} was made for rig {name!r} ({digest}), not rig "
                               f"{rig_name!r} ({rig_hash}): make it with --rig {rig_name}")


def _per_step(per_second: float, control_hz: float) -> float:
    """A per-second figure as a per-step one (to 12 digits: 0.35 / 50 is 0.007, not 0.00699…)."""
    return round(per_second / control_hz, 12)


def make_controller(name: str, contract: ControlContract | None = None,
                    **overrides: object) -> Controller:
    """``"pid"``, ``"lqr"`` or ``"moab-pid"`` for a contract's rate, limits and ball (default:
    the ``rig`` preset's); ``overrides`` are fields of :class:`PIDConfig`, :class:`LQRConfig` or
    :class:`MoabPIDConfig`. The controller's ``made_for`` is ``(rig_name, rig_hash)`` of the
    contract (:func:`check_controller_rig`).

    Raises:
        ValueError: an unknown name, or a value the controller's config refuses.
    """
    c = ControlContract() if contract is None else contract
    # Limits and weights per second, turned into the per-step values at the contract's rate
    # (at the rig rig's 50 Hz: 0.04 rad and 0.007 rad, the values the defaults were tuned at).
    # The tilt stays within the small-angle cap: on the Moab (±22°, its arms reach 17.4° in
    # every direction) 0.25 rad is inside the reach, so every command is a pose the plate takes.
    common: dict[str, object] = {"control_hz": c.control_hz,
                                 "action_bound_rad": c.action_bound_rad,
                                 "rate_limit_rad": _per_step(c.rate_limit_radps, c.control_hz),
                                 "tilt_limit_rad": min(c.tilt_limit_rad, SMALL_ANGLE_TILT_RAD),
                                 "start_hold_s": c.start_hold_s}
    controller: Controller
    if name == "pid":
        controller = PIDController(PIDConfig(**{**common, **overrides}))
    elif name == "lqr":
        common["rolling_factor"] = c.rolling_factor
        common["action_std_rad"] = _per_step(LQR_ACTION_STD_RADPS, c.control_hz)
        controller = LQRController(LQRConfig(**{**common, **overrides}))
    elif name == "moab-pid":
        controller = MoabPIDController(MoabPIDConfig(**{
            "control_hz": c.control_hz, "action_bound_rad": c.action_bound_rad,
            "tilt_limit_rad": c.tilt_limit_rad, **overrides}))
    else:
        raise ValueError(f"unknown controller {name!r}; choose one of "
                         f"{', '.join(CONTROLLERS)} (or give a policy path)")
    controller.name = name  # type: ignore[attr-defined]
    controller.made_for = (c.rig_name, c.rig_hash)  # type: ignore[attr-defined]
    return controller


@dataclass(frozen=True)
class MoabPIDConfig:
    """Project Moab's stock PID (microsoft/moabian ``sw/controllers.py`` ``pid_controller`` at
    4298a6b4, with ``sw/env.py``'s state): gains in degrees of plate angle per metre."""

    kp_deg_per_m: float = 75.0
    """Proportional gain (moabian ``Kp``)."""
    ki_deg_per_m: float = 0.5
    """Gain on the running sum of positions (moabian ``Ki``; per metre of summed samples, not
    per metre-second)."""
    kd_deg_per_mps: float = 45.0
    """Gain on the finite-difference velocity (moabian ``Kd``)."""
    max_angle_deg: float = 22.0
    """Each plate angle is clipped to ± this (moabian ``max_angle``)."""
    control_hz: float = 30.0
    """Rate of the finite difference, ``(x - x_prev) · frequency`` (moabian ``MoabEnv``'s 30)."""
    action_bound_rad: float = 0.1745
    """Largest tilt change per step the loop accepts (the environment's action bound): the
    controller commands absolute angles, so a larger jump is made over several steps."""
    tilt_limit_rad: float = math.radians(22.0)
    """The rig's tilt limit (the angle is also clipped to it)."""
    velocity: str = "estimate"
    """Where the ball velocity comes from: ``"estimate"``, the observation's (the estimator's
    velocity, what the device's difference of raw camera centroids measures), or
    ``"difference"``, moabian's ``(x - x_prev) · control_hz`` of the observation's position.
    The toolkit's position is the latency-compensated estimate, not a raw centroid: its
    difference jumps by 5-10 mm a step (measured on ``moab-task``), which Kd · control_hz =
    1350°/m turns into ±7° of command every step; the device differentiates centroids whose
    noise is a fraction of a millimetre (see docs/sim.md, "Moab's PID")."""

    def __post_init__(self) -> None:
        if self.velocity not in ("estimate", "difference"):
            raise ValueError(f"MoabPIDConfig.velocity must be 'estimate' or 'difference', "
                             f"got {self.velocity!r}")
        require_positive("MoabPIDConfig", kp_deg_per_m=self.kp_deg_per_m,
                         kd_deg_per_mps=self.kd_deg_per_mps, max_angle_deg=self.max_angle_deg,
                         control_hz=self.control_hz, action_bound_rad=self.action_bound_rad,
                         tilt_limit_rad=self.tilt_limit_rad)
        if not (math.isfinite(self.ki_deg_per_m) and self.ki_deg_per_m >= 0):
            raise ValueError(f"MoabPIDConfig.ki_deg_per_m must be >= 0, "
                             f"got {self.ki_deg_per_m!r}")


class MoabPIDController(Controller):
    """Project Moab's stock PID on the toolkit's observation (written anew from its formula).

    Per step, with ``(x, y)`` the ball position in the plate frame (metres): the velocity is the
    observation's estimate (``velocity = "estimate"``, the default) or the finite difference
    ``(x - x_prev) · control_hz`` (``"difference"``; ``x_prev`` is the first position seen,
    so the first step has no difference kick), the integral the running sum of positions
    including this one (``sum_x += x``), and
    ``pitch = clip(Kp x + Ki sum_x + Kd vel_x, ±max_angle)``,
    ``roll = clip(Kp y + Ki sum_y + Kd vel_y, ±max_angle)`` in degrees. In moabian a positive
    pitch raises the plate's +x side and a positive roll its +y side, which is the toolkit's
    ``θy = -pitch``, ``θx = roll`` (:func:`ballplate.rigs.moabian_to_tilt`). The action is the
    step from the commanded tilt to that angle, clipped to the action bound.
    """

    def __init__(self, config: MoabPIDConfig | None = None) -> None:
        self.config = config or MoabPIDConfig()
        self.reset()

    def reset(self) -> None:
        """moabian's ``MoabEnv.reset``: a new derivative and sums of 0. moabian's derivative
        starts from a previous position of 0, so the device's first frame with a ball at x
        differentiates to x · 30 m/s (a 22° kick); its start is a ball placed on a level plate
        that it has seen for a while, so the difference here starts from the first position."""
        self._prev: list[float] | None = None
        self._sum = [0.0, 0.0]

    def angles_deg(self, x: float, y: float, vel: tuple[float, float] | None = None
                   ) -> tuple[float, float]:
        """moabian's ``(pitch, roll)`` in degrees for this step's position and velocity
        (``vel``: None for the finite difference; updates the difference and the sums)."""
        c = self.config
        prev = self._prev if self._prev is not None else [x, y]
        if vel is None:
            vel = ((x - prev[0]) * c.control_hz, (y - prev[1]) * c.control_hz)
        vel_x, vel_y = vel
        self._prev = [x, y]
        self._sum[0] += x
        self._sum[1] += y
        pitch = c.kp_deg_per_m * x + c.ki_deg_per_m * self._sum[0] + c.kd_deg_per_mps * vel_x
        roll = c.kp_deg_per_m * y + c.ki_deg_per_m * self._sum[1] + c.kd_deg_per_mps * vel_y
        limit = c.max_angle_deg
        return min(max(pitch, -limit), limit), min(max(roll, -limit), limit)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One step: action ``[Δθx, Δθy]``."""
        c = self.config
        x, y, vx, vy, theta_x, theta_y = plate_state(obs)
        pitch, roll = self.angles_deg(x, y, (vx, vy) if c.velocity == "estimate" else None)
        limit = c.tilt_limit_rad
        goal_x = min(max(math.radians(roll), -limit), limit)
        goal_y = min(max(-math.radians(pitch), -limit), limit)
        bound = c.action_bound_rad
        return np.array([min(max(goal_x - theta_x, -bound), bound),
                         min(max(goal_y - theta_y, -bound), bound)], dtype=np.float32)
