"""``ballplate-sweep``: many training runs (seeds x a grid of values) scheduled by Ray Tune.

    ballplate-sweep --config training/configs/default.toml --seeds 0,1,2 \\
        --grid utd_ratio=0.5,1.0 --grid env_kwargs.reward.precision_bonus=0,1 --out sweeps/a
    ballplate-sweep ... --address HEAD:6379      # the same sweep on a Ray cluster

Each trial is one ordinary ``ballplate-train`` run of one seed, the trial's own (a config's
``seeds`` list is not used), in its own run folder ``DIR/trials/<trial>/``
(config.json, metrics.csv, curves.png, checkpoint.pth, best_model.pth, final_model.pth, and
``train.log`` with its output), started as a child process of a Ray Tune trial. After training
the trial evaluates ``best_model.pth`` on the config's held-out scenario sets (``eval_scenarios``,
``eval_episodes``, ``eval_seed``: the trainer's own held-out evaluation) and writes
``result.json``. The sweep then writes ``DIR/results.csv`` (one row per trial) and
``DIR/results.png`` (held-out success against each varied value, one mark per seed).

Resuming: the same command again continues the sweep (Ray Tune's experiment state in
``DIR/tune/``). A trial whose ``result.json`` exists is never run again; a trial interrupted
mid-run (Ctrl-C, a killed sweep, a lost node: the trainer writes a checkpoint on SIGINT/SIGTERM,
and every ``checkpoint_interval_steps``) continues from its ``checkpoint.pth`` with
``ballplate-train --resume``; an attempt without a checkpoint to continue (a Ray retry
included) starts clean (:func:`train_command`). On a cluster ``DIR`` must be a folder every
node mounts (NFS), because the run folders live there.

Grid and set keys are SACConfig fields (``utd_ratio``, ``hidden_sizes``) or, with dots, entries
of ``env_kwargs`` (``env_kwargs.reward.precision_bonus``, ``env_kwargs.randomization.
restitution``). Values are JSON (``0.5``, ``true``, ``[64,64]``, ``"edge"``) or a bare string;
commas inside brackets do not split a grid.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import dataclasses
import io
import itertools
import json
import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ballplate.atomic import save_figure_atomic, write_text_atomic
from ballplate.command import UsageError, run_command
from ballplate.training.config import SACConfig, load_config_file

__all__ = ["SweepError", "SweepSpec", "Trial", "main", "parse_assignment", "run_trial",
           "write_results"]

logger = logging.getLogger(__name__)

RESULT_FIELDS = ("held_out_success", "held_out_return", "wall_s", "env_steps", "best_model",
                 "status")
POLL_S = 2.0
"""How often a trial reads its run's metrics.csv and reports progress to Tune."""
TUNE_FOLDER = "tune"


class SweepError(ValueError):
    """A sweep cannot be set up: a bad key or value, or an output folder of another sweep."""


# ----------------------------------------------------------------------------- the trials
def split_values(text: str) -> list[str]:
    """Split ``text`` at commas outside brackets and quotes: ``"[1,2],[3,4]"`` -> 2 values."""
    parts, depth, quote, current = [], 0, False, []
    for ch in text:
        if ch == '"':
            quote = not quote
        elif not quote and ch in "[{":
            depth += 1
        elif not quote and ch in "]}":
            depth -= 1
        if ch == "," and depth == 0 and not quote:
            parts.append("".join(current))
            current = []
        else:
            current.append(ch)
    parts.append("".join(current))
    return [p.strip() for p in parts]


