"""The live view (``--view``): its server, its data, and the page in a real headless Chromium."""

from __future__ import annotations

import math
import threading
import time
import urllib.request

import cv2
import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.calibration.plate import plate_rotation
from ballplate.calibration.tracker import BallLocator
from ballplate.deploy.view import LiveView, ViewError, ViewLocator
from ballplate.simulated.render import FrameRenderer, RenderConfig, Scene

from . import _browser

CAL = default_calibration()


class _Feeder:
    """A ball rolling round the plate: rendered frames through the real tracker into the view,
    and one telemetry row per 20 ms cycle, from a thread (as the loop would)."""

    def __init__(self, view: LiveView) -> None:
        self.view = view
        self.renderer = FrameRenderer(CAL, RenderConfig.realistic(hand_probability=0.0))
        self.locator = ViewLocator(BallLocator(CAL), view)
        self.stop = threading.Event()
        self.cycles = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self.stop.is_set():
            t = time.monotonic() - t0
            xy = np.array([0.08 * math.cos(2 * t), 0.08 * math.sin(2 * t)])
            tilt = (0.05 * math.sin(3 * t), 0.05 * math.cos(3 * t))
            scene = Scene(plate_rotation(*tilt) @ np.array([*xy, 0.02]), 0.02, tilt, 0.15)
            image, _ = self.renderer.render(scene)
            m = self.locator.locate(image, tilt)
            self.view.publish_cycle({
                "t_s": time.monotonic(), "u_m": float(m.position_m[0]),
                "v_m": float(m.position_m[1]), "ball_found": int(m.found),
                "true_u_m": float(xy[0]), "true_v_m": float(xy[1]),
                "tilt_x_rad": tilt[0], "tilt_y_rad": tilt[1], "compute_ms": 0.8 + 0.2 * (
                    self.cycles % 5), "link_ok": 1, "rtt_ms": 2.5, "mode": "active",
                "device_state": "armed", "cycle": self.cycles})
            self.cycles += 1
            time.sleep(0.02)

    def __enter__(self) -> _Feeder:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)


def _wait(predicate, timeout_s: float = 30.0, step_s: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(step_s)
    raise AssertionError("timed out")


def _get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.read()


def test_view_serves_the_state_the_frame_and_an_mjpeg_stream() -> None:
    import json

    with LiveView(0) as view, _Feeder(view) as feeder:
        assert view.url.startswith("http://127.0.0.1:")
        _wait(lambda: feeder.cycles > 20)
        state = json.loads(_get(view.url + "state.json"))
        assert state["cycles"] >= 20 and state["latest"]["device_state"] == "armed"
        assert state["latest"]["mode"] == "active" and state["latest"]["link_ok"] is True
        u = [v for v in state["series"]["u_m"] if v is not None]
        true_u = [v for v in state["series"]["true_u_m"] if v is not None]
        assert len(u) > 10 and abs(u[-1] - true_u[-1]) < 3e-3  # the tracker's, on the plate
        frame = cv2.imdecode(np.frombuffer(_get(view.url + "frame.jpg"), np.uint8),
                             cv2.IMREAD_COLOR)
        assert frame.shape == (480, 640, 3)
        assert b"<canvas" in _get(view.url)
        with urllib.request.urlopen(view.url + "stream.mjpg", timeout=10) as r:
            assert "multipart/x-mixed-replace" in r.headers["Content-Type"]
            data = b""
            while data.count(b"--frame") < 3:
                data += r.read1(65536)
        parts = [p for p in data.split(b"--frame") if b"\r\n\r\n" in p][:2]
        jpegs = [p.split(b"\r\n\r\n", 1)[1] for p in parts]
        assert all(j.startswith(b"\xff\xd8") for j in jpegs) and jpegs[0] != jpegs[1]
        assert _get(view.url + "state.json")  # still serving after a stream client left
    assert view._process is None


def test_view_serves_loopback_only_and_reports_a_taken_port() -> None:
    with pytest.raises(ViewError, match="loopback"):
        LiveView(0, host="0.0.0.0")
    with LiveView(0) as first, pytest.raises(ViewError, match="cannot serve"):
        LiveView(first.port)


@pytest.mark.skipif(_browser.missing() is not None, reason=str(_browser.missing()))
def test_page_loads_the_image_updates_and_the_plots_move_in_headless_chromium(tmp_path) -> None:
    with LiveView(0) as view, _Feeder(view), _browser.Browser() as browser:
        browser.get(view.url)
        first_image = _wait(lambda: browser.run(_browser.IMAGE_SIGNATURE), 30)
        first = _wait(lambda: (lambda s: s if s["stats"]["redraws"] > 0 else None)(
            browser.run(_browser.CANVAS_SIGNATURE)), 30)
        time.sleep(1.5)
        second_image = browser.run(_browser.IMAGE_SIGNATURE)
        second = browser.run(_browser.CANVAS_SIGNATURE)
        assert second_image != first_image  # the MJPEG image updates
        assert second["stats"]["redraws"] > first["stats"]["redraws"] + 3
        assert second["stats"]["cycles"] > first["stats"]["cycles"]
        for plot in ("path", "pos", "tilt", "timing"):
            assert second[plot][1] > 50, plot  # something is drawn
        for plot in ("path", "pos", "tilt"):
            assert second[plot] != first[plot], plot  # and it moves
        text = browser.run("return document.getElementById('status').innerText")
        assert "armed" in text and "active" in text
        png = browser.screenshot_png()
        assert png.startswith(b"\x89PNG")
        (tmp_path / "view.png").write_bytes(png)


def test_deploy_and_demo_refuse_a_bad_view_port_with_one_line(capsys) -> None:
    from ballplate.deploy.cli import main as deploy
    from ballplate.simulated.demo import main as demo

    assert deploy(["--port", "/dev/null-nothing", "--calibration", "sim", "--view", "70000",
                   "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "port must be in 0..65535" in err and "Traceback" not in err
    assert demo(["--view", "-1", "--episodes", "1"]) == 2
    assert "port must be in 0..65535" in capsys.readouterr().err
