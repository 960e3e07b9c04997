"""The evaluation harness: metrics, files, and errors."""

from __future__ import annotations

import json

from ballplate.sim.evaluate import settle_time
from ballplate.training.evaluate import main


def testsettle_time_definition() -> None:
    import numpy as np

    d = np.array([0.05, 0.03, 0.01, 0.03, 0.01, 0.005, 0.004])
    assert settle_time(d, 0.02, 0.1) == 0.4  # inside from the 5th sample on
    assert settle_time(d, 0.001, 0.1) is None
    assert settle_time(np.array([0.001, 0.001]), 0.02, 0.1) == 0.0


def test_cli_writes_json_and_figures(tmp_path, capsys) -> None:
    rc = main(["--controller", "lqr", "--scenarios", "edge", "--episodes", "3", "--seed", "2",
               "--out", str(tmp_path), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "| lqr | edge |" in out
    data = json.loads((tmp_path / "lqr_rig_edge.json").read_text())
    assert data["episodes"] == 3 and len(data["episode_results"]) == 3
    assert 0.0 <= data["success_rate"] <= 1.0 and data["feasible"] is not None
    assert (tmp_path / "lqr_rig_edge_returns.png").stat().st_size > 1000
    assert (tmp_path / "lqr_rig_edge_trajectories.png").stat().st_size > 1000
    assert not list(tmp_path.glob(".*tmp"))


def test_cli_rejects_bad_controller_and_set(tmp_path, capsys) -> None:
    assert main(["--controller", str(tmp_path / "missing.onnx"), "--out", str(tmp_path),
                 "--no-progress"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["--controller", "mpc", "--no-progress"]) == 2
    try:
        main(["--scenarios", "easy"])
    except SystemExit as exc:
        assert exc.code == 2
    else:
        raise AssertionError("unknown scenario set accepted")
