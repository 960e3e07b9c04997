"""``ballplate-export CHECKPOINT -o policy.onnx``: the deterministic actor as a self-describing ONNX
model.

The graph takes ``obs`` (float32 [batch, 8], the observation of
:mod:`ballplate.observation`) and
returns ``action`` (float32 [batch, 2], radians of tilt change per control step). Inside it: the
fixed observation scaling, the actor MLP, ``tanh(mean) · action_bound`` and a clip to
±action_bound. The model's ``metadata_props`` say what the policy was trained for (observation
names, units and order; action bound; control period; environment id, preset and randomisation
hash; estimator settings; ballplate version and git commit), and
:class:`ballplate.deploy.policy.OnnxPolicy` checks them against what the deploy side expects.

The exporter checks its own output: ``onnx.checker`` passes and onnxruntime matches the torch
actor within ``PARITY_TOLERANCE`` on random observations, or nothing is written.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import warnings
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ballplate.atomic import write_bytes_atomic
from ballplate.command import run_command
from ballplate.training.checkpoint import CheckpointError
from ballplate.training.policy import load_checkpoint_policy
from ballplate.training.sac import Actor

__all__ = ["ACTION_NAMES", "PARITY_TOLERANCE", "export_policy", "main", "policy_metadata"]

ACTION_NAMES = ("dtheta_x", "dtheta_y")
PARITY_TOLERANCE = 1e-5
"""Largest allowed |onnxruntime − torch| on any action component (radians)."""
METADATA_FORMAT = "ballplate-policy/1"


class DeterministicPolicy(nn.Module):
    """What the ONNX graph computes: clip(tanh(mean(obs / scale)) · bound, ±bound)."""

    def __init__(self, actor: Actor) -> None:
        super().__init__()
        self.actor = actor
        self.bound = actor.output_bound

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs).clamp(-self.bound, self.bound)


def ballplate_version() -> str:
    """The installed distribution's version, else pyproject.toml's, else ``unknown``."""
    from importlib import metadata

    try:
        return metadata.version("ballplate")
    except metadata.PackageNotFoundError:
        pass
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    if pyproject.is_file():
        import tomllib

        return str(tomllib.loads(pyproject.read_text())["project"]["version"])
    return "unknown"


def git_commit() -> str:
    """HEAD of the source tree, ``+dirty`` when sim/training/deploy differ from it."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "sim", "training",
                                "deploy"], cwd=root, capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty.returncode else "")


def _rolling_factor_of(policy: dict[str, Any]) -> float:
    """The ball's rolling factor of the environment a checkpoint was trained in.

    Checkpoints written before it was recorded name their preset and overrides; the factor is a
    property of that configuration (the estimator's acceleration input), so it is recomputed.
    """
    from ballplate.sim.presets import make_config

    kwargs = json.loads(policy.get("env_kwargs") or "{}")
    return float(make_config(policy["env_preset"], **kwargs).physics.rolling_factor)


