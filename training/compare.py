"""``python -m ballplate.training.compare``: a policy, the LQR and the PID side by side, on the
same seeded scenario sets of several scenario seeds, with the targets of the default policy.

    python -m ballplate.training.compare deploy/policies/default.onnx --seeds 0 1 2 \\
        --episodes 100 --out runs/compare/default

For every scenario seed it prints one Markdown table (policy, LQR and PID rows for each set,
``ballplate.sim.evaluate.format_table``; the last column is the success rate on the starts the
braking oracle can save, ``success_rate_feasible``) and a check of each target against the LQR
of the same table; it writes ``compare.json`` (every figure) and ``compare.md`` (the tables)
atomically into ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ballplate.atomic import write_json_atomic, write_text_atomic
from ballplate.command import bounded_int, run_command
from ballplate.sim.evaluate import (
    EvalResult,
    EvaluationError,
    evaluate,
    format_table,
)
from ballplate.training.loading import load_controller

__all__ = ["TARGETS", "check_targets", "compare", "main"]

TARGETS = {"edge": 0.98, "hard": 0.98, "randomized": 0.99}
"""Least success rate on the oracle-savable starts (``randomized``: on all starts)."""
SETTLED_5MM_TARGET = 0.95
"""Least share of ``randomized`` episodes that settle within 5 mm."""


def _success(result: EvalResult) -> float:
    if result.success_rate_feasible is not None:
        return result.success_rate_feasible
    return result.success_rate


def check_targets(policy: dict[str, EvalResult], lqr: dict[str, EvalResult]
                  ) -> list[tuple[str, bool, str]]:
    """``(target, met, figures)`` for each target of the default policy (issue 10, item 1)."""
    rows: list[tuple[str, bool, str]] = []
    for name, least in TARGETS.items():
        if name in policy:
            value = _success(policy[name])
            what = "savable starts" if policy[name].feasible is not None else "all starts"
            rows.append((f"{name}: success on {what} >= {least:.0%}", value >= least,
                         f"{value:.1%} (LQR {_success(lqr[name]):.1%})"))
    for name in ("randomized", "hard"):
        if name in policy:
            p, q = policy[name].steady_rms_m, lqr[name].steady_rms_m
            met = p is not None and q is not None and p <= q
            rows.append((f"{name}: steady RMS <= LQR's", met,
                         f"{_mm(p)} vs {_mm(q)} mm"))
    if "randomized" in policy:
        share = policy["randomized"].settled_5mm_rate
        rows.append((f"randomized: >= {SETTLED_5MM_TARGET:.0%} settled within 5 mm",
                     share >= SETTLED_5MM_TARGET, f"{share:.0%}"))
    for name, result in policy.items():
        p, q = result.median_settle_2cm_s, lqr[name].median_settle_2cm_s
        met = p is not None and (q is None or p <= q)
        rows.append((f"{name}: median settle to 2 cm <= LQR's", met,
                     f"{_s(p)} vs {_s(q)} s"))
    return rows


def _mm(value: float | None) -> str:
    return "—" if value is None else f"{value * 1000:.2f}"


def _s(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def compare(policy_spec: str, seeds: list[int], sets: list[str], episodes: int,
            preset: str = "rig", progress: bool = True) -> dict[str, Any]:
    """Evaluate the policy, LQR and PID on ``sets`` × ``seeds``; figures and target checks.

    Raises:
        EvaluationError: the policy file cannot be loaded.
    """
    controllers = {"policy": load_controller(policy_spec, preset),
                   "lqr": load_controller("lqr", preset), "pid": load_controller("pid", preset)}
    out: dict[str, Any] = {"policy": policy_spec, "episodes": episodes, "preset": preset,
                           "seeds": {}}
    for seed in seeds:
        results: dict[str, dict[str, EvalResult]] = {name: {} for name in controllers}
        for scenario_set in sets:
            for name, controller in controllers.items():
                label = policy_spec if name == "policy" else name
                results[name][scenario_set] = evaluate(controller, scenario_set, episodes, seed,
                                                       preset, progress=progress, name=label,
                                                       keep_trajectories=0)
        table = format_table([results[name][s] for s in sets for name in controllers])
        checks = check_targets(results["policy"], results["lqr"])
        out["seeds"][str(seed)] = {
            "table": table,
            "targets": [{"target": t, "met": m, "figures": f} for t, m, f in checks],
            "results": {name: {s: r.summary() for s, r in by_set.items()}
                        for name, by_set in results.items()},
        }
    return out


def markdown(report: dict[str, Any]) -> str:
    """The tables and target checks of :func:`compare` as Markdown."""
    parts = []
    for seed, entry in report["seeds"].items():
        parts.append(f"### Scenario seed {seed} ({report['episodes']} episodes per set)\n")
        parts.append(entry["table"] + "\n")
        parts.append("| target | met | policy vs LQR |\n|---|---|---|")
        parts += [f"| {t['target']} | {'yes' if t['met'] else '**no**'} | {t['figures']} |"
                  for t in entry["targets"]]
        parts.append("")
    return "\n".join(parts)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ballplate.training.compare",
        description="A policy, LQR and PID side by side on seeded scenario sets, with the "
                    "default policy's targets.")
    parser.add_argument("policy", help="an .onnx policy or a .pth checkpoint")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                        help="scenario seeds (one table each)")
    parser.add_argument("--sets", nargs="+", default=["randomized", "edge", "hard"],
                        help="scenario sets")
    parser.add_argument("--episodes", type=bounded_int(1), default=100,
                        help="episodes per set (>= 1)")
    parser.add_argument("--preset", default="rig", help="environment preset")
    parser.add_argument("--out", default=None, help="folder for compare.json and compare.md")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    report = compare(args.policy, args.seeds, args.sets, args.episodes, args.preset,
                     progress=not args.no_progress)
    text = markdown(report)
    print(text)
    if args.out:
        out = Path(args.out)
        write_json_atomic(out / "compare.json", report)
        write_text_atomic(out / "compare.md", text + "\n")
        print(f"written to {out}/")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (exit codes: 0 done, 2 bad input, 130 interrupted;
    :mod:`ballplate.command`)."""
    return run_command("python -m ballplate.training.compare", lambda: _run(argv),
                       usage_errors=(EvaluationError,))


if __name__ == "__main__":
    sys.exit(main())
