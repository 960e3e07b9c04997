"""A live view of the deploy loop in a browser: ``--view`` on ``ballplate-deploy`` and
``ballplate-demo``.

The page at ``http://127.0.0.1:PORT/`` shows the camera image with the detection drawn on it
(an MJPEG stream, ``/stream.mjpg``), the ball's path on the plate, the ball position and the tilt
over the last seconds, the loop's compute time (with its p99), and the link and device state
(``/state.json``, polled by the page).

The control loop must not wait for any of it, so the web server runs in a separate process
(``python -m ballplate.deploy.view``, at a lower priority) and the two share memory only: per
cycle the loop writes one row of numbers into a ring buffer (a few microseconds), and at most
``frame_rate_hz``
times a second it copies the newest frame and its detection into a shared image buffer behind a
sequence counter (a seqlock: the reader retries when the writer was busy). Drawing, JPEG
encoding, HTTP and the browser's requests all happen in the view process. Only loopback
addresses are served.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from multiprocessing import shared_memory
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from ballplate.validation import require_range

if TYPE_CHECKING:
    from ballplate.calibration.tracker import BallMeasurement
    from ballplate.deploy.loop import CycleResult, Locator

__all__ = ["LiveView", "ViewError", "ViewLocator"]

log = logging.getLogger(__name__)

MAX_SIZE = (960, 1280)
"""Largest frame (height, width) the view shows; larger frames are shown scaled down."""
RING = 4096
"""Cycles kept in the ring buffer (80 s at 50 Hz; the page shows ``history_s`` of them)."""
FIELDS = ("t_s", "u_m", "v_m", "ball_found", "tilt_x_rad", "tilt_y_rad", "compute_ms",
          "link_ok", "rtt_ms", "mode", "device_state", "true_u_m", "true_v_m", "cycle",
          "link_errors", "frame_age_ms")
MODES = ("active", "level_ball_lost", "level_link_lost", "level_stop")
DEVICE_STATES = ("boot", "idle", "armed", "failsafe")
_HEADER = 8  # int64: frame seq, height, width, frame index, rows written, (spare)
_DET = 4  # float64: centre x, y, radius, found
LOOPBACK = ("127.0.0.1", "localhost", "::1")
_MODE, _STATE = FIELDS.index("mode"), FIELDS.index("device_state")


class ViewError(RuntimeError):
    """The live view could not start (port taken, not a loopback address, ...)."""


def _layout() -> tuple[int, int, int, int]:
    """Byte offsets in the shared block: header, detection, rows, image; and the total."""
    header = _HEADER * 8
    det = header + _DET * 8
    rows = det + RING * len(FIELDS) * 8
    image = rows + MAX_SIZE[0] * MAX_SIZE[1] * 3
    return header, det, rows, image


class _Shared:
    """Numpy views on the shared block."""

    def __init__(self, shm: shared_memory.SharedMemory) -> None:
        header, det, rows, _ = _layout()
        buf = shm.buf
        self.header = np.ndarray((_HEADER,), np.int64, buf, 0)
        self.det = np.ndarray((_DET,), np.float64, buf, header)
        self.rows = np.ndarray((RING, len(FIELDS)), np.float64, buf, det)
        self._buf, self._image_offset = buf, rows

    def image(self, height: int, width: int) -> np.ndarray:
        """The shared image buffer as one contiguous (height, width, 3) frame."""
        return np.ndarray((height, width, 3), np.uint8, self._buf, self._image_offset)


def _code(value: Any, names: tuple[str, ...]) -> float:
    if isinstance(value, str):
        return float(names.index(value)) if value in names else -1.0
    return float("nan")


def _number(value: Any) -> float:
    if isinstance(value, (float, int)):
        return float(value)
    return math.nan


class LiveView:
    """The loop's side of the live view: starts the view process, takes frames and cycles.

    ``port`` 0 picks a free one (see :attr:`url`). Use as a context manager or call
    :meth:`close`.

    Raises:
        ViewError: ``host`` is not a loopback address, or the server could not start.
    """

    def __init__(self, port: int = 8765, host: str = "127.0.0.1", history_s: float = 10.0,
                 frame_rate_hz: float = 15.0, plate_half_size_m: float = 0.15,
                 start_timeout_s: float = 20.0) -> None:
        if host not in LOOPBACK:
            raise ViewError(f"the live view serves loopback addresses only "
                            f"({', '.join(LOOPBACK)}), got {host!r}")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ViewError(f"--view port must be in 0..65535, got {port!r}")
        require_range("", "frame_rate_hz", frame_rate_hz, lo=0, hi=60, lo_open=True,
                      error=ViewError)
        self.frame_period_s = 1.0 / frame_rate_hz
        self._shm = shared_memory.SharedMemory(create=True, size=_layout()[3])
        self._shared = _Shared(self._shm)
        self._shared.header[:] = 0
        self._shared.rows[:] = np.nan
        self._last_frame_t = -math.inf
        self._process: subprocess.Popen[str] | None = subprocess.Popen(
            [sys.executable, "-m", "ballplate.deploy.view", self._shm.name, host, str(port),
             repr(float(history_s)), repr(float(plate_half_size_m))],
            stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        answer = self._wait_for_port(start_timeout_s)
        if not answer.isdigit():
            self.close()
            raise ViewError(f"the live view cannot serve on {host}:{port}: "
                            f"{answer or 'the view process exited'}")
        self.host, self.port = host, int(answer)
        self.url = f"http://{host}:{self.port}/"
        """Where the page is."""

    def _wait_for_port(self, timeout_s: float) -> str:
        """The view process's first line: the port it listens on, or why it cannot."""
        import selectors

        assert self._process is not None and self._process.stdout is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self._process.stdout, selectors.EVENT_READ)
            if not sel.select(timeout_s):
                return f"no answer within {timeout_s} s"
        return self._process.stdout.readline().strip()

    def publish_frame(self, image: np.ndarray, center_px: Any = None, radius_px: float = math.nan,
                      found: bool = False, frame_index: int = 0) -> bool:
        """Offer a frame and its detection; copied only once per frame period. Returns whether
        it was copied."""
        now = time.monotonic()
        if now - self._last_frame_t < self.frame_period_s:
            return False
        self._last_frame_t = now
        s = self._shared
        h, w = image.shape[:2]
        if h > MAX_SIZE[0] or w > MAX_SIZE[1]:
            f = min(MAX_SIZE[0] / h, MAX_SIZE[1] / w)
            image = cv2.resize(image, (int(w * f), int(h * f)), interpolation=cv2.INTER_AREA)
            center_px = None if center_px is None else np.asarray(center_px, float) * f
            radius_px *= f
            h, w = image.shape[:2]
        s.header[0] += 1  # odd: being written
        np.copyto(s.image(h, w), image)
        s.header[1], s.header[2], s.header[3] = h, w, frame_index
        c = (math.nan, math.nan) if center_px is None else (float(center_px[0]),
                                                            float(center_px[1]))
        s.det[:] = (c[0], c[1], radius_px, 1.0 if found else 0.0)
        s.header[0] += 1
        return True

    def publish_cycle(self, row: dict[str, Any]) -> None:
        """One cycle's telemetry row (the loop's ``CycleResult.row``)."""
        values = [_number(row.get(k)) for k in FIELDS]
        values[_MODE] = _code(row.get("mode"), MODES)
        values[_STATE] = _code(row.get("device_state"), DEVICE_STATES)
        s = self._shared
        s.rows[int(s.header[4]) % RING] = values
        s.header[4] += 1

    def wrap(self, on_cycle: Callable[[CycleResult], None] | None
             ) -> Callable[[CycleResult], None]:
        """An ``on_cycle`` callback that publishes each cycle, then calls ``on_cycle``."""
        def publish(result: CycleResult) -> None:
            self.publish_cycle(result.row)
            if on_cycle is not None:
                on_cycle(result)
        return publish

    def close(self) -> None:
        """Stop the view process and free the shared memory (safe to call twice)."""
        process = getattr(self, "_process", None)
        if process is not None:
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(5.0)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(5.0)
            if process.stdout is not None:
                process.stdout.close()
            self._process = None
        if getattr(self, "_shm", None) is not None:
            self._shared = None  # type: ignore[assignment]
            self._shm.close()
            with contextlib.suppress(FileNotFoundError):
                self._shm.unlink()
            self._shm = None  # type: ignore[assignment]

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ViewLocator:
    """A locator that passes each frame and its detection to the live view."""

    def __init__(self, locator: Locator, view: LiveView) -> None:
        self.locator = locator
        self.view = view
        self._frames = 0

    def locate(self, image: np.ndarray, tilt_rad: Sequence[float] | None = None
               ) -> BallMeasurement:
        m = self.locator.locate(image, tilt_rad)
        d = getattr(m, "detection", None)
        self._frames += 1
        if d is not None and d.found:
            self.view.publish_frame(image, d.center_px, d.radius_px, True, self._frames)
        else:
            self.view.publish_frame(image, None, math.nan, False, self._frames)
        return m

    def __getattr__(self, name: str) -> Any:
        return getattr(self.locator, name)


