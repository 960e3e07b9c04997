"""Issue 16, files: no output through a symlink or into another user's folder, no header-only
partial files after a start-up failure."""

from __future__ import annotations

import os

import pytest

from ballplate.atomic import OutputPathError, open_append, prepare_output_dir
from ballplate.deploy.telemetry import TelemetryLog


def test_telemetry_never_writes_through_a_planted_symlink(tmp_path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    (out / "telemetry.csv.partial").symlink_to(victim)
    log = TelemetryLog(out / "telemetry.csv")
    log.write({"cycle": 0, "t_s": 0.0})
    log.close()
    assert victim.read_text() == "keep me"
    assert (out / "telemetry.csv").read_text().startswith("cycle,")


def test_telemetry_of_a_run_that_never_started_leaves_nothing(tmp_path) -> None:
    log = TelemetryLog(tmp_path / "telemetry.csv")
    log.discard()
    assert list(tmp_path.iterdir()) == []


def test_metrics_log_refuses_a_symlink(tmp_path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (tmp_path / "metrics.csv").symlink_to(victim)
    with pytest.raises(OutputPathError, match="symlink"):
        open_append(tmp_path / "metrics.csv")
    assert victim.read_text() == "keep me"


def test_trainer_metrics_csv_is_not_written_through_a_symlink(tmp_path) -> None:
    pytest.importorskip("torch")
    from ballplate.training.train import Trainer
    from tests.training.conftest import tiny_config

    cfg = tiny_config(tmp_path)
    run = tmp_path / cfg.run_name
    run.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (run / "metrics.csv").symlink_to(victim)
    trainer = Trainer(cfg, run)
    with pytest.raises(OutputPathError):
        trainer.log_row(1.0, 1.0)
    assert victim.read_text() == "keep me"


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make a folder of another user")
def test_a_folder_of_another_user_is_refused(tmp_path) -> None:
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chown(shared, 12345, 12345)
    with pytest.raises(OutputPathError, match="another user"):
        prepare_output_dir(shared)


def test_out_onto_a_file_or_into_proc_is_refused(tmp_path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputPathError, match="not a folder"):
        prepare_output_dir(f)
    with pytest.raises(OutputPathError):
        prepare_output_dir(f / "sub")
    with pytest.raises(OutputPathError):
        prepare_output_dir("/proc/ballplate-out")
    with pytest.raises(OutputPathError):
        prepare_output_dir("/proc/self")


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make a folder of another user")
def test_a_calibration_is_not_written_into_a_folder_of_another_user(tmp_path) -> None:
    from ballplate.calibration.errors import CalibrationFileError
    from ballplate.calibration.file import default_calibration, save_calibration

    shared = tmp_path / "shared"
    shared.mkdir()
    os.chown(shared, 12345, 12345)
    with pytest.raises(CalibrationFileError, match="another user"):
        save_calibration(default_calibration(), shared / "rig.json")
    assert list(shared.iterdir()) == []


def _symlinked_out(tmp_path, owner: int | None):
    """``tmp_path/shared/out`` -> ``tmp_path/runs/old`` (a run folder of ours with outputs in
    it), the link owned by ``owner`` (None: ours)."""
    target = tmp_path / "runs" / "old"
    target.mkdir(parents=True)
    (target / "telemetry.csv").write_text("keep me")
    (target / "summary.json").write_text("{}")
    shared = tmp_path / "shared"
    shared.mkdir()
    link = shared / "out"
    link.symlink_to(target)
    if owner is not None:
        os.lchown(link, owner, owner)
    return link, target


def test_a_symlink_of_our_own_to_our_folder_is_followed(tmp_path) -> None:
    link, target = _symlinked_out(tmp_path, owner=None)
    assert prepare_output_dir(link) == link
    assert prepare_output_dir(link / "sub") == link / "sub"
    assert (target / "sub").is_dir()


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make a symlink of another user")
def test_a_symlink_of_another_user_is_refused_by_every_command(tmp_path) -> None:
    """Issue 21 item 2: another user's link to a folder of ours, given as --out (or as a folder
    above it): one line, exit 2, and nothing written or created where it points."""
    import json
    import subprocess
    import sys

    link, target = _symlinked_out(tmp_path, owner=12345)
    with pytest.raises(OutputPathError, match="symlink of another user"):
        prepare_output_dir(link)
    with pytest.raises(OutputPathError, match="symlink of another user"):
        prepare_output_dir(link / "deeper" / "run")
    tiny = tmp_path / "tiny.json"
    tiny.write_text(json.dumps({"env_preset": "nominal", "num_envs": 1, "total_env_steps": 10,
                                "compile": False}))
    seeds = tmp_path / "seeds.json"  # several seeds: the seed-parallel launcher's folders
    seeds.write_text(json.dumps({"env_preset": "nominal", "num_envs": 1, "total_env_steps": 10,
                                 "compile": False, "seeds": [0, 1]}))
    (tmp_path / "w.bin").write_bytes(b"")
    commands = {
        "ballplate-deploy": ["ballplate.deploy.cli", "--policy", "pid", "--port", "x",
                             "--camera", "sim", "--world-state", str(tmp_path / "w.bin"),
                             "--calibration", "sim", "--duration", "0.1", "--out", str(link)],
        "ballplate-demo": ["ballplate.simulated.demo", "--episodes", "1", "--no-compare-sim",
                           "--out", str(link)],
        "ballplate-eval": ["ballplate.training.evaluate", "--policy", "pid", "--episodes", "1",
                           "--out", str(link)],
        "ballplate-train": ["ballplate.training.train", "--config", str(tiny),
                            "--runs-dir", str(link), "--run-name", "new"],
        "ballplate-train (seeds)": ["ballplate.training.train", "--config", str(seeds),
                                    "--runs-dir", str(link), "--run-name", "new"],
        "ballplate-calibrate": ["ballplate.calibration.cli", "default", "-o",
                                str(link / "rig.json")],
    }
    for name, args in commands.items():
        done = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 2, (name, done.stderr[-2000:])
        assert "symlink of another user" in done.stderr and "Traceback" not in done.stderr, (
            name, done.stderr)
        # (PyBullet's C code prints its build time on import, to stderr: not ballplate's line)
        lines = [line for line in done.stderr.strip().splitlines()
                 if not line.startswith("pybullet build time")]
        assert len(lines) == 1, (name, done.stderr)
        assert sorted(p.name for p in target.iterdir()) == ["summary.json", "telemetry.csv"], name
        assert (target / "telemetry.csv").read_text() == "keep me", name
