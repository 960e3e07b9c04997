"""The real-time deploy path.

Holds the observation contract shared with the simulator, the ball state estimator, camera sources,
the ball tracker, the ONNX policy runner, the safety supervisor, the control loop and telemetry.
It must run on a small board with only numpy, OpenCV, onnxruntime and pyserial: it never imports
torch, pybullet or ``training``. It may import ``firmware_protocol`` and ``calibration``.
"""