# ---- the view process ------------------------------------------------------------------------

def _serve(shm_name: str, host: str, port: int, history_s: float,
           plate_half_size_m: float) -> None:
    """The view process: serve until terminated; the first stdout line is the port."""
    with contextlib.suppress(OSError):
        os.nice(10)
    cv2.setNumThreads(1)
    shm = shared_memory.SharedMemory(name=shm_name)
    # The loop's process owns the block: this process must not unlink it when it exits.
    with contextlib.suppress(Exception):
        from multiprocessing import resource_tracker

        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    shared = _Shared(shm)
    try:
        server = ThreadingHTTPServer((host, port), _handler(shared, history_s,
                                                            plate_half_size_m))
    except OSError as exc:
        print(str(exc), flush=True)
        return
    server.daemon_threads = True
    print(server.server_address[1], flush=True)
    server.serve_forever(poll_interval=0.2)


def _read_frame(shared: _Shared, last_seq: int) -> tuple[int, np.ndarray, np.ndarray, int] | None:
    """The newest frame if its sequence number moved on from ``last_seq`` (seqlock read)."""
    for _ in range(20):
        seq = int(shared.header[0])
        if seq == last_seq or seq == 0:
            return None
        if seq % 2:
            time.sleep(0.001)
            continue
        h, w, index = (int(v) for v in shared.header[1:4])
        image = shared.image(h, w).copy()
        det = shared.det.copy()
        if int(shared.header[0]) == seq:
            return seq, image, det, index
    return None


