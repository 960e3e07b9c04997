"""ballplate: a sim-to-real toolkit for ball-and-plate balancing robots.

One import root for the five packages, which live at the repository's top level and are mapped
under it at install time (``package-dir`` in ``pyproject.toml``):

- :mod:`ballplate.sim`: the PyBullet world ``ballplate/BallPlate-v0``, randomisation, scenarios,
  PID/LQR and the evaluation harness;
- :mod:`ballplate.training`: SAC, checkpoints, curves, ONNX export;
- :mod:`ballplate.deploy`: the real-time loop (numpy, OpenCV, onnxruntime and pyserial only);
- :mod:`ballplate.firmware_protocol`: the wire protocol, the reference firmware, the simulated
  device;
- :mod:`ballplate.calibration`: camera, plate, servo and colour calibration in one file.

Importing ``ballplate`` imports none of them.
"""

from __future__ import annotations

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("ballplate")
except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
