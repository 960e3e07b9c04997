"""ONNX policy runner for the deploy loop (onnxruntime and numpy only).

``OnnxPolicy(path, expect={...})`` loads a model written by ``ballplate-export``, checks its input
and output signature and its metadata against the observation contract and against what the
caller expects (control period, action bound, preset, ...), and acts as a controller:
``reset()`` / ``act(obs) -> [dθx, dθy]``. One observation runs through a preallocated I/O binding
on one thread (no per-call allocation of input or output tensors).

A model of observation contract ``ballplate-obs/2`` (metadata ``obs_contract``) takes 12 values:
the runner builds them from the loop's 8-value observation with an
:class:`~ballplate.observation.ObservationMemory` configured from the metadata
(``obs_memory``), so the caller passes the 8 values either way and calls ``reset()`` at the start
of each episode (ball).

``default_policy_path()`` is the policy shipped inside the package (``deploy/policies/``).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ballplate.observation import (
    CONTRACT_V1,
    OBS_CONTRACTS,
    OBS_DIM,
    OBS_NAMES,
    ObservationMemory,
)

__all__ = [
    "OnnxPolicy",
    "PredictMixin",
    "PolicyCorruptError",
    "PolicyError",
    "PolicyMismatchError",
    "PolicyNotFoundError",
    "default_policy_path",
]

METADATA_FORMAT = "ballplate-policy/1"
ACTION_DIM = 2


class PolicyError(Exception):
    """A policy model could not be used."""


class PolicyNotFoundError(PolicyError, FileNotFoundError):
    """The model file does not exist."""


class PolicyCorruptError(PolicyError):
    """The file is not a loadable ONNX model."""


class PolicyMismatchError(PolicyError):
    """The model loads but does not fit: signature, metadata or observation shape."""


def default_policy_path(rig: str = "rig") -> Path:
    """The policy shipped for a rig: ``deploy/policies/NAME.onnx``; ``default.onnx`` for the
    ``rig`` rig (``default`` is its alias, the shipped policy's old name). The file need not
    exist (no policy is shipped for that rig yet); callers say so.

    Raises:
        ValueError: ``rig`` is not a plain name (a path, a rig file), which has no shipped policy.
    """
    name = "default" if rig in ("rig", "default") else rig
    if not name or Path(name).name != name or name.startswith(".") or name.endswith(".toml"):
        raise ValueError(f"no shipped policy for {rig!r}: a shipped policy is named after a "
                         f"built-in rig (deploy/policies/NAME.onnx)")
    return Path(__file__).resolve().parent / "policies" / f"{name}.onnx"


def _same(expected: Any, found: str) -> bool:
    """Compare an expected value with a metadata string (numbers with a relative tolerance)."""
    if isinstance(expected, str):
        return expected == found
    try:
        value = json.loads(found)
    except json.JSONDecodeError:
        return False
    if isinstance(expected, (int, float)) and not isinstance(expected, bool):
        return isinstance(value, (int, float)) and math.isclose(value, expected, rel_tol=1e-9,
                                                                abs_tol=1e-12)
    if isinstance(expected, (list, tuple)):
        return isinstance(value, list) and len(value) == len(expected) and all(
            _same(e, json.dumps(v) if not isinstance(v, str) else v)
            for e, v in zip(expected, value, strict=True))
    return value == expected


class PredictMixin:
    """Stable-Baselines3's ``predict()`` on top of ``act`` / ``act_batch``, so evaluation scripts
    written for SB3 (``stable_baselines3.common.evaluation.evaluate_policy``) run ballplate
    policies. Actions are in the environment's own units (radians, ``±action_bound_rad``), the
    action space ``ballplate/BallPlate-v0`` has by default. The class provides ``act(obs)`` for
    one observation and ``act_batch(obs)`` for a batch."""

    def predict(self, observation: np.ndarray, state: tuple[np.ndarray, ...] | None = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """``(action, state)`` for one observation (8,) or a batch (n, 8), as SB3's
        ``BasePolicy.predict``; ``state`` comes back unchanged.

        A contract-v2 policy remembers the last step of each episode (its ``memory``): predict
        keeps one memory per row of the batch, cleared where ``episode_start`` is true, so each
        environment of a vector env has its own episode, as SB3's recurrent policies do.

        Raises:
            ValueError: ``deterministic=False`` (the exported policy is the deterministic actor
                only) or an observation of the wrong shape.
        """
        if not deterministic:
            raise ValueError("this policy is the deterministic actor only: call predict() with "
                             "deterministic=True (SB3's evaluate_policy does by default)")
        obs = np.asarray(observation, dtype=np.float32)
        memory = getattr(self, "memory", None)
        if memory is None:
            return (self.act(obs) if obs.ndim == 1 else self.act_batch(obs)), state
        batch = obs[None] if obs.ndim == 1 else obs
        if batch.ndim != 2 or batch.shape[1] != OBS_DIM:
            raise ValueError(f"observations must have shape ({OBS_DIM},) or (n, {OBS_DIM}), "
                             f"got {obs.shape}")
        memories = getattr(self, "_predict_memories", None)
        if memories is None or len(memories) != len(batch):
            memories = [copy.deepcopy(memory) for _ in batch]
            for m in memories:
                m.reset()
            self._predict_memories = memories
        if episode_start is not None:
            for m, start in zip(memories, np.asarray(episode_start, bool).reshape(-1),
                                strict=True):
                if start:
                    m.reset()
        if len(batch) == 1:
            # One environment: act() with this episode's memory, the very path the deploy loop
            # takes (a batched run can differ in the last float bit and a long episode shows it).
            own, self.memory = self.memory, memories[0]
            try:
                action = self.act(batch[0])
            finally:
                self.memory = own
            return (action if obs.ndim == 1 else action[None]), state
        actions = self.act_batch(np.stack([m.extend(o)
                                           for m, o in zip(memories, batch, strict=True)]))
        return actions, state


class OnnxPolicy(PredictMixin):
    """A ``ballplate-export`` model as a controller.

    ``expect`` maps metadata keys to required values, e.g. ``{"control_period_s": 0.02,
    "action_bound_rad": 0.1, "env_preset": "rig"}``; a difference raises
    :class:`PolicyMismatchError` naming the key, the expected and the found value.
    """

    def __init__(self, path: str | Path, expect: dict[str, Any] | None = None,
                 threads: int = 1) -> None:
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise PolicyNotFoundError(f"policy model {path} does not exist; export one with "
                                      f"ballplate-export CHECKPOINT -o {path}, or use "
                                      f"default_policy_path()")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(path), options,
                                                providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise PolicyCorruptError(f"{path} is not a loadable ONNX model "
                                     f"({type(exc).__name__}: {exc})") from exc
        self.path = path
        self.metadata: dict[str, str] = dict(
            self.session.get_modelmeta().custom_metadata_map)
        self.contract = self.metadata.get("obs_contract", CONTRACT_V1)
        if self.contract not in OBS_CONTRACTS:
            raise PolicyMismatchError(f"{path}: observation contract {self.contract!r} is not "
                                      f"one of this version's {sorted(OBS_CONTRACTS)}; update "
                                      f"ballplate or re-export the policy")
        self.input_dim = len(OBS_CONTRACTS[self.contract])
        self._check_signature()
        self._check_metadata(expect or {})
        self.memory = self._memory()
        self.action_bound_rad = float(self.metadata["action_bound_rad"])
        self.control_period_s = float(self.metadata["control_period_s"])
        self.obs_names = tuple(json.loads(self.metadata["obs_names"]))
        self._obs = np.zeros((1, self.input_dim), dtype=np.float32)
        self._action = np.zeros((1, ACTION_DIM), dtype=np.float32)
        self._binding = self.session.io_binding()
        self._binding.bind_input("obs", "cpu", 0, np.float32, list(self._obs.shape),
                                 self._obs.ctypes.data)
        self._binding.bind_output("action", "cpu", 0, np.float32, list(self._action.shape),
                                  self._action.ctypes.data)

    def _check_signature(self) -> None:
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or inputs[0].name != "obs":
            raise PolicyMismatchError(f"{self.path}: expected one input named 'obs', found "
                                      f"{[i.name for i in inputs]}")
        if len(outputs) != 1 or outputs[0].name != "action":
            raise PolicyMismatchError(f"{self.path}: expected one output named 'action', found "
                                      f"{[o.name for o in outputs]}")
        for arg, width in ((inputs[0], self.input_dim), (outputs[0], ACTION_DIM)):
            shape = arg.shape
            if arg.type != "tensor(float)" or len(shape) != 2 or shape[1] != width:
                raise PolicyMismatchError(
                    f"{self.path}: expected {arg.name!r} float32 [batch, {width}], found "
                    f"{arg.type} {shape}; export the model with ballplate-export")

    def _check_metadata(self, expect: dict[str, Any]) -> None:
        meta = self.metadata
        if meta.get("ballplate_format") != METADATA_FORMAT:
            raise PolicyMismatchError(
                f"{self.path}: metadata ballplate_format is {meta.get('ballplate_format')!r}, "
                f"expected {METADATA_FORMAT!r}; export the model with ballplate-export")
        required = {"obs_names": list(OBS_CONTRACTS[self.contract]), **expect}
        for key, expected in required.items():
            if key not in meta:
                raise PolicyMismatchError(f"{self.path}: metadata lacks {key!r} (expected "
                                          f"{expected!r}); found keys {sorted(meta)}")
            if not _same(expected, meta[key]):
                raise PolicyMismatchError(f"{self.path}: metadata {key} is {meta[key]}, "
                                          f"expected {expected!r}")
        for key in ("action_bound_rad", "control_period_s"):
            if key not in meta:
                raise PolicyMismatchError(f"{self.path}: metadata lacks {key!r}")

    def _memory(self) -> ObservationMemory | None:
        if self.contract == CONTRACT_V1:
            return None
        try:
            return ObservationMemory(**json.loads(self.metadata["obs_memory"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyMismatchError(f"{self.path}: contract {self.contract} needs metadata "
                                      f"'obs_memory' with its settings ({exc!r}); re-export "
                                      f"the policy with ballplate-export") from exc

    def reset(self) -> None:
        """Start an episode: a contract-v2 policy's observation memory forgets the last one
        (a v1 policy has no memory)."""
        if self.memory is not None:
            self.memory.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action ``[dθx, dθy]`` (float32, radians, within ±action_bound_rad) for one
        observation of shape (8,) (extended to the model's contract here)."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (OBS_DIM,):
            raise PolicyMismatchError(f"observation must have shape ({OBS_DIM},) in the order "
                                      f"{list(OBS_NAMES)}, got shape {obs.shape}")
        self._obs[0] = obs if self.memory is None else self.memory.extend(obs)
        self.session.run_with_iobinding(self._binding)
        return self._action[0].copy()

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions (float32 [n, 2]) for observations of the model's own contract, shape
        (n, input_dim) (stateless: 12 values each for contract v2)."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.input_dim:
            raise PolicyMismatchError(f"observations must have shape (n, {self.input_dim}), "
                                      f"got {obs.shape}")
        return self.session.run(["action"], {"obs": obs})[0]