def policy_metadata(policy: dict[str, Any]) -> dict[str, str]:
    """The ``metadata_props`` of an exported policy, from a checkpoint's ``policy`` entry."""
    from ballplate.observation import CONTRACT_V1, OBS2_UNITS, OBS_CONTRACTS, OBS_UNITS

    contract = policy.get("obs_contract") or CONTRACT_V1
    names = OBS_CONTRACTS.get(contract)
    if names is None or list(policy["obs_names"]) != list(names):
        raise CheckpointError(f"checkpoint was trained on observations {policy['obs_names']} "
                              f"(contract {contract!r}), which is not an observation contract "
                              f"of this version: {OBS_CONTRACTS}")
    values: dict[str, Any] = {
        "ballplate_format": METADATA_FORMAT,
        "rolling_factor": policy.get("rolling_factor", _rolling_factor_of(policy)),
        "obs_contract": contract,
        "obs_names": list(names),
        "obs_units": list(OBS_UNITS if contract == CONTRACT_V1 else OBS2_UNITS),
        "obs_dim": len(names),
        "action_names": list(ACTION_NAMES),
        "action_units": ["rad", "rad"],
        "action_bound_rad": policy["action_bound_rad"],
        "control_period_s": policy["control_period_s"],
        "tilt_limit_rad": policy["tilt_limit_rad"],
        "velocity_limit_mps": policy["velocity_limit_mps"],
        "env_id": policy["env_id"],
        "env_preset": policy["env_preset"],
        "env_kwargs": policy["env_kwargs"],
        "randomization_hash": policy["randomization_hash"],
        "env_config_hash": policy["env_config_hash"],
        "estimator": policy["estimator"],
        "assumed_latency_s": policy["assumed_latency_s"],
        "obs_scale": policy["obs_scale"],
        "mirror_symmetric": bool(policy.get("mirror_symmetric", False)),
        "hidden_sizes": policy["hidden_sizes"],
        "train_seed": policy["seed"],
        "train_env_steps": policy["env_step"],
        "train_wall_s": policy.get("train_wall_s"),
        "train_chosen_at_wall_s": policy.get("chosen_at_wall_s"),
        "train_device": policy.get("device"),
        "train_precision": policy.get("precision"),
        "train_cpu": policy.get("cpu"),
        "ballplate_version": ballplate_version(),
        "git_commit": git_commit(),
        "exported_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    values.update(rig_metadata(policy["env_preset"]))
    if contract != CONTRACT_V1:
        values["obs_memory"] = policy["obs_memory"]
    if policy.get("residual"):
        values["lqr_residual"] = policy["residual"]
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in values.items()}


def rig_metadata(preset: str) -> dict[str, Any]:
    """What an exported policy says about its rig (the one ``preset`` stands for: a preset, a
    built-in rig's name or a rig file): ``rig_name``, ``rig_hash`` (its content hash: what
    ``ballplate-eval`` and ``ballplate-deploy`` compare) and what the loop needs, ``servo_count``,
    ``plate_shape``, ``plate_size_m``, ``rig_tilt_limit_rad`` and ``control_hz``.

    Raises:
        CheckpointError: the rig cannot be read (a rig file moved or changed into an invalid
            one since training).
    """
    from ballplate.rigs import RigError
    from ballplate.sim.presets import rig_for_preset

    try:
        rig = rig_for_preset(preset)
    except RigError as exc:
        raise CheckpointError(f"the checkpoint's rig {preset!r} cannot be read: {exc}") from exc
    return {"rig_name": rig.name, "rig_hash": rig.content_hash(),
            "servo_count": rig.servo_count, "plate_shape": rig.plate.shape,
            "plate_size_m": rig.plate.size_m, "rig_tilt_limit_rad": rig.control.tilt_limit_rad,
            "control_hz": rig.control.rate_hz}


