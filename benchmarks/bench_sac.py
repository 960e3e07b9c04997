"""SAC gradient updates per second and success at equal environment steps: this trainer vs
Stable-Baselines3, side by side in one run, on BallPlate-v0.

    nice .venv/bin/python benchmarks/bench_sac.py                     # both parts
    nice .venv/bin/python benchmarks/bench_sac.py --env-steps 0       # update speed only
    nice .venv/bin/python benchmarks/bench_sac.py --env-steps 0 --precision float32 bf16
                                                       # both precisions and SB3, alternating

Both use the original design's networks (256×256 actor and twin critics), batch 256, replay 1e6,
Adam 3e-4, γ 0.99, τ 0.005, and the default policy's settings (automatic temperature from 0.2
with target entropy −4, actions within 0.03 rad per step), 5000 random steps first, one update
per environment step, 4 environments, 1 thread, the same start distribution (half edge starts,
no curriculum). What differs is only how the update is computed.

Part 1 (update speed): both fill a buffer from the same environment, then time the same number
of updates, alternating between this trainer (in each ``--precision`` given: ``auto`` is what
the trainer picks on this CPU, ``ballplate.cpu.choose_precision``) and SB3 in several rounds;
the ratio of the medians is the figure (target ≥ 2×). Part 2 (learning): both train for
``--env-steps`` environment steps from the same seed (this trainer in the first precision
given) and their deterministic policies run the same held-out ``randomized`` and ``edge``
scenarios (``ballplate.sim.evaluate``). The first line says which CPU, which of its ISA
extensions, and which precision the trainer picks here.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def sb3_model(cfg, seed: int):
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ballplate.training.envs import make_env

    venv = DummyVecEnv([lambda: make_env(cfg, 1.0) for _ in range(cfg.num_envs)])
    venv.seed(seed)
    torch.set_num_threads(cfg.threads)
    return SAC("MlpPolicy", venv, learning_rate=cfg.actor_lr, buffer_size=cfg.buffer_size,
               learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau,
               gamma=cfg.gamma, train_freq=1, gradient_steps=-1,
               ent_coef=f"auto_{cfg.initial_alpha}", target_entropy=cfg.target_entropy,
               policy_kwargs={"net_arch": list(cfg.hidden_sizes)},
               seed=seed, device="cpu", verbose=0)


class SB3Controller:
    """An SB3 model's deterministic policy as a controller."""

    name = "sb3-sac"

    def __init__(self, model) -> None:
        self.model = model

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def update_speed(cfg, precisions: list[str], rounds: int,
                 updates: int) -> tuple[dict[str, list[float]], list[float]]:
    """Updates/s of this trainer in each precision and of SB3, alternating rounds, on buffers
    filled from the same environment."""
    import dataclasses

    from ballplate.training.trainer import Trainer

    trainers = {}
    for precision in precisions:
        trainer = Trainer(dataclasses.replace(cfg, precision=precision),
                          Path("/tmp/bench_sac_unused"))
        while trainer.env_step < 5_000:
            trainer.step_envs()
        t0 = time.perf_counter()
        trainer.train_step()  # compile
        print(f"(torch.compile of the {precision} update, computing in "
              f"{trainer.precision.precision}: {time.perf_counter() - t0:.1f} s, once per run)")
        trainers[precision] = trainer
    model = sb3_model(cfg, cfg.seed)
    model.learn(5_000 // cfg.num_envs * cfg.num_envs + cfg.num_envs, progress_bar=False)
    ours: dict[str, list[float]] = {p: [] for p in precisions}
    theirs: list[float] = []
    for r in range(rounds):
        for precision, trainer in trainers.items():
            t0 = time.perf_counter()
            for _ in range(updates):
                trainer.train_step()
            float(trainer.loss_sum[0])  # wait for the last update
            ours[precision].append(updates / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        model.train(gradient_steps=updates, batch_size=cfg.batch_size)
        theirs.append(updates / (time.perf_counter() - t0))
        print(f"round {r + 1}: " + ", ".join(
            f"ballplate {p} {v[-1]:6.1f} updates/s ({v[-1] / theirs[-1]:.2f}×)"
            for p, v in ours.items()) + f", SB3 {theirs[-1]:6.1f} updates/s")
    for trainer in trainers.values():
        trainer.envs.close()
    model.get_env().close()
    return ours, theirs


def learning(cfg, env_steps: int, episodes: int) -> None:
    """Train both for env_steps and evaluate their deterministic policies on the same sets."""
    import dataclasses

    from ballplate.sim.evaluate import evaluate
    from ballplate.training.policy import TorchPolicy
    from ballplate.training.trainer import Trainer

    out = Path("runs") / "bench_sac"
    cfg = dataclasses.replace(cfg, total_env_steps=env_steps, eval_interval_steps=0,
                              checkpoint_interval_steps=0, run_name="bench_sac",
                              runs_dir=str(out.parent), save_replay_buffer=False)
    t0 = time.perf_counter()
    trainer = Trainer(cfg, out / "ballplate")
    trainer.run()
    ours_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = sb3_model(cfg, cfg.seed)
    model.learn(env_steps, progress_bar=False)
    theirs_s = time.perf_counter() - t0
    print(f"\ntraining wall time for {env_steps} env steps: ballplate {ours_s:.0f} s, SB3 "
          f"{theirs_s:.0f} s, ratio {theirs_s / ours_s:.2f}×")
    print("| trainer | set | success | drop | median settle 2 cm (s) | return mean |")
    print("|---|---|---|---|---|---|")
    for scenarios in ("randomized", "edge"):
        for name, controller in (("ballplate", TorchPolicy(trainer.actor)),
                                 ("SB3", SB3Controller(model))):
            r = evaluate(controller, scenarios, episodes=episodes, seed=0, preset="rig",
                         progress=False, check_feasibility=False, keep_trajectories=0)
            settle = "—" if r.median_settle_2cm_s is None else f"{r.median_settle_2cm_s:.2f}"
            print(f"| {name} | {scenarios} | {r.success_rate * 100:.0f} % | "
                  f"{r.drop_rate * 100:.0f} % | {settle} | {r.return_mean:.1f} |")


def main(argv: list[str] | None = None) -> int:
    import torch

    from ballplate.cpu import PRECISIONS, describe
    from ballplate.training.config import SACConfig
    from ballplate.training.trainer import resolve_precision

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5,
                        help="alternating timing rounds (0: skip part 1)")
    parser.add_argument("--updates", type=int, default=300, help="updates per round")
    parser.add_argument("--env-steps", type=int, default=30_000,
                        help="env steps each trainer learns for in part 2 (0: skip part 2)")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes per set")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--precision", nargs="+", choices=PRECISIONS, default=["auto"],
                        help="this trainer's precision(s), each timed against the same SB3 "
                             "rounds (auto: what the trainer picks on this CPU)")
    parser.add_argument("--bf16", action="store_const", const=["bf16"], dest="precision",
                        help="the same as --precision bf16")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(describe())
    cfg = SACConfig(env_preset="rig", env_kwargs={"action_bound_rad": 0.03}, num_envs=4,
                    curriculum_steps=0, threads=args.threads, initial_alpha=0.2,
                    target_entropy=-4.0, seed=0, precision=args.precision[0])
    if args.rounds:
        ours, theirs = update_speed(cfg, args.precision, args.rounds, args.updates)
        mt = statistics.median(theirs)
        print(f"\nSAC updates/s (median of {args.rounds} rounds, {args.threads} thread(s)), "
              f"Stable-Baselines3 {mt:.1f}:")
        for precision, values in ours.items():
            mo = statistics.median(values)
            ratios = statistics.median(o / t for o, t in zip(values, theirs, strict=True))
            computes = resolve_precision(precision, "cpu").precision
            print(f"  ballplate {precision} ({computes}): {mo:.1f}, ratio {mo / mt:.2f}× "
                  f"(median of the per-round ratios {ratios:.2f}×; target ≥ 2×)")
    if args.env_steps:
        learning(cfg, args.env_steps, args.episodes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
