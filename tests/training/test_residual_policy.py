"""Observation contract v2 and the residual policy on top of the LQR: the memory integrates as
the LQR does, the graph computes the LQR exactly, the gate hands a ball at rest to the LQR alone,
and the exported model (v2 metadata) acts as the torch policy does through OnnxPolicy."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from ballplate.controllers import make_controller
from ballplate.deploy.policy import OnnxPolicy, PolicyMismatchError
from ballplate.observation import CONTRACT_V2, OBS2_NAMES, ObservationMemory
from ballplate.sim.env import BallPlateEnv
from ballplate.sim.scenarios import make_scenarios
from ballplate.training.checkpoint import load_checkpoint, save_checkpoint
from ballplate.training.export import export_policy
from ballplate.training.policy import load_checkpoint_policy
from ballplate.training.symmetry import mirror_group
from ballplate.training.train import Trainer, resolve_device
from tests.training.conftest import tiny_config

RESIDUAL = dict(env_preset="rig", obs_contract=CONTRACT_V2, lqr_residual=True,
                mirror_augmentation=True, symmetric_policy=True)


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    cfg = tiny_config(runs, run_name="residual", **RESIDUAL)
    trainer = Trainer(cfg, runs / cfg.run_name)
    assert trainer.run() == 0
    return runs / cfg.run_name


def _scaled_checkpoint(run, tmp_path, factor):
    """The run's actor with a random output layer of this scale (0: no residual; large: a
    saturated one). The run's own output layer is near zero: the residual starts at zero."""
    payload = load_checkpoint(run / "best_model.pth")
    last = max(k for k in payload["actor"] if k.startswith("net.") and k.endswith(".weight"))
    bias = last.replace("weight", "bias")
    gen = torch.Generator().manual_seed(7)
    for key in (last, bias):
        w = payload["actor"][key]
        payload["actor"][key] = torch.randn(w.shape, generator=gen) * (0.05 * factor)
    return save_checkpoint(tmp_path / f"scaled_{factor}.pth", payload)


def _episodes(controller, reference=None, sets=("hard", "randomized"), n=3):
    """Run ``controller`` (and ``reference`` on the same observations); yield action pairs."""
    for name in sets:
        scenarios = make_scenarios(name, n, seed=4)
        env = BallPlateEnv(config=scenarios.config)
        try:
            for sc in scenarios:
                obs, _ = env.reset(seed=sc.seed, options=sc.options)
                controller.reset()
                if reference is not None:
                    reference.reset()
                for _ in range(200):
                    a = controller.act(obs)
                    b = reference.act(obs) if reference is not None else a
                    yield obs, a, b
                    obs, _, term, trunc, _ = env.step(a)
                    if term or trunc:
                        break
        finally:
            env.close()


def test_memory_integrates_as_the_lqr_does():
    lqr = make_controller("lqr")
    memory = ObservationMemory(0.02, lqr.config.integral_zone_m, lqr.config.integral_limit_ms,
                               lqr.config.tilt_limit_rad)
    scenarios = make_scenarios("randomized", 2, seed=1)
    env = BallPlateEnv(config=scenarios.config)
    nonzero = 0
    try:
        for sc in scenarios:
            obs, _ = env.reset(seed=sc.seed, options=sc.options)
            lqr.reset()
            memory.reset()
            previous = obs[6:8].copy()
            for _ in range(300):
                ext = memory.extend(obs)
                # The LQR's memory before it acts on this observation.
                np.testing.assert_allclose(ext[10:12], lqr._integral, atol=1e-7)
                np.testing.assert_allclose(ext[8:10], previous, atol=0)
                nonzero += bool(np.any(ext[10:12] != 0))
                previous = obs[6:8].copy()
                obs, _, term, trunc, _ = env.step(lqr.act(obs))
                if term or trunc:
                    break
    finally:
        env.close()
    assert nonzero > 100


def test_a_zero_residual_is_the_lqr(residual_run, tmp_path):
    policy = load_checkpoint_policy(_scaled_checkpoint(residual_run, tmp_path, 0.0))
    pairs = list(_episodes(policy, make_controller("lqr")))
    worst = max(float(np.max(np.abs(a - b))) for _, a, b in pairs)
    assert len(pairs) > 500 and worst < 1e-6


