"""Camera sources behind one small interface: ``read_latest()`` returns the newest frame.

- :class:`OpenCVCamera`: a USB camera (device index) or a stream / file (URL or path) through
  ``cv2.VideoCapture``. A background thread reads continuously, so the driver's buffer never holds
  stale frames; the loop gets the newest one, stamped with ``time.monotonic()`` on arrival.
- :class:`SyntheticCamera`: renders the newest simulated world state (any object with the
  ``WorldState`` fields, from a callable) at a fixed frame rate through the calibration's camera
  model (:mod:`ballplate.deploy.render`); the frame's time is the state's physics time. It draws
  when the caller asks, or with ``threaded=True`` on a thread of its own at its frame rate (for
  the realistic frames, which take ~4 ms to draw).

Both are context managers (``with OpenCVCamera(0) as cam: ...``). ``read_latest`` never returns the
same frame twice: ``None`` means "nothing new yet" (or nothing at all); a camera that fails to open
or never delivers a first frame raises :class:`CameraError`.
"""

from __future__ import annotations

import math
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import cv2
import numpy as np
from ballplate.calibration.file import Calibration
from ballplate.deploy.render import FrameRenderer, GroundTruth, RenderConfig, Scene

__all__ = ["Camera", "CameraError", "CameraNotOpenError", "Frame", "LatestFrame", "OpenCVCamera",
           "SyntheticCamera"]

T = TypeVar("T")


class CameraError(RuntimeError):
    """A camera could not be opened, stopped delivering, or delivered something unusable."""


class CameraNotOpenError(CameraError):
    """``read_latest`` was called on a camera that is not open."""


@dataclass(frozen=True)
class Frame:
    """One camera frame."""

    image: np.ndarray
    """BGR image (height, width, 3), uint8."""
    t_s: float
    """When the scene looked like this (``time.monotonic()`` seconds)."""
    index: int
    """Frame counter of this camera, from 0, increasing by one per captured frame."""