def parse_value(text: str) -> Any:
    """A JSON literal (number, true/false, list, quoted string), else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_assignment(text: str, many: bool) -> tuple[str, list[Any]]:
    """``KEY=V`` (or ``KEY=V1,V2`` when ``many``) -> (key with underscores, values).

    Raises:
        SweepError: no ``=``, an empty key, or no value.
    """
    key, sep, values = text.partition("=")
    key = ".".join([key.strip().replace("-", "_").split(".")[0], *key.strip().split(".")[1:]])
    if not sep or not key or not values.strip():
        raise SweepError(f"expected KEY=VALUE{',VALUE...' if many else ''}, got {text!r}")
    items = split_values(values) if many else [values.strip()]
    if any(not item for item in items):
        raise SweepError(f"empty value in {text!r}")
    return key, [parse_value(item) for item in items]


def assign(values: dict[str, Any], key: str, value: Any) -> None:
    """Set ``values[key]``; a dotted key goes into nested tables (``env_kwargs.reward.x``).

    Raises:
        SweepError: the first part is not a SACConfig field, or only ``env_kwargs`` nests.
    """
    first, *rest = key.split(".")
    known = {f for f in SACConfig.__dataclass_fields__}
    if first not in known:
        raise SweepError(f"unknown SACConfig field {first!r} in {key!r}; known fields: "
                         f"{', '.join(sorted(known))}")
    if rest and first != "env_kwargs":
        raise SweepError(f"{key!r}: only env_kwargs has entries (env_kwargs.reward.x); "
                         f"{first} is a plain field")
    if first in ("seed", "seeds", "runs_dir", "run_name"):
        raise SweepError(f"{first} is set by the sweep (--seeds, --out); do not vary or set it")
    if not rest:
        values[key] = value
        return
    table = values.setdefault(first, {})
    for part in rest[:-1]:
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise SweepError(f"{key!r}: {part} is not a table")
    table[rest[-1]] = value


def trial_name(seed: int, point: dict[str, Any]) -> str:
    """Folder name of a trial, e.g. ``utd_ratio=0.5_precision_bonus=1_s0``."""
    parts = [f"{key.split('.')[-1]}="
             f"{value if isinstance(value, str) else json.dumps(value, separators=(',', ':'))}"
             for key, value in point.items()]
    raw = "_".join([*parts, f"s{seed}"])
    return "".join(ch if ch.isalnum() or ch in "-_=.," else "_" for ch in raw)


@dataclass(frozen=True)
class Trial:
    """One training run of the sweep."""

    name: str
    """Run folder name under ``DIR/trials``."""
    seed: int
    """Training seed."""
    point: dict[str, Any]
    """The grid values of this trial (key -> value)."""
    config: dict[str, Any]
    """The full SACConfig of the run (plain JSON)."""


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: a base config, seeds and a grid; stored as ``DIR/sweep.json``."""

    base: dict[str, Any]
    """Config file values with the ``--set`` values applied."""
    grid: dict[str, list[Any]]
    """Varied keys and their values, in the order given."""
    seeds: tuple[int, ...]
    """Training seeds; every grid point runs once per seed."""

    def trials(self, out: Path) -> list[Trial]:
        """Every (grid point, seed) as a validated Trial with its run folder under ``out``.

        Raises:
            SweepError: a combination is not a valid SACConfig.
        """
        trials = []
        keys = list(self.grid)
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            point = dict(zip(keys, combo, strict=True))
            for seed in self.seeds:
                values = copy.deepcopy(self.base)
                for key, value in point.items():
                    assign(values, key, value)
                name = trial_name(seed, point)
                # A trial is one trainer with the trial's seed: the config's own ``seeds`` (the
                # shipped config trains three in parallel) would run them all in every trial.
                values.update(seed=seed, seeds=[], runs_dir=str(out.resolve() / "trials"),
                              run_name=name)
                try:
                    cfg = SACConfig.from_dict(values)
                    check_environment(cfg)
                except (TypeError, ValueError) as exc:
                    raise SweepError(f"trial {name}: {exc}") from None
                trials.append(Trial(name, seed, point, cfg.to_dict()))
        if len({t.name for t in trials}) != len(trials):
            raise SweepError("two grid values give the same trial name; make them distinct")
        return trials

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON."""
        return {"base": self.base, "grid": self.grid, "seeds": list(self.seeds)}


def check_environment(cfg: SACConfig) -> None:
    """Build the environment configuration the trainer will build (no PyBullet, no Ray), so
    that an unknown or bad ``env_kwargs`` entry is refused before any trial starts.

    Raises:
        ValueError: an option the environment does not know, or a value its checks refuse.
    """
    from ballplate.sim.presets import make_config

    if "normalize_actions" in cfg.env_kwargs:
        raise ValueError("env_kwargs must not set normalize_actions: the trainer scales the "
                         "actor's [-1, 1] actions by action_bound_rad itself")
    # The options of ballplate.training.envs.make_env, at the curriculum's full scale.
    options: dict[str, Any] = {
        "edge_start_probability": cfg.edge_start_fraction,
        "start_speed_mps": (0.0, cfg.start_speed_max_mps),
        "edge_start_speed_mps": (0.0, cfg.edge_start_speed_max_mps),
        "curriculum": 1.0,
        **cfg.env_kwargs,
    }
    make_config(options.pop("preset", cfg.env_preset), **options)


def _metrics_rows(run_dir: Path) -> list[dict[str, str]]:
    path = run_dir / "metrics.csv"
    if not path.is_file():
        return []
    with contextlib.suppress(OSError, csv.Error):
        return list(csv.DictReader(io.StringIO(path.read_text())))
    return []


def _die_with_parent() -> None:
    """In the trainer's child process: SIGTERM when the trial's process goes (Linux), so a
    killed sweep or a stopped trial leaves no orphan trainer (it checkpoints on SIGTERM)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _wait_for_previous(run_dir: Path, timeout_s: float = 120.0) -> None:
    """Wait for a trainer of an interrupted attempt that is still writing its checkpoint."""
    path = run_dir / "trainer.pid"
    with contextlib.suppress(OSError, ValueError):
        host, pid = path.read_text().split()
        if host != socket.gethostname():
            return
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            os.kill(int(pid), 0)  # raises once the process is gone
            time.sleep(0.5)


