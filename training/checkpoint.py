"""Checkpoint files: what they hold, atomic writes, loading with clear errors, and the
checkpoint an interrupted run writes.

A checkpoint is one ``torch.save`` dictionary with ``format == "ballplate-sac"``. It always holds
what is needed to act (``actor``, ``policy``: dimensions, hidden sizes, observation scales, action
bound, control period, environment description; ``config``); a full training checkpoint
(``checkpoint.pth``) also holds the critics, targets, temperature, optimiser moments, counters,
RNG states (torch, exploration noise, every environment's) and (optionally) the replay buffer.
Loading uses ``weights_only=True``: a checkpoint cannot run code.

Ctrl-C, and SIGTERM inside :func:`sigterm_as_ctrl_c`, stop a run with a checkpoint
(:func:`save_interrupt_checkpoint`) that no further signal can cut short.
"""

from __future__ import annotations

import contextlib
import json
import logging
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from ballplate.atomic import write_atomic

if TYPE_CHECKING:
    from ballplate.training.trainer import Trainer

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointCorruptError",
    "CheckpointError",
    "CheckpointMismatchError",
    "CheckpointNotFoundError",
    "load_checkpoint",
    "load_training_checkpoint",
    "save_checkpoint",
    "save_interrupt_checkpoint",
    "save_policy",
    "save_training_checkpoint",
    "sigterm_as_ctrl_c",
    "stamp_policy",
]

log = logging.getLogger(__name__)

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


# ----------------------------------------------------------------------------- a run's files
def save_policy(trainer: Trainer, path: Path) -> Path:
    """The trainer's actor alone, with its policy description and config (``best_model.pth``,
    ``final_model.pth``: what ``load_checkpoint_policy`` and ``ballplate-export`` read)."""
    return save_checkpoint(path, {"actor": trainer.actor.state_dict(),
                                  "policy": trainer.policy_description(),
                                  "config": trainer.cfg.to_dict()})


def stamp_policy(path: Path, **values: Any) -> None:
    """Add entries to the policy description of a saved checkpoint (rewritten atomically).

    Raises:
        CheckpointError: ``path`` is not a readable checkpoint.
    """
    payload = load_checkpoint(path)
    payload["policy"].update(values)
    save_checkpoint(path, payload)


def save_training_checkpoint(trainer: Trainer, path: Path) -> Path:
    """Everything needed to continue the trainer's run, written atomically to ``path``."""
    # Here, not at the top: envs imports PyBullet; export and policy read checkpoints without it.
    from ballplate.training.envs import env_rng_states

    s = trainer.state
    payload: dict[str, Any] = {
        "actor": trainer.actor.state_dict(), "policy": trainer.policy_description(),
        "config": trainer.cfg.to_dict(),
        "critics": [c.state_dict() for c in trainer.critics],
        "log_alpha": s.log_alpha.clone(),
        "optimizers": {name: {"m": [t.clone() for t in opt.m],
                              "v": [t.clone() for t in opt.v], "step": opt.step.clone()}
                       for name, opt in (("actor", s.actor_opt), ("critic", s.critic_opt),
                                         ("alpha", s.alpha_opt))},
        "counters": {"env_step": trainer.env_step, "updates": trainer.updates,
                     "episodes": trainer.episodes, "best_eval": trainer.best_eval,
                     "wall_s": trainer.wall_s},
        "rng": {"torch": torch.get_rng_state(),
                "noise": trainer.noise_gen.get_state(),
                "envs": json.dumps(env_rng_states(trainer.envs))},
        "recent": json.dumps([[float(a), int(b), bool(c), bool(d)]
                              for a, b, c, d in trainer.recent]),
    }
    if trainer.cfg.save_replay_buffer:
        payload["replay"] = trainer.buffer.state_dict()
    return save_checkpoint(path, payload)


def load_training_checkpoint(trainer: Trainer, path: Path) -> None:
    """Restore a ``checkpoint.pth`` into the trainer: weights, moments, temperature, buffer,
    counters and RNG states (the environments' included: their next unseeded reset continues
    the saved stream). Episodes in progress are not part of it.

    Raises:
        CheckpointError: ``path`` is not a readable checkpoint.
        CheckpointMismatchError: it holds a policy only, or networks of another shape.
    """
    from ballplate.training.envs import set_env_rng_states

    payload = load_checkpoint(path)
    if "critics" not in payload:
        raise CheckpointMismatchError(f"{path} holds a policy only (best/final model), not "
                                      f"a training checkpoint; resume from checkpoint.pth")
    try:
        trainer.actor.load_state_dict(payload["actor"])
        for critic, sd in zip(trainer.critics, payload["critics"], strict=True):
            critic.load_state_dict(sd)
    except RuntimeError as exc:
        raise CheckpointMismatchError(f"{path}: networks do not fit this config: {exc}") \
            from exc
    s = trainer.state
    s.log_alpha.copy_(payload["log_alpha"])
    for name, opt in (("actor", s.actor_opt), ("critic", s.critic_opt),
                      ("alpha", s.alpha_opt)):
        saved = payload["optimizers"][name]
        for dst, src in zip(opt.m + opt.v, saved["m"] + saved["v"], strict=True):
            dst.copy_(src)
        opt.step.copy_(saved["step"])
    c = payload["counters"]
    trainer.env_step, trainer.updates, trainer.episodes = (c["env_step"], c["updates"],
                                                           c["episodes"])
    trainer.best_eval, trainer.wall_s = float(c["best_eval"]), float(c["wall_s"])
    torch.set_rng_state(payload["rng"]["torch"])
    trainer.noise_gen.set_state(payload["rng"]["noise"])
    set_env_rng_states(trainer.envs, json.loads(payload["rng"]["envs"]))
    if "replay" in payload:
        trainer.buffer.load_state_dict(payload["replay"])
    trainer.recent.extend(tuple(r) for r in json.loads(payload["recent"]))


# ----------------------------------------------------------------------------- interrupts
def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_as_ctrl_c() -> Iterator[None]:
    """Inside the block SIGTERM raises ``KeyboardInterrupt`` as Ctrl-C does (a stopped Ray
    trial, a batch system's time limit), so either ends a run with a checkpoint; the handlers
    of both signals are restored at its end (:func:`save_interrupt_checkpoint` changes them)."""
    previous_sigterm = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    previous_sigint = signal.getsignal(signal.SIGINT)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous_sigterm)
        signal.signal(signal.SIGINT, previous_sigint)


def save_interrupt_checkpoint(trainer: Trainer) -> Path:
    """The checkpoint of an interrupted run, ``run_dir/checkpoint.pth``, written with SIGINT and
    SIGTERM ignored: a second signal while it is written (a repeated Ctrl-C, or the SIGTERMs a
    dying Ray worker's children get) must not lose it. Call it inside :func:`sigterm_as_ctrl_c`,
    which restores the handlers."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    log.warning("interrupted at step %d: writing a checkpoint ...", trainer.env_step)
    path = save_training_checkpoint(trainer, trainer.run_dir / "checkpoint.pth")
    log.warning("saved %s; continue with ballplate-train --resume %s", path, trainer.run_dir)
    return path
