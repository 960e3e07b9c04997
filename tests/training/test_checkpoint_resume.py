"""Checkpoints: a save/load round trip restores everything, resume continues a run, Ctrl-C
writes a checkpoint, and bad checkpoints give clear errors."""

from __future__ import annotations

import json
import os
import shutil
import signal

import numpy as np
import pytest
import torch

from ballplate.training.checkpoint import (
    CheckpointCorruptError,
    CheckpointMismatchError,
    CheckpointNotFoundError,
    load_checkpoint,
    save_checkpoint,
)
from ballplate.training.policy import load_checkpoint_policy
from ballplate.training.train import Trainer, main
from tests.training.conftest import tiny_config


def _tensors(trainer: Trainer) -> list[torch.Tensor]:
    s = trainer.state
    out = [*s.actor, *s.q1, *s.q2, *s.q1_target, *s.q2_target, s.log_alpha]
    for opt in (s.actor_opt, s.critic_opt, s.alpha_opt):
        out += [*opt.m, *opt.v, opt.step]
    b = trainer.buffer
    out += [b.obs[: b.size], b.actions[: b.size], b.rewards[: b.size], b.next_obs[: b.size],
            b.terminated[: b.size]]
    return out


def test_save_and_load_restore_weights_moments_buffer_rng_and_counters(tiny_run, tmp_path):
    cfg = tiny_config(tmp_path)
    original = Trainer(cfg, tmp_path / "a")
    original.load_checkpoint(tiny_run / "checkpoint.pth")
    restored = Trainer(cfg, tmp_path / "b")
    restored.load_checkpoint(tiny_run / "checkpoint.pth")
    assert restored.env_step == 400 and len(restored.buffer) == 400
    assert restored.updates > 100
    assert restored.state.actor_opt.step.item() == restored.updates
    fresh = Trainer(cfg, tmp_path / "c")
    assert not torch.equal(fresh.state.actor[0], restored.state.actor[0])
    for a, b in zip(_tensors(original), _tensors(restored), strict=True):
        assert torch.equal(a, b)
    # Same RNG states: the next update is bit-identical in both.
    original.train_step()
    restored.train_step()
    assert torch.equal(original.loss_sum, restored.loss_sum)
    for a, b in zip(_tensors(original), _tensors(restored), strict=True):
        assert torch.equal(a, b)


def test_resume_continues_the_run_to_the_new_total(tiny_run, tmp_path):
    run = tmp_path / "tiny"
    shutil.copytree(tiny_run, run)
    rows_before = (run / "metrics.csv").read_text().count("\n")
    updates_before = load_checkpoint(run / "checkpoint.pth")["counters"]["updates"]
    assert main(["--resume", str(run), "--total-env-steps", "600"]) == 0
    payload = load_checkpoint(run / "checkpoint.pth")
    assert payload["counters"]["env_step"] == 600
    assert payload["counters"]["updates"] == updates_before + 200
    assert (run / "metrics.csv").read_text().count("\n") > rows_before
    assert json.loads((run / "config.json").read_text())["total_env_steps"] == 600


def _stop_at_step_240(trainer: Trainer, stop) -> None:
    """Make the trainer call ``stop()`` once its environments have made 240 steps."""
    step_envs = trainer.step_envs

    def step_then_stop() -> None:
        step_envs()
        if trainer.env_step >= 240:
            stop()

    trainer.step_envs = step_then_stop


def _ctrl_c() -> None:
    raise KeyboardInterrupt


def test_ctrl_c_writes_a_checkpoint_before_stopping(tmp_path):
    cfg = tiny_config(tmp_path, total_env_steps=10_000)
    trainer = Trainer(cfg, tmp_path / "tiny")
    _stop_at_step_240(trainer, _ctrl_c)
    assert trainer.run() == 130
    payload = load_checkpoint(tmp_path / "tiny" / "checkpoint.pth")
    assert payload["counters"]["env_step"] == 240
    assert len(payload["replay"]["obs"]) == 240


def test_sigterm_writes_a_checkpoint_and_further_signals_cannot_cut_it_short(tmp_path,
                                                                            monkeypatch):
    import ballplate.training.checkpoint as checkpoint

    cfg = tiny_config(tmp_path, total_env_steps=10_000)
    trainer = Trainer(cfg, tmp_path / "tiny")
    _stop_at_step_240(trainer, lambda: os.kill(os.getpid(), signal.SIGTERM))
    save = checkpoint.save_training_checkpoint

    def save_amid_signals(*args):
        # A dying Ray worker's children get more than one SIGTERM; a user presses Ctrl-C twice.
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        return save(*args)

    monkeypatch.setattr(checkpoint, "save_training_checkpoint", save_amid_signals)
    sigterm, sigint = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    assert trainer.run() == 130
    payload = load_checkpoint(tmp_path / "tiny" / "checkpoint.pth")
    assert payload["counters"]["env_step"] == 240
    assert signal.getsignal(signal.SIGTERM) == sigterm
    assert signal.getsignal(signal.SIGINT) == sigint


def test_a_new_run_refuses_to_overwrite_an_existing_one(tiny_run, capsys):
    rc = main(["--runs-dir", str(tiny_run.parent), "--run-name", tiny_run.name,
               "--env-preset", "nominal"])
    assert rc == 2
    assert "--resume" in capsys.readouterr().err


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointNotFoundError, match="does not exist"):
        load_checkpoint_policy(tmp_path / "nope.pth")


@pytest.mark.parametrize("content", [b"", b"not a checkpoint at all", b"PK\x03\x04garbage"])
def test_corrupt_checkpoint_is_a_clear_error(tmp_path, content):
    path = tmp_path / "bad.pth"
    path.write_bytes(content)
    with pytest.raises(CheckpointCorruptError, match="not a readable checkpoint"):
        load_checkpoint_policy(path)


def test_truncated_checkpoint_is_a_clear_error(tiny_run, tmp_path):
    data = (tiny_run / "best_model.pth").read_bytes()
    path = tmp_path / "truncated.pth"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointCorruptError):
        load_checkpoint_policy(path)


def test_a_foreign_torch_file_is_rejected(tmp_path):
    path = tmp_path / "foreign.pth"
    torch.save({"state_dict": {"w": torch.zeros(3)}}, path)
    with pytest.raises(CheckpointCorruptError, match="format"):
        load_checkpoint_policy(path)


def test_mismatched_architecture_is_a_clear_error(tiny_run, tmp_path):
    payload = load_checkpoint(tiny_run / "best_model.pth")
    payload["policy"]["hidden_sizes"] = [64, 64]
    path = save_checkpoint(tmp_path / "mismatch.pth", payload)
    with pytest.raises(CheckpointMismatchError, match=r"hidden \[64, 64\]"):
        load_checkpoint_policy(path)


def test_a_policy_file_cannot_be_resumed(tiny_run, tmp_path):
    trainer = Trainer(tiny_config(tmp_path), tmp_path / "x")
    with pytest.raises(CheckpointMismatchError, match="checkpoint.pth"):
        trainer.load_checkpoint(tiny_run / "best_model.pth")


def test_checkpoint_policy_acts_within_the_bound_and_rejects_wrong_shapes(tiny_run):
    policy = load_checkpoint_policy(tiny_run / "best_model.pth")
    policy.reset()
    action = policy.act(np.zeros(8, dtype=np.float32))
    assert action.shape == (2,) and action.dtype == np.float32
    assert np.all(np.abs(action) <= policy.info["action_bound_rad"])
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        policy.act(np.zeros(6, dtype=np.float32))
