"""``ballplate-sweep``: trials on a local Ray, results files, and resume after a killed sweep."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ballplate.training.sweep import main, parse_assignment, split_values, train_command

from .._ray import local_ray as _local_ray

local_ray = pytest.fixture(scope="module")(_local_ray)

SHIPPED_CONFIG = Path(__file__).resolve().parents[2] / "training" / "configs" / "default.toml"

TINY = {"env_preset": "nominal", "num_envs": 2, "total_env_steps": 400, "learning_starts": 200,
        "buffer_size": 5000, "batch_size": 64, "hidden_sizes": [32, 32], "compile": False,
        "eval_interval_steps": 0, "log_interval_steps": 100, "checkpoint_interval_steps": 0,
        "curriculum_steps": 0, "eval_scenarios": "nominal", "eval_episodes": 2}


def _config(tmp_path: Path, **changes) -> str:
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps({**TINY, **changes}))
    return str(path)


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_grid_values_and_keys_parse() -> None:
    assert split_values('[64,64],[128,128]') == ["[64,64]", "[128,128]"]
    assert parse_assignment("utd-ratio=0.5,1", many=True) == ("utd_ratio", [0.5, 1])
    assert parse_assignment("env_kwargs.reward.precision_bonus=0,1", many=True) == (
        "env_kwargs.reward.precision_bonus", [0, 1])
    assert parse_assignment("eval_scenarios=edge", many=False) == ("eval_scenarios", ["edge"])


def test_an_attempt_resumes_a_checkpoint_or_starts_clean(tmp_path) -> None:
    """What a trial's attempt (a Ray retry too) runs: ``--resume`` when an earlier attempt left a
    checkpoint; otherwise a clean start, without the rows and models of the attempt that died
    before its first checkpoint (docs/scale.md)."""
    run = tmp_path / "s0"
    (run / "tensorboard").mkdir(parents=True)
    for name in ("metrics.csv", "best_model.pth", "final_model.pth", "curves.png", "train.log"):
        (run / name).write_text("from the attempt that died")
    command = train_command(run)
    assert command[-2:] == ["--config", str(run / "trial_config.json")]
    assert sorted(p.name for p in run.iterdir()) == ["train.log"]  # every attempt's output
    (run / "checkpoint.pth").write_bytes(b"")
    (run / "metrics.csv").write_text("rows up to the checkpoint")
    assert train_command(run)[-2:] == ["--resume", str(run)]
    assert (run / "metrics.csv").is_file()


def test_bad_sweeps_are_refused_before_ray_starts(tmp_path, capsys) -> None:
    config = _config(tmp_path)
    for argv, message in [
        (["--grid", "no_such_field=1,2"], "unknown SACConfig field 'no_such_field'"),
        (["--grid", "batch_size=64,0"], "batch_size must be a positive integer"),
        (["--grid", "utd_ratio"], "expected KEY=VALUE"),
        (["--seeds", "0,x"], "--seeds must be integers"),
        (["--set", "seed=3"], "seed is set by the sweep"),
        (["--grid", "seeds=[0],[1]"], "seeds is set by the sweep"),
        # an env_kwargs entry the environment does not know: found before Ray, not by a trial
        (["--grid", "env_kwargs.no_such=1,2"], "unknown environment option 'no_such'"),
        (["--grid", "env_kwargs.reward.no_such=1,2"], "unknown reward option(s) ['no_such']"),
    ]:
        assert main(["--config", config, "--out", str(tmp_path / "bad"), *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "bad").exists()


def test_two_trial_sweep_on_a_local_ray(local_ray, tmp_path, capsys) -> None:
    from ballplate.sim.evaluate import evaluate
    from ballplate.training.policy import load_checkpoint_policy

    out = tmp_path / "sweep"
    assert main(["--config", _config(tmp_path), "--seeds", "3", "--grid", "utd_ratio=0.5,1.0",
                 "--set", "env_kwargs.reward.precision_bonus=0.5", "--out", str(out)]) == 0
    rows = _rows(out)
    assert [(r["trial"], r["utd_ratio"], r["seed"], r["status"]) for r in rows] == [
        ("utd_ratio=0.5_s3", "0.5", "3", "done"), ("utd_ratio=1.0_s3", "1.0", "3", "done")]
    for row in rows:
        run = out / "trials" / row["trial"]
        config = json.loads((run / "config.json").read_text())
        assert config["utd_ratio"] == float(row["utd_ratio"]) and config["seed"] == 3
        assert config["env_kwargs"] == {"reward": {"precision_bonus": 0.5}}
        with open(run / "metrics.csv", newline="") as f:
            metrics = list(csv.DictReader(f))
        assert int(metrics[-1]["env_step"]) == 400 == int(row["env_steps"])
        updates = int(metrics[-1]["updates"])
        # the grid value really trained: updates = utd_ratio x the steps after learning_starts
        assert abs(updates - 200 * config["utd_ratio"]) <= 2
        assert (run / "curves.png").stat().st_size > 1000
        assert Path(row["best_model"]) == run / "best_model.pth"
        # held-out success is the best model's success on the config's held-out episodes
        again = evaluate(load_checkpoint_policy(row["best_model"]), "nominal", episodes=2,
                         seed=config["eval_seed"], preset="nominal", progress=False)
        assert float(row["held_out_success"]) == again.success_rate
        assert float(row["held_out_return"]) == pytest.approx(again.return_mean, rel=1e-9)
        assert float(row["wall_s"]) > 0
    assert (out / "results.png").stat().st_size > 1000
    assert "2 of 2 trials finished" in capsys.readouterr().out


@pytest.mark.slow
def test_a_killed_sweep_resumes_without_redoing_finished_trials(local_ray, tmp_path) -> None:
    out = tmp_path / "sweep"
    config = _config(tmp_path, total_env_steps=1200, checkpoint_interval_steps=200)
    argv = ["--config", config, "--seeds", "0,1", "--max-concurrent", "1", "--out", str(out)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    first, second = out / "trials" / "s0", out / "trials" / "s1"
    with open(tmp_path / "first.log", "w") as log:
        sweep = subprocess.Popen([sys.executable, "-m", "ballplate.training.sweep", *argv,
                                  "--address", local_ray], stdout=log,
                                 stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + 400
        while not ((first / "result.json").is_file() and (second / "checkpoint.pth").is_file()):
            assert sweep.poll() is None, (tmp_path / "first.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the first sweep made no progress"
            time.sleep(0.5)
        sweep.send_signal(signal.SIGKILL)  # a real interruption: the sweep's process is gone
        sweep.wait()
    assert not (second / "result.json").exists()
    finished = {name: _digest(first / name) for name in ("result.json", "metrics.csv",
                                                         "best_model.pth")}

    assert main([*argv, "--address", local_ray]) == 0
    assert {name: _digest(first / name) for name in finished} == finished  # not trained again
    assert (first / "train.log").read_text().count("$ ") == 1
    second_log = (second / "train.log").read_text()
    assert f"--resume {second}" in second_log and "resuming" in second_log
    rows = _rows(out)
    assert [(r["trial"], r["status"], r["env_steps"]) for r in rows] == [
        ("s0", "done", "1200"), ("s1", "done", "1200")]


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds the worker in /proc")
def test_a_lost_trial_process_is_retried_from_its_checkpoint(local_ray, tmp_path) -> None:
    """The trial's Ray worker dies (as with a lost node): the trainer checkpoints on the
    SIGTERM it gets, and Tune's retry continues it with --resume."""
    out = tmp_path / "sweep"
    config = _config(tmp_path, total_env_steps=2000, checkpoint_interval_steps=0)
    run = out / "trials" / "s0"
    killed: list[int] = []

    def kill_the_trial_worker() -> None:
        deadline = time.monotonic() + 400
        while time.monotonic() < deadline:
            rows = (run / "metrics.csv").read_text().splitlines() if (
                run / "metrics.csv").is_file() else []
            if len(rows) > 3 and (run / "trainer.pid").is_file():
                trainer = int((run / "trainer.pid").read_text().split()[1])
                state, ppid = Path(f"/proc/{trainer}/stat").read_text().split(")")[1].split()[:2]
                if state != "Z":  # still training, not done
                    os.kill(int(ppid), signal.SIGKILL)
                    killed.append(int(ppid))
                return
            time.sleep(0.3)

    import threading

    killer = threading.Thread(target=kill_the_trial_worker, daemon=True)
    killer.start()
    assert main(["--config", config, "--seeds", "0", "--out", str(out)]) == 0
    killer.join()
    assert killed, "the trainer finished before its trial's worker could be killed"
    log = (run / "train.log").read_text()
    assert "interrupted at step" in log and f"--resume {run}" in log
    step = int(log.split("interrupted at step ")[1].split(":")[0])
    assert f"resuming {run} at step {step}" in log and 0 < step < 2000
    assert _rows(out)[0]["status"] == "done" and _rows(out)[0]["env_steps"] == "2000"


