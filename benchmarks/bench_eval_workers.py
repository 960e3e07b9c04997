"""Evaluation on 2 Ray workers against one worker (``ballplate-eval --workers 1``), in one run.

Baseline: :func:`ballplate.sim.evaluate.evaluate` in this process, the path of ``--workers 1``.
Measured: the same episodes on ``--workers`` Ray actors (:class:`ballplate.training.distributed.
EvalPool`) on a local Ray started here with as many CPUs. Each repeat times the baseline and the
pool back to back and checks that both gave the same episodes, number for number. The start-up
of Ray and of the workers (once per ``ballplate-eval`` command without ``--address``; nothing
when the command joins a running cluster) is timed apart and added for the end-to-end figure.

Run: ``nice .venv/bin/python benchmarks/bench_eval_workers.py [--episodes 200] [--repeats 3]``;
the figure is the ratio of the medians (pool / one worker; the target is <= 0.6 on 2 cores), with
``uptime``'s load printed next to it: on a shared machine other jobs take cores away.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ballplate.cpu import describe  # noqa: E402
from ballplate.sim.evaluate import evaluate  # noqa: E402
from ballplate.sim.scenarios import make_scenarios  # noqa: E402
from ballplate.training.distributed import EvalPool, ray_session  # noqa: E402
from ballplate.training.loading import load_controller  # noqa: E402


def load() -> str:
    """The 1, 5 and 15 minute load averages, as ``uptime`` prints them."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    """Print the timings and the ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="lqr")
    parser.add_argument("--scenarios", default="randomized")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(describe())  # the CPU these figures come from

    scenario_set = make_scenarios(args.scenarios, args.episodes, args.seed)
    controller = load_controller(args.controller)
    clock = time.perf_counter
    print(f"{args.episodes} episodes of '{args.scenarios}', {args.controller}, "
          f"{os.cpu_count()} CPUs; load before: {load()}")
    t0 = clock()
    with ray_session(None, num_cpus=args.workers):
        t1 = clock()
        with EvalPool(args.controller, args.workers) as pool:
            t2 = clock()
            print(f"start-up: Ray {t1 - t0:.1f} s, {args.workers} workers {t2 - t1:.1f} s")
            # Each worker builds its environment and controller once; warm them before timing.
            pool.evaluate(make_scenarios(args.scenarios, 2 * args.workers, args.seed + 1),
                          name=args.controller, progress=False)
            one: list[float] = []
            many: list[float] = []
            for repeat in range(args.repeats):
                a = clock()
                local = evaluate(controller, scenario_set, progress=False, name=args.controller)
                b = clock()
                remote = pool.evaluate(scenario_set, name=args.controller, progress=False)
                c = clock()
                if remote.to_dict() != local.to_dict():
                    raise SystemExit("the workers' results differ from one worker's")
                one.append(b - a)
                many.append(c - b)
                print(f"repeat {repeat + 1}: 1 worker {b - a:.2f} s, {args.workers} workers "
                      f"{c - b:.2f} s ({(c - b) / (b - a):.2f}x), identical episodes; "
                      f"load {load()}")
    start_up = t2 - t0
    m1, mn = statistics.median(one), statistics.median(many)
    print(f"\n| {args.episodes} episodes | median of {args.repeats} (s) | ratio to 1 worker |")
    print("|---|---|---|")
    print(f"| 1 worker (--workers 1) | {m1:.2f} | 1.00 |")
    print(f"| {args.workers} workers, running Ray (--address) | {mn:.2f} | {mn / m1:.2f} |")
    print(f"| {args.workers} workers incl. local Ray start-up | {mn + start_up:.2f} | "
          f"{(mn + start_up) / m1:.2f} |")
    print(f"\nratio {mn / m1:.2f} ({args.workers} workers / 1 worker, target <= 0.6); "
          f"load after: {load()}")


if __name__ == "__main__":
    main()
