"""``ballplate-train``: train a SAC policy on ``BallPlate-v0``, read top to bottom.

    ballplate-train --config training/configs/default.toml        # the default policy
    ballplate-train --env-preset nominal --total-env-steps 20000  # flags override the file
    ballplate-train --resume runs/<name>                          # continue a run

Each run gets a folder ``runs/<name>/`` with ``config.json`` (the resolved config),
``env_config.json``, ``metrics.csv`` (and TensorBoard events when ``tensorboard`` is installed),
``curves.png``, ``checkpoint.pth`` (everything needed to continue: networks, optimiser moments,
temperature, replay buffer, RNG states), ``best_model.pth`` (the actor that did best on the
held-out evaluation) and ``final_model.pth`` (the actor at the end). Ctrl-C (or SIGTERM) writes
a checkpoint before it stops; ``max_wall_s`` ends a run on a time budget.

The loop: ``num_envs`` environments are stepped one after the other with actions from one
batched actor call; their transitions go into the preallocated replay buffer; after
``learning_starts`` steps, ``utd_ratio`` gradient updates follow each environment step. Losses stay
tensors until a log row is written, so the loop never waits on a ``.item()``.

Robustness beyond the original: a share of training episodes starts in the outer band of the
plate, starts have initial speeds (outward included), and a curriculum grows the randomisation
ranges, the edge share and the start speeds from ``curriculum_start_scale`` to their full value
over ``curriculum_steps``. The curriculum moves in ``CURRICULUM_STAGES`` steps; an environment
picks up a new stage at its next episode start (it is rebuilt with the new ranges).
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import logging
import math
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from ballplate.deploy.atomic import (
    open_append,
    prepare_output_dir,
    save_figure_atomic,
    write_text_atomic,
)
from ballplate.training.config import (
    SACConfig,
    add_config_flags,
    config_from_args,
    load_config_file,
)

__all__ = ["CURRICULUM_STAGES", "TENSORBOARD_TAGS", "Trainer", "curriculum_at", "main",
           "resolve_device"]

log = logging.getLogger(__name__)

SUCCESS_RADIUS_M = 0.02
SUCCESS_WINDOW_S = 1.0
CURRICULUM_STAGES = 8
"""The curriculum scale moves in this many equal steps (each rebuilds environments once)."""

METRIC_FIELDS = ("env_step", "updates", "episodes", "wall_s", "env_steps_per_s",
                 "updates_per_s", "episode_return", "episode_length", "success_rate",
                 "drop_rate", "critic_loss", "actor_loss", "alpha_loss", "alpha", "curriculum",
                 "eval_success_rate", "eval_return_mean", "eval_settle_s")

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


def curriculum_at(cfg: SACConfig, env_step: int) -> float:
    """Curriculum scale at ``env_step``: from ``curriculum_start_scale`` to 1, in stages."""
    if cfg.curriculum_steps == 0:
        return 1.0
    progress = min(env_step / cfg.curriculum_steps, 1.0)
    stage = math.floor(progress * CURRICULUM_STAGES) / CURRICULUM_STAGES
    return cfg.curriculum_start_scale + (1.0 - cfg.curriculum_start_scale) * stage


def make_env(cfg: SACConfig, curriculum: float) -> Any:
    """One training environment with the run's start distribution and curriculum scale."""
    import ballplate.sim  # noqa: F401  (registers BallPlate-v0)
    import gymnasium as gym

    if "normalize_actions" in cfg.env_kwargs:
        raise ValueError("SACConfig.env_kwargs must not set normalize_actions: the trainer "
                         "scales the actor's [-1, 1] actions by action_bound_rad itself")

    kwargs: dict[str, Any] = {
        "preset": cfg.env_preset,
        "edge_start_probability": cfg.edge_start_fraction,
        "start_speed_mps": (0.0, cfg.start_speed_max_mps),
        "edge_start_speed_mps": (0.0, cfg.edge_start_speed_max_mps),
        "curriculum": curriculum,
        **cfg.env_kwargs,
    }
    return gym.make(cfg.env_id, disable_env_checker=True, **kwargs)


def resolve_device(device: str) -> str:
    """``auto``: ``cuda`` when torch sees a CUDA device, else ``cpu``; others as given.

    Raises:
        ValueError: ``cuda`` was asked for and torch sees no CUDA device.
    """
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but torch sees no CUDA device; use "
                         "device = 'auto' or 'cpu'")
    return device


