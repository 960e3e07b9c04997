"""The plain-float paths (update_xy, predict_xy, builder.update_xy) give the array paths' numbers.

The simulator steps the observation builder through these every control step; the deploy loop
goes through ``update``/``observation``. They must not drift apart, bit for bit.
"""

from __future__ import annotations

import numpy as np

from ballplate.estimator import BallStateEstimator
from ballplate.observation import ObservationBuilder


def _measurements(n: int, seed: int) -> list[tuple[float, np.ndarray | None, tuple[float, float]]]:
    rng = np.random.default_rng(seed)
    out = []
    t = 0.0
    for k in range(n):
        t += float(rng.uniform(0.005, 0.03))
        if rng.random() < 0.1:
            z = None  # not seen
        elif rng.random() < 0.03:
            z = np.array([np.nan, 0.0])  # a corrupt measurement is treated as unseen
        elif rng.random() < 0.05:
            z = rng.uniform(-0.15, 0.15, size=2)  # an outlier (gated, then re-acquired)
        else:
            z = np.array([0.05 * np.sin(0.3 * k), 0.04 * np.cos(0.2 * k)]) \
                + rng.normal(0.0, 0.002, size=2)
        out.append((t, z, (float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1)))))
    return out


def test_estimator_update_xy_and_predict_xy_match_update_and_state() -> None:
    a, b = BallStateEstimator(), BallStateEstimator()
    for t, z, tilt in _measurements(3000, seed=1):
        accel = np.array([0.3 * tilt[1], -0.3 * tilt[0]])
        ref = a.update(t, z, accel)
        b.update_xy(t, None if z is None else float(z[0]), 0.0 if z is None else float(z[1]),
                    float(accel[0]), float(accel[1]))
        assert (b.accepted, b.rejected, b.missing) == (a.accepted, a.rejected, a.missing)
        later = t + 0.012
        state = a.state(later, accel)
        p0, p1, v0, v1 = b.predict_xy(later, float(accel[0]), float(accel[1]))
        assert (p0, p1) == tuple(state.position_m.tolist())
        assert (v0, v1) == tuple(state.velocity_mps.tolist())
        assert tuple(ref.position_m.tolist()) == b.predict_xy(t)[:2]


def test_predict_xy_before_the_first_measurement_is_zero() -> None:
    assert BallStateEstimator().predict_xy(1.0, 0.5, 0.5) == (0.0, 0.0, 0.0, 0.0)


def test_builder_update_xy_matches_update() -> None:
    a, b = ObservationBuilder(0.02), ObservationBuilder(0.02)
    for t, z, tilt in _measurements(2000, seed=2):
        a.update(t, z, tilt)
        b.update_xy(t, None if z is None else float(z[0]), 0.0 if z is None else float(z[1]),
                    tilt)
        assert np.array_equal(a.observation(t + 0.01, tilt), b.observation(t + 0.01, tilt))
        est = a.estimator.state(t)
        assert np.array_equal(a.compose(est.position_m, est.velocity_mps, tilt),
                              b.observation(t, tilt))
