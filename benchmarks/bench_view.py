"""Does the live view slow the control loop? The demo's loop with and without ``--view``.

    .venv/bin/python benchmarks/bench_view.py [--episodes 2] [--pairs 2] [--screenshot PNG]

Runs the hardware-in-the-loop demo (simulated device on a pty, realistic frames, tracker, policy)
``--pairs`` times without and with the live view, alternating, each with ``--episodes`` balls
and no pure-simulation run. During every run with the view a headless Chromium (the Debian
package, over chromedriver) has the page open, so the stream is encoded and the plots are
served the whole time. Reported per run: the loop's compute latency (frame in hand to set-point
written, the demo's ``latency_ms_p50``/``p99``) and deadline misses; the baseline is the runs
without the view, in the same session. The load average is printed next to each run.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ballplate.cpu import describe  # noqa: E402
from ballplate.simulated.demo import DemoConfig, run_demo  # noqa: E402
from tests.deploy import _browser  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _watch(url: str, stop: threading.Event, screenshot: Path | None, result: dict) -> None:
    """Open the page in headless Chromium as soon as it is served, keep it open until stopped."""
    deadline = time.monotonic() + 120
    while not stop.is_set() and time.monotonic() < deadline:
        try:
            urllib.request.urlopen(url + "state.json", timeout=2).read()
            break
        except OSError:
            time.sleep(0.2)
    with _browser.Browser(niceness=19) as browser:
        browser.get(url)
        result["opened"] = True
        shot_at = time.monotonic() + 8
        while not stop.wait(0.5):
            if screenshot is not None and "screenshot" not in result and \
                    time.monotonic() > shot_at:
                screenshot.parent.mkdir(parents=True, exist_ok=True)
                screenshot.write_bytes(browser.screenshot_png())
                result["screenshot"] = str(screenshot)
        result["stats"] = browser.run("return window.viewStats")


def one_run(episodes: int, view: bool, screenshot: Path | None, seed: int,
            browser: bool = True) -> dict:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-view-") as out:
        port = _free_port() if view else None
        stop, watched = threading.Event(), {}
        watcher = None
        if view and browser:
            watcher = threading.Thread(target=_watch, daemon=True, args=(
                f"http://127.0.0.1:{port}/", stop, screenshot, watched))
            watcher.start()
        try:
            s = run_demo(DemoConfig(episodes=episodes, seed=seed, out_dir=out,
                                    compare_sim=False, view_port=port), progress=False)
        finally:
            stop.set()
            if watcher is not None:
                watcher.join(30)
    return {"view": view, "browser_open": view and browser, "load": load,
            "p50_ms": s["latency_ms_p50"],
            "p99_ms": s["latency_ms_p99"], "deadline_misses": s["deadline_misses"],
            "cycles": s["cycles"], "success_rate": s["success_rate"], "browser": watched}


def loop_side_cost(n: int = 2000) -> tuple[float, float]:
    """What the loop itself spends on the view: one row per cycle, one 640x480 frame copy per
    frame period (median microseconds per call)."""
    import numpy as np

    from ballplate.deploy.view import LiveView

    image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    row = {"t_s": 1.0, "u_m": 0.01, "v_m": -0.02, "ball_found": 1, "tilt_x_rad": 0.01,
           "tilt_y_rad": 0.0, "compute_ms": 1.2, "link_ok": 1, "rtt_ms": 3.0, "mode": "active",
           "device_state": "armed", "cycle": 5}
    with LiveView(0) as view:
        rows, frames = [], []
        for i in range(n):
            t0 = time.perf_counter()
            view.publish_cycle(row)
            t1 = time.perf_counter()
            view._last_frame_t = -1e9  # force the copy (it is rate-limited to 15/s)
            view.publish_frame(image, (320.0, 240.0), 20.0, True, i)
            t2 = time.perf_counter()
            rows.append(t1 - t0)
            frames.append(t2 - t1)
    return float(np.median(rows)) * 1e6, float(np.median(frames)) * 1e6


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--pairs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--screenshot", type=Path, default=None,
                   help="save a screenshot of the page (PNG) during the first run with the view")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    print(describe())  # the CPU these figures come from
    if _browser.missing():
        print(f"bench_view: {_browser.missing()}", file=sys.stderr)
        return 2
    row_us, frame_us = loop_side_cost()
    print(f"load {os.getloadavg()[0]:.2f}: the loop's own cost of the view: {row_us:.1f} us per "
          f"cycle (one row), {frame_us:.0f} us per frame copied (640x480, at most 15/s)")
    runs = []
    labels = {(False, False): "without view          ", (True, False): "view, no browser      ",
              (True, True): "view + Chromium (nice)"}
    for k in range(args.pairs):
        for view, browser in ((False, False), (True, False), (True, True)):
            r = one_run(args.episodes, view, args.screenshot if k == 0 else None, args.seed,
                        browser)
            runs.append(r)
            print(f"{labels[(view, browser)]}  load {r['load']:.2f}  compute p50 "
                  f"{r['p50_ms']:.3f} ms  p99 {r['p99_ms']:.3f} ms  deadline misses "
                  f"{r['deadline_misses']} of {r['cycles']}"
                  + (f"  page redraws {r['browser'].get('stats', {}).get('redraws')}"
                     if browser else ""), flush=True)
    base = [r["p99_ms"] for r in runs if not r["view"]]
    mb = sum(base) / len(base)
    for browser in (False, True):
        v = [r["p99_ms"] for r in runs if r["view"] and r["browser_open"] == browser]
        mv = sum(v) / len(v)
        print(f"mean p99 without the view {mb:.3f} ms, {labels[(True, browser)].strip()} "
              f"{mv:.3f} ms: difference {mv - mb:+.3f} ms (ratio {mv / mb:.2f}x); target "
              f"within 0.5 ms")
    if args.json:
        args.json.write_text(json.dumps(runs, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
