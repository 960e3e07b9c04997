"""ONNX export: checker, signature, metadata, parity with the torch actor on random and recorded
observations, identical closed-loop outcomes on seeded episodes, and bad input."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
import torch

from ballplate.deploy.policy import OnnxPolicy
from ballplate.observation import OBS_NAMES, OBS_UNITS
from ballplate.training.checkpoint import CheckpointNotFoundError, load_checkpoint, save_checkpoint
from ballplate.training.export import PARITY_TOLERANCE, export_policy, main
from ballplate.training.policy import load_checkpoint_policy


@pytest.fixture(scope="module")
def sharp_checkpoint(tiny_run, tmp_path_factory):
    """The tiny run's actor with its output layer scaled up, so that actions span the whole
    bound (saturated and not) instead of sitting near zero as after 200 updates."""
    payload = load_checkpoint(tiny_run / "best_model.pth")
    last = max(k for k in payload["actor"] if k.endswith(".weight"))
    payload["actor"][last] = payload["actor"][last] * 40.0
    return save_checkpoint(tmp_path_factory.mktemp("sharp") / "sharp.pth", payload)


@pytest.fixture(scope="module")
def exported(sharp_checkpoint, tmp_path_factory):
    out = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    result = export_policy(sharp_checkpoint, out)
    return out, result


def test_model_passes_the_checker_with_the_contracted_signature(exported):
    path, result = exported
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    (inp,), (out,) = model.graph.input, model.graph.output
    assert inp.name == "obs" and out.name == "action"
    assert inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    assert [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim] == ["batch", 8]
    assert [d.dim_param or d.dim_value for d in out.type.tensor_type.shape.dim] == ["batch", 2]
    assert result["parity_max_abs_diff"] <= PARITY_TOLERANCE


def test_metadata_describes_observation_action_and_training(exported, tiny_run):
    path, _ = exported
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert json.loads(meta["obs_names"]) == list(OBS_NAMES)
    assert json.loads(meta["obs_units"]) == list(OBS_UNITS)
    assert float(meta["action_bound_rad"]) == 0.1
    assert float(meta["control_period_s"]) == 0.02
    assert meta["env_id"] == "ballplate/BallPlate-v0" and meta["env_preset"] == "nominal"
    trainer_policy = load_checkpoint(tiny_run / "best_model.pth")["policy"]
    assert meta["randomization_hash"] == trainer_policy["randomization_hash"]
    assert json.loads(meta["estimator"])["position_noise_m"] > 0
    for key in ("ballplate_version", "git_commit", "env_config_hash"):
        assert meta[key]


def test_parity_on_random_observations(exported, sharp_checkpoint):
    path, _ = exported
    torch_policy = load_checkpoint_policy(sharp_checkpoint)
    onnx_policy = OnnxPolicy(path)
    rng = np.random.default_rng(7)
    scale = np.asarray(torch_policy.info["obs_scale"], dtype=np.float32)
    obs = (rng.uniform(-1.5, 1.5, (2000, 8)) * scale).astype(np.float32)
    with torch.inference_mode():
        expected = torch_policy.actor(torch.from_numpy(obs)).numpy()
    got = onnx_policy.act_batch(obs)
    assert np.max(np.abs(got - expected)) <= PARITY_TOLERANCE
    # The actions really span the bound, saturated ones included.
    assert np.max(np.abs(expected)) > 0.099 and np.mean(np.abs(expected) < 0.09) > 0.05
    single = np.stack([onnx_policy.act(o) for o in obs[:200]])
    assert np.max(np.abs(single - expected[:200])) <= PARITY_TOLERANCE


def test_parity_on_recorded_observations_and_identical_closed_loop_outcomes(
        exported, sharp_checkpoint):
    from ballplate.sim.evaluate import evaluate

    path, _ = exported
    torch_policy = load_checkpoint_policy(sharp_checkpoint)
    onnx_policy = OnnxPolicy(path)

    class Recording:
        def __init__(self, inner):
            self.inner, self.seen = inner, []

        def reset(self):
            self.inner.reset()

        def act(self, obs):
            self.seen.append(np.array(obs, dtype=np.float32))
            return self.inner.act(obs)

    recorded = Recording(torch_policy)
    a = evaluate(recorded, "randomized", episodes=4, seed=11, preset="nominal", progress=False)
    b = evaluate(onnx_policy, "randomized", episodes=4, seed=11, preset="nominal",
                 progress=False)
    obs = np.stack(recorded.seen)
    assert len(obs) > 50
    with torch.inference_mode():
        expected = torch_policy.actor(torch.from_numpy(obs)).numpy()
    assert np.max(np.abs(onnx_policy.act_batch(obs) - expected)) <= PARITY_TOLERANCE
    for ra, rb in zip(a.episode_results, b.episode_results, strict=True):
        assert (ra.steps, ra.dropped, ra.success) == (rb.steps, rb.dropped, rb.success)
        assert ra.episode_return == pytest.approx(rb.episode_return, abs=1e-3)


def test_export_of_a_missing_checkpoint_fails_clearly(tmp_path, capsys):
    with pytest.raises(CheckpointNotFoundError):
        export_policy(tmp_path / "missing.pth", tmp_path / "out.onnx")
    assert main([str(tmp_path / "missing.pth"), "-o", str(tmp_path / "out.onnx")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "out.onnx").exists()


def test_export_cli_writes_the_model(sharp_checkpoint, tmp_path, capsys):
    out = tmp_path / "cli.onnx"
    assert main([str(sharp_checkpoint), "-o", str(out)]) == 0
    assert "parity" in capsys.readouterr().out
    OnnxPolicy(out, expect={"env_preset": "nominal", "control_period_s": 0.02})
