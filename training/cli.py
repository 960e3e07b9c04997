"""``ballplate-train``: train a SAC policy on ``BallPlate-v0``.

    ballplate-train --config training/configs/default.toml        # the default policy
    ballplate-train --env-preset nominal --total-env-steps 20000  # flags override the file
    ballplate-train --resume runs/<name>                          # continue a run

Every :class:`ballplate.training.config.SACConfig` field is a flag (its help the field's
docstring); a flag overrides the config file, the file the defaults. Each run gets a folder
``runs/<name>/`` with ``config.json`` (the resolved config), ``env_config.json``,
``metrics.csv`` (and TensorBoard events when ``tensorboard`` is installed), ``curves.png``,
``checkpoint.pth`` (everything needed to continue), ``best_model.pth`` (the actor that did best
on the held-out evaluation), ``final_model.pth`` and ``policy.onnx`` (``best_model.pth``
exported: the deployable artefact, blend included, :func:`export_run`). Ctrl-C (or SIGTERM)
writes a checkpoint before it stops; ``max_wall_s`` ends a run on a training wall-time budget
(then it evaluates and exports as at its end). With ``seeds`` one run per seed
trains in its own process (the config travels to it as a dict) and the best seed's actor
becomes ``<run_name>/best_model.pth`` and ``<run_name>/policy.onnx``.

Exit codes: 0 done, 1 a seed failed, 2 bad input, 130 interrupted (:mod:`ballplate.command`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from ballplate.atomic import prepare_output_dir, write_text_atomic
from ballplate.command import UsageError, run_command
from ballplate.options import add_options, given_values
from ballplate.training.config import SACConfig, load_config_file

__all__ = ["add_config_flags", "config_from_args", "export_run", "main", "train_seeds_main"]


# ----------------------------------------------------------------------------- the flags
_SPELLING = {"every_field": True, "only_given": True}
"""Every SACConfig field is a flag; those given override the config file
(:func:`ballplate.options.add_options`)."""


def add_config_flags(parser: argparse.ArgumentParser) -> None:
    """Add one ``--field-name`` flag per SACConfig field (in the namespace only when given), its
    help text the field's docstring (:mod:`ballplate.options`)."""
    group = parser.add_argument_group("SAC configuration (override the config file)")
    add_options(group, SACConfig, **_SPELLING)


def config_from_args(args: argparse.Namespace, base: dict[str, Any] | None = None) -> SACConfig:
    """Defaults, then ``base`` (e.g. a config file), then the flags that were given.

    Raises:
        ValueError: an unknown field in ``base``, or a value SACConfig refuses.
    """
    return SACConfig.from_dict({**(base or {}),
                                **given_values(SACConfig, args, **_SPELLING)})


# ----------------------------------------------------------------------------- the command
def main(argv: list[str] | None = None) -> int:
    """Console entry point ``ballplate-train`` (exit codes: 0 done, 1 failed, 2 bad input, 130
    interrupted; see :mod:`ballplate.command`)."""
    return run_command("ballplate-train", lambda: _run(argv))


def _parser() -> argparse.ArgumentParser:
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
    return parser


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    # The trainer reports through logging (it is library code); the command shows it.
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.resume:
        run_dir = Path(args.resume)
        if not (run_dir / "checkpoint.pth").is_file():
            raise UsageError(f"{run_dir} holds no checkpoint.pth; give a run folder written by "
                             f"ballplate-train")
        base = json.loads((run_dir / "config.json").read_text())
        if args.config:
            base.update(load_config_file(args.config))
        cfg = config_from_args(args, base)
    else:
        cfg = config_from_args(args, load_config_file(args.config) if args.config else {})
        if args.env_params:
            from ballplate.identify.fitted import fitted_env_kwargs

            cfg = dataclasses.replace(cfg, env_kwargs={
                **fitted_env_kwargs(args.env_params), **cfg.env_kwargs})
        name = cfg.run_name or (f"{cfg.env_preset}_s{cfg.seed}_"
                                f"{datetime.now(timezone.utc):%Y%m%d-%H%M%S}")
        run_dir = Path(cfg.runs_dir) / name
        if (run_dir / "checkpoint.pth").exists():
            raise UsageError(f"{run_dir} already holds a run; continue it with --resume "
                             f"{run_dir} or choose another --run-name")
    if cfg.seeds and not args.resume:
        code = train_seeds_main(cfg, run_dir)
        if code == 0:
            print(export_run(run_dir))
        return code
    # torch, PyBullet and Gymnasium load here, not for --help or a bad flag.
    from ballplate.training.trainer import Trainer

    prepare_output_dir(run_dir, "the run folder")  # not a file, ours, writable
    trainer = Trainer(cfg, run_dir)  # a ValueError (an unknown env_kwargs option): bad input
    if args.resume:
        trainer.load_checkpoint(run_dir / "checkpoint.pth")
        print(f"resuming {run_dir} at step {trainer.env_step}", file=sys.stderr)
    code = trainer.run()
    if code == 0:
        print(export_run(run_dir))
    return code


