"""The deploy loop's stages, one at a time, natively and on Debian arm64 under qemu-user.

Each stage is the code one control cycle of ``ballplate-deploy`` runs (the shipped policy, the
simulated rig's calibration): policy inference, the tracker on a 640x480 frame (steady state,
region of interest around the last position), the estimator and observation, the codec (one
SETPOINT encoded, one TELEMETRY frame decoded), and the synthetic camera's frame rendering (the
simulated rig's camera, not a stage a Pi with a real camera runs). The medians of the same code on
the same host, once as x86-64 and once emulated in the arm64 root of
``tools/arm64_root.py``, give an emulated/native ratio per stage. Emulated time is not a
Raspberry Pi's time: qemu-user translates every aarch64 instruction (NEON included) into host
code, so the ratio says how much slower emulation is here, nothing about a Pi.

    .venv/bin/python benchmarks/bench_arm64_stages.py --compare [--repeats 200] [--json out.json]
    python benchmarks/bench_arm64_stages.py --repeats 200       # this machine only, JSON on stdout

``--compare`` builds (or reuses) the arm64 root, installs this checkout into it, runs this script
there and here, and prints the table with the host CPU (lscpu's model name).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

STAGES = ("infer", "track", "estimate", "codec", "render")
"""Stage names, in the loop's order (render: the synthetic camera's, simulation only)."""


def _median_ms(fn: Callable[[int], object], repeats: int, warmup: int) -> tuple[float, float]:
    """Median wall-clock ms and median CPU ms (the process's, all its threads) per call."""
    for i in range(warmup):
        fn(i)
    wall, cpu = [], []
    for i in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn(warmup + i)
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


def measure(repeats: int, warmup: int) -> dict[str, object]:
    """Median ms per call of each stage on this interpreter (see the module docstring)."""
    import numpy as np

    from ballplate.calibration.file import default_calibration
    from ballplate.deploy.observation import ObservationBuilder
    from ballplate.deploy.policy import OnnxPolicy, default_policy_path
    from ballplate.deploy.render import FrameRenderer
    from ballplate.deploy.tracker import BallLocator
    from ballplate.firmware_protocol import codec
    from ballplate.firmware_protocol.world_state import WorldState

    calibration = default_calibration()
    renderer = FrameRenderer(calibration)
    half = calibration.plate.plate_half_size_m
    radius = calibration.plate.ball_radius_m

    def state(i: int) -> WorldState:
        # the ball circles the plate centre, 3 mm a frame: the tracker's region of interest
        # follows it as it follows a ball in the loop
        a = 0.05 * i
        return WorldState(time.monotonic(), (0.05 * np.cos(a), 0.05 * np.sin(a), radius),
                          radius, (0.01, -0.01), half, True, 1)

    frames = [renderer.render(state(i))[0] for i in range(16)]
    locator = BallLocator(calibration)
    policy = OnnxPolicy(default_policy_path())
    builder = ObservationBuilder(radius)
    telemetry = codec.encode_frame(codec.Telemetry(2, 7, 0, 1, 2, 3, 100, -100, 0, 0, 0, 9), 3)
    decoder = codec.StreamDecoder()
    obs = np.zeros(8, np.float32)

    def infer(i: int) -> object:
        obs[0] = 0.001 * (i % 50)
        return policy.act(obs)

    def track(i: int) -> object:
        return locator.locate(frames[i % len(frames)], (0.01, -0.01))

    def estimate(i: int) -> object:
        t = 0.02 * i
        builder.update(t, np.array([0.05 * np.cos(t), 0.05 * np.sin(t)]), (0.01, -0.01))
        return builder.observation(t + 0.01, (0.01, -0.01))

    def codec_round(i: int) -> object:
        codec.encode_frame(codec.Setpoint(i % 3000, -(i % 3000), i), i % 256)
        return decoder.feed(telemetry)

    def render(i: int) -> object:
        return renderer.render(state(i))

    stages = {"infer": infer, "track": track, "estimate": estimate, "codec": codec_round,
              "render": render}
    timed = {name: _median_ms(fn, repeats, warmup) for name, fn in stages.items()}
    return {"machine": platform.machine(), "python": platform.python_version(),
            "repeats": repeats, "ms": {k: v[0] for k, v in timed.items()},
            "cpu_ms": {k: v[1] for k, v in timed.items()}}


def host_cpu() -> str:
    """lscpu's model name of this machine (the emulated run's CPU too)."""
    import subprocess

    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or "unknown"
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return "unknown"


def compare(repeats: int, warmup: int, skip_install: bool = False) -> dict[str, object]:
    """Both runs and their ratio per stage."""
    repo = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(repo))
    from tools.arm64_root import ARM64_PYTHON, build_root, install_checkout, run_in_root

    root = build_root()
    if not skip_install:
        install_checkout(root, repo)
    script = Path(__file__).resolve()
    load = [os.getloadavg()[0]]
    native = measure(repeats, warmup)
    load.append(os.getloadavg()[0])
    # the same niceness as the native run (run_in_root's nice is for the tests)
    done = run_in_root(root, [ARM64_PYTHON, "-", "--repeats", str(repeats),
                              "--warmup", str(warmup)], input_text=script.read_text(),
                       timeout_s=3600, nice=False)
    if done.returncode != 0:
        raise SystemExit(f"the emulated run failed:\n{done.stderr[-2000:]}")
    emulated = json.loads(done.stdout.strip().splitlines()[-1])
    load.append(os.getloadavg()[0])
    ratio = {k: emulated["ms"][k] / native["ms"][k] for k in STAGES}
    cpu_ratio = {k: emulated["cpu_ms"][k] / native["cpu_ms"][k] for k in STAGES}
    return {"cpu": host_cpu(), "native": native, "emulated": emulated, "ratio": ratio,
            "cpu_ratio": cpu_ratio, "load_1min": load, "qemu": root.qemu_version}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=200, help="timed calls per stage")
    p.add_argument("--warmup", type=int, default=20, help="untimed calls per stage first")
    p.add_argument("--compare", action="store_true",
                   help="run natively and in the arm64 root under qemu-user, print the ratios")
    p.add_argument("--skip-install", action="store_true",
                   help="--compare: use the ballplate already installed in the root")
    p.add_argument("--json", help="write the result here too")
    args = p.parse_args()
    if not args.compare:
        print(json.dumps(measure(args.repeats, args.warmup)))
        return 0
    from ballplate.cpu import describe

    print(describe())  # the host CPU these figures come from (stdout stays JSON without --compare)
    result = compare(args.repeats, args.warmup, args.skip_install)
    load = ", ".join(f"{v:.1f}" for v in result["load_1min"])
    print(f"host CPU: {result['cpu']}; {result['qemu']}; {args.repeats} calls per stage; "
          f"1-min load before/between/after: {load}")
    print(f"{'stage':<10}{'native ms':>11}{'emulated ms':>13}{'ratio':>8}"
          f"{'native CPU ms':>15}{'emulated CPU ms':>17}{'CPU ratio':>11}")
    for k in STAGES:
        n, e = result["native"], result["emulated"]
        print(f"{k:<10}{n['ms'][k]:>11.3f}{e['ms'][k]:>13.3f}{result['ratio'][k]:>7.0f}x"
              f"{n['cpu_ms'][k]:>15.3f}{e['cpu_ms'][k]:>17.3f}{result['cpu_ratio'][k]:>10.0f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