def _overlay(image: np.ndarray, det: np.ndarray, index: int) -> np.ndarray:
    if det[3] > 0 and np.all(np.isfinite(det[:3])):
        c = (int(round(det[0] * 16)), int(round(det[1] * 16)))
        cv2.circle(image, c, int(round(det[2] * 16)), (60, 255, 60), 2, cv2.LINE_AA, 4)
        cv2.drawMarker(image, (int(round(det[0])), int(round(det[1]))), (60, 255, 60),
                       cv2.MARKER_CROSS, 12, 1, cv2.LINE_AA)
        label = f"frame {index}  ball ({det[0]:.1f}, {det[1]:.1f}) px"
    else:
        label = f"frame {index}  no ball"
    cv2.putText(image, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3,
                cv2.LINE_AA)
    cv2.putText(image, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1,
                cv2.LINE_AA)
    return image


def _state(shared: _Shared, history_s: float, plate_half_size_m: float) -> dict[str, Any]:
    written = int(shared.header[4])
    n = min(written, RING)
    if n == 0:
        return {"cycles": 0, "plate_half_size_m": plate_half_size_m, "series": {},
                "latest": {}, "frame_index": int(shared.header[3])}
    slots = (np.arange(written - n, written) % RING)
    rows = shared.rows[slots].copy()
    t = rows[:, 0]
    keep = np.isfinite(t) & (t >= np.nanmax(t) - history_s)
    rows = rows[keep]
    cols = {k: rows[:, i] for i, k in enumerate(FIELDS)}
    compute = cols["compute_ms"][np.isfinite(cols["compute_ms"])]
    latest = rows[-1]

    def clean(a: np.ndarray) -> list[float | None]:
        return [None if not math.isfinite(v) else round(float(v), 6) for v in a]

    mode = int(latest[FIELDS.index("mode")]) if math.isfinite(latest[FIELDS.index("mode")]) \
        else -1
    state = latest[FIELDS.index("device_state")]
    dt = np.diff(cols["t_s"])
    return {
        "cycles": written, "plate_half_size_m": plate_half_size_m,
        "frame_index": int(shared.header[3]),
        "series": {k: clean(cols[k] - (cols["t_s"][-1] if k == "t_s" else 0))
                   for k in ("t_s", "u_m", "v_m", "true_u_m", "true_v_m", "tilt_x_rad",
                             "tilt_y_rad", "compute_ms", "ball_found")},
        "latest": {
            "t_s": float(latest[0]),
            "link_ok": bool(latest[FIELDS.index("link_ok")] == 1),
            "rtt_ms": clean(latest[[FIELDS.index("rtt_ms")]])[0],
            "link_errors": clean(latest[[FIELDS.index("link_errors")]])[0],
            "frame_age_ms": clean(latest[[FIELDS.index("frame_age_ms")]])[0],
            "mode": MODES[mode] if 0 <= mode < len(MODES) else "?",
            "device_state": DEVICE_STATES[int(state)]
            if math.isfinite(state) and 0 <= int(state) < len(DEVICE_STATES) else "?",
            "compute_ms_p50": float(np.percentile(compute, 50)) if len(compute) else None,
            "compute_ms_p99": float(np.percentile(compute, 99)) if len(compute) else None,
            "loop_hz": float(1.0 / np.median(dt)) if len(dt) and np.median(dt) > 0 else None},
    }


