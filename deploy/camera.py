"""Camera sources behind one small interface: ``read_latest()`` returns the newest frame.

- :class:`OpenCVCamera`: a USB camera (device index) or a stream / file (URL or path) through
  ``cv2.VideoCapture``. A background thread reads continuously, so the driver's buffer never holds
  stale frames; the loop gets the newest one, stamped with ``time.monotonic()`` on arrival.
- camera sources that other packages plug in under a name (:func:`camera_plugins`, the
  ``ballplate.cameras`` entry-point group): the simulated rig's ``sim`` camera
  (:class:`ballplate.simulated.camera.SyntheticCamera`) is one. The rig path never imports them;
  :func:`open_camera` loads one only when ``--camera`` names it.

Cameras are context managers (``with OpenCVCamera(0) as cam: ...``). ``read_latest`` never
returns the same frame twice: ``None`` means "nothing new yet" (or nothing at all); a camera that
fails to open or never delivers a first frame raises :class:`CameraError`.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Generic, TypeVar

import cv2
import numpy as np

from ballplate.calibration.file import Calibration

__all__ = ["CAMERA_PLUGIN_GROUP", "Camera", "CameraError", "CameraNotOpenError", "CameraPlugin",
           "Frame", "LatestFrame", "OpenCVCamera", "camera_plugins", "open_camera"]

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

    stamps_exposure: bool = False
    """Whether a frame's ``t_s`` is already the moment the scene looked like that (a simulated
    camera's physics time), so the estimator dates nothing back; a real camera stamps arrival,
    and the policy's ``assumed_latency_s`` dates it back."""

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
        self._cap: cv2.VideoCapture | None = None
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


CAMERA_PLUGIN_GROUP = "ballplate.cameras"
"""The entry-point group under which other packages offer camera sources by name."""

CameraPlugin = Callable[[Calibration, Mapping[str, Any]], Camera]
"""A plugged-in camera source: ``factory(calibration, options) -> Camera`` (``options`` holds
the command's camera options, e.g. ``world_state``)."""


def camera_plugins() -> dict[str, EntryPoint]:
    """The camera sources installed under :data:`CAMERA_PLUGIN_GROUP`, by name (not loaded)."""
    return {ep.name: ep for ep in entry_points(group=CAMERA_PLUGIN_GROUP)}


def open_camera(spec: str, calibration: Calibration,
                options: Mapping[str, Any] | None = None) -> Camera:
    """A camera from ``--camera``: a plugged-in source's name (``sim``), a device index, or a
    URL/path for OpenCV.

    Raises:
        ValueError: the plugged-in source refuses its options (the message names them).
        CameraError: the plugged-in source cannot be loaded.
    """
    plugins = camera_plugins()
    if spec in plugins:
        try:
            factory: CameraPlugin = plugins[spec].load()
        except ImportError as exc:
            raise CameraError(f"camera source {spec!r} cannot be loaded ({exc}); reinstall "
                              f"ballplate") from exc
        return factory(calibration, dict(options or {}))
    source: int | str = int(spec) if spec.isdigit() else spec
    return OpenCVCamera(source)
