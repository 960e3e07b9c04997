"""Soft Actor-Critic training for ball-and-plate policies (floor 5).

Holds the SAC trainer, replay buffer, checkpoints, training curves, the export to ONNX, the
``ballplate-eval`` command with the policy loader (:mod:`ballplate.training.loading`) and the Ray
pool and sweeps. May import every room below (``sim``, ``deploy``, ``identify``, ``calibration``,
the protocol, the ground floor); only tests and ``simulated`` import it. Needs the ``train`` extra
(torch, pybullet, gymnasium, onnx).
"""