@pytest.mark.slow
def test_the_shipped_config_sweeps_two_seeds_and_resumes_after_an_interruption(
        local_ray, tmp_path) -> None:
    """Issue 21 item 1: each trial trains one seed (not the config's ``seeds = [0, 1, 2]``), a
    trial without periodic evaluation still gives its row, and a killed sweep resumes."""
    out = tmp_path / "sweep"
    argv = ["--config", str(SHIPPED_CONFIG), "--seeds", "0,1", "--max-concurrent", "1",
            # tiny: about 100 updates a trial (bf16 updates are slow on a CPU without AMX)
            "--set", "total_env_steps=400", "--set", "learning_starts=300",
            "--set", "eval_interval_steps=0", "--set", "checkpoint_interval_steps=100",
            "--set", "log_interval_steps=100", "--set", "eval_episodes=2",
            "--address", local_ray, "--out", str(out)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    first, second = out / "trials" / "s0", out / "trials" / "s1"
    with open(tmp_path / "first.log", "w") as log:
        sweep = subprocess.Popen([sys.executable, "-m", "ballplate.training.sweep", *argv],
                                 stdout=log, stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + 900
        while not ((first / "result.json").is_file() and (second / "checkpoint.pth").is_file()):
            assert sweep.poll() is None, (tmp_path / "first.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the first sweep made no progress"
            time.sleep(0.5)
        sweep.send_signal(signal.SIGKILL)
        sweep.wait()
    import tomllib

    shipped_seeds = tomllib.loads(SHIPPED_CONFIG.read_text())["seeds"]
    assert (f"the config's seeds {shipped_seeds} are not used"
            in (tmp_path / "first.log").read_text())
    assert not (second / "result.json").exists()
    finished = _digest(first / "best_model.pth")

    assert main(argv) == 0
    rows = _rows(out)
    assert [(r["trial"], r["seed"], r["status"], r["env_steps"]) for r in rows] == [
        ("s0", "0", "done", "400"), ("s1", "1", "done", "400")]
    for row in rows:
        run = out / "trials" / row["trial"]
        config = json.loads((run / "config.json").read_text())
        # one trainer with the trial's seed, in the trial's own folder; no seed-parallel runs
        assert config["seed"] == int(row["seed"]) and config["seeds"] == []
        assert config["compile"] is True and config["env_preset"] == "rig"
        assert 0.0 <= float(row["held_out_success"]) <= 1.0
    assert sorted(p.name for p in (out / "trials").iterdir()) == ["s0", "s1"]
    assert _digest(first / "best_model.pth") == finished  # not trained again
    second_log = (second / "train.log").read_text()
    assert f"--resume {second}" in second_log and "already holds a run" not in second_log
