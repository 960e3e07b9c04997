"""What ``ballplate-eval``, the Ray workers and the comparison evaluate, from its name.

:func:`load_controller` takes ``default``, ``pid``, ``lqr``, an ONNX policy (through the deploy
loader, so a policy deploy would refuse is refused here too) or a training checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ballplate.sim.evaluate import EvaluationError

__all__ = ["load_controller"]


def load_controller(spec: str, preset: str = "rig", check_preset: bool = False) -> Any:
    """``"default"`` (the policy shipped for the preset's rig: ``deploy/policies/<rig>.onnx``
    where it exists, else ``default.onnx``, the ``rig`` rig's), ``"pid"``, ``"lqr"``, an
    ``.onnx`` policy or a ``.pth``/``.pt`` training checkpoint.

    An ONNX policy goes through deploy's loader (its metadata checks); with ``check_preset`` its
    ``env_preset`` must be ``preset`` and its rig (metadata ``rig_hash``; none: the ``rig``
    rig) the rig ``preset`` stands for (a built-in rig's name or a rig file work as presets).

    Raises:
        EvaluationError: the controller cannot be loaded, or does not fit.
    """
    from ballplate.controllers import CONTROLLERS
    from ballplate.rigs import RigError
    from ballplate.sim.presets import preset_controller, rig_for_preset

    try:
        rig = rig_for_preset(preset)
    except RigError as exc:
        raise EvaluationError(str(exc)) from exc
    if spec in CONTROLLERS:
        return preset_controller(spec, preset=preset)
    if spec == "default":
        # The policy shipped for this rig, deploy/policies/<rig>.onnx, where one is shipped;
        # default.onnx (the `rig` rig's) otherwise, which the rig check then refuses with its
        # one line on another rig.
        from ballplate.deploy.policy import default_policy_path
        from ballplate.rigs import BUILTIN_RIGS

        shipped = default_policy_path(rig.name) if rig.name in BUILTIN_RIGS else None
        spec = str(shipped if shipped is not None and shipped.is_file()
                   else default_policy_path())
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix not in (".onnx", ".pth", ".pt"):
        raise EvaluationError(f"policy must be 'default', 'pid', 'lqr', 'moab-pid' or a policy "
                              f"file (.onnx, .pth, .pt), got {spec!r}")
    if not path.is_file():
        raise EvaluationError(f"policy file {spec!r} does not exist")
    if suffix == ".onnx":
        try:
            from ballplate.deploy.policy import PolicyError
            from ballplate.deploy.runtime import load_policy
        except ImportError as exc:
            raise EvaluationError(f"cannot load {spec!r}: deploy.policy.OnnxPolicy is not "
                                  f"available ({exc}); is onnxruntime installed?") from exc
        try:
            # The deploy loader: a policy deploy would refuse is refused here too (a policy
            # made for another rig among them, unless cross-evaluating on purpose).
            policy = load_policy(str(path), rig=rig if check_preset else None).controller
        except PolicyError as exc:
            raise EvaluationError(str(exc)) from exc
        trained_on = policy.metadata.get("env_preset")
        if check_preset and trained_on is not None and trained_on != preset:
            raise EvaluationError(f"{spec} was trained on preset {trained_on!r}, not "
                                  f"{preset!r}: evaluate it with --preset {trained_on} (or pass "
                                  f"--any-preset to cross-evaluate on purpose)")
        return policy
    try:
        from ballplate.training.policy import load_checkpoint_policy
    except ImportError as exc:
        raise EvaluationError(f"cannot load {spec!r}: training.policy.load_checkpoint_policy "
                              f"is not available ({exc}); install the 'train' extra") from exc
    try:
        return load_checkpoint_policy(str(path))
    except Exception as exc:  # noqa: BLE001 - torch/pickle raise many types for a bad file
        raise EvaluationError(f"{spec} is not a loadable training checkpoint "
                              f"({type(exc).__name__}: {exc}); point --policy at a "
                              f"checkpoint written by ballplate-train") from exc
