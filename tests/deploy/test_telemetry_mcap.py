"""Telemetry to MCAP (what Foxglove opens), read back with the ``mcap`` package's own reader."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from ballplate.deploy.telemetry import TELEMETRY_COLUMNS, TelemetryLog, load_telemetry
from ballplate.deploy.telemetry_export import MissingExtraError, export_mcap, main


def write_run(run: Path, cycles: int = 50) -> None:
    """A run folder as the deploy loop leaves it: telemetry.csv (the real writer) and summary."""
    run.mkdir(parents=True, exist_ok=True)
    with TelemetryLog(run / "telemetry.csv") as log:
        for i in range(cycles):
            found = i % 7 != 3
            log.write({"cycle": i, "t_s": 100.0 + 0.02 * i, "lateness_ms": 0.1 * (i % 3),
                       "compute_ms": 1.5 + 0.01 * i, "ball_found": int(found),
                       "u_m": 0.05 - 0.001 * i if found else "", "v_m": -0.02 + 0.0005 * i,
                       "tilt_x_rad": 0.01, "tilt_y_rad": -0.005 * (i % 5), "mode": "RUN",
                       "device_state": "ARMED", "link_ok": 1, "episode": i // 25})
    (run / "summary.json").write_text(json.dumps({"cycles": cycles, "latency_ms_p50": 1.7}))
    os.utime(run / "telemetry.csv", (1_760_000_000.0, 1_760_000_000.0))


def read_back(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        messages = [(schema, channel, message) for schema, channel, message
                    in reader.iter_messages()]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return header, summary, messages, metadata


def test_round_trip_through_the_mcap_reader(tmp_path: Path) -> None:
    run = tmp_path / "run"
    write_run(run)
    out = export_mcap(run)
    assert out == run / "telemetry.mcap"
    header, summary, messages, metadata = read_back(out)
    assert header.library == "ballplate"
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == {"/ballplate/telemetry", "/ballplate/summary"}
    for channel in topics.values():
        assert channel.message_encoding == "json"
        assert summary.schemas[channel.schema_id].encoding == "jsonschema"
    schema = json.loads(summary.schemas[topics["/ballplate/telemetry"].schema_id].data)
    assert set(schema["properties"]) == set(TELEMETRY_COLUMNS)
    assert summary.statistics.message_count == 51
    first_schema, first_channel, first = messages[0]
    assert first_channel.topic == "/ballplate/summary"
    assert json.loads(first.data) == {"cycles": 50, "latency_ms_p50": 1.7}

    csv_columns = load_telemetry(run / "telemetry.csv")
    rows = [json.loads(m.data) for _, c, m in messages if c.topic == "/ballplate/telemetry"]
    assert len(rows) == 50
    for i, row in enumerate(rows):
        assert set(row) == set(TELEMETRY_COLUMNS)
        for name, value in row.items():
            expected = csv_columns[name][i]
            if isinstance(expected, str):
                assert value == (expected or None)
            elif math.isnan(expected):
                assert value is None  # an empty cell (JSON has no NaN)
            else:
                assert value == pytest.approx(expected, rel=1e-12)
    times = [m.log_time for _, c, m in messages if c.topic == "/ballplate/telemetry"]
    assert times == sorted(times)
    assert times[-1] == 1_760_000_000 * 10**9  # the last cycle at the file's end time
    assert times[1] - times[0] == pytest.approx(0.02e9, abs=10)
    assert metadata["ballplate"]["cycles"] == "50"


def test_cli_export_and_bad_folders(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    write_run(run, cycles=5)
    assert main(["export", str(run), "--mcap", "-o", str(tmp_path / "x.mcap")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert read_back(tmp_path / "x.mcap")[1].statistics.message_count == 6
    assert main(["export", str(tmp_path / "empty"), "--mcap"]) == 2
    assert "holds no telemetry.csv" in capsys.readouterr().err
    (run / "telemetry.csv").rename(run / "telemetry.csv.partial")
    assert main(["export", str(run), "--mcap"]) == 2
    assert "did not finish" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", str(run)])  # a format must be chosen


def test_without_the_extra_the_error_names_it(tmp_path: Path, monkeypatch, capsys) -> None:
    run = tmp_path / "run"
    write_run(run, cycles=3)
    monkeypatch.setitem(sys.modules, "mcap.writer", None)  # as if mcap were not installed
    with pytest.raises(MissingExtraError, match=r"pip install 'ballplate\[mcap\]'"):
        export_mcap(run)
    assert main(["export", str(run), "--mcap"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ballplate[mcap]" in err
    assert not list(run.glob("*.mcap*")) and not list(run.glob(".*tmp"))


def _extra_field(run: Path) -> None:
    lines = (run / "telemetry.csv").read_text().splitlines()
    lines[5] += ",surplus"
    (run / "telemetry.csv").write_text("\n".join(lines) + "\n")


def _huge_field(run: Path) -> None:
    lines = (run / "telemetry.csv").read_text().splitlines()
    lines[5] = "x" * 200_000 + lines[5][lines[5].index(","):]
    (run / "telemetry.csv").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("damage", [
    _extra_field, _huge_field,
    lambda run: (run / "summary.json").write_text("[" * 100_000),
    lambda run: (run / "summary.json").write_text('{"cycles": ' + "9" * 5000 + "}"),
    lambda run: (run / "summary.json").write_text("[1, 2]"),
    lambda run: ((run / "summary.json").unlink(), os.mkfifo(run / "summary.json")),
], ids=["extra_field", "200kB_field", "deep_summary", "5001_digits", "summary_list",
        "summary_fifo"])
@pytest.mark.timeout(20)
def test_a_damaged_run_folder_is_one_line_exit_2_and_writes_nothing(tmp_path: Path, capsys,
                                                                    damage) -> None:
    run = tmp_path / "run"
    write_run(run)
    damage(run)
    assert main(["export", str(run), "--mcap"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (run / "telemetry.mcap").exists()
