"""Random and corrupted frames never crash the tracker and never invent a ball."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

from ballplate.calibration.file import default_calibration
from ballplate.calibration.tracker import BallLocator, FrameError, detect_ball
from ballplate.simulated.render import FrameRenderer, RenderConfig

from ._scenes import ball_on_plate

CAL = default_calibration()
CONFIG = BallLocator(CAL).config
EMPTY_PLATE, _ = FrameRenderer(CAL, RenderConfig(seed=9)).render(
    ball_on_plate(np.random.default_rng(9), visible=False))


@settings(max_examples=60, deadline=None)
@given(arrays(st.sampled_from([np.uint8, np.uint16, np.float32, np.int8]),
              array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=12)))
def test_arbitrary_arrays_give_a_detection_or_a_frame_error(frame: np.ndarray) -> None:
    try:
        det = detect_ball(frame, CONFIG)
    except FrameError:
        return
    assert not det.found  # tiny or random images hold no ball-sized round orange blob


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(0, 479), count=st.integers(1, 60), seed=st.integers(0, 2**31 - 1),
       predicted=st.one_of(st.none(), st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)),
                           st.just((float("nan"), 0.0))))
def test_damaged_frames_without_a_ball_stay_empty(rows: int, count: int, seed: int,
                                                   predicted) -> None:
    """Torn rows (a half-transferred USB frame), random grey bands and a wild prediction."""
    rng = np.random.default_rng(seed)
    image = EMPTY_PLATE.copy()
    image[rows:] = 0
    for _ in range(count):
        r = int(rng.integers(0, 480))
        image[r] = rng.integers(0, 256, (640, 1), dtype=np.uint8)
    det = detect_ball(image, CONFIG, predicted)
    assert not det.found
