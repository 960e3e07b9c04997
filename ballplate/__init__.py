"""ballplate: a sim-to-real toolkit for ball-and-plate balancing robots.

One import root for the rooms, which live at the repository's top level and are mapped under it
at install time (``package-dir`` in ``pyproject.toml``), one floor per layer
(docs/architecture.md; ``tests/project/test_layering.py`` holds them):

- the ground floor, this package's own modules: the observation contract and estimator,
  validation, the classical controllers, the option generator, command handling, atomic writes;
  they import none of the rooms;
- :mod:`ballplate.firmware_protocol`: the wire protocol, the host client, the reference firmware;
- :mod:`ballplate.calibration`: camera, plate, servo and colour calibration in one file, and the
  ball tracker;
- :mod:`ballplate.deploy`: the real-time loop (numpy, OpenCV, onnxruntime and pyserial only);
- :mod:`ballplate.sim`: the PyBullet world ``ballplate/BallPlate-v0``, randomisation, scenarios
  and the evaluation harness;
- :mod:`ballplate.identify`: excitation and the fit of the simulator to a rig;
- :mod:`ballplate.training`: SAC, checkpoints, curves, ONNX export, ``ballplate-eval``;
- :mod:`ballplate.simulated`: the simulated hardware (renderer, synthetic camera, device
  simulator, firmware on simavr, the demo).

Importing ``ballplate`` imports none of them.
"""

from __future__ import annotations

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("ballplate")
except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