STALE_OUTPUTS = ("metrics.csv", "best_model.pth", "final_model.pth", "curves.png")
"""What an attempt killed before its first checkpoint leaves that a clean start must not keep."""


def train_command(run_dir: Path) -> list[str]:
    """``ballplate-train`` for a trial: continue its checkpoint, else start from config.

    An attempt (the first, or a Ray retry) continues the ``checkpoint.pth`` an earlier attempt
    wrote; without one the trial starts clean: the outputs of an attempt killed before its
    first checkpoint are deleted (``train.log`` keeps every attempt's output).
    """
    train = [sys.executable, "-m", "ballplate.training.train"]
    if (run_dir / "checkpoint.pth").is_file():
        return [*train, "--resume", str(run_dir)]
    for name in STALE_OUTPUTS:
        (run_dir / name).unlink(missing_ok=True)
    shutil.rmtree(run_dir / "tensorboard", ignore_errors=True)
    return [*train, "--config", str(run_dir / "trial_config.json")]


def held_out_evaluation(cfg: SACConfig, policy_path: Path) -> tuple[float, float]:
    """Mean success rate and return of a policy on the config's held-out scenario sets."""
    from ballplate.sim.evaluate import evaluate
    from ballplate.training.policy import load_checkpoint_policy

    policy = load_checkpoint_policy(str(policy_path))
    results = [evaluate(policy, name.strip(), episodes=cfg.eval_episodes, seed=cfg.eval_seed,
                        preset=cfg.env_preset, progress=False, check_feasibility=False,
                        keep_trajectories=0)
               for name in cfg.eval_scenarios.split(",")]
    return (sum(r.success_rate for r in results) / len(results),
            sum(r.return_mean for r in results) / len(results))


