"""The training curves of a run: ``curves.png`` drawn from its ``metrics.csv``."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ballplate.atomic import save_figure_atomic

__all__ = ["plot_curves"]

_PANELS = (("episode_return", "average episode reward"), ("actor_loss", "actor loss"),
           ("critic_loss", "critic loss"), ("alpha_loss", "alpha loss"), ("alpha", "alpha"),
           ("eval_success_rate", "held-out success rate"))


def plot_curves(metrics_csv: Path, out_png: Path) -> None:
    """The training curves of the original report (average episode reward, actor, critic and
    alpha loss, alpha) plus the held-out success rate, as one PNG written atomically; nothing
    when metrics.csv has no rows yet."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter

    with open(metrics_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return

    def column(name: str) -> tuple[np.ndarray, np.ndarray]:
        x = np.array([float(r["env_step"]) for r in rows])
        y = np.array([float(r[name]) if r[name] not in ("", "nan") else np.nan for r in rows])
        keep = np.isfinite(y)
        return x[keep], y[keep]

    fig = Figure(figsize=(13, 7))
    axes = fig.subplots(2, 3)
    for ax, (name, title) in zip(axes.flat, _PANELS, strict=True):
        x, y = column(name)
        ax.plot(x, y, marker="o" if name.startswith("eval") else None, ms=3)
        if name == "eval_success_rate":
            xs, ys = column("success_rate")
            ax.plot(xs, ys, alpha=0.5, label="training episodes")
            ax.plot([], [], marker="o", ms=3, color="C0", label="held-out evaluation")
            ax.legend(fontsize=8)
            ax.set_ylim(-0.02, 1.02)
        ax.set_title(title)
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:g}k"))
        ax.grid(alpha=0.3)
    fig.suptitle(f"SAC training: {metrics_csv.parent.name}")
    fig.tight_layout()
    save_figure_atomic(fig, out_png, dpi=90)
