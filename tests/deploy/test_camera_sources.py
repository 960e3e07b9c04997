"""Camera sources: the synthetic camera over the world-state side channel, OpenCV capture."""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.calibration.plate import plate_rotation
from ballplate.calibration.tracker import BallLocator
from ballplate.deploy.camera import (
    CameraError,
    CameraNotOpenError,
    Frame,
    LatestFrame,
    OpenCVCamera,
)
from ballplate.simulated.camera import SyntheticCamera

CAL = default_calibration()


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _state(t_s: float, xy=(0.05, -0.02), tilt=(0.05, 0.1), visible: bool = True):
    position = plate_rotation(*tilt) @ np.array([*xy, 0.02])
    return SimpleNamespace(t_s=t_s, ball_position_world_m=tuple(position), ball_radius_m=0.02,
                           tilt_rad=tilt, plate_half_size_m=0.15, ball_visible=visible)


def test_synthetic_camera_renders_the_newest_state_at_its_frame_rate() -> None:
    clock = FakeClock()
    states = [_state(clock.t)]
    with SyntheticCamera(CAL, lambda: states[-1], fps=50, clock=clock) as cam:
        first = cam.read_latest()
        assert first is not None and first.index == 0 and first.t_s == pytest.approx(100.0)
        assert cam.read_latest() is None  # the next frame is not due yet
        clock.t += 0.021
        states.append(_state(clock.t, xy=(-0.04, 0.06)))
        second = cam.read_latest()
        assert second is not None and second.index == 1 and second.t_s == pytest.approx(100.021)
        m = BallLocator(CAL).locate(second.image, (0.05, 0.1))
        assert m.found and m.position_m == pytest.approx([-0.04, 0.06], abs=1.5e-3)
        assert cam.last_truth is not None and cam.last_truth.ball_visible


def test_synthetic_camera_with_nothing_to_show() -> None:
    cam = SyntheticCamera(CAL, lambda: None, fps=100)
    with pytest.raises(CameraNotOpenError):
        cam.read_latest()
    with cam:
        t0 = time.monotonic()
        assert cam.read_latest(timeout_s=0.02) is None
        assert time.monotonic() - t0 >= 0.015
    with SyntheticCamera(CAL, lambda: _state(1.0, visible=False)) as cam:
        frame = cam.read_latest()
        assert frame is not None and not BallLocator(CAL).locate(frame.image).found


def test_synthetic_camera_rejects_a_broken_state() -> None:
    broken = SimpleNamespace(t_s=1.0, ball_position_world_m=(np.nan, 0, 0), ball_radius_m=0.02,
                             tilt_rad=(0, 0), plate_half_size_m=0.15, ball_visible=True)
    with SyntheticCamera(CAL, lambda: broken) as cam, pytest.raises(CameraError, match="world"):
        cam.read_latest()
    with SyntheticCamera(CAL, lambda: object()) as cam, pytest.raises(CameraError):
        cam.read_latest()
    with pytest.raises(ValueError, match="fps"):
        SyntheticCamera(CAL, lambda: None, fps=0)


def test_synthetic_camera_reads_the_world_state_side_channel(tmp_path: Path) -> None:
    world_state = pytest.importorskip("ballplate.simulated.world_state")
    path = tmp_path / "world.bin"
    writer = world_state.WorldStateWriter(path)
    reader = world_state.WorldStateReader(path)
    tilt = (-0.08, 0.12)
    position = plate_rotation(*tilt) @ np.array([0.07, 0.03, 0.02])
    writer.write(world_state.WorldState(time.monotonic(), tuple(position), 0.02, tilt, 0.15,
                                        True))
    with SyntheticCamera(CAL, reader.read) as cam:
        frame = cam.read_latest(timeout_s=0.5)
    assert frame is not None
    m = BallLocator(CAL).locate(frame.image, tilt)
    assert m.found and m.position_m == pytest.approx([0.07, 0.03], abs=1.5e-3)


def _video(path: Path, frames: int) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for i in range(frames):
        image = np.zeros((120, 160, 3), np.uint8)
        cv2.putText(image, str(i), (10, 80), cv2.FONT_HERSHEY_SIMPLEX, 2, (255, 255, 255), 3)
        writer.write(image)
    writer.release()
    return path


