"""The Gymnasium environment ``BallPlate-v0``."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ballplate.observation import ObservationBuilder, observation_bounds
from ballplate.sim.config import EnvConfig
from ballplate.sim.mechanism import ServoDrive, ServoState
from ballplate.sim.physics import PlatePhysics, display_available
from ballplate.sim.presets import make_config
from ballplate.sim.randomization import EpisodeParams, sample_episode_params, sample_start

__all__ = ["MAX_START_WAIT_S", "BallPlateEnv"]

MAX_START_WAIT_S = 1.0
"""A reset waits at most this long for the camera's first frame of the ball (seconds)."""


class BallPlateEnv(gym.Env):
    """Balance a ball on a plate tilted by two servos, seen by a camera.

    A square plate on two revolute joints in series (outer about world x, inner about the tilted
    y) carries a ball. Each control step the agent changes the commanded tilt; hobby servos
    follow it late, at limited speed, with gain and trim errors; a camera measures the ball's
    position late, noisily, at its own frame rate, sometimes not at all; the same Kalman filter
    and observation builder as the deploy loop
    (:class:`ballplate.observation.ObservationBuilder`)
    turn those measurements into the observation. The true state is in ``info``.

    **Observation** (``Box(8,)``, float32; frames and estimator in
    :mod:`ballplate.observation`):

    =====  ========  =====  ================================================  ==============
    index  name      unit   meaning                                           bounds
    =====  ========  =====  ================================================  ==============
    0      x         m      estimated ball centre, world x, from plate centre  ±1
    1      y         m      estimated ball centre, world y                     ±1
    2      z         m      estimated ball centre height (one radius above     ±1
                            the surface point under the ball)
    3      vx        m/s    estimated velocity, world x, clipped               ±1
    4      vy        m/s    estimated velocity, world y, clipped               ±1
    5      vz        m/s    estimated velocity, world z, clipped               ±1
    6      theta_x   rad    commanded tilt about world x                       ±tilt_limit
    7      theta_y   rad    commanded tilt about the plate's y                 ±tilt_limit
    =====  ========  =====  ================================================  ==============

    Positive θy lowers the plate's +x edge (the ball rolls to +x); positive θx raises the +y edge
    (the ball rolls to −y).

    **Action** (``Box(2,)``, float32, ±``action_bound_rad``): ``[Δθx, Δθy]``, the change of the
    commanded tilt this step. Out-of-range actions are clipped; the commanded tilt is clipped to
    ±``tilt_limit_rad``; a NaN or infinite action raises ``ValueError``.

    **Reward** (each term in ``info``; d = true ball distance from the plate centre, v = its true
    speed on the plate, θ the commanded tilt): ``reward_distance = -w_d · d / half_size``,
    ``reward_velocity = -w_v · |v|``, ``reward_angle = -0.5 (θx² + θy²)``, ``reward_bonus = +1``
    while d < 5 cm, ``reward_precision = +precision_bonus`` while d < 2 cm (0 by default, so the
    original's reward); ``reward_drop = -drop_penalty`` when the ball leaves the plate (0 by
    default: no termination penalty, as the original report removed it). The report does not
    give its distance and velocity terms' form; these are ours (weights in ``RewardConfig``).

    **Episode end**: terminated when the ball's centre leaves the plate's square or falls below
    its surface; truncated after ``episode_s`` (default 10 s = 500 steps at 50 Hz).

    **Start**: the ball is released ``drop_height_m`` above a plate point with an initial velocity
    along the plate: ordinary starts are uniform over ``start_fraction`` of the plate; with
    ``edge_start_probability`` a start lies in the outer band (``edge_band_fraction``) with a speed
    up to 0.3 m/s in any direction. ``reset(seed=..., options={"ball_xy_m": (x, y),
    "ball_velocity_mps": (vx, vy), "tilt_rad": (θx, θy), "params": {name: value}})`` replays any
    scenario exactly; ``info["params"]`` holds every sampled value
    (:class:`ballplate.sim.randomization.EpisodeParams`). The start is honest: the plate holds its
    start tilt until the camera's first frame of the ball has reached the estimator, and the
    first observation is that of the next control instant (``info["start_wait_s"]``).

    **Timing**: physics at 240 Hz; each control step lasts one period plus uniform jitter, and
    the number of physics steps is whatever brings the simulated time closest to the control
    clock, so any control rate works. Servo commands take effect ``action_delay_s`` after the
    step that issued them; camera frames are exposed at ``camera_hz`` and reach the estimator
    ``observation_latency_s`` later, stamped with the arrival time minus ``assumed_latency_s``.

    **Arguments**: ``preset`` (``"rig"`` default, ``"nominal"``, ``"seed"``), ``config`` (a full
    :class:`ballplate.sim.config.EnvConfig`, overrides the preset), ``render_mode`` (``"human"``
    opens the
    PyBullet GUI, ``"rgb_array"`` returns a 320×240 image), and any field of ``EnvConfig`` or
    ``RandomizationConfig`` as a keyword (``control_hz=100``, ``edge_start_probability=0.3``,
    ``curriculum=0.5``, ``episode_s=20``); ``normalize_actions=True`` makes the action space
    ``Box(-1, 1, (2,))`` (scaled by ``action_bound_rad`` inside ``step``), the normalised space
    Stable-Baselines3's checker and most RL libraries expect.

    **Version history**: v0: first version; later added (defaults unchanged, rollouts
    identical): the optional ``reward_precision`` term (``RewardConfig.precision_bonus``, 0);
    the optional normalised action space (``normalize_actions``, off); ``set_curriculum``;
    issue 10 (rollouts differ): honest starts, servo deadband and pulse-width quantisation
    (``servo_deadband_rad``, ``servo_quantum_rad``), the optional ``reward_drop`` term.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(self, preset: str = "rig", config: EnvConfig | None = None,
                 render_mode: str | None = None, normalize_actions: bool = False,
                 **overrides: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        if config is None:
            config = make_config(preset, **overrides)
        elif overrides:
            raise ValueError(f"give either config or keyword overrides, not both "
                             f"(got overrides {sorted(overrides)})")
        self.config = config
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": config.control_hz}
        self._rand = config.effective_randomization
        limit = config.tilt_limit_rad
        low, high = observation_bounds(1.0, config.velocity_limit_mps, limit)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        if not isinstance(normalize_actions, bool):
            raise ValueError(f"normalize_actions must be true or false, got {normalize_actions!r}")
        # With normalize_actions the agent acts in [-1, 1] (what SB3 and most RL libraries expect)
        # and the environment scales by action_bound_rad; the default keeps radians.
        self.normalize_actions = normalize_actions
        self._action_scale = config.action_bound_rad if normalize_actions else 1.0
        bound = np.full(2, 1.0 if normalize_actions else config.action_bound_rad,
                        dtype=np.float32)
        self.action_space = spaces.Box(-bound, bound, dtype=np.float32)
        self._obs_low, self._obs_high = low, high
        gui = render_mode == "human"
        if gui and not display_available():
            warnings.warn("render_mode='human' but no display is available: running headless",
                          RuntimeWarning, stacklevel=2)
            gui = False
        self._geometry = config.plate_geometry
        self._round = self._geometry.shape == "round"
        self._physics = PlatePhysics(config.physics, gui=gui, geometry=self._geometry)
        # Three servos: each servo's own dynamics and the plate pose by forward kinematics
        # (ballplate.sim.mechanism); two servos keep the per-axis servo model below.
        self._drive = ServoDrive(config.rig) if config.three_servo else None
        sensor = config.rig.sensor if config.rig is not None else None
        self._camera_below = getattr(sensor, "mount", "above") == "below"
        self._camera_position = getattr(sensor, "position_m", None)
        self._builder = ObservationBuilder(config.physics.ball_radius_m, config.estimator,
                                           config.velocity_limit_mps,
                                           config.physics.rolling_factor)
        self._physics_hz = config.physics.physics_hz
        self._period_s = config.control_period_s
        self._max_steps = config.max_episode_steps
        self._half = config.physics.plate_half_size_m
        self.params: EpisodeParams | None = None
        self._reset_state()

    def _reset_state(self) -> None:
        self._t = 0.0
        self._steps_done = 0  # physics steps since the episode start
        self._control_steps = 0
        self._target = [0.0, 0.0]
        self._servo_queue: list[tuple[float, float, float]] = []  # (apply time, θx, θy)
        self._frames: list[tuple[float, float, float, bool]] = []  # (arrival, u, v, seen)
        self._next_frame_t = 0.0
        self._last_state = None
        self._held = (0.0, 0.0)  # servo positions held inside the deadband (joint targets)
        self._start_wait_s = 0.0

    # ------------------------------------------------------------------ sampling
    def sample_params(self) -> EpisodeParams:
        """Draw one episode's parameters from the ranges (uses ``self.np_random``)."""
        return sample_episode_params(self.np_random, self._rand, self.config.physics)

    def sample_start(self) -> tuple[tuple[float, float], tuple[float, float], bool]:
        """Draw a start position and velocity on the plate: ``(xy_m, velocity_mps, is_edge)``."""
        return sample_start(self.np_random, self._rand, self._half,
                            shape=self._geometry.shape)

    def set_curriculum(self, curriculum: float) -> None:
        """Scale the randomisation ranges by ``curriculum`` (``EnvConfig.curriculum``) from the
        next ``reset`` on (ranges are sampled only there); ``gymnasium.vector`` reaches it as
        ``envs.call("set_curriculum", c)``. The random stream goes on: the environment is not
        rebuilt.

        Raises:
            ValueError: ``curriculum`` does not lie in [0, 1].
        """
        self.config = replace(self.config, curriculum=curriculum)
        self._rand = self.config.effective_randomization

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; see the class docstring for ``options``."""
        super().reset(seed=seed)
        self._rng = self.np_random
        options = dict(options or {})
        known = {"ball_xy_m", "ball_velocity_mps", "tilt_rad", "params"}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: {sorted(known)}")
        # Always draw everything, in the same order, so overriding one value leaves the rest
        # of the episode exactly as it would have been.
        params = self.sample_params()
        xy, velocity, edge = self.sample_start()
        if options.get("params"):
            params = params.with_overrides(dict(options["params"]))
        if "ball_xy_m" in options:
            xy = _pair("ball_xy_m", options["ball_xy_m"])
            edge = self._extent(xy) >= self._rand.edge_band_fraction[0] * self._half
        if "ball_velocity_mps" in options:
            velocity = _pair("ball_velocity_mps", options["ball_velocity_mps"])
        tilt = _pair("tilt_rad", options.get("tilt_rad", (0.0, 0.0)))
        limit = self.config.tilt_limit_rad
        tilt = (min(max(tilt[0], -limit), limit), min(max(tilt[1], -limit), limit))
        if self._extent(xy) >= self._half:
            raise ValueError(f"ball_xy_m {xy!r} lies outside the plate "
                             f"({'radius' if self._round else 'half size'} {self._half} m)")

        self.params = params
        self._reset_state()
        self._jitter = params.control_jitter_s
        self._noise = params.observation_noise_m
        self._dropout = params.dropout_probability
        self._latency = params.observation_latency_s
        self._delay = params.action_delay_s
        self._frame_dt = 1.0 / params.camera_hz
        self._next_frame_t = params.camera_phase_s
        self._gain = params.servo_gain
        self._offset = params.servo_offset_rad
        self._deadband = params.servo_deadband_rad
        self._quantum = params.servo_quantum_rad
        physics = self._physics
        physics.configure(params.physics(self.config.physics))
        self._target = [tilt[0], tilt[1]]
        self._held = (0.0, 0.0)
        drive = self._drive
        if drive is None:
            self._held = self._servo_tilt(tilt[0], tilt[1], force=True)
            physics.reset(xy, params.drop_height_m, velocity, self._held)
        else:
            drive.configure(params.servo_speed_radps, self._deadband, self._quantum)
            px, py, lift = drive.reset(*self._plate_tilt(tilt[0], tilt[1]))
            physics.reset(xy, params.drop_height_m, velocity, (px, py), lift_m=lift)
        builder = self._builder
        builder.ball_radius_m = params.ball_radius_m
        builder.reset()
        # Honest start: the camera's first frame of the released ball is exposed at
        # camera_phase_s and reaches the estimator observation_latency_s later; until then the
        # plate holds its start tilt and nothing acts. The episode's first observation is that
        # of the first control instant after a frame with the ball has arrived.
        t = 0.0
        while not builder.estimator.initialized:
            if physics.ball_state().off_plate or t >= MAX_START_WAIT_S:
                break
            t = self._advance(tilt[0], tilt[1])
        self._start_wait_s = t
        state = physics.ball_state()
        self._last_state = state
        obs = self._observation(t)
        info = self._info(state, t, rewards=False)
        info["start_wait_s"] = t
        info["params"] = params.to_dict()
        info["start"] = {"ball_xy_m": list(xy), "ball_velocity_mps": list(velocity),
                         "tilt_rad": list(tilt), "edge": edge}
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one tilt change and advance one control period."""
        if self.params is None:
            raise RuntimeError("call reset() before step()")
        try:
            ax, ay = action.tolist() if isinstance(action, np.ndarray) else action
            ax, ay = float(ax), float(ay)
        except (TypeError, ValueError):
            raise ValueError(f"action must be a pair [dtheta_x, dtheta_y], "
                             f"got {action!r}") from None
        if not (math.isfinite(ax) and math.isfinite(ay)):
            raise ValueError(f"action must be finite, got action={[ax, ay]!r}")
        if self.normalize_actions:
            ax, ay = ax * self._action_scale, ay * self._action_scale
        cfg = self.config
        bound, limit = cfg.action_bound_rad, cfg.tilt_limit_rad
        # Clip the change to ±bound and the new target to ±limit (conditional expressions:
        # this runs every step, and min/max calls cost more).
        ax = bound if ax > bound else (-bound if ax < -bound else ax)
        ay = bound if ay > bound else (-bound if ay < -bound else ay)
        tx, ty = self._target[0] + ax, self._target[1] + ay
        tx = limit if tx > limit else (-limit if tx < -limit else tx)
        ty = limit if ty > limit else (-limit if ty < -limit else ty)
        self._target = [tx, ty]
        self._control_steps += 1
        t_end = self._advance(tx, ty)
        physics = self._physics
        state = physics.ball_state()
        self._last_state = state
        obs = self._observation(t_end)

        info = self._info(state, t_end)
        reward = info["reward_distance"] + info["reward_velocity"] + info["reward_angle"] \
            + info["reward_bonus"] + info["reward_precision"] + info["reward_drop"]
        terminated = state.off_plate
        truncated = (not terminated) and self._control_steps >= self._max_steps
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), bool(terminated), bool(truncated), info

    # ------------------------------------------------------------------ pieces
    def _advance(self, tx: float, ty: float) -> float:
        """Command the tilt ``(tx, ty)`` and run one control period: servos, physics, camera
        frames, and the frames that arrive by its end into the estimator. Returns its end."""
        cfg = self.config
        self._servo_queue.append((self._t + self._delay, tx, ty))

        period = self._period_s
        if self._jitter > 0.0:
            # Generator.uniform(-j, j) is -j + 2j·random(), bit for bit, at a third of the cost.
            period += -self._jitter + 2.0 * self._jitter * self._rng.random()
        t_end = self._t + period
        n_end = int(round(t_end * self._physics_hz))
        physics = self._physics
        dt = physics.dt_s
        queue = self._servo_queue
        step_simulation, cid = physics._p.stepSimulation, physics.client_id
        # Step the physics in runs between events (a servo command taking effect, a camera
        # frame), so the common case is a tight loop of stepSimulation calls. Event times are
        # turned into step indices: a command acts at the first step at or after its time, a
        # frame is exposed after the first step that ends at or past its time.
        eps = 1e-12
        ceil = math.ceil
        k = self._steps_done
        frame_k = ceil(self._next_frame_t / dt - 1e-9)
        drive = self._drive
        if drive is not None:
            # Three servos: every physics step moves the servos and puts the plate at their
            # forward kinematics.
            drive_pose, advance = physics.drive_pose, drive.advance
            while k < n_end:
                if queue and queue[0][0] <= k * dt + eps:
                    _, qx, qy = queue.pop(0)
                    while queue and queue[0][0] <= k * dt + eps:
                        _, qx, qy = queue.pop(0)
                    drive.command(*self._plate_tilt(qx, qy))
                px, py, lift = advance(dt)
                drive_pose(lift, px, py, dt)
                step_simulation(cid)
                k += 1
                if self._next_frame_t <= k * dt + eps:
                    self._capture(k * dt)
        while k < n_end:
            if queue and queue[0][0] <= k * dt + eps:
                _, qx, qy = queue.pop(0)
                while queue and queue[0][0] <= k * dt + eps:
                    _, qx, qy = queue.pop(0)
                physics.set_tilt(*self._servo_tilt(qx, qy))
            stop = n_end if frame_k > n_end else (frame_k if frame_k > k else k + 1)
            if queue:
                servo_k = ceil(queue[0][0] / dt - 1e-9)
                if servo_k < stop:
                    stop = servo_k if servo_k > k else k + 1
            for _ in range(stop - k):
                step_simulation(cid)
            k = stop
            if self._next_frame_t <= k * dt + eps:
                self._capture(k * dt)
                frame_k = ceil(self._next_frame_t / dt - 1e-9)
        self._steps_done = max(self._steps_done, n_end)
        self._t = t_end

        builder = self._builder
        frames = self._frames
        while frames and frames[0][0] <= t_end + 1e-12:
            arrival, u, v, seen = frames.pop(0)
            stamp = max(arrival - cfg.assumed_latency_s, 0.0)
            builder.update_xy(stamp, u if seen else None, v, (tx, ty))
        return t_end

    def _plate_tilt(self, theta_x: float, theta_y: float) -> tuple[float, float]:
        """Three servos: the tilt the device's servo commands are computed for, with this
        episode's gain and trim errors (per axis, at the plate, as on two servos); the servos'
        resolution and deadband act on the servo angles (:class:`ServoDrive`)."""
        return (self._gain[0] * theta_x + self._offset[0],
                self._gain[1] * theta_y + self._offset[1])

    def _extent(self, xy: tuple[float, float]) -> float:
        """How far out a plate point is: its radius on a round plate, max(|x|, |y|) on a
        square one (what the plate's size and the edge band are measured in)."""
        return math.hypot(xy[0], xy[1]) if self._round else max(abs(xy[0]), abs(xy[1]))

    def _servo_tilt(self, theta_x: float, theta_y: float, force: bool = False
                    ) -> tuple[float, float]:
        """Joint target the servos go to for a commanded tilt.

        The command is sent as a pulse width of finite resolution (rounded to multiples of
        ``servo_quantum_rad``), the servo turns it into a position with gain and trim errors, and
        its deadband keeps it where it is unless the new position differs from the held one by
        at least ``servo_deadband_rad`` (per axis; ``force`` moves it regardless, at reset).
        """
        q = self._quantum
        if q > 0.0:
            theta_x, theta_y = round(theta_x / q) * q, round(theta_y / q) * q
        jx = self._gain[0] * theta_x + self._offset[0]
        jy = self._gain[1] * theta_y + self._offset[1]
        hx, hy = self._held
        db = self._deadband
        if force or abs(jx - hx) >= db:
            hx = jx
        if force or abs(jy - hy) >= db:
            hy = jy
        self._held = (hx, hy)
        return hx, hy

    def _measure(self, u: float, v: float) -> tuple[float, float]:
        if self._noise > 0.0:
            nu, nv = self._rng.normal(0.0, self._noise, size=2).tolist()
            return u + nu, v + nv
        return u, v

    def _capture(self, t_s: float) -> None:
        """Expose the camera frames due by physics time ``t_s`` (held until the next frame)."""
        physics = self._physics
        u, v, w = physics.ball_position_plate()
        half = self._half
        # The camera cannot see a ball that has fallen off the plate.
        if self._round:
            visible = u * u + v * v <= half * half and w >= 0.0
        else:
            visible = -half <= u <= half and -half <= v <= half and w >= 0.0
        lift = w - self.params.ball_radius_m
        if lift > 1e-4 and self._camera_position is not None and self._camera_below:
            # A camera below the plate looks up through it from its own position: the tracker
            # reports where the line from the lens to the ball meets the rolling-ball plane.
            u, v = self._seen_from(u, v, w)
        elif lift > 1e-4:
            # A ball in the air is seen from above, along the world vertical: the tracker
            # reports where that line meets the rolling-ball plane of the plate.
            qx, qy = physics.tilt()
            s = lift / (math.cos(qx) * math.cos(qy))
            u += s * math.cos(qx) * math.sin(qy)
            v -= s * math.sin(qx)
        rng, dropout = self._rng, self._dropout
        while self._next_frame_t <= t_s + 1e-12:
            mu, mv = self._measure(u, v)
            seen = visible and not (dropout > 0.0 and rng.random() < dropout)
            self._frames.append((self._next_frame_t + self._latency, mu, mv, seen))
            self._next_frame_t += self._frame_dt

    def _seen_from(self, u: float, v: float, w: float) -> tuple[float, float]:
        """Plate-frame point where the ray from the camera (``sensor.position_m``, world) to
        the ball centre ``(u, v, w)`` (plate frame) meets the plane ``w = radius``."""
        physics = self._physics
        qx, qy = physics.tilt()
        rot = _rotation_t(qx, qy)
        cam = np.asarray(self._camera_position, dtype=float)
        # The camera in the plate frame: R^T (c - origin), the origin at the surface centre.
        origin = np.array([0.0, 0.0, physics.lift()])
        s = self._geometry.pivot_below_surface_m
        if s:
            pivot = np.array([0.0, 0.0, physics.lift() - s])
            c = rot @ (cam - pivot) - np.array([0.0, 0.0, s])
        else:
            c = rot @ (cam - origin)
        r = self.params.ball_radius_m
        if abs(w - c[2]) < 1e-9:
            return u, v
        k = (r - c[2]) / (w - c[2])
        return float(c[0] + k * (u - c[0])), float(c[1] + k * (v - c[1]))

    def _observation(self, t_s: float) -> np.ndarray:
        obs = self._builder.observation(t_s, (self._target[0], self._target[1]))
        x, y = obs[:2].tolist()
        if not (-1.0 <= x <= 1.0 and -1.0 <= y <= 1.0):
            np.clip(obs, self._obs_low, self._obs_high, out=obs)
        return obs

    def _info(self, state: Any, t_s: float, rewards: bool = True) -> dict[str, Any]:
        """The true state and the reward terms (zero at reset)."""
        rw = self.config.reward
        pp, vp = state.position_plate_m, state.velocity_plate_mps
        tx, ty = self._target
        d, speed = state.distance_m, state.speed_mps
        return {
            "t_s": t_s,
            "position_plate_m": pp,
            "velocity_plate_mps": vp,
            "position_world_m": state.position_world_m,
            "distance_m": d,
            "commanded_tilt_rad": (tx, ty),
            "off_plate": state.off_plate,
            "reward_distance": -rw.distance_weight * d / self._half if rewards else 0.0,
            "reward_velocity": -rw.velocity_weight * speed if rewards else 0.0,
            "reward_angle": -rw.angle_weight * (tx * tx + ty * ty) if rewards else 0.0,
            "reward_bonus": (rw.bonus if d < rw.bonus_radius_m else 0.0) if rewards else 0.0,
            "reward_precision": ((rw.precision_bonus if d < rw.precision_radius_m else 0.0)
                                 if rewards else 0.0),
            "reward_drop": -rw.drop_penalty if (rewards and state.off_plate) else 0.0,
        }

    def true_tilt(self) -> tuple[float, float]:
        """The plate's true tilt now (joint angles, radians)."""
        return self._physics.tilt()

    def servo_state(self) -> ServoState | None:
        """Three servos: what each servo was sent, holds and is at (degrees) and the plate
        pose they give (tilt, height, the arms' shift and turn); None on two servos. What the
        simulated device reports per step (:mod:`ballplate.sim.mechanism`)."""
        return None if self._drive is None else self._drive.state()

    @property
    def physics(self) -> PlatePhysics:
        """The underlying PyBullet scene."""
        return self._physics

    def render(self) -> np.ndarray | None:
        """``rgb_array``: a 320×240 RGB image of the scene; ``human``: the GUI shows it."""
        if self.render_mode != "rgb_array":
            return None
        import pybullet as p

        half = self._half
        view = p.computeViewMatrixFromYawPitchRoll([0, 0, 0], 4.0 * half, 30.0, -45.0, 0.0, 2,
                                                   physicsClientId=self._physics.client_id)
        proj = p.computeProjectionMatrixFOV(45.0, 320 / 240, 0.01, 10.0)
        _, _, rgba, _, _ = p.getCameraImage(320, 240, view, proj,
                                            physicsClientId=self._physics.client_id)
        return np.asarray(rgba, dtype=np.uint8).reshape(240, 320, 4)[:, :, :3].copy()

    def close(self) -> None:
        """Free the PyBullet scene."""
        physics = getattr(self, "_physics", None)
        if physics is not None:
            physics.close()


def _rotation_t(theta_x: float, theta_y: float) -> np.ndarray:
    """``(Rx(θx) Ry(θy))^T``: world to plate frame."""
    cx, sx = math.cos(theta_x), math.sin(theta_x)
    cy, sy = math.cos(theta_y), math.sin(theta_y)
    return np.array([[cy, 0.0, sy], [sx * sy, cx, -sx * cy], [-cx * sy, sx, cx * cy]]).T


def _pair(name: str, value: Any) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"reset option {name} must be a pair of numbers, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"reset option {name} must be finite, got {value!r}")
    return a, b


