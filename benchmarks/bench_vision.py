"""Vision benchmark: tracker full-frame and ROI time against the plain HSV pipeline, frame
rendering time, position error against ground truth, detection rate on the robustness set.

    .venv/bin/python benchmarks/bench_vision.py [--frames 300] [--threads 1] [--json out.json]

The baseline, timed on the same frames in the same run, is the plain pipeline of
shared/notes/MEASURED.md: BGR->HSV, inRange, moments of the full frame (no morphology, no gates,
no sub-pixel refinement, no plate mapping). Times are medians and 99th percentiles per frame.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ballplate.calibration.file import default_calibration  # noqa: E402
from ballplate.calibration.plate import plate_rotation  # noqa: E402
from ballplate.deploy.render import FrameRenderer, RenderConfig, Scene  # noqa: E402
from ballplate.deploy.tracker import BallLocator, detect_ball  # noqa: E402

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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--threads", type=int, default=1,
                   help="cv2.setNumThreads (-1 = OpenCV default, 0 = no threading)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    cv2.setNumThreads(args.threads)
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
    if args.json:
        args.json.write_text(json.dumps({
            "baseline_ms": b, "tracker_full_ms": float(np.median(t_full)),
            "tracker_roi_ms": float(np.median(t_roi)),
            "locator_ms": float(np.median(t_locate)), "render_ms": float(np.median(t_render)),
            "render_robust_ms": float(np.median(t_render_robust)), "rms_mm": rms_mm,
            "robust_detection_rate": found / n, "false_detections": false_hits}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