def episode_success(terminated: bool, steps_within_2cm: int, period_s: float) -> bool:
    """Training-time success, the evaluation harness's criterion (``ballplate.sim.evaluate``): the
    ball was
    not dropped and stayed within 2 cm of the centre for the whole final second."""
    return (not terminated) and steps_within_2cm >= round(SUCCESS_WINDOW_S / period_s)


@dataclass
class Trainer:
    """One training run: networks, buffer, environments, counters, and its folder."""

    cfg: SACConfig
    run_dir: Path
    env_step: int = 0
    updates: int = 0
    episodes: int = 0
    best_eval: float = -math.inf
    wall_s: float = 0.0
    recent: deque = field(default_factory=lambda: deque(maxlen=50))

    def __post_init__(self) -> None:
        import torch
        from ballplate.deploy.observation import CONTRACT_V2, ObservationMemory
        from ballplate.training.buffer import ReplayBuffer
        from ballplate.training.sac import Actor, Critic, SACHyper, build_state, sac_update
        from ballplate.training.symmetry import mirror_batch

        cfg = self.cfg
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.torch = torch
        self.device = resolve_device(cfg.device)
        self.curriculum = curriculum_at(cfg, 0)
        self.envs = [make_env(cfg, self.curriculum) for _ in range(cfg.num_envs)]
        self.env_curriculum = [self.curriculum] * cfg.num_envs
        env0 = self.envs[0].unwrapped
        self.env_config = env0.config
        self.action_dim = env0.action_space.shape[0]
        self.action_bound = float(self.env_config.action_bound_rad)
        half = self.env_config.physics.plate_half_size_m
        vlim, tilt = self.env_config.velocity_limit_mps, self.env_config.tilt_limit_rad
        # Fixed observation scales (a fraction of the plate half size, velocity limit and tilt
        # limit; for contract v2 also the tilt limit and the integral's clamp) make typical
        # inputs of order one; they are part of the actor, so the exported graph applies them.
        scales = [half] * 3 + [vlim] * 3 + [tilt] * 2
        self.residual = None
        self.memories: list[Any] | None = None
        base = None
        if cfg.obs_contract == CONTRACT_V2:
            from ballplate.sim.controllers import LQRConfig

            if cfg.lqr_residual or cfg.lqr_blend:
                from ballplate.training.residual import LQRBase, lqr_spec

                self.residual = lqr_spec(cfg.env_preset, cfg.residual_bound_rad,
                                         cfg.residual_gate_radius_m, cfg.residual_gate_speed_mps,
                                         mode="blend" if cfg.lqr_blend else "residual")
                base = LQRBase(self.residual)
                zone, cap = self.residual.integral_zone_m, self.residual.integral_limit_ms
            else:
                zone, cap = LQRConfig.integral_zone_m, LQRConfig.integral_limit_ms
            self.memories = [ObservationMemory(self.env_config.control_period_s, zone, cap, tilt)
                             for _ in range(cfg.num_envs)]
            scales += [tilt] * 2 + [cap] * 2
        obs_dim = len(scales)
        obs_scale = torch.tensor(scales, dtype=torch.float32) * cfg.obs_scale_fraction
        learned_bound = cfg.residual_bound_rad if cfg.lqr_residual else self.action_bound
        self.actor = Actor(obs_dim, self.action_dim, cfg.hidden_sizes, obs_scale,
                           learned_bound, mirror_symmetric=cfg.symmetric_policy, base=base,
                           output_bound=(max(self.action_bound, self.residual.rate_limit_rad)
                                         if cfg.lqr_blend else self.action_bound),
                           blend=cfg.lqr_blend).to(self.device)
        if cfg.lqr_residual:
            # The residual's mean starts at zero, so the deterministic policy starts as the LQR
            # (exploration comes from the log-std half, which is left as initialised).
            out_layer = self.actor.net[-1]
            with torch.no_grad():
                out_layer.weight[: self.action_dim].zero_()
                out_layer.bias[: self.action_dim].zero_()
        self.critics = [Critic(obs_dim, self.action_dim, cfg.hidden_sizes).to(self.device)
                        for _ in range(4)]
        self.state = build_state(self.actor, *self.critics, initial_alpha=cfg.initial_alpha)
        target_entropy = (-float(self.action_dim) if cfg.target_entropy is None
                          else cfg.target_entropy)
        hp = SACHyper(gamma=cfg.gamma, tau=cfg.tau, actor_lr=cfg.actor_lr,
                      critic_lr=cfg.critic_lr, alpha_lr=cfg.alpha_lr, adam_eps=cfg.adam_eps,
                      target_entropy=target_entropy, log_std_min=cfg.log_std_min,
                      log_std_max=cfg.log_std_max, bf16=cfg.bf16_matmuls)
        update = functools.partial(sac_update, hp=hp)
        self.update = torch.compile(update) if cfg.compile else update
        self.buffer = ReplayBuffer(cfg.buffer_size, obs_dim, self.action_dim, seed=cfg.seed,
                                   device=self.device)
        self.noise_gen = torch.Generator(device=self.device).manual_seed(cfg.seed + 1)
        self.mirror = mirror_batch if cfg.mirror_augmentation else None
        self.loss_sum = torch.zeros(4, device=self.device)
        self.loss_count = 0
        self.obs = np.stack([self._first_obs(i, env.reset(seed=cfg.seed * 1000 + i)[0])
                             for i, env in enumerate(self.envs)])
        self.ep_return = np.zeros(cfg.num_envs)
        self.ep_length = np.zeros(cfg.num_envs, dtype=int)
        self.steps_within = np.zeros(cfg.num_envs, dtype=int)
        self.eval_row: dict[str, float] = {}
        self._writer = None

    # ------------------------------------------------------------------ acting
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Normalised actions in (-1, 1) for all environments: uniform before learning starts,
        then sampled from the squashed Gaussian policy."""
        torch = self.torch
        from ballplate.training.sac import actor_sample

        n, dev = len(obs), self.device
        if self.env_step < self.cfg.learning_starts:
            return (torch.rand((n, self.action_dim), generator=self.noise_gen, device=dev)
                    * 2 - 1).cpu().numpy()
        noise = torch.randn((n, self.action_dim), generator=self.noise_gen, device=dev)
        with torch.no_grad():
            obs_n = torch.from_numpy(obs).to(dev) / self.state.obs_scale
            action, _ = actor_sample(self.state.actor, obs_n, noise, self.cfg.log_std_min,
                                     self.cfg.log_std_max)
        return action.cpu().numpy()

    def env_actions(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The environments' actions (radians) for SAC's normalised ones: times the bound, or
        for a residual policy the LQR's action plus the gated residual."""
        if self.residual is None or self.cfg.lqr_blend:
            return actions * self.action_bound
        torch = self.torch
        with torch.no_grad():
            out = self.actor.env_action(torch.from_numpy(obs).to(self.device),
                                        torch.from_numpy(actions).to(self.device))
        return out.cpu().numpy()

    def _first_obs(self, i: int, obs: np.ndarray) -> np.ndarray:
        """Environment ``i``'s first observation of an episode, in the run's contract."""
        if self.memories is None:
            return obs
        self.memories[i].reset()
        return self.memories[i].extend(obs)

    def step_envs(self) -> None:
        """One step of every environment; transitions into the buffer; episode ends handled."""
        cfg, n = self.cfg, self.cfg.num_envs
        actions = self.act(self.obs)
        env_actions = self.env_actions(self.obs, actions)
        next_obs = np.empty_like(self.obs)
        rewards = np.empty(n, dtype=np.float32)
        terminated = np.zeros(n, dtype=np.float32)
        policy_obs = np.empty_like(self.obs)
        for i, env in enumerate(self.envs):
            o, r, term, trunc, info = env.step(env_actions[i])
            if self.memories is not None:
                o = self.memories[i].extend(o)
            next_obs[i], rewards[i], terminated[i] = o, r, float(term)
            self.ep_return[i] += r
            self.ep_length[i] += 1
            within = float(info["distance_m"]) < SUCCESS_RADIUS_M
            self.steps_within[i] = self.steps_within[i] + 1 if within else 0
            if term or trunc:
                success = episode_success(term, int(self.steps_within[i]),
                                          self.env_config.control_period_s)
                self.recent.append((self.ep_return[i], self.ep_length[i], success, bool(term)))
                self.episodes += 1
                self.ep_return[i], self.ep_length[i], self.steps_within[i] = 0.0, 0, 0
                if self.env_curriculum[i] != self.curriculum:
                    env.close()
                    env = self.envs[i] = make_env(cfg, self.curriculum)
                    self.env_curriculum[i] = self.curriculum
                    o, _ = env.reset(seed=cfg.seed * 1000 + 100 * self.episodes + i)
                else:
                    o, _ = env.reset()
                o = self._first_obs(i, o)
            policy_obs[i] = o
        self.buffer.add(self.obs, actions, rewards, next_obs, terminated)
        self.obs = policy_obs
        self.env_step += n
        self.curriculum = curriculum_at(cfg, self.env_step)

    def train_step(self) -> None:
        """One gradient update on a replay batch (no host sync: losses accumulate as a tensor)."""
        batch = self.buffer.sample(self.cfg.batch_size)
        if self.mirror is not None:
            batch = self.mirror(batch, self.noise_gen)
        noise = self.torch.randn((2, self.cfg.batch_size, self.action_dim),
                                 generator=self.noise_gen, device=self.device)
        self.loss_sum += self.update(self.state, *batch, noise)
        self.loss_count += 1
        self.updates += 1

    # ------------------------------------------------------------------ the loop
    def run(self) -> int:
        """Train until ``total_env_steps``; returns a process exit status (130 on Ctrl-C)."""
        from tqdm import tqdm

        cfg = self.cfg
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.run_dir / "config.json",
                          json.dumps(cfg.to_dict(), indent=2) + "\n")
        write_text_atomic(self.run_dir / "env_config.json",
                          json.dumps(self.env_config.to_dict(), indent=2, default=repr) + "\n")
        self._open_tensorboard()
        bar = tqdm(total=cfg.total_env_steps, initial=self.env_step, unit="step",
                   dynamic_ncols=True, desc=self.run_dir.name, mininterval=1.0)
        next_log = _next_multiple(self.env_step, cfg.log_interval_steps)
        next_eval = _next_multiple(self.env_step, cfg.eval_interval_steps)
        next_ckpt = _next_multiple(self.env_step, cfg.checkpoint_interval_steps)
        owed = 0.0
        start, wall0 = time.perf_counter(), self.wall_s
        last_t, last_step, last_updates = start, self.env_step, self.updates
        previous_sigterm = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
        previous_sigint = signal.getsignal(signal.SIGINT)
        try:
            if cfg.lqr_residual and self.env_step == 0 and cfg.eval_interval_steps:
                # The zero-initialised residual policy is the LQR: evaluated first, it is the
                # floor that best_model.pth starts from.
                self.evaluate()
            while self.env_step < cfg.total_env_steps:
                before = self.env_step
                self.step_envs()
                bar.update(self.env_step - before)
                if self.env_step >= cfg.learning_starts:
                    owed += cfg.utd_ratio * (self.env_step - before)
                    while owed >= 1.0:
                        self.train_step()
                        owed -= 1.0
                self.wall_s = wall0 + time.perf_counter() - start
                done = self.env_step >= cfg.total_env_steps or (
                    cfg.max_wall_s > 0 and self.wall_s >= cfg.max_wall_s)
                if self.env_step >= next_eval or (done and cfg.eval_interval_steps):
                    next_eval += cfg.eval_interval_steps
                    self.evaluate()
                if self.env_step >= next_log or done:
                    next_log += cfg.log_interval_steps
                    now = time.perf_counter()
                    row = self.log_row(sps=(self.env_step - last_step) / (now - last_t),
                                       ups=(self.updates - last_updates) / (now - last_t))
                    last_t, last_step, last_updates = now, self.env_step, self.updates
                    bar.set_postfix(ret=f"{row['episode_return']:.0f}",
                                    success=f"{row['success_rate']:.2f}",
                                    alpha=f"{row['alpha']:.3f}", refresh=False)
                if cfg.checkpoint_interval_steps and self.env_step >= next_ckpt:
                    next_ckpt += cfg.checkpoint_interval_steps
                    self.save_checkpoint()
                if done:
                    break
        except KeyboardInterrupt:
            bar.close()
            # A second signal while the checkpoint is written (a repeated Ctrl-C, or the
            # SIGTERMs a dying Ray worker's children get) must not lose the checkpoint.
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            log.warning("interrupted at step %d: writing a checkpoint ...", self.env_step)
            self.save_checkpoint()
            log.warning("saved %s; continue with ballplate-train --resume %s",
                        self.run_dir / "checkpoint.pth", self.run_dir)
            return 130
        finally:
            signal.signal(signal.SIGTERM, previous_sigterm)
            signal.signal(signal.SIGINT, previous_sigint)
        bar.close()
        if not (self.run_dir / "best_model.pth").exists():
            self.save_policy(self.run_dir / "best_model.pth")
        self._stamp_run_wall_time(self.run_dir / "best_model.pth")
        self.save_policy(self.run_dir / "final_model.pth")
        self.save_checkpoint()
        self.plot()
        for env in self.envs:
            env.close()
        log.info("done: %d env steps, %d updates in %.0f s; run folder %s", self.env_step,
                 self.updates, self.wall_s, self.run_dir)
        return 0

    # ------------------------------------------------------------------ evaluation and logs
    def evaluate(self) -> None:
        """Deterministic policy on the held-out scenario set; keeps the best as best_model.pth."""
        from ballplate.sim.evaluate import evaluate
        from ballplate.training.policy import TorchPolicy

        cfg = self.cfg
        results = [evaluate(TorchPolicy(self._cpu_actor(), self.policy_description()),
                            name.strip(), episodes=cfg.eval_episodes,
                            seed=cfg.eval_seed, preset=cfg.env_preset, progress=False,
                            check_feasibility=False, keep_trajectories=0)
                   for name in cfg.eval_scenarios.split(",")]
        settles = [r.median_settle_2cm_s for r in results if r.median_settle_2cm_s is not None]
        self.eval_row = {"eval_success_rate": float(np.mean([r.success_rate for r in results])),
                         "eval_return_mean": float(np.mean([r.return_mean for r in results])),
                         "eval_settle_s": float(np.median(settles)) if settles else math.nan}
        # Success first; among equal success rates the higher mean return wins.
        score = self.eval_row["eval_success_rate"] + 1e-6 * self.eval_row["eval_return_mean"]
        if score > self.best_eval:
            self.best_eval = score
            self.save_policy(self.run_dir / "best_model.pth")
            self._stamp(self.run_dir / "best_model.pth", eval_score=score,
                        eval_success_rate=self.eval_row["eval_success_rate"])

    def log_row(self, sps: float, ups: float) -> dict[str, float]:
        """Append one row to metrics.csv (and TensorBoard), refresh the curves at evaluations."""
        losses = (self.loss_sum / max(self.loss_count, 1)).tolist()
        self.loss_sum.zero_()
        self.loss_count = 0
        recent = list(self.recent)
        nan = float("nan")
        row: dict[str, float] = {
            "env_step": self.env_step, "updates": self.updates, "episodes": self.episodes,
            "wall_s": round(self.wall_s, 2), "env_steps_per_s": round(sps, 1),
            "updates_per_s": round(ups, 1),
            "episode_return": float(np.mean([r[0] for r in recent])) if recent else nan,
            "episode_length": float(np.mean([r[1] for r in recent])) if recent else nan,
            "success_rate": float(np.mean([r[2] for r in recent])) if recent else nan,
            "drop_rate": float(np.mean([r[3] for r in recent])) if recent else nan,
            "critic_loss": losses[0], "actor_loss": losses[1], "alpha_loss": losses[2],
            "alpha": losses[3] if self.updates else self.cfg.initial_alpha,
            "curriculum": self.curriculum,
            "eval_success_rate": nan, "eval_return_mean": nan, "eval_settle_s": nan,
        }
        if self.updates == 0:
            row.update(critic_loss=nan, actor_loss=nan, alpha_loss=nan)
        row.update(self.eval_row)
        had_eval = bool(self.eval_row)
        self.eval_row = {}
        # Never through a symlink or into another user's file (a shared --runs-dir).
        with open_append(self.run_dir / "metrics.csv") as f:
            writer = csv.DictWriter(f, fieldnames=METRIC_FIELDS)
            if f.tell() == 0:
                writer.writeheader()
            writer.writerow(row)
        if self._writer is not None:
            for key, value in row.items():
                if key in TENSORBOARD_TAGS and math.isfinite(value):
                    self._writer.add_scalar(TENSORBOARD_TAGS[key], value, self.env_step)
        if had_eval:
            self.plot()
        return row

    def plot(self) -> None:
        """Write curves.png from metrics.csv."""
        path = self.run_dir / "metrics.csv"
        if path.exists():
            plot_curves(path, self.run_dir / "curves.png")

    def _open_tensorboard(self) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional; metrics.csv has everything
            return
        self._writer = SummaryWriter(str(self.run_dir / "tensorboard"))

    # ------------------------------------------------------------------ checkpoints
    def _cpu_actor(self) -> Any:
        """The actor for evaluation on this host (itself on a CPU run, a copy otherwise)."""
        if self.device == "cpu":
            return self.actor
        import copy

        return copy.deepcopy(self.actor).to("cpu")

    def policy_description(self) -> dict[str, Any]:
        """What a deployed policy must know about its training (stored in every checkpoint)."""
        from ballplate.deploy.observation import OBS2_UNITS, OBS_CONTRACTS, OBS_UNITS

        env_cfg = self.env_config
        contract = self.cfg.obs_contract
        names = OBS_CONTRACTS[contract]
        return {
            "obs_contract": contract,
            "obs_memory": self.memories[0].settings if self.memories else None,
            "residual": self.residual.to_dict() if self.residual else None,
            "train_wall_s": round(self.wall_s, 1),
            "obs_dim": self.actor.obs_dim, "action_dim": self.action_dim,
            "hidden_sizes": list(self.cfg.hidden_sizes),
            "obs_scale": self.actor.obs_scale.tolist(),
            "mirror_symmetric": self.actor.mirror_symmetric,
            "action_bound_rad": self.actor.output_bound,
            "learned_bound_rad": self.actor.action_bound,
            "control_period_s": env_cfg.control_period_s,
            "obs_names": list(names),
            "obs_units": list(OBS_UNITS if len(names) == len(OBS_UNITS) else OBS2_UNITS),
            "env_id": self.cfg.env_id, "env_preset": self.cfg.env_preset,
            "env_kwargs": json.dumps(self.cfg.env_kwargs, sort_keys=True, default=repr),
            "randomization_hash": env_cfg.randomization.config_hash(),
            "env_config_hash": env_cfg.config_hash(),
            "estimator": json.dumps(_plain(env_cfg.estimator), sort_keys=True),
            "assumed_latency_s": env_cfg.assumed_latency_s,
            "tilt_limit_rad": env_cfg.tilt_limit_rad,
            "velocity_limit_mps": env_cfg.velocity_limit_mps,
            "rolling_factor": env_cfg.physics.rolling_factor,
            "seed": self.cfg.seed, "env_step": self.env_step, "updates": self.updates,
        }

    def save_policy(self, path: Path) -> None:
        """The actor alone (what ``load_checkpoint_policy`` and ``ballplate-export`` read)."""
        from ballplate.training.checkpoint import save_checkpoint

        save_checkpoint(path, {"actor": self.actor.state_dict(),
                               "policy": self.policy_description(),
                               "config": self.cfg.to_dict()})

    def _stamp(self, path: Path, **values: Any) -> None:
        """Add entries to a saved actor's policy description."""
        from ballplate.training.checkpoint import load_checkpoint, save_checkpoint

        payload = load_checkpoint(path)
        payload["policy"].update(values)
        save_checkpoint(path, payload)

    def _stamp_run_wall_time(self, path: Path) -> None:
        """Record the whole run's training wall time in a saved actor (``train_wall_s``; the
        time at which it was chosen stays as ``chosen_at_wall_s``)."""
        from ballplate.training.checkpoint import load_checkpoint

        policy = load_checkpoint(path)["policy"]
        self._stamp(path, chosen_at_wall_s=policy.get("chosen_at_wall_s",
                                                      policy.get("train_wall_s")),
                    train_wall_s=round(self.wall_s, 1))

    def save_checkpoint(self) -> None:
        """Everything needed to continue this run, written atomically to checkpoint.pth."""
        from ballplate.training.checkpoint import save_checkpoint

        s = self.state
        payload: dict[str, Any] = {
            "actor": self.actor.state_dict(), "policy": self.policy_description(),
            "config": self.cfg.to_dict(),
            "critics": [c.state_dict() for c in self.critics],
            "log_alpha": s.log_alpha.clone(),
            "optimizers": {name: {"m": [t.clone() for t in opt.m],
                                  "v": [t.clone() for t in opt.v], "step": opt.step.clone()}
                           for name, opt in (("actor", s.actor_opt), ("critic", s.critic_opt),
                                             ("alpha", s.alpha_opt))},
            "counters": {"env_step": self.env_step, "updates": self.updates,
                         "episodes": self.episodes, "best_eval": self.best_eval,
                         "wall_s": self.wall_s},
            "rng": {"torch": self.torch.get_rng_state(),
                    "noise": self.noise_gen.get_state(),
                    "envs": json.dumps([env.unwrapped.np_random.bit_generator.state
                                        for env in self.envs])},
            "recent": json.dumps([[float(a), int(b), bool(c), bool(d)]
                                  for a, b, c, d in self.recent]),
        }
        if self.cfg.save_replay_buffer:
            payload["replay"] = self.buffer.state_dict()
        save_checkpoint(self.run_dir / "checkpoint.pth", payload)

    def load_checkpoint(self, path: Path) -> None:
        """Continue from a checkpoint.pth: weights, moments, temperature, buffer, RNG, counters.

        Episodes that were in progress when it was written are not restored (PyBullet's state is
        not saved); every environment starts a fresh episode from its saved random state.
        """
        from ballplate.training.checkpoint import CheckpointMismatchError, load_checkpoint

        payload = load_checkpoint(path)
        if "critics" not in payload:
            raise CheckpointMismatchError(f"{path} holds a policy only (best/final model), not "
                                          f"a training checkpoint; resume from checkpoint.pth")
        try:
            self.actor.load_state_dict(payload["actor"])
            for critic, sd in zip(self.critics, payload["critics"], strict=True):
                critic.load_state_dict(sd)
        except RuntimeError as exc:
            raise CheckpointMismatchError(f"{path}: networks do not fit this config: {exc}") \
                from exc
        s = self.state
        s.log_alpha.copy_(payload["log_alpha"])
        for name, opt in (("actor", s.actor_opt), ("critic", s.critic_opt),
                          ("alpha", s.alpha_opt)):
            saved = payload["optimizers"][name]
            for dst, src in zip(opt.m + opt.v, saved["m"] + saved["v"], strict=True):
                dst.copy_(src)
            opt.step.copy_(saved["step"])
        c = payload["counters"]
        self.env_step, self.updates, self.episodes = c["env_step"], c["updates"], c["episodes"]
        self.best_eval, self.wall_s = float(c["best_eval"]), float(c["wall_s"])
        self.torch.set_rng_state(payload["rng"]["torch"])
        self.noise_gen.set_state(payload["rng"]["noise"])
        if "replay" in payload:
            self.buffer.load_state_dict(payload["replay"])
        self.recent.extend(tuple(r) for r in json.loads(payload["recent"]))
        self.curriculum = curriculum_at(self.cfg, self.env_step)
        for env in self.envs:
            env.close()
        self.envs = [make_env(self.cfg, self.curriculum) for _ in range(self.cfg.num_envs)]
        self.env_curriculum = [self.curriculum] * self.cfg.num_envs
        obs = []
        for env, state in zip(self.envs, json.loads(payload["rng"]["envs"]), strict=False):
            env.reset(seed=0)
            env.unwrapped.np_random.bit_generator.state = state
            obs.append(env.reset()[0])
        self.obs = np.stack([self._first_obs(i, o) for i, o in enumerate(obs)])
        self.ep_return[:] = 0.0
        self.ep_length[:] = 0
        self.steps_within[:] = 0


