"""Environment steps per second against bare PyBullet stepping of the same scene, in one run.

Baseline: the same plate-and-ball scene (built by ``ballplate.sim.physics.PlatePhysics``), driven
with raw
PyBullet calls the way a minimal environment must: per control step set the two joint targets,
step the physics (240 Hz, 4.8 substeps per 50 Hz control step on average), read the ball's
position and velocity. The environment adds the servo and camera models, the observation builder
(Kalman filter) and the reward. Also timed: the observation builder alone, to show its share.

Run: ``.venv/bin/python benchmarks/bench_env.py [--steps N] [--repeats R]``; the figure is the
ratio of the best of R interleaved timings of each (the median is printed too).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ballplate.cpu import describe  # noqa: E402
from ballplate.observation import ObservationBuilder  # noqa: E402
from ballplate.sim.env import BallPlateEnv  # noqa: E402


def bench_env(preset: str, steps: int) -> tuple[float, float, int]:
    """``(step-only steps/s, steps/s with resets, resets)`` of BallPlateEnv, constant action.

    The bare baseline never resets, so the figure compared with it times ``step`` alone; the
    episode resets (a ball that rolls off a trimmed plate, a new drop) are timed apart.
    """
    env = BallPlateEnv(preset=preset)
    env.reset(seed=0, options={"ball_xy_m": (0.0, 0.0), "ball_velocity_mps": (0.0, 0.0)})
    action = np.zeros(2, dtype=np.float32)
    clock = time.perf_counter
    stepping = resetting = 0.0
    resets = 0
    for done in range(1, steps + 1):
        t0 = clock()
        _, _, terminated, truncated, _ = env.step(action)
        t1 = clock()
        stepping += t1 - t0
        if terminated or truncated:
            env.reset(seed=done)
            resetting += clock() - t1
            resets += 1
    env.close()
    return steps / stepping, steps / (stepping + resetting), resets


def bench_bare(preset: str, steps: int) -> float:
    """Control steps per second of raw PyBullet calls on the same scene."""
    import pybullet as p

    env = BallPlateEnv(preset=preset)
    env.reset(seed=0, options={"ball_xy_m": (0.0, 0.0), "ball_velocity_mps": (0.0, 0.0)})
    physics = env.physics
    cid = physics.client_id
    plate, ball = physics.body_ids
    hz, control_hz = physics.params.physics_hz, env.config.control_hz
    speed, force = physics.params.joint_max_speed_radps, physics.params.joint_max_torque_nm
    gain = physics.params.joint_position_gain
    n_done = 0
    start = time.perf_counter()
    for k in range(1, steps + 1):
        for j in (0, 1):
            p.setJointMotorControl2(plate, j, p.POSITION_CONTROL, targetPosition=0.0,
                                    force=force, positionGain=gain, maxVelocity=speed,
                                    physicsClientId=cid)
        n_end = int(round(k / control_hz * hz))
        for _ in range(n_end - n_done):
            p.stepSimulation(cid)  # positional client id, as the environment passes it
        n_done = n_end
        p.getBasePositionAndOrientation(ball, cid)
        p.getBaseVelocity(ball, cid)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def bench_builder(steps: int) -> float:
    """Updates-plus-observations per second of the observation builder alone (the env's path)."""
    builder = ObservationBuilder(0.02)
    builder.update_xy(0.0, 0.01, 0.0, (0.0, 0.0))
    start = time.perf_counter()
    for k in range(1, steps + 1):
        t = k * 0.02
        builder.update_xy(t - 0.005, 0.01, 0.001 * (k % 7), (0.01, 0.0))
        builder.observation(t, (0.01, 0.0))
    return steps / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    """Print steps/s of the environment and of bare PyBullet, and their ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="control steps per timing")
    parser.add_argument("--repeats", type=int, default=15, help="timings per figure")
    parser.add_argument("--preset", default="rig")
    args = parser.parse_args(argv)
    print(describe())  # the CPU these figures come from

    env_rates, with_reset_rates, bare_rates, builder_rates = [], [], [], []
    resets = 0
    for _ in range(args.repeats):  # interleaved, so drift of a noisy machine hits both alike
        bare_rates.append(bench_bare(args.preset, args.steps))
        step_rate, with_resets, n_resets = bench_env(args.preset, args.steps)
        env_rates.append(step_rate)
        with_reset_rates.append(with_resets)
        resets += n_resets
        builder_rates.append(bench_builder(args.steps))
    print(f"preset {args.preset}, {args.repeats} interleaved timings of {args.steps} control "
          f"steps at 50 Hz (240 Hz physics)")
    # The best timing is the figure (as timeit reports it): on this shared VM the slower ones
    # are other processes and host stalls, which hit whichever timing was running. The median
    # is printed next to it to show the spread.
    for label, pick in (("best", max), ("median", statistics.median)):
        env_rate, bare_rate = pick(env_rates), pick(bare_rates)
        per_step_env, per_step_bare = 1e6 / env_rate, 1e6 / bare_rate
        per_step_builder = 1e6 / pick(builder_rates)
        print(f"[{label}] bare PyBullet, same scene : {bare_rate:9.0f} steps/s "
              f"({per_step_bare:6.1f} us/step)")
        print(f"[{label}] BallPlateEnv.step         : {env_rate:9.0f} steps/s "
              f"({per_step_env:6.1f} us/step)")
        print(f"[{label}]   of which ObservationBuilder (update + observation): "
              f"{per_step_builder:6.1f} us/step")
        print(f"[{label}] ratio env / bare (time per step): {per_step_env / per_step_bare:.2f}x "
              f"(goal <= 2x); without the builder: "
              f"{(per_step_env - per_step_builder) / per_step_bare:.2f}x")
        per_step_reset = 1e6 / pick(with_reset_rates)
        print(f"[{label}] with the episode resets counted in ({resets / args.repeats:.1f} per "
              f"{args.steps} steps): {per_step_reset:6.1f} us/step, "
              f"{per_step_reset / per_step_bare:.2f}x bare")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