def test_the_gate_leaves_a_ball_at_rest_to_the_lqr(residual_run, tmp_path):
    policy = load_checkpoint_policy(_scaled_checkpoint(residual_run, tmp_path, 5.0))
    actor = policy.actor
    at_rest = torch.zeros((1, 12))
    at_rest[0, 2] = 0.02  # the ball centre one radius above the level plate's centre
    with torch.inference_mode():
        assert torch.equal(actor(at_rest), torch.zeros((1, 2)))
        lqr, gate = actor.base(at_rest)
        assert float(gate) == 0.0
        # Away from rest the saturated residual moves the action by up to its bound.
        moving = at_rest.clone()
        moving[0, 0], moving[0, 1], moving[0, 3], moving[0, 4] = 0.1, 0.04, 0.3, -0.2
        lqr, gate = actor.base(moving)
        assert float(gate) == 1.0
        images = moving.unsqueeze(-2) * actor.mirror_obs
        mean, _ = actor.net(images / actor.obs_scale).chunk(2, dim=-1)
        learned = (torch.tanh(mean) * actor.mirror_action).mean(dim=-2) * actor.action_bound
        assert float(torch.max(torch.abs(learned))) > 1e-4
        torch.testing.assert_close(actor(moving), lqr + learned, atol=1e-7, rtol=0)
        # Half-way in (d = 1.4 cm at rest: gate 0.5) half the residual.
        half = at_rest.clone()
        half[0, 0] = 0.02 / 2**0.5
        lqr, gate = actor.base(half)
        assert float(gate) == pytest.approx(0.5, abs=1e-5)


def test_the_symmetric_residual_policy_is_mirror_equivariant(residual_run, tmp_path):
    actor = load_checkpoint_policy(_scaled_checkpoint(residual_run, tmp_path, 30.0)).actor
    obs_signs, action_signs = mirror_group(12)
    obs = torch.randn((64, 12)) * torch.tensor([0.05] * 3 + [0.2] * 3 + [0.05] * 4 + [0.01] * 2)
    with torch.inference_mode():
        base = actor(obs)
        for g in range(4):
            torch.testing.assert_close(actor(obs * obs_signs[g]), base * action_signs[g],
                                       atol=1e-6, rtol=0)


def test_export_v2_metadata_and_stateful_runner_match_torch(residual_run, tmp_path):
    checkpoint = _scaled_checkpoint(residual_run, tmp_path, 30.0)
    out = tmp_path / "residual.onnx"
    result = export_policy(checkpoint, out)
    meta = result["metadata"]
    assert meta["obs_contract"] == CONTRACT_V2
    assert json.loads(meta["obs_names"]) == list(OBS2_NAMES)
    assert json.loads(meta["obs_dim"]) == 12
    assert json.loads(meta["obs_memory"])["period_s"] == pytest.approx(0.02)
    residual = json.loads(meta["lqr_residual"])
    np.testing.assert_allclose(residual["gain"], make_controller("lqr").K, rtol=1e-12)
    assert json.loads(meta["train_wall_s"]) > 0 and json.loads(meta["train_seed"]) == 3
    onnx_policy = OnnxPolicy(out)
    assert onnx_policy.input_dim == 12
    torch_policy = load_checkpoint_policy(checkpoint)
    pairs = list(_episodes(onnx_policy, torch_policy, n=2))
    worst = max(float(np.max(np.abs(a - b))) for _, a, b in pairs)
    assert worst < 1e-5
    # The residual does act: the policy is not the LQR.
    lqr_pairs = list(_episodes(load_checkpoint_policy(checkpoint), make_controller("lqr"),
                               sets=("hard",), n=1))
    assert max(float(np.max(np.abs(a - b))) for _, a, b in lqr_pairs) > 1e-3
    with pytest.raises(PolicyMismatchError, match="shape"):
        onnx_policy.act(np.zeros(12, dtype=np.float32))


def test_residual_needs_contract_v2(tmp_path):
    with pytest.raises(ValueError, match="obs_contract"):
        tiny_config(tmp_path, lqr_residual=True)


def test_device_auto_picks_cuda_only_when_there_is_one():
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto") == expected
    assert resolve_device("cpu") == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA"):
            resolve_device("cuda")


@pytest.mark.skipif(not torch.cuda.is_available(),
                    reason="needs a CUDA device (torch.cuda.is_available() is False here)")
def test_a_residual_run_trains_on_cuda(tmp_path):
    cfg = tiny_config(tmp_path, run_name="cuda", device="auto", compile=True, **RESIDUAL)
    trainer = Trainer(cfg, tmp_path / "cuda")
    assert trainer.device == "cuda" and trainer.buffer.obs.is_cuda
    # precision "auto" picks bf16 only on a CPU with native support, never on CUDA.
    assert trainer.precision.precision == "float32" and "CUDA" in trainer.precision.reason
    assert trainer.run() == 0
    saved = json.loads((tmp_path / "cuda" / "config.json").read_text())
    assert saved["resolved"]["device"] == "cuda"
    policy = load_checkpoint_policy(tmp_path / "cuda" / "final_model.pth")
    assert next(policy.actor.parameters()).device.type == "cpu"