def run_trial(params: dict[str, Any]) -> None:
    """Ray Tune trainable: one ordinary training run, then its held-out evaluation.

    Reports progress (env steps, held-out success of the periodic evaluations) to Tune while
    the trainer runs, and the final row from ``result.json``.

    Raises:
        RuntimeError: the trainer exited with an error (its output is in ``train.log``).
    """
    from ray import tune

    # One seed per trial, also for an experiment stored before sweeps cleared ``seeds``.
    cfg = dataclasses.replace(SACConfig.from_dict(params["config"]), seeds=())
    run_dir = Path(cfg.runs_dir) / cfg.run_name
    result_path = run_dir / "result.json"
    if result_path.is_file():  # finished in an earlier attempt: never trained twice
        tune.report(json.loads(result_path.read_text()))
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    _wait_for_previous(run_dir)
    write_text_atomic(run_dir / "trial_config.json", json.dumps(cfg.to_dict(), indent=2))
    command = train_command(run_dir)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(run_dir / "train.log", "a") as log:
        log.write(f"\n$ {' '.join(command)}\n")
        log.flush()
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env,
                                stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
    write_text_atomic(run_dir / "trainer.pid", f"{socket.gethostname()} {proc.pid}\n")
    try:
        while proc.poll() is None:
            time.sleep(POLL_S)
            rows = _metrics_rows(run_dir)
            if rows:
                tune.report({"env_steps": int(rows[-1]["env_step"]),
                             "training_success": _float(rows[-1]["success_rate"])})
    finally:
        if proc.poll() is None:  # the trial was stopped: let the trainer checkpoint
            proc.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f"ballplate-train exited with status {proc.returncode}; "
                           f"see {run_dir / 'train.log'}")
    rows = _metrics_rows(run_dir)
    success, ret = held_out_evaluation(cfg, run_dir / "best_model.pth")
    result = {"trial": cfg.run_name, "held_out_success": success, "held_out_return": ret,
              "wall_s": _float(rows[-1]["wall_s"]) if rows else math.nan,
              "env_steps": int(rows[-1]["env_step"]) if rows else 0,
              "best_model": str(run_dir / "best_model.pth"), "status": "done"}
    write_text_atomic(result_path, json.dumps(result, indent=2) + "\n")
    tune.report(result)


def _float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


# ----------------------------------------------------------------------------- results
def write_results(out: Path, trials: list[Trial], grid_keys: list[str]) -> list[dict[str, Any]]:
    """``out/results.csv`` (one row per trial) and ``out/results.png``; returns the rows."""
    rows = []
    for trial in trials:
        path = out / "trials" / trial.name / "result.json"
        result = json.loads(path.read_text()) if path.is_file() else {
            "held_out_success": math.nan, "held_out_return": math.nan, "wall_s": math.nan,
            "env_steps": 0, "best_model": "", "status": "not finished"}
        row: dict[str, Any] = {"trial": trial.name,
                               **{k: json.dumps(v) for k, v in trial.point.items()},
                               "seed": trial.seed}
        row.update({k: result.get(k, "") for k in RESULT_FIELDS})
        rows.append(row)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=["trial", *grid_keys, "seed", *RESULT_FIELDS],
                            lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(out / "results.csv", buffer.getvalue())
    plot_results(out / "results.png", rows, grid_keys)
    return rows


def plot_results(path: Path, rows: list[dict[str, Any]], grid_keys: list[str]) -> None:
    """Held-out success against each varied value (against the seed when nothing varies), one
    mark per seed (colour) and trial; unfinished trials are left out."""
    from matplotlib.figure import Figure

    keys = grid_keys or ["seed"]
    seeds = sorted({r["seed"] for r in rows})
    fig = Figure(figsize=(4.5 * len(keys), 3.8))
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    for ax, key in zip(axes, keys, strict=True):
        labels = list(dict.fromkeys(str(r[key]) for r in rows))
        for i, seed in enumerate(seeds):
            mine = [r for r in rows if r["seed"] == seed and r["status"] == "done"]
            offset = (i - (len(seeds) - 1) / 2) * 0.06 if key != "seed" else 0.0
            ax.plot([labels.index(str(r[key])) + offset for r in mine],
                    [r["held_out_success"] for r in mine], "o", color=f"C{i % 10}",
                    label=f"seed {seed}", alpha=0.85)
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlim(-0.5, len(labels) - 0.5)
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(key)
        ax.set_ylabel("held-out success rate")
        ax.grid(alpha=0.3)
    if seeds and grid_keys:
        axes[0].legend(fontsize=8)
    done = sum(r["status"] == "done" for r in rows)
    fig.suptitle(f"sweep: {done} of {len(rows)} trials finished")
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=90)