class LatestFrame(Generic[T]):
    """The newest frame a camera's own thread produced, handed to the reader at most once.

    The producer thread ``put``s every frame (one that replaces a frame nobody took counts in
    ``dropped``), ``fail``s with the exception that stopped it, or ``end``s at the end of its
    stream; the reader ``take``s the newest frame it has not taken yet, waiting for one up to a
    timeout. ``index`` gives an item's frame counter (items are frames, or frames with what came
    with them).
    """

    def __init__(self, name: str, index: Callable[[T], int]) -> None:
        self.name = name
        """What produces the frames, for the error message (``"camera 0 reader"``)."""
        self._index = index
        self._cond = threading.Condition()
        self._latest: T | None = None
        self._taken = -1
        self._error: BaseException | None = None
        self.ended = False
        """True once the producer reported the end of its stream."""
        self.dropped = 0
        """Frames replaced by a newer one before anybody took them."""

    def restart(self) -> None:
        """Forget a failure and an end of stream (the camera is opened again)."""
        with self._cond:
            self._error = None
            self.ended = False

    def put(self, item: T) -> None:
        """Keep ``item`` as the newest frame and wake the reader."""
        with self._cond:
            if self._latest is not None and self._index(self._latest) > self._taken:
                self.dropped += 1
            self._latest = item
            self._cond.notify_all()

    def fail(self, exc: BaseException) -> None:
        """The producer stopped with ``exc``: the reader's next ``take`` raises it."""
        with self._cond:
            self._error = exc
            self._cond.notify_all()

    def end(self) -> None:
        """The producer's stream ended: ``take`` no longer waits."""
        with self._cond:
            self.ended = True
            self._cond.notify_all()

    def wake(self) -> None:
        """Wake a waiting reader (it goes on waiting unless there is something for it)."""
        with self._cond:
            self._cond.notify_all()

    def wait_first(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a first frame, a failure or the end; whether a frame
        came."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._latest is None and self._error is None and not self.ended:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            return self._latest is not None

    def take(self, timeout_s: float = 0.0) -> T | None:
        """The newest frame not taken before, waiting up to ``timeout_s`` for one; None if none
        came (at once after the end of the stream).

        Raises:
            CameraError: the producer failed (its exception is the cause).
        """
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while True:
                if self._error is not None:
                    raise CameraError(f"{self.name} failed: {self._error!r}") from self._error
                item = self._latest
                if item is not None and self._index(item) > self._taken:
                    self._taken = self._index(item)
                    return item
                left = deadline - time.monotonic()
                if left <= 0 or self.ended:
                    return None
                self._cond.wait(left)


class Camera(ABC):
    """A frame source with ``open``, ``close`` and ``read_latest``; a context manager."""

    @abstractmethod
    def open(self) -> None:
        """Start the camera; raises CameraError when it cannot."""

    @abstractmethod
    def close(self) -> None:
        """Stop the camera and release it (safe to call twice)."""

    @property
    @abstractmethod
    def is_open(self) -> bool:
        """Whether the camera is started."""

    @abstractmethod
    def read_latest(self, timeout_s: float = 0.0) -> Frame | None:
        """The newest frame not returned before, waiting up to ``timeout_s`` for one; None if
        there is none."""

    def __enter__(self) -> Camera:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class OpenCVCamera(Camera):
    """``cv2.VideoCapture`` with a reader thread that keeps only the newest frame."""

    def __init__(self, source: int | str, *, width: int | None = None, height: int | None = None,
                 fps: float | None = None, first_frame_timeout_s: float = 3.0,
                 backend: int = cv2.CAP_ANY, clock: Callable[[], float] = time.monotonic) -> None:
        if isinstance(source, str) and source.isdigit():
            source = int(source)
        self.source = source
        self.width, self.height, self.fps = width, height, fps
        self.first_frame_timeout_s = first_frame_timeout_s
        self.backend = backend
        self.clock = clock
        self._cap: Any = None
        self._thread: threading.Thread | None = None
        self._running = False
        self._frames: LatestFrame[Frame] = LatestFrame(f"camera {source!r} reader",
                                                       lambda frame: frame.index)
        self._next_index = 0

    @property
    def ended(self) -> bool:
        """True when the source reported end of stream (a file played to its end)."""
        return self._frames.ended

    @property
    def frames_dropped(self) -> int:
        """Frames replaced by a newer one before anybody read them (the drained buffer)."""
        return self._frames.dropped

    @property
    def is_open(self) -> bool:
        return self._running

    def open(self) -> None:
        if self._running:
            return
        cap = cv2.VideoCapture(self.source, self.backend)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"cannot open camera {self.source!r}: check the device index "
                              f"(ls /dev/video*), the URL or the file path")
        # Not every backend honours these; the reader thread drains the buffer regardless.
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        if self.width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        if self.height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        if self.fps:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        self._cap = cap
        self._running = True
        self._frames.restart()
        self._thread = threading.Thread(target=self._reader, name=f"camera-{self.source}",
                                        daemon=True)
        self._thread.start()
        if not self._frames.wait_first(self.first_frame_timeout_s):
            self.close()
            raise CameraError(f"camera {self.source!r} opened but delivered no frame within "
                              f"{self.first_frame_timeout_s} s: is another program using it, "
                              f"or is the stream empty?")

    def _reader(self) -> None:
        cap = self._cap
        failures = 0
        try:
            while self._running:
                ok, image = cap.read()
                t = self.clock()
                if not ok or image is None:
                    failures += 1
                    if isinstance(self.source, str) and failures >= 3:
                        self._frames.end()
                        return
                    time.sleep(0.005)
                    continue
                failures = 0
                if image.ndim == 2:
                    image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
                self._frames.put(Frame(image, t, self._next_index))
                self._next_index += 1
        except BaseException as exc:  # surfaced to the caller by read_latest
            self._frames.fail(exc)

    def read_latest(self, timeout_s: float = 0.0) -> Frame | None:
        if not self._running:
            raise CameraNotOpenError(f"camera {self.source!r} is not open: call open() or use "
                                     f"it in a with-block")
        return self._frames.take(timeout_s)

    def close(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class SyntheticCamera(Camera):
    """Renders the newest world state at ``fps`` frames per second.

    ``state_source`` returns the newest state (an object with the ``WorldState`` fields) or None
    when there is none yet; ``ballplate.firmware_protocol.world_state.WorldStateReader(path).read``
    is one.
    Frames are rendered on demand in the caller's thread (about 1 ms), at most one per frame
    period; the frame's ``t_s`` is the state's ``t_s`` (physics time, ``time.monotonic()`` clock).
    Motion blur uses the ball velocity from the last two states. ``latency_s`` delays what the
    camera shows, as a real camera's exposure and transfer do: each frame shows the newest state
    at least that old (the states are sampled whenever ``read_latest`` is called, so call it at
    least at the frame rate).
    """

    def __init__(self, calibration: Calibration, state_source: Callable[[], Any | None],
                 fps: float = 100.0, render_config: RenderConfig | None = None,
                 clock: Callable[[], float] = time.monotonic, latency_s: float = 0.0,
                 threaded: bool = False) -> None:
        if not (math.isfinite(fps) and 0 < fps <= 1000):
            raise ValueError(f"SyntheticCamera fps must be in (0, 1000], got {fps!r}")
        if not (math.isfinite(latency_s) and 0 <= latency_s <= 1):
            raise ValueError(f"SyntheticCamera latency_s must be in [0, 1] s, got {latency_s!r}")
        self.latency_s = float(latency_s)
        self._history: deque[tuple[float, Any]] = deque()
        self.calibration = calibration
        self.state_source = state_source
        self.period_s = 1.0 / fps
        self.renderer = FrameRenderer(calibration, render_config)
        self.clock = clock
        self._open = False
        self._next_due = -math.inf
        self._index = 0
        self._previous: tuple[float, np.ndarray] | None = None
        self.last_truth: GroundTruth | None = None
        """Ground truth of the last frame returned (for tests and benchmarks)."""
        self.threaded = threaded
        """Render on a thread of the camera's own at ``fps`` (as a real camera exposes on its
        own clock) instead of in the caller's thread when it asks."""
        self._thread: threading.Thread | None = None
        self._frames: LatestFrame[tuple[Frame, GroundTruth]] = LatestFrame(
            "synthetic camera thread", lambda got: got[0].index)

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        if self._open:
            return
        self._open = True
        self._next_due = -math.inf
        if self.threaded:
            self._frames.restart()
            self._thread = threading.Thread(target=self._run, name="synthetic-camera",
                                            daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._open = False
        if self._thread is not None:
            self._frames.wake()
            self._thread.join(timeout=2.0)
            self._thread = None

    def _run(self) -> None:
        """The camera's own clock: one frame per period, the newest kept for the reader."""
        try:
            while self._open:
                now = self.clock()
                if now < self._next_due:
                    time.sleep(min(self._next_due - now, 0.05))
                    continue
                got = self._capture(now, now + self.period_s)
                if got is not None:
                    self._frames.put(got)
        except BaseException as exc:  # surfaced to the caller by read_latest
            self._frames.fail(exc)

    def _sample(self, now: float) -> Any | None:
        """The state to show now: the newest one, or the newest at least ``latency_s`` old."""
        state = self.state_source()
        if self.latency_s == 0 or state is None:
            return state
        t = getattr(state, "t_s", None)
        if not self._history or (isinstance(t, (int, float)) and t > self._history[-1][0]):
            self._history.append((float(t) if isinstance(t, (int, float)) else now, state))
        chosen = None
        while self._history and self._history[0][0] <= now - self.latency_s + 1e-9:
            chosen = self._history.popleft()
        if chosen is not None:
            self._history.appendleft(chosen)  # stays the answer until a newer one is old enough
            return chosen[1]
        return None

    def read_latest(self, timeout_s: float = 0.0) -> Frame | None:
        if not self._open:
            raise CameraNotOpenError("synthetic camera is not open: call open() or use it in a "
                                     "with-block")
        if self.threaded:
            got = self._frames.take(timeout_s)
            if got is None:
                return None
            self.last_truth = got[1]
            return got[0]
        now = self.clock()
        if now < self._next_due:
            wait = self._next_due - now
            if wait > timeout_s:
                return None
            time.sleep(wait)
            now = self.clock()
        got = self._capture(now, now + max(0.0, timeout_s))
        if got is None:
            return None
        self.last_truth = got[1]
        return got[0]

    def _capture(self, now: float, deadline: float) -> tuple[Frame, GroundTruth] | None:
        """Sample the state to show now (waiting until ``deadline`` for one) and render it."""
        state = self._sample(now)
        while state is None and self.clock() < deadline:
            time.sleep(min(0.001, self.period_s))
            state = self._sample(self.clock())
        if state is None:
            return None
        # Keep the k/fps cadence; after a stall of more than a period, restart it from now.
        due = self._next_due + self.period_s if math.isfinite(self._next_due) else -math.inf
        self._next_due = due if due > now else now + self.period_s
        try:
            t_s = float(state.t_s)
            position = np.asarray(state.ball_position_world_m, dtype=float).reshape(3)
            velocity = None
            if self._previous is not None and t_s > self._previous[0]:
                velocity = (position - self._previous[1]) / (t_s - self._previous[0])
                if not np.all(np.abs(velocity) < 20):
                    velocity = None  # a new drop: the ball jumped
            self._previous = (t_s, position)
            scene = Scene.of(state, velocity)
        except (AttributeError, TypeError, ValueError) as exc:
            raise CameraError(f"the world state cannot be rendered: {exc}") from exc
        image, truth = self.renderer.render(scene)
        frame = Frame(image, t_s if math.isfinite(t_s) else now, self._index)
        self._index += 1
        return frame, truth
