"""Issue 16: the demo on a 5 % bit-flip line, and with its device killed mid-run (a clean exit 1
with the summary and --json written, not a traceback)."""

from __future__ import annotations

import json
import threading

import pytest

from ballplate.simulated import demo, device_sim

pytestmark = [pytest.mark.hil, pytest.mark.slow]


def test_demo_runs_on_a_line_with_five_percent_bit_flips(tmp_path, capsys) -> None:
    code = demo.main(["--episodes", "1", "--episode-s", "2", "--no-compare-sim",
                      "--corrupt-rate", "0.05", "--out", str(tmp_path / "o"),
                      "--json", str(tmp_path / "s.json")])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["episodes"] == 1
    assert summary["device"]["counters"]["flipped_bytes"] > 0
    assert summary["link_errors"] > 0


def test_demo_whose_device_dies_exits_1_and_still_writes_its_json(tmp_path, monkeypatch,
                                                                  capsys) -> None:
    real_start = device_sim.start_device_sim

    def start_and_kill_later(*args, **kwargs):
        handle = real_start(*args, **kwargs)
        threading.Timer(3.0, handle.process.kill).start()
        return handle

    monkeypatch.setattr(device_sim, "start_device_sim", start_and_kill_later)
    code = demo.main(["--episodes", "3", "--episode-s", "2", "--no-compare-sim",
                      "--out", str(tmp_path / "o"), "--json", str(tmp_path / "s.json")])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "Traceback" not in err and "lost" in err
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["device_error"]
    assert summary["episodes"] < 3
    assert summary["device_losses"] >= 1
