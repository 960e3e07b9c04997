"""Calibration of a real rig: camera intrinsics, plate homography, servo mapping, ball colour.

Everything lands in one versioned JSON calibration file, validated on load. On floor 2: imports the
ground floor, the protocol's host client (the guided servo step), numpy and OpenCV only, so the
deploy path can load a calibration on a small board.

- :mod:`ballplate.calibration.camera`: chessboard intrinsics and distortion.
- :mod:`ballplate.calibration.plate`: camera pose relative to the plate (corners or ArUco markers),
  pixel <-> plate metres with the ball-centre parallax.
- :mod:`ballplate.calibration.color`: the ball's HSV range.
- :mod:`ballplate.calibration.servo`: ``ServoMap`` (tilt <-> servo horn angles; direct drive or
  horn and
  push rod).
- :mod:`ballplate.calibration.file`: ``Calibration``, ``load_calibration``, ``save_calibration``,
  ``default_calibration`` (the simulated rig).
- :mod:`ballplate.calibration.guided_servo`: the interactive levelling, sign and gain procedure
  of the servos, and its wiring to a device over a serial link.
- :mod:`ballplate.calibration.markers`: the printable ArUco sheet, clicking the plate
  corners.
- :mod:`ballplate.calibration.tracker`: the ball tracker on a frame (``detect_ball``,
  ``BallLocator``), which the deploy loop and ``ballplate-calibrate color --check`` share.
- :mod:`ballplate.calibration.cli`: ``ballplate-calibrate`` (parses and prints).
- :mod:`ballplate.calibration.errors`: ``CalibrationError`` and its subclasses.
"""
