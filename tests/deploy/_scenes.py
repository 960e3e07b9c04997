"""Random scenes of the simulated rig, the ball resting on the plate (for the vision tests)."""

from __future__ import annotations

import numpy as np

from ballplate.calibration.plate import plate_rotation
from ballplate.simulated.render import Scene


def ball_on_plate(rng: np.random.Generator, reach_m: float = 0.13, tilt_rad: float = 0.2,
                  speed_mps: float = 0.0, visible: bool = True) -> Scene:
    """A scene with the ball resting on the tilted plate at a random place."""
    x, y = rng.uniform(-reach_m, reach_m, 2)
    tilt = (float(rng.uniform(-tilt_rad, tilt_rad)), float(rng.uniform(-tilt_rad, tilt_rad)))
    R = plate_rotation(*tilt)
    velocity = R @ np.array([*rng.normal(0, speed_mps, 2), 0.0]) if speed_mps > 0 else None
    return Scene(R @ np.array([x, y, 0.02]), 0.02, tilt, 0.15, visible, velocity)