# ----------------------------------------------------------------------------- the command
def build_spec(args: argparse.Namespace) -> SweepSpec:
    """The sweep the flags describe.

    Raises:
        SweepError, ValueError, FileNotFoundError: a bad flag or config file.
    """
    base = load_config_file(args.config) if args.config else {}
    if getattr(args, "rig", None):
        base["rig"] = args.rig
    for text in args.set:
        key, (value,) = parse_assignment(text, many=False)
        assign(base, key, value)
    grid: dict[str, list[Any]] = {}
    for text in args.grid:
        key, values = parse_assignment(text, many=True)
        if key in grid:
            raise SweepError(f"--grid {key} is given twice")
        assign(copy.deepcopy(base), key, values[0])  # checks the key
        grid[key] = values
    try:
        seeds = tuple(int(s) for s in split_values(args.seeds))
    except ValueError:
        raise SweepError(f"--seeds must be integers separated by commas, got {args.seeds!r}") \
            from None
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds has a repeated seed: {args.seeds!r}")
    return SweepSpec(base, grid, seeds)


def check_output_folder(out: Path, spec: SweepSpec) -> bool:
    """Whether ``out`` holds this sweep already (a resume); writes ``sweep.json`` when new.

    Raises:
        SweepError: ``out`` holds another sweep, or is a file.
    """
    path = out / "sweep.json"
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out} is a file; give a folder")
    if path.is_file():
        stored = json.loads(path.read_text())
        if stored != json.loads(json.dumps(spec.to_dict())):
            raise SweepError(f"{out} holds a different sweep (see {path}); run the same "
                             f"command to resume it, or choose another --out")
        return True
    write_text_atomic(path, json.dumps(spec.to_dict(), indent=2) + "\n")
    return False


def run_sweep(out: Path, trials: list[Trial], resources: dict[str, float],
              max_concurrent: int | None, max_failures: int) -> None:
    """Schedule the trials with Ray Tune (new, or restored from ``out/tune``).

    Raises:
        ScaleError: Ray Tune is not installed (Ray without its ``tune`` part).
    """
    try:
        from ray import tune
    except ImportError:
        from ballplate.training.distributed import ScaleError

        raise ScaleError("Ray Tune is not installed: install the 'scale' extra "
                         "(pip install 'ballplate[scale]', which pulls ray[tune])") from None

    trainable = tune.with_resources(run_trial, resources)
    storage = out.resolve()
    experiment = storage / TUNE_FOLDER
    if tune.Tuner.can_restore(str(experiment)):
        logger.info("resuming the Ray Tune experiment in %s", experiment)
        tuner = tune.Tuner.restore(str(experiment), trainable=trainable,
                                   resume_unfinished=True, resume_errored=True)
    else:
        tuner = tune.Tuner(
            trainable,
            param_space={"config": tune.grid_search([t.config for t in trials])},
            tune_config=tune.TuneConfig(
                num_samples=1, max_concurrent_trials=max_concurrent,
                trial_name_creator=_tune_trial_name, trial_dirname_creator=_tune_trial_name),
            run_config=tune.RunConfig(
                name=TUNE_FOLDER, storage_path=str(storage), verbose=1,
                failure_config=tune.FailureConfig(max_failures=max_failures)))
    tuner.fit()


