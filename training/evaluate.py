"""``ballplate-eval``: a controller or a policy file on seeded scenario sets, as a table.

``ballplate-eval --policy default|pid|lqr|PATH --scenarios NAME [NAME ...] --episodes N --seed S
--preset P --out DIR`` prints a table, writes ``<set>.json`` and PNG figures (return histogram,
trajectories) into DIR. The harness and its metrics are :mod:`ballplate.sim.evaluate`'s; this
module loads what is evaluated (:func:`ballplate.training.loading.load_controller`) and reads
``--env-params`` fits (:mod:`ballplate.identify.fitted`), so it sits above both.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ballplate.atomic import prepare_output_dir, write_json_atomic
from ballplate.command import bounded_int, run_command
from ballplate.sim.evaluate import (
    EvalResult,
    EvaluationError,
    evaluate,
    format_table,
    result_stem,
    save_figures,
    slug,
)
from ballplate.sim.scenarios import SCENARIO_SETS, USUAL_SETS, ScenarioSet, make_scenarios
from ballplate.training.loading import load_controller

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """``ballplate-eval``: evaluate a controller or policy on scenario sets (exit codes: 0 ok,
    2 bad input, 130 interrupted)."""
    return run_command("ballplate-eval", lambda: _run(argv), usage_errors=(EvaluationError,))


def _run(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(
        prog="ballplate-eval",
        description="Evaluate a controller (pid, lqr) or a policy file (.onnx, .pth, .pt) on "
                    "seeded scenario sets of the ball-and-plate simulator.")
    parser.add_argument("--policy", default="lqr",
                        help="'default' (the shipped policy), 'pid', 'lqr', 'moab-pid' (Project "
                             "Moab's stock PID), or a path to an .onnx policy or a .pth/.pt "
                             "checkpoint (default: lqr)")
    # The old spelling, kept working but not advertised: one word, --policy, across commands.
    parser.add_argument("--controller", dest="policy", default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)
    parser.add_argument("--scenarios", nargs="+", default=["nominal"],
                        help=f"scenario set(s): {', '.join(SCENARIO_SETS)} or all (the first "
                             f"four)")
    parser.add_argument("--episodes", type=bounded_int(1, 1_000_000), default=100,
                        help="episodes per set (1..1000000)")
    parser.add_argument("--seed", type=bounded_int(0, 2**32 - 1), default=0,
                        help="scenario seed")
    parser.add_argument("--preset", default="rig", help="environment preset: rig, nominal, seed")
    parser.add_argument("--rig", default=None, metavar="NAME|FILE",
                        help="the rig to simulate: a built-in rig (rig, rig-linkage, seed, "
                             "moab) or a rig file (docs/rigs.md); replaces --preset")
    parser.add_argument("--any-preset", action="store_true",
                        help="evaluate a policy on a preset other than the one it was trained on")
    parser.add_argument("--env-params", metavar="FITTED.json",
                        help="an identified plate (ballplate-identify): its ranges for the "
                             "randomised sets, its values for nominal and edge")
    parser.add_argument("--out", default=None,
                        help="output folder (default runs/eval/<controller>)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--workers", type=bounded_int(1, 4096), default=1,
                        help="Ray workers that share each set's episodes (results identical "
                             "to 1 worker; needs the 'scale' extra; docs/scale.md)")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="Ray cluster to run the workers on (what 'ray start --head' "
                             "prints); default: a local Ray with --workers CPUs")
    args = parser.parse_args(argv)
    if args.rig is not None:
        if args.preset != "rig":
            raise EvaluationError("give --rig or --preset, not both")
        from ballplate.rigs import RigError, load_rig

        try:
            load_rig(args.rig)
        except RigError as exc:
            raise EvaluationError(str(exc)) from exc
        args.preset = args.rig

    sets = list(USUAL_SETS) if args.scenarios == ["all"] else args.scenarios
    for name in sets:
        if name not in SCENARIO_SETS:
            parser.error(f"unknown scenario set {name!r}; choose from "
                         f"{', '.join(SCENARIO_SETS)} or all")
    with contextlib.ExitStack() as stack:
        run_set = _set_runner(args, stack)
        out_dir = prepare_output_dir(args.out or Path("runs") / "eval" / slug(args.policy))
        results = []
        fitted: dict[str, Any] = {}
        if args.env_params:
            from ballplate.identify.fitted import fitted_config, fitted_physics

            fitted = {"config": fitted_config(args.env_params, args.preset),
                      "nominal_params": fitted_physics(args.env_params)}
        for name in sets:
            scenario_set = make_scenarios(name, args.episodes, args.seed, args.preset, **fitted)
            result = run_set(scenario_set)
            results.append(result)
            write_json_atomic(out_dir / f"{result_stem(result)}.json",
                              {**result.to_dict(),
                               "config_hash": scenario_set.config.config_hash(),
                               "command": "ballplate-eval " + " ".join(
                                   sys.argv[1:] if argv is None else argv)})
            if not args.no_figures:
                save_figures(result, out_dir, scenario_set.config.physics.plate_half_size_m)
    print(format_table(results))
    print(f"\nwritten to {out_dir}/")
    return 0


def _set_runner(args: argparse.Namespace, stack: contextlib.ExitStack
                ) -> Callable[[ScenarioSet], EvalResult]:
    """Evaluate a set in this process (``--workers 1``) or on Ray workers (docs/scale.md)."""
    # Loaded here in every case: a policy that does not fit is refused before Ray starts.
    controller = load_controller(args.policy, args.preset, check_preset=not args.any_preset)
    if args.workers == 1 and not args.address:
        return lambda scenario_set: evaluate(controller, scenario_set, name=args.policy,
                                             progress=not args.no_progress)
    from ballplate.training.distributed import EvalPool, ray_session

    stack.enter_context(ray_session(args.address, num_cpus=args.workers))
    pool = stack.enter_context(EvalPool(args.policy, args.workers, args.preset))
    return lambda scenario_set: pool.evaluate(scenario_set, name=args.policy,
                                              progress=not args.no_progress)


if __name__ == "__main__":
    raise SystemExit(main())
