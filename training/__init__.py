"""Soft Actor-Critic training for ball-and-plate policies.

Holds the SAC trainer, replay buffer, checkpoints, training curves and the export to ONNX. May
import ``sim`` and ``deploy``; nothing in ``deploy`` may import it. Needs the ``train`` extra
(torch, pybullet, gymnasium, onnx).
"""
