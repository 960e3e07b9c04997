"""The touch panel as the loop's ball sensor: a source beside the camera, and its locator.

The loop reads "frames" from a source and finds the ball in each with a locator
(:mod:`ballplate.deploy.loop`); with ``--sensor touch`` the source is :class:`TouchSource`,
whose frames are the panel's readings that came over the servo link (TOUCH_SAMPLE, protocol
1.1), and the locator is :class:`TouchLocator`, which maps a reading's raw values to plate
metres through the calibration's ``touch`` section. The estimator gets every reading at the
instant its X was sampled (the device clock mapped to the host's), so it runs at the panel's
rate, with its noise, and a reading without a touch is a dropout. A panel that stops
reporting (cut wire, reset device, panel switched off) leaves the estimator without
measurements: the ball counts as lost after ``max_dropout_s``, the supervisor levels the plate
as for a lost ball, the silence is logged and counted, and the loop goes on once readings come
back. The observation contract is the camera's.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import Calibration
from ballplate.calibration.touch import TouchCalibration
from ballplate.deploy.link import SupervisedLink

__all__ = ["TouchFrame", "TouchLocator", "TouchMeasurement", "TouchSource", "TouchStats"]

log = logging.getLogger(__name__)

FRAME_BITS = 25 * 10
"""A TOUCH_SAMPLE on the wire: 19 bytes of payload, type, seq, CRC, COBS code and delimiter,
10 bits each: the least delay any reading has, added to the clock mapping's."""


@dataclass(frozen=True)
class TouchFrame:
    """The newest reading as a frame, with the ones that came with it since the last frame."""

    image: np.ndarray
    """``[raw_x, raw_y, touched, pressure]`` of the newest reading."""
    t_s: float
    """When its X was sampled (``time.monotonic()`` seconds)."""
    index: int
    """Readings handed out before it, by this source."""
    earlier: tuple[tuple[float, np.ndarray], ...] = ()
    """``(t_s, image)`` of the older readings since the previous frame, oldest first."""


@dataclass(frozen=True)
class TouchMeasurement:
    """The ball's position from one reading (the fields the loop reads of a
    :class:`ballplate.calibration.tracker.BallMeasurement`)."""

    found: bool
    position_m: np.ndarray
    confidence: float


@dataclass
class TouchStats:
    """What the source saw over the run (for the summary)."""

    readings: int = 0
    touched: int = 0
    lost_on_the_wire: int = 0
    silences: int = 0
    """Times the panel fell silent for longer than ``silence_s`` (and came back or not)."""
    restarts: int = 0
    """SET_CONFIG TOUCH_RATE_HZ sent to wake a silent panel."""
    longest_silence_s: float = 0.0
    intervals_s: list[float] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Plain figures: counts, the touched share, the readings' rate."""
        iv = np.asarray(self.intervals_s) if self.intervals_s else np.array([np.nan])
        return {"touch_readings": self.readings, "touch_touched": self.touched,
                "touch_lost_on_wire": self.lost_on_the_wire, "touch_silences": self.silences,
                "touch_restarts": self.restarts,
                "touch_longest_silence_s": round(self.longest_silence_s, 4),
                "touch_rate_hz": (round(1.0 / float(np.median(iv)), 2)
                                  if np.isfinite(iv).all() else None)}


class TouchSource:
    """The panel's readings from the servo link, shaped as a camera (``read_latest``)."""

    stamps_exposure = True
    """Readings carry the instant they were taken: the loop subtracts no latency."""

    def __init__(self, link: SupervisedLink, silence_s: float = 0.1,
                 baudrate: int | None = None, restart_every_s: float = 0.5) -> None:
        """``silence_s``: no reading for this long is a silent panel (logged, counted);
        ``restart_every_s``: while silent, the device is asked for its readings again this
        often (a reset device's panel is off until the host sets its rate)."""
        self.link = link
        self.silence_s = silence_s
        self.stats = TouchStats()
        self._index = 0
        self._wire_s = FRAME_BITS / float(baudrate or link.baudrate)
        self._last_t: float | None = None
        self._last_arrival: float | None = None
        self._silent = False
        self.restart_every_s = restart_every_s
        self._last_restart = 0.0

    def summary(self) -> dict[str, Any]:
        """The source's figures for the session's summary.json."""
        return self.stats.to_dict()

    def open(self) -> None:
        """Nothing to open: the link carries the readings."""

    def close(self) -> None:
        """Nothing to close."""

    def read_latest(self) -> TouchFrame | None:
        """The newest reading and the ones before it since the last call, or None."""
        import time

        self.link.read()
        readings = self.link.touch_readings()
        now = time.monotonic()
        if not readings:
            self._watch_silence(now)
            return None
        if self._silent:
            log.warning("touch panel: readings again after %.2f s", now - (self._last_arrival
                                                                             or now))
            self._silent = False
        self._last_arrival = now
        frames = []
        for r in readings:
            s = r.sample
            t = r.host_time_s - self._wire_s
            if self._last_t is not None and t > self._last_t:
                self.stats.intervals_s.append(t - self._last_t)
            self._last_t = t
            self.stats.readings += 1
            self.stats.touched += int(r.touched)
            frames.append((t, np.array([s.raw_x, s.raw_y, int(r.touched), s.pressure], float)))
        self.stats.lost_on_the_wire = self.link.touch_samples_lost
        t_new, image = frames[-1]
        frame = TouchFrame(image, t_new, self._index, tuple(frames[:-1]))
        self._index += len(frames)
        return frame

    def _watch_silence(self, now: float) -> None:
        if self._last_arrival is None:
            return
        quiet = now - self._last_arrival
        self.stats.longest_silence_s = max(self.stats.longest_silence_s, quiet)
        if not self._silent and quiet > self.silence_s:
            self._silent = True
            self.stats.silences += 1
            log.warning("touch panel: no reading for %.2f s (cable, panel or device?); the "
                        "ball counts as lost and the plate levels", quiet)
        if self._silent and now - self._last_restart >= self.restart_every_s:
            self._last_restart = now
            self.stats.restarts += 1
            self.link.restart_touch()


class TouchLocator:
    """A reading to the ball's plate-frame position through the calibration's touch map."""

    def __init__(self, touch: TouchCalibration) -> None:
        self.touch = touch

    @classmethod
    def from_calibration(cls, calibration: Calibration) -> TouchLocator:
        """The locator of a calibration with a ``touch`` section.

        Raises:
            CalibrationError: the calibration has no touch section.
        """
        if calibration.touch is None:
            raise CalibrationError("the calibration has no touch section: run "
                                   "`ballplate-calibrate touch ... -c FILE` first")
        return cls(calibration.touch)

    def locate(self, image: np.ndarray, tilt_rad: Any = None) -> TouchMeasurement:
        """Where the ball presses, or not found when the reading is not a touch."""
        if not image[2]:
            return TouchMeasurement(False, np.array([np.nan, np.nan]), 0.0)
        x, y = self.touch.to_plate(image[0], image[1])
        return TouchMeasurement(True, np.array([x, y]), 1.0)
