"""Checkpoint files: atomic writes, and loading with clear errors.

A checkpoint is one ``torch.save`` dictionary with ``format == "ballplate-sac"``. It always holds
what is needed to act (``actor``, ``policy``: dimensions, hidden sizes, observation scales, action
bound, control period, environment description); a full training checkpoint also holds the
critics, targets, temperature, optimiser moments, counters, RNG states and (optionally) the
replay buffer. Loading uses ``weights_only=True``: a checkpoint cannot run code.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from ballplate.deploy.atomic import write_atomic

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointCorruptError",
    "CheckpointError",
    "CheckpointMismatchError",
    "CheckpointNotFoundError",
    "load_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "ballplate-sac"
CHECKPOINT_VERSION = 1


class CheckpointError(Exception):
    """A checkpoint could not be used."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """The checkpoint file does not exist."""


class CheckpointCorruptError(CheckpointError):
    """The file is not a readable ballplate checkpoint."""


class CheckpointMismatchError(CheckpointError):
    """The checkpoint is readable but does not fit what it is loaded into."""


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus format and version) to ``path`` atomically."""
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **payload}
    return write_atomic(path, lambda tmp: torch.save(payload, tmp))


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`, checking format and version."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointNotFoundError(
            f"{path} is a folder; give a checkpoint file such as {path / 'best_model.pth'}")
    if not path.is_file():
        raise CheckpointNotFoundError(f"checkpoint {path} does not exist; give the path of a "
                                      f".pth file written by ballplate-train")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointCorruptError(
            f"{path} is not a readable checkpoint ({type(exc).__name__}: {exc}); it may be "
            f"truncated or not a ballplate-train file") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointCorruptError(f"{path}: expected a {CHECKPOINT_FORMAT!r} checkpoint, "
                                     f"found format {found!r}")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointMismatchError(f"{path}: checkpoint version {payload.get('version')!r}, "
                                      f"this ballplate reads version {CHECKPOINT_VERSION}")
    for key in ("actor", "policy"):
        if key not in payload:
            raise CheckpointCorruptError(f"{path}: checkpoint lacks {key!r}")
    return payload
