"""Telemetry exported to MCAP, opened the way Foxglove opens it: with Foxglove's own MCAP reader
(``@mcap/core``'s indexed reader, the library inside Foxglove, and ``@foxglove/wasm-zstd`` for the
chunks) in Node.js, every message decoded and checked against its channel's JSON Schema.

The Node packages (``tests/deploy/foxglove/package.json``, pinned) are installed from the npm
registry on first use; without Node.js and npm the test skips and says so.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ballplate.deploy.telemetry_export import export_mcap
from ballplate.deploy.telemetry_export import main as export_main

sys.path.insert(0, str(Path(__file__).parent))
from test_telemetry_mcap import write_run  # noqa: E402

FOXGLOVE = Path(__file__).parent / "foxglove"


@pytest.fixture(scope="module")
def node() -> str:
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("Node.js and npm are needed to open MCAP files with Foxglove's reader "
                    "(apt-get install nodejs npm)")
    if not (FOXGLOVE / "node_modules" / "@mcap" / "core").is_dir():
        done = subprocess.run([npm, "install", "--no-audit", "--no-fund", "--loglevel=error"],
                              cwd=FOXGLOVE, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            pytest.skip("could not install Foxglove's MCAP reader from the npm registry: "
                        + (done.stderr.strip().splitlines() or ["npm failed"])[-1])
    return node


def run_foxglove_reader(node: str, path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([node, str(FOXGLOVE / "open_mcap.cjs"), str(path)], cwd=FOXGLOVE,
                          capture_output=True, text=True, timeout=120)


def open_in_foxglove_reader(node: str, path: Path) -> dict:
    done = run_foxglove_reader(node, path)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_foxglove_reader_opens_an_exported_run(tmp_path: Path, node: str) -> None:
    run = tmp_path / "run"
    write_run(run, cycles=300)
    out = export_mcap(run)
    opened = open_in_foxglove_reader(node, out)
    assert opened["library"] == "ballplate"
    assert opened["compression"] == ["zstd"] and opened["chunks"] >= 1
    assert opened["messageCount"] == 301 and opened["ordered"]
    assert opened["metadata"] == ["ballplate"]
    topics = {t["topic"]: t for t in opened["topics"]}
    telemetry = topics["/ballplate/telemetry"]
    assert telemetry["messages"] == 300 and telemetry["badFields"] == 0
    # What a Foxglove plot panel needs: the numbers as numbers, on a time axis 0.02 s apart.
    assert {"t_s", "u_m", "v_m", "tilt_x_rad", "tilt_y_rad", "compute_ms"} <= set(
        telemetry["numericFields"])
    first, last = int(telemetry["firstLogTimeNs"]), int(telemetry["lastLogTimeNs"])
    assert last - first == pytest.approx(299 * 0.02e9, abs=1e3)
    summary = topics["/ballplate/summary"]
    assert summary["messages"] == 1 and summary["badFields"] == 0


def test_foxglove_reader_opens_the_command_output(tmp_path: Path, node: str) -> None:
    run = tmp_path / "run"
    write_run(run)
    # A damaged summary is refused in one line (issue 21: nothing half-exported); without it,
    # the telemetry exports on its own.
    (run / "summary.json").write_text("[not, an object")
    target = tmp_path / "elsewhere" / "run.mcap"
    assert export_main(["export", str(run), "--mcap", "-o", str(target)]) == 2
    assert not target.exists()
    (run / "summary.json").unlink()
    assert export_main(["export", str(run), "--mcap", "-o", str(target)]) == 0
    opened = open_in_foxglove_reader(node, target)
    assert [t["topic"] for t in opened["topics"]] == ["/ballplate/telemetry"]


def test_a_truncated_file_is_refused_by_the_reader(tmp_path: Path, node: str) -> None:
    run = tmp_path / "run"
    write_run(run)
    out = export_mcap(run)
    data = out.read_bytes()
    out.write_bytes(data[: len(data) // 2])
    done = run_foxglove_reader(node, out)
    assert done.returncode == 1 and "cannot open" in done.stderr