def export_policy(checkpoint: str | Path, out: str | Path, verify_samples: int = 4096,
                  seed: int = 0) -> dict[str, Any]:
    """Export a checkpoint's actor to ``out`` (atomically); returns metadata and parity figures.

    Raises ``CheckpointError`` for an unusable checkpoint and ``RuntimeError`` when the ONNX
    model fails the checker or the parity check (then nothing is written).
    """
    import onnx
    import onnxruntime as ort

    policy = load_checkpoint_policy(checkpoint)
    module = DeterministicPolicy(policy.actor).eval()
    meta = policy_metadata(policy.info)
    obs_dim = policy.actor.obs_dim
    example = torch.zeros((1, obs_dim), dtype=torch.float32)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmpdir:
        raw = Path(tmpdir) / "raw.onnx"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(module, (example,), str(raw), input_names=["obs"],
                              output_names=["action"], dynamo=False, opset_version=17,
                              dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}})
        model = onnx.load(str(raw))
    # The tracer leaves the action width symbolic (it comes out of a chunk); pin it.
    action_dim = policy.actor.action_dim
    for dim, value in zip(model.graph.output[0].type.tensor_type.shape.dim, ("batch", action_dim),
                          strict=True):
        if isinstance(value, str):
            dim.dim_param = value
        else:
            dim.dim_value = value
    model.producer_name = "ballplate-export"
    model.doc_string = (f"ballplate ball-and-plate policy: obs float32 [batch, {obs_dim}] "
                        f"({', '.join(json.loads(meta['obs_names']))}; contract "
                        f"{meta['obs_contract']}) -> action float32 [batch, 2] (dtheta_x, "
                        f"dtheta_y; rad per control step)")
    del model.metadata_props[:]
    for key, value in meta.items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model, full_check=True)
    data = model.SerializeToString()

    # Parity: random observations spanning the observation box, plus zeros.
    rng = np.random.default_rng(seed)
    scale = np.asarray(policy.info["obs_scale"], dtype=np.float32)
    obs = (rng.uniform(-1.0, 1.0, (verify_samples, obs_dim)) * scale).astype(np.float32)
    if policy.actor.base is not None:
        # Near the centre and at rest too, where the residual's gate and the LQR matter most.
        obs[: verify_samples // 4] *= 0.05
    obs[0] = 0.0
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
    onnx_actions = session.run(["action"], {"obs": obs})[0]
    with torch.inference_mode():
        torch_actions = module(torch.from_numpy(obs)).numpy()
    max_diff = float(np.max(np.abs(onnx_actions - torch_actions)))
    if not max_diff <= PARITY_TOLERANCE:
        raise RuntimeError(f"ONNX export differs from the torch actor by {max_diff:.3g} rad "
                           f"(tolerance {PARITY_TOLERANCE}); not written")

    write_bytes_atomic(out, data)
    return {"path": str(out), "bytes": len(data), "parity_max_abs_diff": max_diff,
            "metadata": meta}


def _check_checkpoint_rig(checkpoint: str, rig_spec: str) -> None:
    """Raises CheckpointError when the checkpoint was trained on another rig than ``rig_spec``
    (or ValueError, a RigError, for a rig that cannot be read)."""
    from ballplate.rigs import load_rig

    rig = load_rig(rig_spec)
    made = rig_metadata(load_checkpoint_policy(checkpoint).info["env_preset"])
    if made["rig_hash"] != rig.content_hash():
        raise CheckpointError(f"{checkpoint} was trained on rig {made['rig_name']!r} "
                              f"({made['rig_hash']}), not rig {rig.name!r} "
                              f"({rig.content_hash()})")


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``ballplate-export`` (exit codes: 0 done, 1 the export failed its
    parity check, 2 bad input, 130 interrupted; :mod:`ballplate.command`)."""
    return run_command("ballplate-export", lambda: _run(argv),
                       usage_errors=(CheckpointError, OSError), failures=(RuntimeError,))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ballplate-export",
                                     description="Export a SAC checkpoint's deterministic actor "
                                                 "to a self-describing ONNX model.")
    parser.add_argument("checkpoint", help="a .pth written by ballplate-train "
                                           "(best_model.pth, final_model.pth or checkpoint.pth)")
    parser.add_argument("-o", "--output", required=True, help="ONNX file to write")
    parser.add_argument("--rig", default=None, metavar="NAME|FILE",
                        help="refuse to export unless the checkpoint was trained on this rig "
                             "(a built-in rig or a rig file)")
    return parser


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    # a CheckpointError, ValueError or OSError is the user's file or path: bad input (exit 2);
    # a RuntimeError (parity failure) is the export itself failing (exit 1)
    if args.rig is not None:
        _check_checkpoint_rig(args.checkpoint, args.rig)
    result = export_policy(args.checkpoint, args.output)
    meta = result["metadata"]
    print(f"wrote {result['path']} ({result['bytes']} bytes); parity vs torch: max |diff| "
          f"{result['parity_max_abs_diff']:.2e} rad; preset {meta['env_preset']}, randomisation "
          f"{meta['randomization_hash']}, commit {meta['git_commit']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
