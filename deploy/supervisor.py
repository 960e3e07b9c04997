"""Safety supervisor: the last word on the plate tilt before it becomes servo commands.

Whatever the policy says, the supervisor keeps the commanded tilt inside the limits, moves it no
faster than the slew limit, replaces a non-finite action with "hold", and levels the plate at a
bounded rate when the ball has been lost for more than a few frames or the servo link is down. It
is pure logic (no I/O, no clock), so it is tested directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from ballplate.validation import require_positive, require_range

__all__ = ["Mode", "SafetyConfig", "SafetySupervisor", "SupervisorDecision"]


class Mode(str, Enum):
    """Why the supervisor commanded what it did."""

    ACTIVE = "active"
    """The policy's action was applied (after clamping)."""
    LEVEL_BALL_LOST = "level_ball_lost"
    """The ball has not been seen for too long: the plate is being levelled."""
    LEVEL_LINK_LOST = "level_link_lost"
    """The servo link is down: the plate is being levelled (on reconnect it starts level)."""
    LEVEL_STOP = "level_stop"
    """The loop is stopping: the plate is being levelled before disarming."""


@dataclass(frozen=True)
class SafetyConfig:
    """Limits the supervisor enforces."""

    tilt_limit_rad: float = 0.25
    """Largest commanded tilt about either axis (radians)."""
    slew_limit_radps: float = 6.0
    """Largest rate of change of the commanded tilt (rad/s)."""
    level_rate_radps: float = 0.5
    """Rate at which the plate is brought back to level in a fault (rad/s)."""
    ball_lost_cycles: int = 5
    """Cycles without a tracked ball after which the plate is levelled."""
    action_bound_rad: float = 0.1
    """Largest accepted tilt change per cycle from the policy (radians)."""

    def __post_init__(self) -> None:
        require_positive("SafetyConfig", tilt_limit_rad=self.tilt_limit_rad,
                         slew_limit_radps=self.slew_limit_radps,
                         level_rate_radps=self.level_rate_radps,
                         action_bound_rad=self.action_bound_rad)
        if self.tilt_limit_rad > math.radians(45):
            raise ValueError(f"SafetyConfig.tilt_limit_rad must be at most 45° (0.785 rad), "
                             f"got {self.tilt_limit_rad!r}")
        require_range("SafetyConfig", "ball_lost_cycles", self.ball_lost_cycles, lo=1,
                      integer=True)


@dataclass(frozen=True)
class SupervisorDecision:
    """The tilt to command this cycle and why."""

    tilt_rad: tuple[float, float]
    mode: Mode
    nan_rejected: bool
    clamped: bool


class SafetySupervisor:
    """Integrates the policy's tilt increments under limits and fault handling."""

    def __init__(self, config: SafetyConfig, period_s: float) -> None:
        require_range("", "period_s", period_s, lo=0, lo_open=True)
        self.config = config
        self.period_s = float(period_s)
        self.reset()

    def reset(self) -> None:
        """Start level, with no faults."""
        self._tilt = np.zeros(2)
        self._cycles_without_ball = 0
        self.nan_rejections = 0

    @property
    def tilt_rad(self) -> tuple[float, float]:
        """The tilt most recently commanded."""
        return float(self._tilt[0]), float(self._tilt[1])

    def _move_towards(self, target: np.ndarray, rate_radps: float) -> None:
        step = rate_radps * self.period_s
        self._tilt = self._tilt + np.clip(target - self._tilt, -step, step)

    def step(self, action_rad: np.ndarray | None, ball_visible: bool, link_ok: bool,
             stopping: bool = False) -> SupervisorDecision:
        """Decide this cycle's tilt from the policy's action and the health of the loop."""
        cfg = self.config
        self._cycles_without_ball = 0 if ball_visible else self._cycles_without_ball + 1
        nan_rejected = False
        if stopping or not link_ok or self._cycles_without_ball > cfg.ball_lost_cycles:
            mode = (Mode.LEVEL_STOP if stopping else
                    Mode.LEVEL_LINK_LOST if not link_ok else Mode.LEVEL_BALL_LOST)
            self._move_towards(np.zeros(2), min(cfg.level_rate_radps, cfg.slew_limit_radps))
            return SupervisorDecision(self.tilt_rad, mode, False, False)
        action = np.zeros(2) if action_rad is None else np.asarray(action_rad, float).reshape(2)
        if not np.all(np.isfinite(action)):
            nan_rejected = True
            self.nan_rejections += 1
            action = np.zeros(2)
        bounded = np.clip(action, -cfg.action_bound_rad, cfg.action_bound_rad)
        target = np.clip(self._tilt + bounded, -cfg.tilt_limit_rad, cfg.tilt_limit_rad)
        before = self._tilt.copy()
        self._move_towards(target, cfg.slew_limit_radps)
        clamped = bool(np.any(bounded != action) or
                       np.any(np.abs(self._tilt - before - action) > 1e-12))
        return SupervisorDecision(self.tilt_rad, Mode.ACTIVE, nan_rejected, clamped)