def _handler(shared: _Shared, history_s: float, plate_half_size_m: float) -> type:
    class Handler(BaseHTTPRequestHandler):
        server_version = "ballplate-view"

        def log_message(self, *args: Any) -> None:  # keep the terminal quiet
            pass

        def _send(self, body: bytes, kind: str) -> None:
            self.send_response(200)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802 - the http.server API
            path = self.path.split("?")[0]
            if path == "/":
                self._send(PAGE.encode(), "text/html; charset=utf-8")
            elif path == "/state.json":
                self._send(json.dumps(_state(shared, history_s, plate_half_size_m)).encode(),
                           "application/json")
            elif path == "/frame.jpg":
                got = _read_frame(shared, -1)
                if got is None:
                    self.send_error(503, "no frame yet")
                    return
                _, image, det, index = got
                ok, data = cv2.imencode(".jpg", _overlay(image, det, index))
                self._send(data.tobytes(), "image/jpeg")
            elif path == "/stream.mjpg":
                self._stream()
            else:
                self.send_error(404)

        def _stream(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            last = -1
            try:
                while True:
                    got = _read_frame(shared, last)
                    if got is None:
                        time.sleep(0.02)
                        continue
                    last, image, det, index = got
                    ok, data = cv2.imencode(".jpg", _overlay(image, det, index),
                                            [cv2.IMWRITE_JPEG_QUALITY, 80])
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                     + str(len(data)).encode() + b"\r\n\r\n" + data.tobytes()
                                     + b"\r\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError, OSError):
                return

    return Handler


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>ballplate live view</title>
<style>
body { font-family: sans-serif; margin: 12px; background: #1d1f21; color: #ddd; }
h1 { font-size: 18px; margin: 0 0 8px 0; }
.grid { display: grid; grid-template-columns: auto auto; gap: 10px; align-items: start; }
.panel { background: #282a2e; padding: 8px; border-radius: 6px; }
.panel h2 { font-size: 13px; margin: 0 0 4px 0; color: #aaa; font-weight: normal; }
#status td { padding: 1px 8px 1px 0; font-size: 13px; }
.ok { color: #7c7; } .bad { color: #e66; }
canvas { background: #1d1f21; display: block; }
</style></head><body>
<h1>ballplate live view</h1>
<div class="grid">
 <div class="panel"><h2>camera, detection drawn</h2>
  <img id="camera" src="/stream.mjpg" width="640" height="480" alt="camera"></div>
 <div class="panel"><h2>ball path on the plate (last seconds; grey: truth)</h2>
  <canvas id="path" width="300" height="300"></canvas>
  <h2 style="margin-top:8px">state</h2><table id="status"></table></div>
 <div class="panel"><h2>ball position (m) over time</h2>
  <canvas id="pos" width="640" height="150"></canvas></div>
 <div class="panel"><h2>tilt (rad) over time</h2>
  <canvas id="tilt" width="300" height="150"></canvas></div>
 <div class="panel"><h2>loop compute time (ms), frame to set-point</h2>
  <canvas id="timing" width="640" height="120"></canvas></div>
</div>
<script>
window.viewStats = {polls: 0, redraws: 0, lastT: null, cycles: 0, errors: 0};
function series(ctx, w, h, t, ys, colors, lo, hi, span) {
  ctx.strokeStyle = '#444'; ctx.beginPath(); ctx.moveTo(0, h/2); ctx.lineTo(w, h/2); ctx.stroke();
  ys.forEach(function(y, k) {
    ctx.strokeStyle = colors[k]; ctx.beginPath(); var pen = false;
    for (var i = 0; i < t.length; i++) {
      if (y[i] === null || t[i] === null) continue;  // a cycle without a new frame
      var px = w + t[i] / span * w, py = h - (y[i] - lo) / (hi - lo) * h;
      if (pen) ctx.lineTo(px, py); else ctx.moveTo(px, py); pen = true;
    }
    ctx.stroke();
  });
}
function draw(s) {
  var S = s.series, L = s.latest, H = s.plate_half_size_m, span = 10;
  var c = document.getElementById('path').getContext('2d');
  c.clearRect(0, 0, 300, 300); c.strokeStyle = '#777'; c.strokeRect(10, 10, 280, 280);
  function pp(x, y) { return [150 + x / H * 140, 150 - y / H * 140]; }
  [['true_u_m', 'true_v_m', '#888'], ['u_m', 'v_m', '#f90']].forEach(function(k) {
    var xs = S[k[0]] || [], ys = S[k[1]] || []; c.strokeStyle = k[2]; c.beginPath();
    var pen = false;
    for (var i = 0; i < xs.length; i++) {
      if (xs[i] === null || ys[i] === null) continue;
      var p = pp(xs[i], ys[i]); if (pen) c.lineTo(p[0], p[1]); else c.moveTo(p[0], p[1]);
      pen = true;
    }
    c.stroke();
  });
  var xs = S.u_m || [], ys = S.v_m || [];
  for (var i = xs.length - 1; i >= 0; i--) if (xs[i] !== null) {
    var p = pp(xs[i], ys[i]); c.fillStyle = '#f90'; c.beginPath();
    c.arc(p[0], p[1], 5, 0, 6.283); c.fill(); break; }
  var t = S.t_s || [];
  var g = document.getElementById('pos').getContext('2d'); g.clearRect(0, 0, 640, 150);
  series(g, 640, 150, t, [S.u_m || [], S.v_m || []], ['#f90', '#6af'], -H, H, span);
  g = document.getElementById('tilt').getContext('2d'); g.clearRect(0, 0, 300, 150);
  series(g, 300, 150, t, [S.tilt_x_rad || [], S.tilt_y_rad || []], ['#e66', '#7c7'],
         -0.35, 0.35, span);
  g = document.getElementById('timing').getContext('2d'); g.clearRect(0, 0, 640, 120);
  var top = Math.max(2, (L.compute_ms_p99 || 1) * 1.5);
  series(g, 640, 120, t, [S.compute_ms || []], ['#fc6'], 0, top, span);
  g.fillStyle = '#aaa'; g.fillText('0 .. ' + top.toFixed(1) + ' ms', 4, 12);
  function f(v, d) { return v === null || v === undefined ? '-' : v.toFixed(d); }
  var rows = [
    ['link', L.link_ok ? '<span class="ok">ok</span>' : '<span class="bad">down</span>'],
    ['device', L.device_state], ['supervisor', L.mode], ['round trip', f(L.rtt_ms, 2) + ' ms'],
    ['link errors', f(L.link_errors, 0)], ['loop', f(L.loop_hz, 1) + ' Hz'],
    ['compute p50 / p99', f(L.compute_ms_p50, 2) + ' / ' + f(L.compute_ms_p99, 2) + ' ms'],
    ['frame age', f(L.frame_age_ms, 1) + ' ms'], ['frame', String(s.frame_index)],
    ['cycles', String(s.cycles)]];
  document.getElementById('status').innerHTML = rows.map(function(r) {
    return '<tr><td>' + r[0] + '</td><td>' + r[1] + '</td></tr>'; }).join('');
  window.viewStats.redraws += 1; window.viewStats.lastT = L.t_s;
  window.viewStats.cycles = s.cycles;
}
function poll() {
  fetch('/state.json', {cache: 'no-store'}).then(function(r) { return r.json(); })
    .then(function(s) { window.viewStats.polls += 1; if (s.cycles > 0) draw(s); })
    .catch(function() { window.viewStats.errors += 1; })
    .finally(function() { setTimeout(poll, 200); });
}
poll();
</script></body></html>
"""


if __name__ == "__main__":
    _serve(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]))
