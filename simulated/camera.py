"""The simulated rig's camera: synthetic frames of the simulated device's world state.

- :class:`SyntheticCamera`: renders the newest simulated world state (any object with the
  ``WorldState`` fields, from a callable) at a fixed frame rate through the calibration's camera
  model (:mod:`ballplate.simulated.render`); the frame's time is the state's physics time. It draws
  when the caller asks, or with ``threaded=True`` on a thread of its own at its frame rate (for
  the realistic frames, which take ~4 ms to draw).
- :func:`live_states`: a world-state source that reads as "nothing" once the simulator is gone.
- :func:`world_state_camera`: the ``sim`` camera of ``ballplate-deploy --camera sim
  --world-state PATH``, plugged into the rig path through the ``ballplate.cameras`` entry point
  (the rig path never imports this module).

It shares the :class:`~ballplate.deploy.camera.Camera` interface and
:class:`~ballplate.deploy.camera.Frame` type with the OpenCV camera.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ballplate.calibration.file import Calibration
from ballplate.command import UsageError
from ballplate.deploy.camera import Camera, CameraError, CameraNotOpenError, Frame, LatestFrame
from ballplate.simulated.render import FrameRenderer, GroundTruth, RenderConfig, Scene, SceneState
from ballplate.simulated.world_state import WorldStateReader
from ballplate.validation import require_range

__all__ = ["WORLD_STALE_S", "SyntheticCamera", "live_states", "world_state_camera"]

WORLD_STALE_S = 0.5
"""A world state older than this is a scene nobody simulates any more (the device is gone)."""


def live_states(source: Callable[[], SceneState | None], max_age_s: float = WORLD_STALE_S,
                clock: Callable[[], float] = time.monotonic
                ) -> Callable[[], SceneState | None]:
    """Wrap a world-state source so that a state older than ``max_age_s`` reads as None.

    The simulated device publishes its scene about every 4 ms; when its process dies the file
    keeps the last one, and a camera rendering it would report a ball forever.
    """
    def read() -> SceneState | None:
        state = source()
        if state is None:
            return None
        t = getattr(state, "t_s", None)
        return state if isinstance(t, float) and clock() - t <= max_age_s else None
    return read


def world_state_camera(calibration: Calibration, options: Mapping[str, Any]) -> SyntheticCamera:
    """The ``sim`` camera: synthetic frames of the world-state file ``options["world_state"]``
    that ``ballplate-device-sim --world-state PATH`` publishes, read as nothing once stale.

    Raises:
        UsageError: no world-state file given, or none at that path yet.
    """
    path = options.get("world_state")
    if not path:
        raise UsageError("--camera sim needs --world-state PATH (the file the simulated device "
                         "publishes with its --world-state)")
    if not Path(path).is_file():
        raise UsageError(f"--world-state {path} does not exist: start ballplate-device-sim "
                         f"with --world-state {path} first")
    fps = float(options.get("fps", 100.0))
    return SyntheticCamera(calibration, live_states(WorldStateReader(path).read), fps=fps)


class SyntheticCamera(Camera):
    """Renders the newest world state at ``fps`` frames per second.

    ``state_source`` returns the newest state (an object with the ``WorldState`` fields) or None
    when there is none yet; ``ballplate.simulated.world_state.WorldStateReader(path).read``
    is one.
    Frames are rendered on demand in the caller's thread (about 1 ms), at most one per frame
    period; the frame's ``t_s`` is the state's ``t_s`` (physics time, ``time.monotonic()`` clock).
    Motion blur uses the ball velocity from the last two states. ``latency_s`` delays what the
    camera shows, as a real camera's exposure and transfer do: each frame shows the newest state
    at least that old (the states are sampled whenever ``read_latest`` is called, so call it at
    least at the frame rate).
    """

    stamps_exposure = True

    def __init__(self, calibration: Calibration, state_source: Callable[[], SceneState | None],
                 fps: float = 100.0, render_config: RenderConfig | None = None,
                 clock: Callable[[], float] = time.monotonic, latency_s: float = 0.0,
                 threaded: bool = False) -> None:
        require_range("SyntheticCamera", "fps", fps, lo=0, hi=1000, lo_open=True)
        require_range("SyntheticCamera", "latency_s", latency_s, lo=0, hi=1, unit="s")
        self.latency_s = float(latency_s)
        self._history: deque[tuple[float, SceneState]] = deque()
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

    def _sample(self, now: float) -> SceneState | None:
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
