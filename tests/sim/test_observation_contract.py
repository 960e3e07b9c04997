"""The observation comes from deploy.observation.ObservationBuilder and follows its contract."""

from __future__ import annotations

import numpy as np

from ballplate.observation import ObservationBuilder, plate_rotation
from ballplate.sim.env import BallPlateEnv


class RecordingBuilder(ObservationBuilder):
    """The real builder, remembering the last observation it produced."""

    last: np.ndarray | None = None

    def observation(self, t_s, tilt_rad):  # noqa: ANN001, ANN201 - same signature as parent
        self.last = super().observation(t_s, tilt_rad)
        return self.last


def test_observation_is_the_builders_output(nominal_env: BallPlateEnv) -> None:
    env = nominal_env
    old = env._builder
    env._builder = RecordingBuilder(old.ball_radius_m, old.estimator.config,
                                    old.velocity_limit_mps, old.rolling_factor)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, env._builder.last)
    for _ in range(20):
        obs, *_ = env.step(np.array([0.01, -0.01]))
        np.testing.assert_array_equal(obs, env._builder.last)


def test_observation_tracks_truth_and_geometry() -> None:
    env = BallPlateEnv(preset="nominal", observation_noise_m=(0.0, 0.0),
                       observation_latency_s=(0.0, 0.0), assumed_latency_s=0.0,
                       dropout_probability=(0.0, 0.0), camera_hz=(50.0, 50.0))
    try:
        obs, _ = env.reset(seed=3, options={"ball_xy_m": (0.03, -0.04),
                                            "ball_velocity_mps": (0.0, 0.0)})
        for _ in range(30):
            obs, _, _, _, info = env.step(np.array([0.004, 0.004]))
        R = plate_rotation(float(obs[6]), float(obs[7]))
        plate = R.T @ obs[:3].astype(float)
        # Estimated plate position within 2 mm of the truth, one radius above the surface.
        assert np.linalg.norm(plate[:2] - info["position_plate_m"][:2]) < 2e-3
        assert abs(plate[2] - env.params.ball_radius_m) < 1e-6
        np.testing.assert_allclose(obs[6:], info["commanded_tilt_rad"], atol=1e-7)
    finally:
        env.close()


def test_velocities_are_clipped_to_the_limit(nominal_env: BallPlateEnv) -> None:
    env = nominal_env
    # 1.2 m/s: faster balls are gated out by the estimator at the default noise settings.
    obs, _ = env.reset(seed=1, options={"ball_xy_m": (-0.13, 0.0),
                                        "ball_velocity_mps": (1.2, 0.0)})
    seen = []
    for _ in range(10):
        obs, _, terminated, _, info = env.step(np.zeros(2))
        seen.append(obs[3:6].copy())
        if terminated:
            break
    seen = np.array(seen)
    assert np.all(np.abs(seen) <= 1.0 + 1e-6)
    assert seen[:, 0].max() >= 0.999  # the true speed is 1.2 m/s: clipped, not lost
    assert env.observation_space.contains(obs)