def _tune_trial_name(trial: Any) -> str:
    return str(trial.config["config"]["run_name"])


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``ballplate-sweep`` (exit codes: 0 every trial finished, 1 some did
    not (run it again to resume), 2 bad input, 130 interrupted before the sweep started;
    :mod:`ballplate.command`)."""
    return run_command("ballplate-sweep", lambda: _run(argv), usage_errors=(SweepError,))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ballplate-sweep",
        description="Run a grid of training runs (every value combination x every seed) on "
                    "Ray Tune, then write DIR/results.csv and DIR/results.png. The same "
                    "command again resumes an interrupted sweep. Needs the 'scale' extra.",
        epilog="Keys are SACConfig fields or env_kwargs entries with dots "
               "(env_kwargs.reward.precision_bonus); values are JSON or bare strings. "
               "docs/scale.md has the cluster set-up.")
    parser.add_argument("--config", metavar="FILE", help="JSON or TOML file of SACConfig fields")
    parser.add_argument("--seeds", default="0", help="training seeds, e.g. 0,1,2 (default 0)")
    parser.add_argument("--rig", default=None, metavar="NAME|FILE",
                        help="train every trial on this rig (a built-in rig or a rig file; the "
                             "config's rig = ...)")
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                        help="a varied key and its values (repeat for a product grid)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=V",
                        help="a fixed override of the config file (repeatable)")
    parser.add_argument("--address", metavar="ADDR",
                        help="Ray cluster to join (what 'ray start --head' prints); default: "
                             "a local Ray on this machine's CPUs")
    parser.add_argument("--max-concurrent", type=int, default=None, metavar="N",
                        help="trials running at once (default: as many as the CPUs allow)")
    parser.add_argument("--gpus-per-trial", type=float, default=0.0, metavar="F",
                        help="GPUs Ray reserves per trial (fractions share one GPU); the "
                             "trainer itself runs on the CPU")
    parser.add_argument("--max-failures", type=int, default=2, metavar="N",
                        help="times a trial is retried after its node or process died")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="sweep folder (trials/, tune/, results.csv, results.png)")
    return parser


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    out = Path(args.out)
    if args.max_concurrent is not None and args.max_concurrent < 1:
        raise SweepError(f"--max-concurrent must be >= 1, got {args.max_concurrent}")
    if not (math.isfinite(args.gpus_per_trial) and args.gpus_per_trial >= 0):
        raise SweepError(f"--gpus-per-trial must be >= 0, got {args.gpus_per_trial}")
    if args.max_failures < 0:
        raise SweepError(f"--max-failures must be >= 0, got {args.max_failures}")
    spec = build_spec(args)
    trials = spec.trials(out)
    resumed = check_output_folder(out, spec)
    from ballplate.training.distributed import ScaleError, ray_session

    threads = max(int(t.config["threads"]) for t in trials)
    resources = {"cpu": threads, "gpu": args.gpus_per_trial}
    if spec.base.get("seeds"):
        print(f"the config's seeds {list(spec.base['seeds'])} are not used: each trial trains "
              f"one seed of --seeds ({args.seeds})", file=sys.stderr)
    print(f"{'resuming' if resumed else 'starting'} a sweep of {len(trials)} trials in {out}/",
          file=sys.stderr)
    try:
        with ray_session(args.address):
            run_sweep(out, trials, resources, args.max_concurrent, args.max_failures)
    except ScaleError as exc:  # Ray or its Tune part missing: the user's install to fix
        raise UsageError(str(exc)) from exc
    except KeyboardInterrupt:
        pass
    rows = write_results(out, trials, list(spec.grid))
    done = sum(r["status"] == "done" for r in rows)
    print(f"{done} of {len(rows)} trials finished; {out / 'results.csv'}, "
          f"{out / 'results.png'}")
    if done < len(rows):
        print("run the same command again to resume the unfinished trials", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
