"""The SAC training loop, read top to bottom: :class:`Trainer` holds one run's networks, replay
buffer, environments and counters, and :meth:`Trainer.run` trains until ``total_env_steps``.

The loop: the ``num_envs`` environments (:func:`ballplate.training.envs.make_vector_env`) step
together with actions from one batched actor call; their transitions go into the preallocated
replay buffer; after ``learning_starts`` steps, ``utd_ratio`` gradient updates
(:func:`ballplate.training.sac.sac_update`, one function) follow each environment step. Losses
stay tensors until a log row is written, so the loop never waits on a ``.item()``. Every
``eval_interval_steps`` the deterministic policy runs the held-out scenario sets and the best
becomes ``best_model.pth``; rows go to :class:`ballplate.training.logger.MetricsLogger`;
checkpoints are :mod:`ballplate.training.checkpoint`'s.
"""

from __future__ import annotations

import copy
import functools
import json
import logging
import math
import time
from collections import deque
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ballplate.atomic import write_text_atomic
from ballplate.cpu import PrecisionChoice, choose_precision, cpu_info, onednn_isa_cap
from ballplate.cpu import summary as cpu_summary
from ballplate.observation import (
    CONTRACT_V2,
    OBS2_UNITS,
    OBS_CONTRACTS,
    OBS_UNITS,
    ObservationMemory,
)
from ballplate.sim.scoring import SUCCESS_RADIUS_M, SUCCESS_WINDOW_S, window_steps
from ballplate.training.buffer import ReplayBuffer
from ballplate.training.checkpoint import (
    load_checkpoint,
    load_training_checkpoint,
    save_interrupt_checkpoint,
    save_policy,
    save_training_checkpoint,
    sigterm_as_ctrl_c,
    stamp_policy,
)
from ballplate.training.config import RESOLVED_KEY, SACConfig
from ballplate.training.curves import plot_curves
from ballplate.training.envs import curriculum_at, make_vector_env
from ballplate.training.logger import MetricsLogger
from ballplate.training.sac import Actor, Critic, SACHyper, actor_sample, build_state, sac_update
from ballplate.training.symmetry import mirror_batch

__all__ = ["SUCCESS_RADIUS_M", "SUCCESS_WINDOW_S", "Trainer", "episode_success",
           "resolve_device", "resolve_precision"]

log = logging.getLogger(__name__)



def resolve_device(device: str) -> str:
    """``auto``: ``cuda`` when torch sees a CUDA device, else ``cpu``; others as given.

    Raises:
        ValueError: ``cuda`` was asked for and torch sees no CUDA device.
    """
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but torch sees no CUDA device; use "
                         "device = 'auto' or 'cpu'")
    return device


def resolve_precision(requested: str, device: str) -> PrecisionChoice:
    """The update's precision on this machine for a config's ``precision``
    (:func:`ballplate.cpu.choose_precision` on this CPU's flags and oneDNN cap)."""
    return choose_precision(requested, device, cpu_info().flags, onednn_isa_cap())


def episode_success(terminated: bool, steps_within_2cm: int, period_s: float) -> bool:
    """Training-time success, the evaluation's criterion (``ballplate.sim.scoring``):
    the ball was not dropped and stayed within 2 cm of the centre for the whole final second."""
    return (not terminated) and steps_within_2cm >= window_steps(SUCCESS_WINDOW_S, period_s)


