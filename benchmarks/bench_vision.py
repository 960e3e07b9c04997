"""Vision benchmark: tracker full-frame and ROI time against the plain HSV pipeline, frame
rendering time, position error against ground truth, detection rate on the robustness set.

    .venv/bin/python benchmarks/bench_vision.py [--frames 300] [--threads 1] [--json out.json]

The baseline, timed on the same frames in the same run, is the plain pipeline of
shared/notes/MEASURED.md: BGR->HSV, inRange, moments of the full frame (no morphology, no gates,
no sub-pixel refinement, no plate mapping). Times are medians and 99th percentiles per frame.

The realistic part (issue 14) renders ``RenderConfig.realistic()`` frames (shading, specular
highlight, soft shadow, motion blur, noise, lighting changes, vignetting, MJPEG), calibrates the
colour on the first frame as a user would (``calibrate_color`` at the ball's centre), and compares
the tracker with the issue-5 tracker (``benchmarks/_tracker_issue5.py``, the code as it was) on
the same frames: clear frames, a dark arm over 60 % of the ball, ball-coloured hands in every
frame (their fingers over the ball in half), a 20 ms rolling shutter, and frames without a ball.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ballplate.calibration.color import calibrate_color  # noqa: E402
from ballplate.calibration.file import default_calibration  # noqa: E402
from ballplate.calibration.plate import plate_rotation  # noqa: E402
from ballplate.calibration.tracker import BallLocator, RadiusModel, detect_ball  # noqa: E402
from ballplate.cpu import describe  # noqa: E402
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene  # noqa: E402

ROBUST = RenderConfig(noise_std=4.0, gain_range=(0.6, 1.3), gradient_levels=35.0,
                      exposure_s=0.008, distractors=5, occlusion_fraction=(0.0, 0.35), seed=7)


def scenes(n: int, seed: int, visible: bool = True, speed: float = 0.0) -> list[Scene]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x, y = rng.uniform(-0.13, 0.13, 2)
        tilt = (float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.2, 0.2)))
        R = plate_rotation(*tilt)
        v = R @ np.array([*rng.normal(0, speed, 2), 0.0]) if speed else None
        out.append(Scene(R @ np.array([x, y, 0.02]), 0.02, tilt, 0.15, visible, v))
    return out


def timed(fn, items, repeat: int = 3) -> np.ndarray:
    """Per-call times (ms) of fn over items, best of ``repeat`` passes per item."""
    for item in items[:10]:
        fn(item)
    times = np.empty((repeat, len(items)))
    for r in range(repeat):
        for i, item in enumerate(items):
            t0 = time.perf_counter()
            fn(item)
            times[r, i] = time.perf_counter() - t0
    return times.min(axis=0) * 1e3


def baseline(image: np.ndarray, lower, upper) -> tuple[float, float] | None:
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, lower, upper)
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] == 0:
        return None
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def _issue5_tracker():
    """The tracker as issue 5 left it (the baseline of the realistic comparison)."""
    path = Path(__file__).with_name("_tracker_issue5.py")
    spec = importlib.util.spec_from_file_location("_tracker_issue5", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


REALISTIC_SETS = {
    "clear": RenderConfig.realistic(hand_probability=0.0, seed=21),
    "60 % under a dark arm": RenderConfig.realistic(hand_probability=0.0,
                                                    occlusion_fraction=(0.6, 0.6), seed=22),
    "ball-coloured hand in view": RenderConfig.realistic(hand_probability=1.0, seed=23),
    "rolling shutter 20 ms": RenderConfig.realistic(hand_probability=0.0, rolling_shutter_s=0.02,
                                                    seed=24),
}


def realistic(n: int) -> dict:
    """Detection and accuracy of both trackers on realistic frames, and the timings."""
    cal0 = default_calibration()
    first, truth = FrameRenderer(cal0, RenderConfig.realistic(hand_probability=0.0,
                                                              seed=20)).render(scenes(1, 20)[0])
    color = calibrate_color(first, truth.ball_center_px, 6)
    cal = replace(cal0, color=color)
    old = _issue5_tracker()
    old_cfg = old.BallLocator(cal).config
    new_cfg = BallLocator(cal).config
    out: dict = {"color": [list(color.hsv_lower), list(color.hsv_upper)], "sets": {}}
    for name, rc in REALISTIC_SETS.items():
        renderer = FrameRenderer(cal, rc)
        frames = [(s, *renderer.render(s)) for s in scenes(n, 30 + len(name), speed=0.4)]
        row = {}
        for label, fn in (("issue 5", lambda im, s: old.detect_ball(im, old_cfg)),
                          ("this", lambda im, s: detect_ball(
                              im, new_cfg, None, RadiusModel.of(cal, s.tilt_rad)))):
            errors, found = [], 0
            for s, image, t in frames:
                d = fn(image, s)
                if d.found:
                    found += 1
                    errors.append(float(np.hypot(*(d.center_px - t.ball_center_seen_px))))
            e = np.array(errors) if errors else np.array([np.nan])
            row[label] = {"found": found / n, "p95_px": float(np.percentile(e, 95)),
                          "within_3px": float(np.sum(e <= 3.0)) / n,
                          "off_3px_while_found": int(np.sum(e > 3.0)),
                          "max_px": float(np.nanmax(e))}
        covered = [t.covered_fraction for _, _, t in frames]
        row["covered_mean"] = float(np.mean(covered))
        out["sets"][name] = row
    renderer = FrameRenderer(cal, RenderConfig.realistic(hand_probability=0.3, seed=25))
    empty = [renderer.render(s)[0] for s in scenes(n, 26, visible=False)]
    out["false_detections"] = {
        "issue 5": sum(old.detect_ball(im, old_cfg).found for im in empty),
        "this": sum(detect_ball(im, new_cfg).found for im in empty)}
    clear_renderer = FrameRenderer(cal, REALISTIC_SETS["clear"])
    clear_scenes = scenes(n, 27, speed=0.4)
    frames = [clear_renderer.render(s) for s in clear_scenes]
    images = [f[0] for f in frames]
    predicted = [t.ball_center_px + np.array([3.0, -2.0]) for _, t in frames]
    lo, hi = color.hsv_lower, color.hsv_upper
    idx = list(range(n))
    t_base = timed(lambda im: baseline(im, lo, hi), images)
    t_old_full = timed(lambda im: old.detect_ball(im, old_cfg), images)
    t_old_roi = timed(lambda i: old.detect_ball(images[i], old_cfg, predicted[i]), idx)
    t_full = timed(lambda im: detect_ball(im, new_cfg), images)
    t_roi = timed(lambda i: detect_ball(images[i], new_cfg, predicted[i]), idx)
    hand_renderer = FrameRenderer(cal, REALISTIC_SETS["ball-coloured hand in view"])
    hand_images = [hand_renderer.render(s)[0] for s in clear_scenes]
    t_old_hand = timed(lambda im: old.detect_ball(im, old_cfg), hand_images)
    t_hand = timed(lambda im: detect_ball(im, new_cfg), hand_images)
    t_render = timed(clear_renderer.render, clear_scenes)
    t_render_hand = timed(FrameRenderer(cal, RenderConfig.realistic(
        hand_probability=1.0, rolling_shutter_s=0.02, seed=28)).render, clear_scenes)
    out["times_ms"] = {k: {"median": float(np.median(v)), "p99": float(np.percentile(v, 99))}
                       for k, v in (("baseline", t_base), ("issue 5 full", t_old_full),
                                    ("issue 5 roi", t_old_roi), ("full", t_full),
                                    ("roi", t_roi), ("issue 5 full, hands", t_old_hand),
                                    ("full, hands", t_hand), ("render realistic", t_render),
                                    ("render realistic + hand + rolling shutter",
                                     t_render_hand))}
    return out


def print_realistic(r: dict) -> None:
    print(f"\nrealistic frames (issue 14), colour calibrated on the first frame: HSV "
          f"{tuple(r['color'][0])} .. {tuple(r['color'][1])}")
    t = r["times_ms"]
    for k, v in t.items():
        ratio = ""
        if k in ("full", "roi", "full, hands"):
            ref = {"full": "issue 5 full", "roi": "issue 5 roi",
                   "full, hands": "issue 5 full, hands"}[k]
            ratio = f"  = {v['median'] / t[ref]['median']:.2f}x issue-5 tracker"
        print(f"  {k:44s} median {v['median']:.3f} ms, p99 {v['p99']:.3f} ms{ratio}")
    print(f"  {'set':28s} {'tracker':8s} {'found':>7s} {'p95 px':>7s} {'<=3 px':>7s} "
          f"{'>3 px':>6s} {'max px':>7s}")
    for name, row in r["sets"].items():
        for label in ("issue 5", "this"):
            m = row[label]
            print(f"  {name:28s} {label:8s} {m['found']:7.1%} {m['p95_px']:7.2f} "
                  f"{m['within_3px']:7.1%} {m['off_3px_while_found']:6d} {m['max_px']:7.1f}")
    f = r["false_detections"]
    print(f"  frames without a ball (hands in 30 %): false detections issue 5 {f['issue 5']}, "
          f"this {f['this']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--threads", type=int, default=1,
                   help="cv2.setNumThreads (-1 = OpenCV default, 0 = no threading)")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--realistic-only", action="store_true",
                   help="only the realistic-frame comparison (issue 14)")
    args = p.parse_args(argv)
    print(describe())  # the CPU these figures come from
    cv2.setNumThreads(args.threads)
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"{os.getloadavg()[2]:.2f}")
    if args.realistic_only:
        r = realistic(args.frames)
        print_realistic(r)
        if args.json:
            args.json.write_text(json.dumps(r, indent=2))
        return 0
    cal = default_calibration()
    n = args.frames
    locator = BallLocator(cal)
    cfg = locator.config

    renderer = FrameRenderer(cal, RenderConfig(seed=1))
    clean_scenes = scenes(n, 1)
    frames = [renderer.render(s) for s in clean_scenes]
    images = [f[0] for f in frames]
    lo, hi = cal.color.hsv_lower, cal.color.hsv_upper
    predicted = [t.ball_center_px + np.array([3.0, -2.0]) for _, t in frames]

    t_base = timed(lambda im: baseline(im, lo, hi), images)
    t_full = timed(lambda im: detect_ball(im, cfg), images)
    t_roi = timed(lambda i: detect_ball(images[i], cfg, predicted[i]), list(range(n)))

    def locate_full(i: int):
        locator.reset()
        return locator.locate(images[i], clean_scenes[i].tilt_rad)

    t_locate = timed(locate_full, list(range(n)))
    t_render = timed(renderer.render, clean_scenes)
    robust_renderer = FrameRenderer(cal, ROBUST)
    robust_scenes = scenes(n, 2, speed=0.4)
    t_render_robust = timed(robust_renderer.render, robust_scenes)

    errors = []
    for i in range(n):
        m = locate_full(i)
        if m.found:
            errors.append(m.position_m - frames[i][1].ball_plate_m)
    errors = np.array(errors)
    rms_mm = float(np.sqrt(np.mean(np.sum(errors**2, axis=1)))) * 1e3
    max_mm = float(np.max(np.linalg.norm(errors, axis=1))) * 1e3
    clean_rate = len(errors) / n

    found, robust_errors = 0, []
    for s in robust_scenes:
        image, truth = robust_renderer.render(s)
        locator.reset()
        m = locator.locate(image, s.tilt_rad)
        if m.found:
            found += 1
            robust_errors.append(np.linalg.norm(m.position_m - truth.ball_plate_m))
    false_hits = 0
    for s in scenes(n, 3, visible=False):
        image, _ = robust_renderer.render(s)
        locator.reset()
        false_hits += int(locator.locate(image).found)

    base_false = 0
    for s in scenes(n, 3, visible=False):
        image, _ = robust_renderer.render(s)
        base_false += int(baseline(image, lo, hi) is not None)

    def stat(t: np.ndarray) -> str:
        return f"median {np.median(t):.3f} ms, p99 {np.percentile(t, 99):.3f} ms"

    b = float(np.median(t_base))
    print(f"OpenCV {cv2.__version__}, cv2 threads {cv2.getNumThreads()}, {n} frames 640x480")
    print(f"baseline HSV+inRange+moments (full frame): {stat(t_base)}")
    print(f"tracker full frame:  {stat(t_full)}  = {np.median(t_full) / b:.2f}x baseline")
    print(f"tracker ROI:         {stat(t_roi)}  = {np.median(t_roi) / b:.2f}x baseline")
    print(f"locator full frame (tracker + undistort + plate mapping): {stat(t_locate)}")
    print(f"render (default: markers, shading, noise): {stat(t_render)}")
    print(f"render (robustness set: + lighting, gradient, blur, distractors, occluder): "
          f"{stat(t_render_robust)}")
    print(f"position error, default frames: RMS {rms_mm:.3f} mm, max {max_mm:.3f} mm, "
          f"detected {clean_rate:.1%}")
    print(f"robustness set: detected {found / n:.1%} ({found}/{n}), error p95 "
          f"{np.percentile(robust_errors, 95) * 1e3:.2f} mm")
    print(f"frames without a ball (robustness set): tracker false detections {false_hits}/{n}; "
          f"baseline 'found' something in {base_false}/{n}")
    r = realistic(args.frames)
    print_realistic(r)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"realistic": r,
            "baseline_ms": b, "tracker_full_ms": float(np.median(t_full)),
            "tracker_roi_ms": float(np.median(t_roi)),
            "locator_ms": float(np.median(t_locate)), "render_ms": float(np.median(t_render)),
            "render_robust_ms": float(np.median(t_render_robust)), "rms_mm": rms_mm,
            "robust_detection_rate": found / n, "false_detections": false_hits}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
