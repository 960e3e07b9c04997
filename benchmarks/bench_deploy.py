"""Deploy loop latency and deadline misses in hardware in the loop, next to a bare pipeline.

Runs ``ballplate-demo``'s real loop (simulated device on a pty, synthetic 640×480 frames, tracker,
estimator, policy, supervisor, protocol) at a given rate and reports the compute latency from
frame in hand to set-point bytes written (p50/p99) and the deadline miss rate. The baseline, in
the same run and process, is the least work any such loop must do per cycle on the same frames:
HSV threshold + moments on the full frame, one ONNX inference, one encoded set-point written to
a pty. The ratio says what the loop's structure (ROI tracking, Kalman filter, supervisor,
telemetry, link health) costs on top.

    python benchmarks/bench_deploy.py --controller default --seconds 20
    python benchmarks/bench_deploy.py --controller lqr --period-ms 10 --seconds 20   # 100 Hz
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pty
import sys
import time
import tty
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ballplate.cpu import describe  # noqa: E402


def bare_pipeline_ms(frames: list[np.ndarray], repeats: int = 3) -> np.ndarray:
    """Per-frame ms of threshold+moments, one ONNX inference and one set-point write."""
    import cv2

    from ballplate.calibration.file import default_calibration
    from ballplate.deploy.policy import OnnxPolicy, default_policy_path
    from ballplate.firmware_protocol import codec

    color = default_calibration().color
    lo, hi = np.array(color.hsv_lower, np.uint8), np.array(color.hsv_upper, np.uint8)
    policy = OnnxPolicy(default_policy_path())
    master, slave = pty.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    times = []
    obs = np.zeros(8, np.float32)
    try:
        for _ in range(repeats):
            for img in frames:
                t0 = time.perf_counter()
                mask = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), lo, hi)
                m = cv2.moments(mask, binaryImage=True)
                if m["m00"] > 0:
                    obs[0], obs[1] = m["m10"] / m["m00"] * 1e-3, m["m01"] / m["m00"] * 1e-3
                a = policy.act(obs)
                os.write(master, codec.encode_frame(codec.Setpoint(int(a[0] * 1e4),
                                                                   int(a[1] * 1e4), 0), 0))
                times.append((time.perf_counter() - t0) * 1e3)
                with contextlib.suppress(BlockingIOError):
                    os.read(slave, 4096)
    finally:
        os.close(master)
        os.close(slave)
    return np.array(times)


def idle_scheduler_misses(period_s: float, cycles: int) -> tuple[int, float]:
    """Deadline misses of the same scheduler doing no work: the platform's own floor."""
    from ballplate.deploy.scheduler import DeadlineScheduler

    sched = DeadlineScheduler(period_s)
    sched.start()
    for _ in range(cycles):
        sched.wait()
    late = np.array(sched.stats.lateness_s) * 1e3
    return sched.stats.deadline_misses, float(np.percentile(late, 99))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="default")
    p.add_argument("--period-ms", type=float, default=None)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--out", default="runs/bench_deploy")
    args = p.parse_args()
    print(describe())  # the CPU these figures come from

    from ballplate.deploy.telemetry import load_telemetry
    from ballplate.simulated.demo import DemoConfig, run_demo

    episodes = max(1, int(args.seconds // 10))
    summary = run_demo(DemoConfig(controller=args.controller, episodes=episodes,
                                  episode_s=10.0, seed=11, out_dir=args.out,
                                  period_s=None if args.period_ms is None
                                  else args.period_ms / 1000, compare_sim=True),
                       progress=False)
    cols = load_telemetry(Path(args.out) / "telemetry.csv")
    compute = cols["compute_ms"][np.isfinite(cols["compute_ms"])]

    from ballplate.calibration.file import default_calibration
    from ballplate.simulated.render import FrameRenderer
    from ballplate.simulated.world_state import WorldState

    renderer = FrameRenderer(default_calibration())
    rng = np.random.default_rng(0)
    frames = [renderer.render(WorldState(0.0, (float(x), float(y), 0.02), 0.02, (0.05, -0.03),
                                         0.15, True))[0]
              for x, y in rng.uniform(-0.12, 0.12, size=(50, 2))]
    bare = bare_pipeline_ms(frames)

    idle_misses, idle_late_p99 = idle_scheduler_misses(summary["period_s"], summary["cycles"])

    rate = 1.0 / summary["period_s"]
    print(f"deploy loop ({args.controller}, {rate:.0f} Hz, {summary['cycles']} cycles, "
          f"{summary['episodes']} balls)")
    print(f"  compute latency frame->bytes: p50 {np.percentile(compute, 50):.3f} ms, "
          f"p99 {np.percentile(compute, 99):.3f} ms, max {compute.max():.3f} ms")
    print(f"  deadline misses: {summary['deadline_misses']} of {summary['cycles']} "
          f"({summary['deadline_miss_rate'] * 100:.2f} %)")
    print(f"idle scheduler, same period and cycle count, no work: {idle_misses} misses "
          f"({idle_misses / summary['cycles'] * 100:.2f} %), lateness p99 {idle_late_p99:.3f} ms "
          f"(the platform's own stalls)")
    print("  stage p50 ms: " + ", ".join(f"{k} {v:.3f}" for k, v in
                                           summary["stage_ms_p50"].items() if v is not None))
    print(f"bare pipeline (full-frame threshold + moments, ONNX, pty write): "
          f"p50 {np.percentile(bare, 50):.3f} ms, p99 {np.percentile(bare, 99):.3f} ms")
    print(f"ratio loop/bare: p50 {np.percentile(compute, 50) / np.percentile(bare, 50):.2f}x, "
          f"p99 {np.percentile(compute, 99) / np.percentile(bare, 99):.2f}x")
    print(f"success in the loop {summary['success_rate'] * 100:.0f} % vs pure simulation of the "
          f"same starts {summary['sim_success_rate'] * 100:.0f} % "
          f"(settle median {summary['settle_time_s_median']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
