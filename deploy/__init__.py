"""The real-time rig path (floor 3).

Holds camera sources, the ONNX policy runner, the safety supervisor, the supervised link, the
control loop, the session, telemetry and the live view, and ``ballplate-deploy``. It must run on a
small board with only numpy, OpenCV, onnxruntime and pyserial: it imports the ground floor,
``calibration`` and the protocol's host side, nothing else, not even lazily (no ``sim``,
``training``, ``simulated``, torch, pybullet or gymnasium). The simulated camera plugs in through
the ``ballplate.cameras`` entry point (:func:`ballplate.deploy.camera.open_camera`).
"""