def test_one_command_trains_several_seeds_and_keeps_the_best(tmp_path):
    from ballplate.training.train import main

    code = main(["--env-preset", "nominal", "--num-envs", "2", "--total-env-steps", "300",
                 "--learning-starts", "150", "--buffer-size", "2000", "--batch-size", "32",
                 "--hidden-sizes", "16,16", "--no-compile", "--eval-interval-steps", "300",
                 "--eval-episodes", "1", "--eval-scenarios", "nominal",
                 "--checkpoint-interval-steps", "0", "--curriculum-steps", "0",
                 "--runs-dir", str(tmp_path), "--run-name", "multi", "--seeds", "4,5"])
    assert code == 0
    summary = json.loads((tmp_path / "multi" / "seeds.json").read_text())
    assert [o["seed"] for o in summary["seeds"]] == [4, 5]
    assert all(o["exit"] == 0 and o["eval_score"] is not None for o in summary["seeds"])
    best = load_checkpoint(tmp_path / "multi" / "best_model.pth")["policy"]
    assert best["seed"] == summary["best_seed"]
    assert best["train_wall_s"] >= best["chosen_at_wall_s"] > 0
    for seed in (4, 5):
        assert (tmp_path / f"multi_s{seed}" / "final_model.pth").exists()


def test_the_blend_is_the_lqr_at_rest_and_the_learned_policy_away_from_it(tmp_path):
    cfg = tiny_config(tmp_path, run_name="blend", env_preset="rig", obs_contract=CONTRACT_V2,
                      lqr_blend=True, symmetric_policy=True, total_env_steps=200,
                      learning_starts=100, env_kwargs={"action_bound_rad": 0.03})
    trainer = Trainer(cfg, tmp_path / "blend")
    assert trainer.run() == 0
    policy = load_checkpoint_policy(tmp_path / "blend" / "final_model.pth")
    actor = policy.actor
    assert actor.blend and actor.output_bound == pytest.approx(0.04)
    assert actor.action_bound == pytest.approx(0.03)
    with torch.inference_mode():
        at_rest = torch.zeros((1, 12))
        at_rest[0, 2] = 0.02
        lqr, gate = actor.base(at_rest)
        assert float(gate) == 0.0 and torch.equal(actor(at_rest), lqr)
        far = at_rest.clone()
        far[0, 0], far[0, 3] = 0.12, 0.3
        lqr, gate = actor.base(far)
        plain_images = far.unsqueeze(-2) * actor.mirror_obs
        mean, _ = actor.net(plain_images / actor.obs_scale).chunk(2, dim=-1)
        plain = (torch.tanh(mean) * actor.mirror_action).mean(dim=-2) * actor.action_bound
        assert float(gate) == 1.0
        torch.testing.assert_close(actor(far), plain, atol=1e-7, rtol=0)
    out = tmp_path / "blend.onnx"
    meta = export_policy(tmp_path / "blend" / "final_model.pth", out)["metadata"]
    assert json.loads(meta["lqr_residual"])["mode"] == "blend"
    assert float(meta["action_bound_rad"]) == pytest.approx(0.04)
    pairs = list(_episodes(OnnxPolicy(out), policy, n=1))
    assert max(float(np.max(np.abs(a - b))) for _, a, b in pairs) < 1e-5


def test_an_exported_v1_policy_wraps_into_the_blend(sharp_v1_onnx, tmp_path):
    from ballplate.training.residual import main as residual_main

    out = tmp_path / "blend.pth"
    assert residual_main([str(sharp_v1_onnx), "-o", str(out), "--train-wall-s", "12"]) == 0
    blend = load_checkpoint_policy(out)
    assert blend.info["train_wall_s"] == 12
    v1 = OnnxPolicy(sharp_v1_onnx)
    rng = np.random.default_rng(1)
    for _ in range(50):
        obs = (rng.uniform(-1, 1, 8) * [0.1, 0.1, 0.02, 0.3, 0.3, 0.01, 0.1, 0.1]).astype(
            np.float32)
        obs[0] = 0.1  # 10 cm from the centre: the gate is open
        blend.reset()
        np.testing.assert_allclose(blend.act(obs), v1.act(obs), atol=1e-6)
    at_rest = np.zeros(8, dtype=np.float32)
    at_rest[2] = 0.02
    blend.reset()
    lqr = make_controller("lqr")
    np.testing.assert_allclose(blend.act(at_rest), lqr.act(at_rest), atol=1e-7)
    assert residual_main([str(tmp_path / "missing.onnx"), "-o", str(out)]) == 2


@pytest.fixture
def sharp_v1_onnx(tiny_run, tmp_path):
    payload = load_checkpoint(tiny_run / "best_model.pth")
    last = max(k for k in payload["actor"] if k.endswith(".weight"))
    payload["actor"][last] = payload["actor"][last] * 40.0
    payload["policy"]["mirror_symmetric"] = True
    path = save_checkpoint(tmp_path / "v1.pth", payload)
    export_policy(path, tmp_path / "v1.onnx")
    return tmp_path / "v1.onnx"
