"""Issue 22 item 5: the closing summary of ballplate-deploy and ballplate-demo is a short table a
person reads (balls kept, latency p50/p99, deadline misses, link errors, device losses), and the
JSON still goes to the files given."""

from __future__ import annotations

import json

import pytest

SUMMARY = {"cycles": 1500, "deadline_misses": 3, "latency_ms_p50": 1.234, "latency_ms_p99": 4.5,
           "link_errors": 7, "reconnects": 1, "device_losses": 2, "device_lost_at_end": True,
           "levelled_s": 0.5, "ball_detected_fraction": 0.9876}


def _table(text: str) -> dict[str, str]:
    """name -> value of the table's lines (two spaces or more between them)."""
    rows = {}
    for line in text.splitlines():
        if line.startswith("  ") and "  " in line.strip():
            name, value = line.strip().split("  ", 1)
            rows[name.strip()] = value.strip()
    return rows


def test_the_table_has_one_line_per_figure() -> None:
    from ballplate.deploy.telemetry import summary_table

    text = summary_table(SUMMARY, [("balls kept", "6 of 8")])
    assert _table(text) == {
        "balls kept": "6 of 8",
        "ball seen": "98.8 % of 1500 cycles",
        "latency p50 / p99": "1.23 / 4.50 ms",
        "deadline misses": "3 of 1500 cycles",
        "link errors": "7",
        "reconnects": "1",
        "device losses": "2 (lost at the end)",
        "plate levelled": "0.50 s",
    }
    assert text.splitlines()[0].strip().startswith("balls kept")
    # the values line up in one column
    assert len({line.index(value) for line, value in zip(text.splitlines(),
                                                          _table(text).values(), strict=True)}) == 1


def test_a_run_without_cycles_still_reads() -> None:
    from ballplate.deploy.telemetry import summary_table

    rows = _table(summary_table({"cycles": 0, "latency_ms_p50": None, "latency_ms_p99": None}))
    assert rows["latency p50 / p99"] == "- / - ms"
    assert rows["deadline misses"] == "0 of 0 cycles" and rows["device losses"] == "0"


@pytest.mark.hil
def test_deploy_prints_the_table_and_writes_the_json(tmp_path, capsys) -> None:
    from ballplate.deploy.cli import main
    from ballplate.simulated.device_sim import start_device_sim

    handle = start_device_sim(115200, world_state_path=tmp_path / "world.bin")
    try:
        handle.drop_ball(0.0, 0.0)
        code = main(["--policy", "lqr", "--port", handle.device_path, "--camera", "sim",
                     "--world-state", str(tmp_path / "world.bin"), "--calibration", "sim",
                     "--duration", "1.5", "--out", str(tmp_path / "out")])
    finally:
        handle.stop()
    out = capsys.readouterr().out
    assert code == 0, out
    assert "{" not in out  # a table, not JSON
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    rows = _table(out)
    assert rows["latency p50 / p99"] == (f"{summary['latency_ms_p50']:.2f} / "
                                         f"{summary['latency_ms_p99']:.2f} ms")
    assert rows["deadline misses"] == f"{summary['deadline_misses']} of {summary['cycles']} cycles"
    assert rows["link errors"] == str(summary["link_errors"])
    assert rows["device losses"] == str(summary["device_losses"]) == "0"
    assert summary["cycles"] > 40


@pytest.mark.hil
@pytest.mark.slow
def test_demo_prints_balls_kept_beside_the_simulator_and_writes_the_json(tmp_path,
                                                                        capsys) -> None:
    from ballplate.simulated import demo

    code = demo.main(["--episodes", "2", "--episode-s", "2", "--out", str(tmp_path / "o"),
                      "--json", str(tmp_path / "s.json")])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "{" not in out
    summary = json.loads((tmp_path / "s.json").read_text())
    assert json.loads((tmp_path / "o" / "summary.json").read_text()) == summary
    kept = sum(not e["dropped"] for e in summary["episode_results"])
    sim_kept = sum(not e["dropped"] for e in summary["sim_episode_results"])
    rows = _table(out)
    assert rows["balls kept"] == f"{kept} of 2 (simulation: {sim_kept} of 2)"
    centred = sum(e["success"] for e in summary["episode_results"])
    assert rows["balls centred"].startswith(f"{centred} of 2 (simulation: ")
    assert rows["latency p50 / p99"] == (f"{summary['latency_ms_p50']:.2f} / "
                                         f"{summary['latency_ms_p99']:.2f} ms")
    assert rows["deadline misses"] == f"{summary['deadline_misses']} of {summary['cycles']} cycles"
    assert rows["link errors"] == str(summary["link_errors"])
    assert rows["device losses"] == "0"
    assert str(tmp_path / "s.json") in out