def export_run(run_dir: Path) -> str:
    """The run's deployable artefact: ``run_dir/best_model.pth`` exported to
    ``run_dir/policy.onnx`` (the policy as it is deployed, the LQR blend included where the
    config has one; its metadata carries the rig, seed, training wall time, CPU and precision).
    Returns the line that says what was written (the command prints it).

    Raises:
        ballplate.training.checkpoint.CheckpointError: the checkpoint cannot be exported.
        RuntimeError: the ONNX model failed the checker or the parity check (nothing written).
    """
    from ballplate.training.export import export_policy

    out = run_dir / "policy.onnx"
    meta = export_policy(run_dir / "best_model.pth", out)["metadata"]
    blend = json.loads(meta.get("lqr_residual", "null"))
    form = (f"LQR {blend['mode']}, gate {blend['gate_radius_m']} m / "
            f"{blend['gate_speed_mps']} m/s" if blend else "the learned policy alone")
    return (f"policy: {out} (rig {meta['rig_name']}, seed {meta['train_seed']}, "
            f"{meta['train_env_steps']} env steps, train_wall_s {meta['train_wall_s']}, "
            f"{meta['train_precision']} on {meta['train_cpu']}; {form})")


# ----------------------------------------------------------------------------- several seeds
def _train_one(cfg_dict: dict[str, Any], run_dir: str, log_path: str) -> int:
    """One seed's run in a child process (progress and messages into its own log)."""
    import os

    from ballplate.training.trainer import Trainer

    with open(log_path, "w") as log:
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        cfg = SACConfig.from_dict(cfg_dict)
        return Trainer(cfg, Path(run_dir)).run()


def train_seeds_main(cfg: SACConfig, run_dir: Path) -> int:
    """Train ``cfg.seeds`` in parallel processes (each gets its config as a dict); the best
    seed's actor becomes ``run_dir/best_model.pth`` and ``run_dir/seeds.json`` lists every
    seed's outcome. Returns the exit status: 0 all seeds done, 1 one failed.

    Raises:
        UsageError: a seed's folder holds a run already.
        KeyboardInterrupt: Ctrl-C (after the seeds' processes stopped).
    """
    import multiprocessing as mp
    import shutil

    from ballplate.training.checkpoint import load_checkpoint

    for seed in cfg.seeds:
        child_dir = run_dir.parent / f"{run_dir.name}_s{seed}"
        if (child_dir / "checkpoint.pth").exists():
            raise UsageError(f"{child_dir} already holds a run; choose another --run-name")
    prepare_output_dir(run_dir, "the run folder")  # not a file, ours, no other user's symlink
    # Each seed logs its precision into its own train.log; the command says it once here.
    from ballplate.training.trainer import resolve_device, resolve_precision

    choice = resolve_precision(cfg.precision, resolve_device(cfg.device))
    print(f"precision: {choice.reason}")
    if choice.warning:
        print(f"warning: {choice.warning}", file=sys.stderr)
    start = time.perf_counter()
    ctx = mp.get_context("spawn")
    jobs = []
    for seed in cfg.seeds:
        child = dataclasses.replace(cfg, seed=seed, seeds=(),
                                    run_name=f"{run_dir.name}_s{seed}")
        child_dir = prepare_output_dir(run_dir.parent / child.run_name, "a seed's run folder")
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
        raise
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
