"""``python -m ballplate.training.train``: the ``ballplate-train`` command, and the names other
code has imported from here.

The jobs live in their own modules: the command (parsing, the seed-parallel launcher) in
:mod:`ballplate.training.cli`, the loop in :mod:`ballplate.training.trainer`, the environments
and the curriculum in :mod:`ballplate.training.envs`, ``metrics.csv`` and TensorBoard in
:mod:`ballplate.training.logger`, ``curves.png`` in :mod:`ballplate.training.curves`, checkpoint
files in :mod:`ballplate.training.checkpoint`. The names below load their module when first
used, so ``ballplate-train --help`` and a bad flag answer without importing torch or PyBullet.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

from ballplate.training.cli import main, train_seeds_main

_HOMES = {
    "CURRICULUM_STAGES": "ballplate.training.envs",
    "curriculum_at": "ballplate.training.envs",
    "make_env": "ballplate.training.envs",
    "METRIC_FIELDS": "ballplate.training.logger",
    "TENSORBOARD_TAGS": "ballplate.training.logger",
    "plot_curves": "ballplate.training.curves",
    "SUCCESS_RADIUS_M": "ballplate.training.trainer",
    "Trainer": "ballplate.training.trainer",
    "resolve_device": "ballplate.training.trainer",
}
"""Where each re-exported name lives."""

__all__ = ["main", "train_seeds_main", *_HOMES]


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":
    sys.exit(main())
