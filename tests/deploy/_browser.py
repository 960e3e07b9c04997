"""Headless Chromium from the Debian packages, driven over chromedriver's W3C WebDriver HTTP API
(loopback only; no downloaded browser, no Python WebDriver package)."""

from __future__ import annotations

import base64
import json
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--window-size=1120,1000"]


def missing() -> str | None:
    """Why the browser cannot run here, or None."""
    for path in (CHROMIUM, CHROMEDRIVER):
        if shutil.which(path) is None:
            return f"{path} not installed (Debian packages chromium, chromium-driver)"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Browser:
    """One headless Chromium session with a fresh profile; a context manager."""

    def __init__(self, timeout_s: float = 60.0, niceness: int = 0) -> None:
        self.port = _free_port()
        self.profile = tempfile.TemporaryDirectory(prefix="ballplate-chromium-")
        prefix = ["nice", "-n", str(niceness)] if niceness else []
        self.driver = subprocess.Popen(prefix + [CHROMEDRIVER, f"--port={self.port}"],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.base = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self._call("GET", "/status")
                break
            except OSError:
                if time.monotonic() > deadline or self.driver.poll() is not None:
                    self.close()
                    raise
                time.sleep(0.1)
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": CHROMIUM,
                                   "args": ARGS + [f"--user-data-dir={self.profile.name}"]}}}}
        try:
            self.session = self._call("POST", "/session", caps, timeout_s)["sessionId"]
        except Exception:
            self.close()
            raise

    def _call(self, method: str, path: str, body: Any = None, timeout_s: float = 30.0) -> Any:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=timeout_s) as r:
            return json.loads(r.read())["value"]

    def get(self, url: str) -> None:
        self._call("POST", f"/session/{self.session}/url", {"url": url})

    def run(self, script: str, *args: Any) -> Any:
        """Run JavaScript in the page (``return ...`` gives the value)."""
        return self._call("POST", f"/session/{self.session}/execute/sync",
                          {"script": script, "args": list(args)})

    def screenshot_png(self) -> bytes:
        return base64.b64decode(self._call("GET", f"/session/{self.session}/screenshot"))

    def close(self) -> None:
        try:
            if getattr(self, "session", None):
                self._call("DELETE", f"/session/{self.session}")
        except OSError:
            pass
        finally:
            if self.driver.poll() is None:
                self.driver.terminate()
                try:
                    self.driver.wait(10)
                except subprocess.TimeoutExpired:
                    self.driver.kill()
            self.profile.cleanup()

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# Draws the camera <img> into a canvas and sums its pixels: changes when a new frame shows.
IMAGE_SIGNATURE = """
const img = document.getElementById('camera');
if (!img || !img.naturalWidth) return null;
const c = document.createElement('canvas'); c.width = 160; c.height = 120;
const g = c.getContext('2d'); g.drawImage(img, 0, 0, 160, 120);
const d = g.getImageData(0, 0, 160, 120).data; let s = 0;
for (let i = 0; i < d.length; i += 7) s = (s * 31 + d[i]) % 1000000007;
return s;
"""

CANVAS_SIGNATURE = """
const out = {};
for (const id of ['path', 'pos', 'tilt', 'timing']) {
  const c = document.getElementById(id); const d = c.getContext('2d')
      .getImageData(0, 0, c.width, c.height).data;
  let s = 0, ink = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3]) { ink++; s = (s * 31 + d[i] + i) % 1000000007; }
  }
  out[id] = [s, ink];
}
out.stats = window.viewStats;
return out;
"""
