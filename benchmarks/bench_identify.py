"""Identification against hidden truths: ``ballplate-demo --excite`` + ``ballplate-identify fit``.

Draws random plates from the ``rig`` preset's ranges (seeded), runs the excitation on the
simulated device with each as its physics (in real time), fits the run, and checks the fit
against the truth with the issue's tolerances: per-axis effective gain (rolling factor × servo
gain) ±5 %, per-axis effective level offset (mount offset + servo trim) ±2 mrad, servo speed
±15 %, camera latency ±5 ms. The baseline, measured in the same run, is the error of assuming
the preset's centre instead of the fit; the ratio says how much closer the fit is.

    python benchmarks/bench_identify.py --truths 10 --seed 0 --out runs/bench_identify

About 70 s per truth (the excitation runs in real time) plus the fit.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ballplate.cpu import describe

TOLERANCES = {"effective_gain": 0.05, "effective_offset_rad": 0.002, "servo_speed_radps": 0.15,
              "camera_latency_s": 0.005}


def draw_truth(rng: np.random.Generator) -> dict:
    """One plate from the rig preset's ranges (every key of an episode's params)."""
    from ballplate.sim.presets import make_config
    from ballplate.sim.randomization import sample_episode_params

    config = make_config("rig")
    return sample_episode_params(rng, config.randomization, config.physics).to_dict()


def truth_targets(truth: dict) -> dict:
    """What the fit must find, from the truth (rolling factor of the ball type)."""
    k = 3 / 5 if truth["ball_hollow"] else 5 / 7
    return {"effective_gain": [k * g for g in truth["servo_gain"]],
            "effective_offset_rad": [m + o for m, o in zip(truth["mount_offset_rad"],
                                                           truth["servo_offset_rad"],
                                                           strict=True)],
            "servo_speed_radps": truth["servo_speed_radps"],
            "camera_latency_s": truth["observation_latency_s"]}


def errors(estimate: dict, target: dict) -> dict:
    """Per quantity, the worst error over the axes (relative for gain and speed)."""
    out = {}
    for key, tol in TOLERANCES.items():
        est, tgt = np.atleast_1d(estimate[key]), np.atleast_1d(target[key])
        err = np.abs(est - tgt)
        if key in ("effective_gain", "servo_speed_radps"):
            err = err / np.abs(tgt)
        out[key] = float(np.max(err))
        out[key + "_ok"] = bool(out[key] <= tol)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--truths", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="the short excitation schedule")
    p.add_argument("--out", default="runs/bench_identify")
    p.add_argument("--reuse", action="store_true",
                   help="fit the runs already in --out (completed excitations) again instead of "
                        "recording new ones (the same truths: the same --seed)")
    args = p.parse_args(argv)
    print(describe())  # the CPU these figures come from
    from ballplate.identify.excite import ExcitationConfig, ExcitationError
    from ballplate.identify.fit import IdentificationError, fit_run, fitted_document, load_run
    from ballplate.simulated.excite import demo_excitation

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    preset = truth_targets(draw_truth_centre())
    rows = []
    for i in range(args.truths):
        truth = draw_truth(rng)
        run = out / f"truth{i}"
        config = ExcitationConfig.quick() if args.quick else ExcitationConfig()
        attempts = 0
        t0 = time.monotonic()
        aborted = None
        meta = run / "excitation.json"
        if args.reuse and meta.exists() and json.loads(meta.read_text()).get("completed"):
            attempts = 3  # reuse the recorded run
        while attempts < 3:
            attempts += 1
            try:
                demo_excitation(run, truth, config)
                aborted = None
                break
            except ExcitationError as exc:
                aborted = str(exc)
                print(f"truth {i}: attempt {attempts} aborted: {exc} (load average "
                      f"{os.getloadavg()[0]:.1f})", flush=True)
        if aborted is not None:
            rows.append({"truth": i, "attempts": attempts, "ok": False, "aborted": aborted})
            continue
        try:
            result = fit_run(load_run(run))
        except IdentificationError as exc:  # the fit refuses the run: a failed truth, not a crash
            print(f"truth {i}: FAIL  the fit refused the run: {exc}", flush=True)
            rows.append({"truth": i, "attempts": attempts, "ok": False, "refused": str(exc)})
            continue
        doc = fitted_document(result, run)
        e = doc["estimates"]
        estimate = {"effective_gain": e["effective_gain"]["value"],
                    "effective_offset_rad": e["effective_offset_rad"]["value"],
                    "servo_speed_radps": e["servo_speed_radps"]["value"],
                    "camera_latency_s": e["camera_latency_s"]["value"]}
        target = truth_targets(truth)
        err, base = errors(estimate, target), errors(preset, target)
        ok = all(err[k + "_ok"] for k in TOLERANCES)
        rows.append({"truth": i, "attempts": None if args.reuse else attempts, "ok": ok,
                     "errors": err,
                     "preset_errors": base, "estimate": estimate, "target": target,
                     "score": doc["fit"], "warnings": doc["warnings"],
                     "wall_s": time.monotonic() - t0})
        verdict = "PASS" if ok else "FAIL"
        print(f"truth {i}: {verdict}  gain err {100 * err['effective_gain']:.1f} % "
              f"(preset {100 * base['effective_gain']:.1f} %), offset err "
              f"{1000 * err['effective_offset_rad']:.2f} mrad "
              f"(preset {1000 * base['effective_offset_rad']:.2f}), speed err "
              f"{100 * err['servo_speed_radps']:.1f} % (preset "
              f"{100 * base['servo_speed_radps']:.1f} %), latency err "
              f"{1000 * err['camera_latency_s']:.1f} ms (preset "
              f"{1000 * base['camera_latency_s']:.1f}); held-out RMS "
              f"{doc['fit'].get('heldout_rms_mm', math.nan):.2f} mm", flush=True)
    passed = sum(r["ok"] for r in rows)
    fitted = [r for r in rows if "errors" in r]
    summary = {"truths": len(rows), "passed": passed, "tolerances": TOLERANCES,
               "aborted": sum("aborted" in r for r in rows),
               "refused": sum("refused" in r for r in rows),
               "load_average": os.getloadavg(), "rows": rows,
               "worst": {k: max((r["errors"][k] for r in fitted), default=math.nan)
                         for k in TOLERANCES},
               "preset_worst": {k: max((r["preset_errors"][k] for r in fitted), default=math.nan)
                                for k in TOLERANCES}}
    ratio = {k: summary["worst"][k] / max(summary["preset_worst"][k], 1e-12) for k in TOLERANCES}
    summary["worst_ratio_fit_to_preset"] = ratio
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"\n{passed}/{len(rows)} truths within every tolerance ({summary['aborted']} runs "
          f"aborted); load average "
          f"{os.getloadavg()[0]:.1f}")
    for k in TOLERANCES:
        print(f"  worst {k}: fit {summary['worst'][k]:.4g}, preset centre "
              f"{summary['preset_worst'][k]:.4g}, ratio {ratio[k]:.3f} (tolerance "
              f"{TOLERANCES[k]})")
    return 0 if passed == len(rows) else 1


def draw_truth_centre() -> dict:
    """The rig preset's centre (what one would assume without identification)."""
    from ballplate.simulated.excite import device_truth

    return device_truth({}).to_dict()


if __name__ == "__main__":
    sys.exit(main())
