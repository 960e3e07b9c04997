"""A tiny real training run shared by the checkpoint and export tests (a few seconds)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ballplate.training.config import SACConfig


def tiny_config(runs_dir: Path, **changes) -> SACConfig:
    """A fast configuration: nominal rig, 2 envs, 32×32 networks, eager float32 updates (the
    same arithmetic on every CPU: ``precision = "auto"`` would be bf16 with AMX)."""
    values = dict(env_preset="nominal", num_envs=2, total_env_steps=400, learning_starts=200,
                  buffer_size=5_000, batch_size=64, hidden_sizes=(32, 32), compile=False,
                  precision="float32",
                  eval_interval_steps=0, log_interval_steps=100, checkpoint_interval_steps=0,
                  curriculum_steps=0, runs_dir=str(runs_dir), run_name="tiny", seed=3)
    values.update(changes)
    return SACConfig(**values)


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory) -> Path:
    """Folder of a finished 400-step run (checkpoint.pth, best_model.pth, final_model.pth)."""
    from ballplate.training.train import Trainer

    runs = tmp_path_factory.mktemp("runs")
    cfg = tiny_config(runs)
    trainer = Trainer(cfg, runs / cfg.run_name)
    assert trainer.run() == 0
    return runs / cfg.run_name