def test_opencv_camera_never_returns_a_frame_twice_and_drains_the_stream(tmp_path: Path) -> None:
    video = _video(tmp_path / "clip.avi", 40)
    with OpenCVCamera(str(video)) as cam:
        first = cam.read_latest(timeout_s=1.0)
        assert first is not None and first.image.shape == (120, 160, 3)
        deadline = time.monotonic() + 3.0
        while not cam.ended and time.monotonic() < deadline:
            time.sleep(0.01)
        assert cam.ended
        last = cam.read_latest()
        # The reader kept going while nobody read: the newest frame is the last of the clip.
        assert last is not None and last.index == 39 and last.t_s >= first.t_s
        assert cam.frames_dropped > 0
        assert cam.read_latest(timeout_s=0.05) is None
    assert not cam.is_open
    with pytest.raises(CameraNotOpenError):
        cam.read_latest()


def test_opencv_camera_that_cannot_open_says_so(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match="cannot open camera"):
        OpenCVCamera(str(tmp_path / "missing.avi")).open()
    (tmp_path / "empty.avi").write_bytes(b"")
    with pytest.raises(CameraError):
        OpenCVCamera(str(tmp_path / "empty.avi"), first_frame_timeout_s=0.5).open()


def test_synthetic_camera_latency_shows_an_older_state() -> None:
    clock = FakeClock()
    states: list = []

    def newest():
        return states[-1] if states else None

    with SyntheticCamera(CAL, newest, fps=1000, clock=clock, latency_s=0.03) as cam:
        shown = []
        for k in range(10):
            clock.t = 100.0 + 0.01 * k
            states.append(_state(clock.t, xy=(-0.1 + 0.02 * k, 0.0)))
            frame = cam.read_latest()
            shown.append(None if frame is None else round(frame.t_s - 100.0, 3))
    # Nothing is 30 ms old for the first three reads; then each frame is the state 30 ms ago.
    assert shown[:3] == [None, None, None]
    assert shown[3:] == [round(0.01 * (k - 3), 3) for k in range(3, 10)]
    with pytest.raises(ValueError, match="latency_s"):
        SyntheticCamera(CAL, newest, latency_s=-0.1)


def test_threaded_synthetic_camera_exposes_on_its_own_clock() -> None:
    """With ``threaded`` the frames are drawn on the camera's thread at its rate, whether or not
    anybody reads, and each is returned once, with its own ground truth."""
    from ballplate.simulated.render import RenderConfig

    t0 = time.monotonic()
    state = lambda: _state(time.monotonic(), xy=(0.1 * (time.monotonic() - t0), 0.0))  # noqa: E731
    cam = SyntheticCamera(CAL, state, fps=50, threaded=True,
                          render_config=RenderConfig.realistic(hand_probability=0.0))
    with cam:
        first = cam.read_latest(timeout_s=2.0)
        assert first is not None and cam.last_truth is not None
        time.sleep(0.5)  # nobody reads: the camera keeps exposing and keeps only the newest
        newest = cam.read_latest(timeout_s=1.0)
        assert newest is not None and newest.index >= first.index + 10
        assert cam.last_truth.ball_plate_m[0] > 0.03
        again = cam.read_latest()
        assert again is None or again.index > newest.index  # never the same frame twice
    assert cam._thread is None
    with pytest.raises(CameraNotOpenError):
        cam.read_latest()


def test_latest_frame_hands_each_frame_once_and_surfaces_the_producers_end() -> None:
    """The holder both threaded cameras keep their newest frame in."""
    import threading

    frames: LatestFrame[Frame] = LatestFrame("test producer", lambda f: f.index)
    image = np.zeros((2, 2, 3), np.uint8)
    assert frames.take(timeout_s=0.01) is None and not frames.wait_first(0.01)
    for i in range(3):
        frames.put(Frame(image, float(i), i))
    assert frames.dropped == 2  # replaced before anybody took them
    newest = frames.take()
    assert newest is not None and newest.index == 2 and frames.take() is None
    # a frame put by another thread while the reader waits
    threading.Timer(0.05, frames.put, args=(Frame(image, 3.0, 3),)).start()
    got = frames.take(timeout_s=2.0)
    assert got is not None and got.index == 3
    frames.end()
    t = time.monotonic()
    assert frames.take(timeout_s=5.0) is None and time.monotonic() - t < 1.0  # ended: no wait
    frames.fail(OSError("unplugged"))
    with pytest.raises(CameraError, match="test producer failed: OSError") as caught:
        frames.take()
    assert isinstance(caught.value.__cause__, OSError)
    frames.restart()
    assert not frames.ended and frames.take() is None
