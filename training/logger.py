"""What a training run records as it goes: one row of ``metrics.csv`` per log interval and the
same scalars as TensorBoard events, under Stable-Baselines3's tag names.

``metrics.csv`` has everything; the TensorBoard events are written only when ``tensorboard`` is
installed (the ``dev`` and ``tensorboard`` extras have it).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from ballplate.atomic import open_append

__all__ = ["METRIC_FIELDS", "TENSORBOARD_TAGS", "MetricsLogger"]

METRIC_FIELDS = ("env_step", "updates", "episodes", "wall_s", "env_steps_per_s",
                 "updates_per_s", "episode_return", "episode_length", "success_rate",
                 "drop_rate", "critic_loss", "actor_loss", "alpha_loss", "alpha", "curriculum",
                 "eval_success_rate", "eval_return_mean", "eval_settle_s")
"""The columns of ``metrics.csv``, in order."""

TENSORBOARD_TAGS = {
    "updates": "train/n_updates", "critic_loss": "train/critic_loss",
    "actor_loss": "train/actor_loss", "alpha_loss": "train/ent_coef_loss",
    "alpha": "train/ent_coef", "curriculum": "train/curriculum",
    "episode_return": "rollout/ep_rew_mean", "episode_length": "rollout/ep_len_mean",
    "success_rate": "rollout/success_rate", "drop_rate": "rollout/drop_rate",
    "episodes": "time/episodes", "wall_s": "time/time_elapsed", "env_steps_per_s": "time/fps",
    "updates_per_s": "time/updates_per_s", "eval_success_rate": "eval/success_rate",
    "eval_return_mean": "eval/mean_reward", "eval_settle_s": "eval/settle_time_s",
}
"""TensorBoard tag of each ``metrics.csv`` column, named as Stable-Baselines3's SAC logs them
(``train/actor_loss``, ``rollout/ep_rew_mean``, ``time/fps``, ...), so dashboards made for SB3
runs show ballplate runs; the step axis is ``env_step``."""


class MetricsLogger:
    """Appends rows to ``run_dir/metrics.csv`` and, once :meth:`open_tensorboard` found
    TensorBoard, writes them as scalars to ``run_dir/tensorboard``."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.csv_path = run_dir / "metrics.csv"
        self._writer: Any = None

    def open_tensorboard(self) -> None:
        """Start the TensorBoard event file; without ``tensorboard`` installed, nothing."""
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional; metrics.csv has everything
            return
        self._writer = SummaryWriter(str(self.run_dir / "tensorboard"))

    def write(self, row: dict[str, float]) -> None:
        """Append ``row`` (a value for every :data:`METRIC_FIELDS` column) to metrics.csv, its
        finite values to TensorBoard at step ``row["env_step"]``.

        Raises:
            ballplate.atomic.OutputPathError: metrics.csv is a symlink or another
                user's file (never written through, e.g. in a shared runs folder).
        """
        with open_append(self.csv_path) as f:
            writer = csv.DictWriter(f, fieldnames=METRIC_FIELDS)
            if f.tell() == 0:
                writer.writeheader()
            writer.writerow(row)
        if self._writer is not None:
            for key, value in row.items():
                if key in TENSORBOARD_TAGS and math.isfinite(value):
                    self._writer.add_scalar(TENSORBOARD_TAGS[key], value, row["env_step"])

    def close(self) -> None:
        """Flush and close the TensorBoard event file (metrics.csv is closed after each row)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
