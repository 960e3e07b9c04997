"""The simulator's ground truth as the demo reads it: the newest world state the simulated device
published, the true plate-frame ball position in it, and a diagnostic locator that hands the loop
that truth instead of the tracker's measurement."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ballplate.calibration.tracker import BallMeasurement, Detection
from ballplate.observation import plate_rotation

if TYPE_CHECKING:
    from ballplate.simulated.camera import SyntheticCamera
    from ballplate.simulated.world_state import WorldState

__all__ = ["TruthLocator", "WorldTruth", "true_plate_xy"]


def true_plate_xy(state: WorldState | None) -> tuple[float, float] | None:
    """The ball's true position in the plate frame (m); None without a visible ball."""
    if state is None or not state.ball_visible:
        return None
    p = plate_rotation(*state.tilt_rad).T @ np.asarray(state.ball_position_world_m, float)
    return float(p[0]), float(p[1])


class WorldTruth:
    """The newest world state, as the loop's camera last read it.

    ``read`` is the camera's state source (it keeps what it returns); ``state`` and
    ``ball_xy`` are that state and its true ball position, for scoring and the telemetry.
    """

    def __init__(self, source: Callable[[], WorldState | None]) -> None:
        self.source = source
        self.state: WorldState | None = None
        """The state returned by the last ``read`` (None before one, or without a state)."""

    def read(self) -> WorldState | None:
        """Read the newest state from the source and keep it."""
        self.state = self.source()
        return self.state

    def ball_xy(self) -> tuple[float, float] | None:
        """The true plate-frame ball position of the kept state (None: no ball)."""
        return true_plate_xy(self.state)


class TruthLocator:
    """Diagnostic locator: the true ball position behind each rendered frame (no tracker).

    It reads the ground truth the synthetic camera kept for the frame it returned last, so the
    frame's timing (rate, latency) is the camera's and only the image processing is skipped.
    """

    def __init__(self, camera: SyntheticCamera) -> None:
        self.camera = camera

    def locate(self, image: np.ndarray, tilt_rad: tuple[float, float] | None = None
               ) -> BallMeasurement:
        """The ball of the camera's last frame, from its ground truth (``image`` unused)."""
        truth = self.camera.last_truth
        found = truth is not None and bool(truth.ball_visible)
        position = (np.asarray(truth.ball_plate_m, float)[:2] if truth is not None and found
                    else np.full(2, np.nan))
        return BallMeasurement(found, position, 1.0 if found else 0.0, Detection.not_found())