def plot_curves(metrics_csv: Path, out_png: Path) -> None:
    """The training curves of the original report (average episode reward, actor, critic and
    alpha loss, alpha) plus the held-out success rate, as one PNG written atomically."""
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

    panels = [("episode_return", "average episode reward"), ("actor_loss", "actor loss"),
              ("critic_loss", "critic loss"), ("alpha_loss", "alpha loss"), ("alpha", "alpha"),
              ("eval_success_rate", "held-out success rate")]
    fig = Figure(figsize=(13, 7))
    axes = fig.subplots(2, 3)
    for ax, (name, title) in zip(axes.flat, panels, strict=True):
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


def _plain(obj: Any) -> Any:
    from dataclasses import asdict, is_dataclass

    return asdict(obj) if is_dataclass(obj) else obj


def _next_multiple(value: int, interval: int) -> float:
    return math.inf if interval <= 0 else (value // interval + 1) * interval




def _train_one(cfg_dict: dict[str, Any], run_dir: str, log_path: str) -> int:
    """One seed's run in a child process (progress and messages into its own log)."""
    import os

    with open(log_path, "w") as log:
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        cfg = SACConfig.from_dict(cfg_dict)
        return Trainer(cfg, Path(run_dir)).run()


def train_seeds_main(cfg: SACConfig, run_dir: Path) -> int:
    """Train ``cfg.seeds`` in parallel processes; the best seed's actor becomes
    ``run_dir/best_model.pth`` and ``run_dir/seeds.json`` lists every seed's outcome."""
    import multiprocessing as mp
    import shutil
    from dataclasses import replace

    from ballplate.training.checkpoint import load_checkpoint

    for seed in cfg.seeds:
        child_dir = run_dir.parent / f"{run_dir.name}_s{seed}"
        if (child_dir / "checkpoint.pth").exists():
            print(f"error: {child_dir} already holds a run; choose another --run-name",
                  file=sys.stderr)
            return 2
    run_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    ctx = mp.get_context("spawn")
    jobs = []
    for seed in cfg.seeds:
        child = replace(cfg, seed=seed, seeds=(), run_name=f"{run_dir.name}_s{seed}")
        child_dir = run_dir.parent / child.run_name
        child_dir.mkdir(parents=True, exist_ok=True)
        proc = ctx.Process(target=_train_one, args=(child.to_dict(), str(child_dir),
                                                     str(child_dir / "train.log")))
        proc.start()
        jobs.append((seed, child_dir, proc))
        print(f"seed {seed}: {child_dir} (log {child_dir / 'train.log'})")
    outcomes = []
    try:
        for seed, child_dir, proc in jobs:
            proc.join()
            best = child_dir / "best_model.pth"
            score = None
            if proc.exitcode == 0 and best.exists():
                score = load_checkpoint(best)["policy"].get("eval_score")
            outcomes.append({"seed": seed, "run": str(child_dir), "exit": proc.exitcode,
                             "eval_score": score})
    except KeyboardInterrupt:
        for _, _, proc in jobs:
            proc.terminate()
        for _, _, proc in jobs:
            proc.join()
        return 130
    wall = time.perf_counter() - start
    done = [o for o in outcomes if o["eval_score"] is not None]
    summary = {"seeds": outcomes, "wall_s": round(wall, 1)}
    if done:
        winner = max(done, key=lambda o: o["eval_score"])
        shutil.copyfile(Path(winner["run"]) / "best_model.pth", run_dir / "best_model.pth.tmp")
        (run_dir / "best_model.pth.tmp").replace(run_dir / "best_model.pth")
        summary["best_seed"] = winner["seed"]
    write_text_atomic(run_dir / "seeds.json", json.dumps(summary, indent=2) + "\n")
    for o in outcomes:
        print(f"seed {o['seed']}: exit {o['exit']}, held-out score {o['eval_score']}")
    print(f"{len(cfg.seeds)} seeds in {wall:.0f} s; best: seed {summary.get('best_seed')} -> "
          f"{run_dir / 'best_model.pth'}")
    return 0 if len(done) == len(outcomes) else 1


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``ballplate-train`` (exit codes: 0 done, 1 failed, 2 bad input, 130
    interrupted; see :mod:`ballplate.command`)."""
    from ballplate.command import run_command

    return run_command("ballplate-train", lambda: _run(argv))


def _run(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(
        prog="ballplate-train", description="Train a SAC policy on BallPlate-v0.",
        epilog="Every SACConfig field is a flag; a flag overrides the config file.")
    parser.add_argument("--config", metavar="FILE", help="JSON or TOML file of SACConfig fields")
    parser.add_argument("--resume", metavar="RUN", help="run folder to continue "
                        "(its config.json is the base; flags such as --total-env-steps "
                        "override it)")
    parser.add_argument("--env-params", metavar="FITTED.json",
                        help="train on an identified plate (ballplate-identify): its "
                             "randomisation ranges replace the preset's")
    add_config_flags(parser)
    args = parser.parse_args(argv)
    # The trainer reports through logging (it is library code); the command shows it.
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        if args.resume:
            run_dir = Path(args.resume)
            if not (run_dir / "checkpoint.pth").is_file():
                print(f"error: {run_dir} holds no checkpoint.pth; give a run folder written by "
                      f"ballplate-train", file=sys.stderr)
                return 2
            base = json.loads((run_dir / "config.json").read_text())
            if args.config:
                base.update(load_config_file(args.config))
            cfg = config_from_args(args, base)
        else:
            cfg = config_from_args(args, load_config_file(args.config) if args.config else {})
            if args.env_params:
                from dataclasses import replace

                from ballplate.sim.fitted import fitted_env_kwargs

                cfg = replace(cfg, env_kwargs={**fitted_env_kwargs(args.env_params),
                                               **cfg.env_kwargs})
            name = cfg.run_name or (f"{cfg.env_preset}_s{cfg.seed}_"
                                    f"{datetime.now(timezone.utc):%Y%m%d-%H%M%S}")
            run_dir = Path(cfg.runs_dir) / name
            if (run_dir / "checkpoint.pth").exists():
                print(f"error: {run_dir} already holds a run; continue it with --resume "
                      f"{run_dir} or choose another --run-name", file=sys.stderr)
                return 2
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if cfg.seeds and not args.resume:
        return train_seeds_main(cfg, run_dir)
    try:
        prepare_output_dir(run_dir, "the run folder")  # not a file, ours, writable
        trainer = Trainer(cfg, run_dir)
    except ValueError as exc:  # e.g. an unknown environment option in env_kwargs
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.resume:
        trainer.load_checkpoint(run_dir / "checkpoint.pth")
        print(f"resuming {run_dir} at step {trainer.env_step}", file=sys.stderr)
    return trainer.run()


if __name__ == "__main__":
    sys.exit(main())
