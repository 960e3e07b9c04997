"""The default command ends with the deployable artefact (``policy.onnx``, the blend in the
graph) in its run folder, and its wall-time budget stops a run cleanly with the artefact written."""

from __future__ import annotations

import json
from pathlib import Path

import onnx
import pytest

from ballplate.deploy.policy import default_policy_path
from ballplate.training.checkpoint import load_checkpoint
from ballplate.training.evaluate import main as eval_main
from ballplate.training.train import main as train_main

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--total-env-steps", "400", "--learning-starts", "200", "--num-envs", "2",
        "--hidden-sizes", "32,32", "--batch-size", "64", "--buffer-size", "5000", "--no-compile",
        "--precision", "float32", "--curriculum-steps", "0", "--log-interval-steps", "100",
        "--checkpoint-interval-steps", "0"]
"""The default config made tiny: a few seconds of training, the same policy form."""


def _metadata(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


def test_the_default_command_ends_with_a_deployable_blend(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture) -> None:
    code = train_main(["--config", str(ROOT / "training/configs/default.toml"), "--rig", "rig",
                       "--runs-dir", str(tmp_path), "--seeds", "5", *TINY,
                       "--eval-interval-steps", "200", "--eval-episodes", "1",
                       "--eval-scenarios", "edge"])
    assert code == 0
    policy = tmp_path / "default" / "policy.onnx"
    meta = _metadata(policy)
    blend = json.loads(meta["lqr_residual"])
    assert blend["mode"] == "blend"
    assert (blend["gate_radius_m"], blend["gate_speed_mps"]) == (0.15, 10.0)
    assert meta["rig_name"] == "rig" and json.loads(meta["train_seed"]) == 5
    chosen = load_checkpoint(tmp_path / "default_s5" / "best_model.pth")["policy"]
    assert json.loads(meta["train_wall_s"]) == chosen["train_wall_s"] > 0
    assert meta["train_precision"] == "float32" and meta["train_cpu"] == chosen["cpu"]
    assert f"policy: {policy}" in capsys.readouterr().out
    code = eval_main(["--policy", str(policy), "--scenarios", "nominal", "--episodes", "1",
                      "--no-progress", "--no-figures", "--out", str(tmp_path / "eval")])
    assert code == 0


def test_the_wall_budget_stops_a_run_with_the_artefact_written(tmp_path: Path) -> None:
    code = train_main(["--config", str(ROOT / "training/configs/default.toml"),
                       "--runs-dir", str(tmp_path), "--run-name", "budget", "--seeds", "", *TINY,
                       "--total-env-steps", "10000000", "--max-wall-s", "3",
                       "--eval-interval-steps", "0"])
    assert code == 0
    run = tmp_path / "budget"
    meta = _metadata(run / "policy.onnx")
    steps = json.loads(meta["train_env_steps"])
    assert 0 < steps < 10_000_000  # the budget stopped it, not the step count
    final = load_checkpoint(run / "final_model.pth")["policy"]
    assert final["env_step"] == steps and json.loads(meta["train_wall_s"]) == final["train_wall_s"]
    assert (run / "checkpoint.pth").is_file()


def test_default_names_the_shipped_policy_of_each_rig() -> None:
    assert default_policy_path() == default_policy_path("rig") == default_policy_path("default")
    assert default_policy_path().name == "default.onnx" and default_policy_path().is_file()
    assert default_policy_path("moab") == default_policy_path().parent / "moab.onnx"
    with pytest.raises(ValueError, match="no shipped policy"):
        default_policy_path("plates/mine.toml")
