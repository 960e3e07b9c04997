"""The ONNX policy runner: loads models, checks signature and metadata, acts, never needs torch.

The models here are built with ``onnx.helper`` (a linear policy with the exporter's metadata), so
the runner is tested on the deploy side alone; the exporter's own output is tested in
``tests/training/test_export_parity.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from ballplate.deploy.policy import (
    OnnxPolicy,
    PolicyCorruptError,
    PolicyMismatchError,
    PolicyNotFoundError,
    default_policy_path,
)
from ballplate.observation import OBS_NAMES, OBS_UNITS

REPO = Path(__file__).resolve().parents[2]
BOUND = 0.1


def _metadata(**changes: str) -> dict[str, str]:
    meta = {"ballplate_format": "ballplate-policy/1", "obs_names": json.dumps(list(OBS_NAMES)),
            "obs_units": json.dumps(list(OBS_UNITS)), "action_bound_rad": "0.1",
            "control_period_s": "0.02", "env_preset": "rig", "env_id": "BallPlate-v0"}
    meta.update(changes)
    return {k: v for k, v in meta.items() if v is not None}


def _linear_model(path: Path, weight: np.ndarray, obs_width: int = 8, act_width: int = 2,
                  input_name: str = "obs", **meta: str) -> Path:
    """action = clip(obs @ W, ±BOUND), as float32 [batch, obs_width] -> [batch, act_width]."""
    w = numpy_helper.from_array(weight.astype(np.float32), "W")
    lo = numpy_helper.from_array(np.array(-BOUND, np.float32), "lo")
    hi = numpy_helper.from_array(np.array(BOUND, np.float32), "hi")
    graph = helper.make_graph(
        [helper.make_node("MatMul", [input_name, "W"], ["raw"]),
         helper.make_node("Clip", ["raw", "lo", "hi"], ["action"])],
        "linear_policy",
        [helper.make_tensor_value_info(input_name, TensorProto.FLOAT, ["batch", obs_width])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", act_width])],
        initializer=[w, lo, hi])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for key, value in _metadata(**meta).items():
        model.metadata_props.add(key=key, value=value)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


@pytest.fixture()
def weight() -> np.ndarray:
    return np.random.default_rng(0).normal(0, 0.5, (8, 2))


def test_acts_like_the_graph_and_clips_to_the_bound(tmp_path, weight):
    policy = OnnxPolicy(_linear_model(tmp_path / "p.onnx", weight))
    policy.reset()
    rng = np.random.default_rng(1)
    for _ in range(50):
        obs = rng.normal(0, 0.3, 8).astype(np.float32)
        action = policy.act(obs)
        assert action.shape == (2,) and action.dtype == np.float32
        np.testing.assert_allclose(action, np.clip(obs @ weight, -BOUND, BOUND), atol=1e-6)
    batch = rng.normal(0, 0.3, (5, 8)).astype(np.float32)
    np.testing.assert_allclose(policy.act_batch(batch), np.clip(batch @ weight, -BOUND, BOUND),
                               atol=1e-6)
    assert policy.action_bound_rad == BOUND and policy.control_period_s == 0.02
    assert policy.obs_names == OBS_NAMES


def test_each_call_returns_a_fresh_array(tmp_path, weight):
    policy = OnnxPolicy(_linear_model(tmp_path / "p.onnx", weight))
    first = policy.act(np.full(8, 0.1, np.float32))
    kept = first.copy()
    policy.act(np.full(8, -0.1, np.float32))
    np.testing.assert_array_equal(first, kept)


def test_expectations_that_match_pass_and_others_name_the_key(tmp_path, weight):
    path = _linear_model(tmp_path / "p.onnx", weight)
    OnnxPolicy(path, expect={"control_period_s": 0.02, "action_bound_rad": 0.1,
                             "env_preset": "rig", "obs_names": list(OBS_NAMES)})
    with pytest.raises(PolicyMismatchError, match=r"control_period_s is 0.02, expected 0.01"):
        OnnxPolicy(path, expect={"control_period_s": 0.01})
    with pytest.raises(PolicyMismatchError, match="env_preset"):
        OnnxPolicy(path, expect={"env_preset": "seed"})
    with pytest.raises(PolicyMismatchError, match="lacks 'estimator'"):
        OnnxPolicy(path, expect={"estimator": "{}"})


def test_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(PolicyNotFoundError, match="does not exist"):
        OnnxPolicy(tmp_path / "absent.onnx")


@pytest.mark.parametrize("content", [b"", b"\x00\x01garbage" * 10, b"not onnx"])
def test_corrupt_model_is_a_clear_error(tmp_path, content):
    path = tmp_path / "bad.onnx"
    path.write_bytes(content)
    with pytest.raises(PolicyCorruptError, match="not a loadable ONNX model"):
        OnnxPolicy(path)


def test_truncated_model_is_a_clear_error(tmp_path, weight):
    data = _linear_model(tmp_path / "p.onnx", weight).read_bytes()
    path = tmp_path / "cut.onnx"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyCorruptError):
        OnnxPolicy(path)


def test_wrong_input_width_is_rejected(tmp_path):
    path = _linear_model(tmp_path / "p6.onnx", np.zeros((6, 2)), obs_width=6)
    with pytest.raises(PolicyMismatchError, match=r"'obs' float32 \[batch, 8\]"):
        OnnxPolicy(path)


def test_wrong_output_width_is_rejected(tmp_path):
    path = _linear_model(tmp_path / "p3.onnx", np.zeros((8, 3)), act_width=3)
    with pytest.raises(PolicyMismatchError, match=r"'action' float32 \[batch, 2\]"):
        OnnxPolicy(path)


def test_wrong_input_name_is_rejected(tmp_path, weight):
    path = _linear_model(tmp_path / "pn.onnx", weight, input_name="state")
    with pytest.raises(PolicyMismatchError, match="input named 'obs'"):
        OnnxPolicy(path)


def test_a_model_without_ballplate_metadata_is_rejected(tmp_path, weight):
    path = _linear_model(tmp_path / "pm.onnx", weight, ballplate_format=None)
    with pytest.raises(PolicyMismatchError, match="ballplate_format"):
        OnnxPolicy(path)


def test_a_model_trained_on_other_observations_is_rejected(tmp_path, weight):
    names = json.dumps(["y", "x", "z", "vy", "vx", "vz", "theta_y", "theta_x"])
    path = _linear_model(tmp_path / "po.onnx", weight, obs_names=names)
    with pytest.raises(PolicyMismatchError, match="obs_names"):
        OnnxPolicy(path)


@pytest.mark.parametrize("shape", [(7,), (9,), (1, 8), (2, 4)])
def test_wrong_observation_shape_at_call_is_a_clear_error(tmp_path, weight, shape):
    policy = OnnxPolicy(_linear_model(tmp_path / "p.onnx", weight))
    with pytest.raises(PolicyMismatchError, match=r"shape \(8,\)"):
        policy.act(np.zeros(shape, np.float32))


def test_runner_imports_neither_torch_nor_pybullet(tmp_path, weight):
    path = _linear_model(tmp_path / "p.onnx", weight)
    code = ("import sys, numpy as np; from deploy.policy import OnnxPolicy; "
            f"p = OnnxPolicy({str(path)!r}); p.act(np.zeros(8, np.float32)); "
            "bad = [m for m in ('torch', 'pybullet', 'training') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_shipped_default_policy_loads_and_acts():
    path = default_policy_path()
    assert path == REPO / "deploy" / "policies" / "default.onnx"
    if not path.exists():
        pytest.fail(f"the default policy {path} is not shipped")
    # Contract v2 (the LQR blend): the runner extends the loop's 8 values itself.
    policy = OnnxPolicy(path, expect={"obs_contract": "ballplate-obs/2",
                                      "obs_names": list(OBS_NAMES) + ["prev_theta_x",
                                                                      "prev_theta_y", "int_x",
                                                                      "int_y"],
                                      "env_preset": "rig"})
    action = policy.act(np.zeros(8, np.float32))
    assert np.all(np.abs(action) <= policy.action_bound_rad)
    assert float(policy.metadata["train_wall_s"]) > 0
