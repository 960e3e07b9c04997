"""One-observation policy latency: ONNX (the deploy runner) vs torch eager vs plain numpy.

    .venv/bin/python benchmarks/bench_inference.py [--model deploy/policies/default.onnx]

All three run the same weights (the ONNX model's initialisers) on one thread. Prints median and
p99 per call and the ratio to torch eager, measured in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _timings(fn, obs: np.ndarray, repeats: int) -> np.ndarray:
    for o in obs[:200]:
        fn(o)
    out = np.empty(repeats)
    for i in range(repeats):
        o = obs[i % len(obs)]
        t0 = time.perf_counter_ns()
        fn(o)
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3


def main(argv: list[str] | None = None) -> int:
    from deploy.policy import OnnxPolicy, default_policy_path

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(default_policy_path()))
    parser.add_argument("--repeats", type=int, default=20_000)
    args = parser.parse_args(argv)

    import onnx
    import onnxruntime as ort
    import torch
    from onnx import numpy_helper

    torch.set_num_threads(1)
    policy = OnnxPolicy(args.model)
    model = onnx.load(args.model)
    weights = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    # Rebuild the actor from the graph's own tensors: Gemm weights are [out, in].
    mats = [w for w in weights.values() if w.ndim == 2]
    biases = [w for w in weights.values() if w.ndim == 1 and w.shape[0] != 8]
    scale = next(w for w in weights.values() if w.ndim == 1 and w.shape[0] == 8)
    bound = policy.action_bound_rad
    if len(mats) != len(biases):
        raise SystemExit(f"unexpected graph initialisers: {[w.shape for w in weights.values()]}")

    def numpy_act(obs: np.ndarray) -> np.ndarray:
        x = obs / scale
        for w, b in zip(mats[:-1], biases[:-1], strict=True):
            x = np.maximum(w @ x + b, 0.0)
        mean = (mats[-1] @ x + biases[-1])[:2]
        return np.clip(np.tanh(mean) * bound, -bound, bound)

    layers: list[torch.nn.Module] = []
    for i, (w, b) in enumerate(zip(mats, biases, strict=True)):
        lin = torch.nn.Linear(w.shape[1], w.shape[0])
        lin.weight.data = torch.from_numpy(w.copy())
        lin.bias.data = torch.from_numpy(b.copy())
        layers += [lin] if i == len(mats) - 1 else [lin, torch.nn.ReLU()]
    net = torch.nn.Sequential(*layers).eval()
    scale_t = torch.from_numpy(scale.copy())

    def torch_act(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            mean = net(torch.from_numpy(obs) / scale_t)[:2]
            return (torch.tanh(mean) * bound).clamp(-bound, bound).numpy()

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(args.model, options, providers=["CPUExecutionProvider"])

    def ort_run(obs: np.ndarray) -> np.ndarray:
        return session.run(["action"], {"obs": obs[None]})[0][0]

    rng = np.random.default_rng(0)
    obs = (rng.uniform(-0.5, 0.5, (1000, 8)) * scale).astype(np.float32)
    ref = np.stack([torch_act(o) for o in obs[:100]])
    for name, fn in (("numpy", numpy_act), ("onnx", policy.act)):
        diff = np.max(np.abs(np.stack([fn(o) for o in obs[:100]]) - ref))
        if diff > 1e-5:
            raise SystemExit(f"{name} disagrees with torch by {diff:.2e}: not the same policy")

    rows = []
    for name, fn in (("torch eager (inference_mode)", torch_act),
                     ("onnxruntime sess.run", ort_run),
                     ("OnnxPolicy.act (I/O binding)", policy.act),
                     ("numpy matmuls", numpy_act)):
        t = _timings(fn, obs, args.repeats)
        rows.append((name, float(np.median(t)), float(np.percentile(t, 99))))
    base = rows[0][1]
    print(f"one observation, 1 thread, {args.repeats} calls each, model {args.model}")
    print(f"{'runner':32s} {'median µs':>10s} {'p99 µs':>10s} {'median vs torch':>16s}")
    for name, med, p99 in rows:
        print(f"{name:32s} {med:10.1f} {p99:10.1f} {base / med:15.2f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())