class _Every:
    """Milestones every ``interval`` environment steps after ``env_step`` (none for 0)."""

    def __init__(self, interval: int, env_step: int) -> None:
        self.interval = interval
        self.next = math.inf if interval <= 0 else (env_step // interval + 1) * interval

    def due(self, env_step: int) -> bool:
        """Whether ``env_step`` reached the next milestone (then the one after is next)."""
        if env_step < self.next:
            return False
        self.next += self.interval
        return True


class Trainer:
    """One training run: networks, buffer, environments, counters, and its folder.

    Raises:
        ValueError: (constructor) the config asks for CUDA without one, or an environment
            option the environment refuses.
    """

    def __init__(self, cfg: SACConfig, run_dir: Path) -> None:
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.run_dir = run_dir
        self.device = resolve_device(cfg.device)
        self.precision = resolve_precision(cfg.precision, self.device)
        self.cpu = cpu_summary()
        log.info("precision: %s [%s]", self.precision.reason, self.cpu["model"] or "CPU model "
                 "not known")
        if self.precision.warning:
            log.warning("warning: %s", self.precision.warning)
        self.env_step = 0
        self.updates = 0
        self.episodes = 0
        self.best_eval = -math.inf
        self.wall_s = 0.0
        self.last_eval_s = 0.0
        """Wall time of the last held-out evaluation (the wall budget keeps room for one)."""
        self.recent: deque[tuple[float, int, bool, bool]] = deque(maxlen=50)
        """(return, length, success, dropped) of the last 50 training episodes."""

        self.curriculum = curriculum_at(cfg, 0)
        self.envs = make_vector_env(cfg, self.curriculum)
        self.env_config = self.envs.get_attr("config")[0]
        self.action_dim = self.envs.single_action_space.shape[0]
        self.action_bound = float(self.env_config.action_bound_rad)
        self._build_networks()
        self.buffer = ReplayBuffer(cfg.buffer_size, self.actor.obs_dim, self.action_dim,
                                   seed=cfg.seed, device=self.device)
        self.noise_gen = torch.Generator(device=self.device).manual_seed(cfg.seed + 1)
        self.mirror = mirror_batch if cfg.mirror_augmentation else None
        self.loss_sum = torch.zeros(4, device=self.device)
        self.loss_count = 0
        self.ep_return = np.zeros(cfg.num_envs)
        self.ep_length = np.zeros(cfg.num_envs, dtype=int)
        self.steps_within = np.zeros(cfg.num_envs, dtype=int)
        self.eval_row: dict[str, float] = {}
        self.logger = MetricsLogger(run_dir)
        self.obs = self._start_episodes(seed=[cfg.seed * 1000 + i for i in range(cfg.num_envs)])

    def _build_networks(self) -> None:
        """Actor, twin critics and their targets, the SAC state and the (compiled) update; for
        contract v2 the per-environment observation memories and the LQR base."""
        cfg, env_cfg = self.cfg, self.env_config
        half = env_cfg.physics.plate_half_size_m
        vlim, tilt = env_cfg.velocity_limit_mps, env_cfg.tilt_limit_rad
        # Fixed observation scales (a fraction of the plate half size, velocity limit and tilt
        # limit; for contract v2 also the tilt limit and the integral's clamp) make typical
        # inputs of order one; they are part of the actor, so the exported graph applies them.
        scales = [half] * 3 + [vlim] * 3 + [tilt] * 2
        self.residual = None
        self.memories: list[ObservationMemory] | None = None
        base = None
        if cfg.obs_contract == CONTRACT_V2:
            from ballplate.controllers import LQRConfig

            if cfg.lqr_residual or cfg.lqr_blend:
                from ballplate.training.residual import LQRBase, lqr_spec

                self.residual = lqr_spec(cfg.env_preset, cfg.residual_bound_rad,
                                         cfg.residual_gate_radius_m, cfg.residual_gate_speed_mps,
                                         mode="blend" if cfg.lqr_blend else "residual")
                base = LQRBase(self.residual)
                zone, cap = self.residual.integral_zone_m, self.residual.integral_limit_ms
            else:
                zone, cap = LQRConfig.integral_zone_m, LQRConfig.integral_limit_ms
            self.memories = [ObservationMemory(env_cfg.control_period_s, zone, cap, tilt)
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
                      log_std_max=cfg.log_std_max, bf16=self.precision.precision == "bf16")
        update = functools.partial(sac_update, hp=hp)
        self.update = torch.compile(update) if cfg.compile else update

    # ------------------------------------------------------------------ acting
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Normalised actions in (-1, 1) for all environments: uniform before learning starts,
        then sampled from the squashed Gaussian policy."""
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
        with torch.no_grad():
            out = self.actor.env_action(torch.from_numpy(obs).to(self.device),
                                        torch.from_numpy(actions).to(self.device))
        return out.cpu().numpy()

    def _first_obs(self, i: int, obs: np.ndarray) -> np.ndarray:
        """Environment ``i``'s first observation of an episode, in the run's contract (the
        honest start: the environment's first observation, a fresh memory)."""
        if self.memories is None:
            return obs
        self.memories[i].reset()
        return self.memories[i].extend(obs)

    def _next_obs(self, i: int, obs: np.ndarray) -> np.ndarray:
        """Environment ``i``'s observation after a step, in the run's contract."""
        return obs if self.memories is None else self.memories[i].extend(obs)

    def _start_episodes(self, seed: list[int] | None = None) -> np.ndarray:
        """Every environment starts a fresh episode; their first observations."""
        obs, _ = self.envs.reset(seed=seed)
        self.ep_return[:] = 0.0
        self.ep_length[:] = 0
        self.steps_within[:] = 0
        return np.stack([self._first_obs(i, o) for i, o in enumerate(obs)])

    def step_envs(self) -> None:
        """One step of every environment; transitions into the buffer; episode ends counted."""
        actions = self.act(self.obs)
        obs, rewards, terminated, truncated, infos = self.envs.step(
            self.env_actions(self.obs, actions))
        done = terminated | truncated
        # Autoreset in the same step: a finished episode's last observation and info are in
        # infos["final_obs"] and infos["final_info"], its next episode's first one in obs. The
        # transition stored ends at the true last observation, never across the reset.
        distance = infos["distance_m"]
        if done.any():
            distance = np.where(done, infos["final_info"]["distance_m"], distance)
        self.ep_return += rewards
        self.ep_length += 1
        self.steps_within = np.where(distance < SUCCESS_RADIUS_M, self.steps_within + 1, 0)
        next_obs = np.empty_like(self.obs)
        policy_obs = np.empty_like(self.obs)
        for i in range(self.cfg.num_envs):
            if not done[i]:
                next_obs[i] = policy_obs[i] = self._next_obs(i, obs[i])
                continue
            next_obs[i] = self._next_obs(i, infos["final_obs"][i])
            policy_obs[i] = self._first_obs(i, obs[i])
            success = episode_success(bool(terminated[i]), int(self.steps_within[i]),
                                      self.env_config.control_period_s)
            self.recent.append((self.ep_return[i], self.ep_length[i], success,
                                bool(terminated[i])))
            self.episodes += 1
            self.ep_return[i], self.ep_length[i], self.steps_within[i] = 0.0, 0, 0
        self.buffer.add(self.obs, actions, rewards, next_obs, terminated)
        self.obs = policy_obs
        self.env_step += self.cfg.num_envs
        curriculum = curriculum_at(self.cfg, self.env_step)
        if curriculum != self.curriculum:  # a new stage: each env takes it at its next reset
            self.curriculum = curriculum
            self.envs.call("set_curriculum", curriculum)

    def train_step(self) -> None:
        """One gradient update on a replay batch (no host sync: losses accumulate as a tensor)."""
        batch = self.buffer.sample(self.cfg.batch_size)
        if self.mirror is not None:
            batch = self.mirror(batch, self.noise_gen)
        noise = torch.randn((2, self.cfg.batch_size, self.action_dim),
                            generator=self.noise_gen, device=self.device)
        self.loss_sum += self.update(self.state, *batch, noise)
        self.loss_count += 1
        self.updates += 1

    # ------------------------------------------------------------------ the loop
    def run(self) -> int:
        """Train until ``total_env_steps`` or the wall budget ``max_wall_s`` (whichever comes
        first; the budget is kept: the run stops before an iteration or an evaluation would
        pass it), evaluate and write the run's files.

        Returns:
            The process exit status: 0, or 130 when Ctrl-C or SIGTERM stopped the run (after
            writing ``checkpoint.pth``).
        """
        from tqdm import tqdm

        cfg = self.cfg
        self.run_dir.mkdir(parents=True, exist_ok=True)
        resolved = {"device": self.device, "precision": self.precision.precision,
                    "precision_reason": self.precision.reason, "cpu": self.cpu}
        write_text_atomic(self.run_dir / "config.json",
                          json.dumps({**cfg.to_dict(), RESOLVED_KEY: resolved}, indent=2) + "\n")
        write_text_atomic(self.run_dir / "env_config.json",
                          json.dumps(self.env_config.to_dict(), indent=2, default=repr) + "\n")
        self.logger.open_tensorboard()
        bar = tqdm(total=cfg.total_env_steps, initial=self.env_step, unit="step",
                   dynamic_ncols=True, desc=self.run_dir.name, mininterval=1.0)
        evals = _Every(cfg.eval_interval_steps, self.env_step)
        logs = _Every(cfg.log_interval_steps, self.env_step)
        checkpoints = _Every(cfg.checkpoint_interval_steps, self.env_step)
        owed = 0.0  # gradient updates due and not yet done
        start, wall0 = time.perf_counter(), self.wall_s
        last_t, last_step, last_updates = start, self.env_step, self.updates
        iteration_t = start
        with sigterm_as_ctrl_c():
            try:
                if cfg.lqr_residual and self.env_step == 0 and cfg.eval_interval_steps:
                    # The zero-initialised residual policy is the LQR: evaluated first, it is
                    # the floor that best_model.pth starts from.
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
                    now = time.perf_counter()
                    self.wall_s = wall0 + now - start
                    # The wall budget: stop when the next iteration (as long as the last one)
                    # would pass it, or when an evaluation due now (as long as the last one)
                    # would: that evaluation is then the final one, so the recorded training
                    # wall time never exceeds max_wall_s.
                    iteration_s, iteration_t = now - iteration_t, now
                    budget = cfg.max_wall_s if cfg.max_wall_s > 0 else math.inf
                    eval_due = evals.due(self.env_step)
                    done = (self.env_step >= cfg.total_env_steps
                            or self.wall_s + iteration_s >= budget
                            or (eval_due and self.wall_s + self.last_eval_s >= budget))
                    if eval_due or (done and cfg.eval_interval_steps):
                        self.evaluate()
                    if logs.due(self.env_step) or done:
                        now = time.perf_counter()
                        row = self.log_row(sps=(self.env_step - last_step) / (now - last_t),
                                           ups=(self.updates - last_updates) / (now - last_t))
                        last_t, last_step, last_updates = now, self.env_step, self.updates
                        bar.set_postfix(ret=f"{row['episode_return']:.0f}",
                                        success=f"{row['success_rate']:.2f}",
                                        alpha=f"{row['alpha']:.3f}", refresh=False)
                    if checkpoints.due(self.env_step):
                        self.save_checkpoint()
                    if done:
                        break
            except KeyboardInterrupt:
                bar.close()
                save_interrupt_checkpoint(self)
                self.logger.close()
                return 130
        bar.close()
        best = self.run_dir / "best_model.pth"
        if not best.exists():
            save_policy(self, best)
        # The whole run's training wall time; the time at which it was chosen stays.
        chosen = load_checkpoint(best)["policy"]
        stamp_policy(best, chosen_at_wall_s=chosen.get("chosen_at_wall_s",
                                                       chosen.get("train_wall_s")),
                     train_wall_s=round(self.wall_s, 1))
        save_policy(self, self.run_dir / "final_model.pth")
        self.save_checkpoint()
        self.logger.close()
        self.plot()
        self.envs.close()
        log.info("done: %d env steps, %d updates in %.0f s; run folder %s", self.env_step,
                 self.updates, self.wall_s, self.run_dir)
        return 0

    # ------------------------------------------------------------------ evaluation and logs
    def evaluate(self) -> None:
        """Deterministic policy on the held-out scenario set; keeps the best as best_model.pth."""
        from ballplate.sim.evaluate import evaluate
        from ballplate.training.policy import TorchPolicy

        cfg = self.cfg
        started = time.perf_counter()
        results = [evaluate(TorchPolicy(self._cpu_actor(), self.policy_description()),
                            name.strip(), episodes=cfg.eval_episodes,
                            seed=cfg.eval_seed, preset=cfg.env_preset, progress=False,
                            check_feasibility=False, keep_trajectories=0)
                   for name in cfg.eval_scenarios.split(",")]
        settles = [r.median_settle_2cm_s for r in results if r.median_settle_2cm_s is not None]
        self.eval_row = {"eval_success_rate": float(np.mean([r.success_rate for r in results])),
                         "eval_return_mean": float(np.mean([r.return_mean for r in results])),
                         "eval_settle_s": float(np.median(settles)) if settles else math.nan}
        self.last_eval_s = time.perf_counter() - started
        # Success first; among equal success rates the higher mean return wins.
        score = self.eval_row["eval_success_rate"] + 1e-6 * self.eval_row["eval_return_mean"]
        if score > self.best_eval:
            self.best_eval = score
            best = self.run_dir / "best_model.pth"
            save_policy(self, best)
            stamp_policy(best, eval_score=score,
                         eval_success_rate=self.eval_row["eval_success_rate"])

    def log_row(self, sps: float, ups: float) -> dict[str, float]:
        """Append one row to metrics.csv (and TensorBoard), refresh the curves at evaluations.

        Raises:
            ballplate.atomic.OutputPathError: metrics.csv must not be written (a
                symlink, another user's file).
        """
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
        self.logger.write(row)
        if had_eval:
            self.plot()
        return row

    def plot(self) -> None:
        """Write curves.png from metrics.csv."""
        path = self.run_dir / "metrics.csv"
        if path.exists():
            plot_curves(path, self.run_dir / "curves.png")

    # ------------------------------------------------------------------ what is saved
    def _cpu_actor(self) -> Actor:
        """The actor for evaluation on this host (itself on a CPU run, a copy otherwise)."""
        if self.device == "cpu":
            return self.actor
        return copy.deepcopy(self.actor).to("cpu")

    def policy_description(self) -> dict[str, Any]:
        """What a deployed policy must know about its training (stored in every checkpoint)."""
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
            "device": self.device, "precision": self.precision.precision,
            "cpu": self.cpu["model"],
        }

    def save_checkpoint(self) -> None:
        """Everything needed to continue this run, written atomically to checkpoint.pth."""
        save_training_checkpoint(self, self.run_dir / "checkpoint.pth")

    def load_checkpoint(self, path: Path) -> None:
        """Continue from a checkpoint.pth: weights, moments, temperature, buffer, RNG, counters.

        Episodes that were in progress when it was written are not restored (PyBullet's state is
        not saved); every environment starts a fresh episode from its saved random state.

        Raises:
            ballplate.training.checkpoint.CheckpointError: not a training checkpoint of a run
                with this config's networks.
        """
        load_training_checkpoint(self, path)
        self.curriculum = curriculum_at(self.cfg, self.env_step)
        self.envs.call("set_curriculum", self.curriculum)
        self.obs = self._start_episodes()


def _plain(obj: Any) -> Any:
    return asdict(obj) if is_dataclass(obj) else obj
