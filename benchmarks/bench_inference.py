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

from ballplate.cpu import describe  # noqa: E402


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


def _session(model: str):
    """An onnxruntime session of ``model`` on one thread, as OnnxPolicy runs it."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    return ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])


def _print_table(runners: list, repeats: int, base_name: str, width: int) -> None:
    """Time each ``(name, fn, observations)`` and print median, p99 and the median's ratio to
    the first runner's (the baseline, named ``base_name`` in the header)."""
    rows = []
    for name, fn, data in runners:
        t = _timings(fn, data, repeats)
        rows.append((name, float(np.median(t)), float(np.percentile(t, 99))))
    base = rows[0][1]
    label = f"median vs {base_name}"
    print(f"{'runner':{width}s} {'median µs':>10s} {'p99 µs':>10s} {label:>{len(label) + 1}s}")
    for name, med, p99 in rows:
        print(f"{name:{width}s} {med:10.1f} {p99:10.1f} {base / med:{len(label)}.2f}×")


def main(argv: list[str] | None = None) -> int:
    from ballplate.deploy.policy import OnnxPolicy, default_policy_path

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(default_policy_path()))
    parser.add_argument("--repeats", type=int, default=20_000)
    args = parser.parse_args(argv)
    print(describe())  # the CPU these figures come from

    import onnx
    import torch
    from onnx import numpy_helper

    from ballplate.training.symmetry import mirror_group

    torch.set_num_threads(1)
    policy = OnnxPolicy(args.model)
    if policy.memory is not None:
        return _bench_contract_v2(policy, args)
    model = onnx.load(args.model)
    weights = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    # Rebuild the actor from the graph's own tensors, layer by layer in graph order: a Gemm
    # weight is [out, in] (transB), a MatMul weight [in, out].
    mats = []
    for node in model.graph.node:
        if node.op_type in ("Gemm", "MatMul"):
            w = next(weights[name] for name in node.input if name in weights)
            mats.append(w if node.op_type == "Gemm" else w.T)
    biases = [weights[k] for k in sorted((k for k in weights if k.endswith(".bias")),
                                         key=lambda k: int(k.split(".")[-2]))]
    scale = weights["actor.obs_scale"]
    bound = policy.action_bound_rad
    if len(mats) != len(biases):
        raise SystemExit(f"unexpected graph initialisers: {[w.shape for w in weights.values()]}")
    # A mirror-symmetric policy averages the actor over the plate's four mirror images.
    symmetric = policy.metadata.get("mirror_symmetric") == "true"
    if symmetric:
        obs_signs_t, action_signs_t = mirror_group()
    else:
        obs_signs_t, action_signs_t = torch.ones(1, 8), torch.ones(1, 2)
    obs_signs, action_signs = obs_signs_t.numpy(), action_signs_t.numpy()

    def numpy_act(obs: np.ndarray) -> np.ndarray:
        x = (obs_signs * obs) / scale
        for w, b in zip(mats[:-1], biases[:-1], strict=True):
            x = np.maximum(x @ w.T + b, 0.0)
        mean = (x @ mats[-1].T + biases[-1])[:, :2]
        return np.clip((np.tanh(mean) * action_signs).mean(0) * bound, -bound, bound)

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
            mean = net(torch.from_numpy(obs) * obs_signs_t / scale_t)[:, :2]
            action = (torch.tanh(mean) * action_signs_t).mean(0) * bound
            return action.clamp(-bound, bound).numpy()

    session = _session(args.model)

    def ort_run(obs: np.ndarray) -> np.ndarray:
        return session.run(["action"], {"obs": obs[None]})[0][0]

    rng = np.random.default_rng(0)
    obs = (rng.uniform(-0.5, 0.5, (1000, 8)) * scale).astype(np.float32)
    ref = np.stack([torch_act(o) for o in obs[:100]])
    for name, fn in (("numpy", numpy_act), ("onnx", policy.act)):
        diff = np.max(np.abs(np.stack([fn(o) for o in obs[:100]]) - ref))
        if diff > 1e-5:
            raise SystemExit(f"{name} disagrees with torch by {diff:.2e}: not the same policy")

    print(f"one observation, 1 thread, {args.repeats} calls each, model {args.model}"
          f"{' (mirror-symmetric: 4 images per call)' if symmetric else ''}")
    _print_table([("torch eager (inference_mode)", torch_act, obs),
                  ("onnxruntime sess.run", ort_run, obs),
                  ("OnnxPolicy.act (I/O binding)", policy.act, obs),
                  ("numpy matmuls", numpy_act, obs)], args.repeats, "torch", 32)
    return 0


def _bench_contract_v2(policy, args) -> int:
    """A contract-v2 model (e.g. the LQR blend, whose graph also computes the LQR): the plain
    actor rebuilds above do not apply; time onnxruntime on the 12 values against the runner,
    which builds them from the 8-value observation (ObservationMemory) and runs the graph."""

    session = _session(args.model)
    rng = np.random.default_rng(0)
    scale = np.array([0.1, 0.1, 0.02, 0.3, 0.3, 0.01, 0.05, 0.05], dtype=np.float32)
    obs = (rng.uniform(-1.0, 1.0, (1000, 8)) * scale).astype(np.float32)
    ext = np.stack([policy.memory.extend(o) for o in obs])
    policy.reset()

    def ort_run(o12: np.ndarray) -> np.ndarray:
        return session.run(["action"], {"obs": o12[None]})[0][0]

    print(f"one observation, 1 thread, {args.repeats} calls each, model {args.model} "
          f"(contract {policy.contract})")
    _print_table([("onnxruntime sess.run (12 values)", ort_run, ext),
                  ("OnnxPolicy.act (memory + binding)", policy.act, obs)], args.repeats,
                 "sess.run", 36)
    return 0


if __name__ == "__main__":
    sys.exit(main())
