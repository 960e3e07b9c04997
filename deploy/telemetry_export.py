"""``ballplate-telemetry``: a deploy or demo run's telemetry in the formats robotics tools open.

    ballplate-telemetry export runs/deploy --mcap                 # runs/deploy/telemetry.mcap
    ballplate-telemetry export runs/demo --mcap -o demo.mcap

MCAP (https://mcap.dev) is the log format Foxglove opens directly: drop the file on Foxglove and
plot any column (``/ballplate/telemetry.u_m``, ``.compute_ms``, ...) against time. The file
holds, with JSON message encoding and a JSON Schema per channel (zstd-compressed chunks, indexed):

- ``/ballplate/telemetry``: one message per control cycle, every column of ``telemetry.csv``
  (:data:`ballplate.deploy.telemetry.TELEMETRY_COLUMNS`; an empty cell is ``null``);
- ``/ballplate/summary``: ``summary.json`` once, at the start of the run (when the folder has it;
  one that is there but unreadable stops the export: remove it to export without it);
- a metadata record ``ballplate`` naming the source folder and the time base.

Time stamps: the cycle times ``t_s`` of the CSV, placed so that the last cycle is at the
telemetry file's modification time (the CSV is renamed into place when the run ends), so
Foxglove shows the run at about the wall-clock time it ran.

The ``mcap`` package is an optional extra (``pip install 'ballplate[mcap]'``), imported only when
a file is written.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ballplate.atomic import write_atomic
from ballplate.command import run_command
from ballplate.deploy.telemetry import load_telemetry

__all__ = ["MissingExtraError", "TelemetryExportError", "export_mcap", "main"]

log = logging.getLogger(__name__)

TELEMETRY_TOPIC = "/ballplate/telemetry"
SUMMARY_TOPIC = "/ballplate/summary"
TELEMETRY_SCHEMA = "ballplate.Telemetry"
SUMMARY_SCHEMA = "ballplate.RunSummary"


class TelemetryExportError(Exception):
    """A run folder cannot be exported (no telemetry, unreadable, or the target is bad)."""


class MissingExtraError(TelemetryExportError):
    """An optional dependency of the export is not installed; the message names the extra."""


def _import_mcap_writer() -> Any:
    try:
        from mcap.writer import Writer
    except ImportError:
        raise MissingExtraError("MCAP export needs the 'mcap' package: pip install "
                                "'ballplate[mcap]'") from None
    return Writer


def _cell(value: Any) -> Any:
    """A CSV cell as JSON: numbers (integers where integral), strings, null for empty/NaN."""
    if isinstance(value, str):
        return value if value != "" else None
    if value is None:
        return None
    number = float(value)
    if not math.isfinite(number):
        return None
    return int(number) if number.is_integer() else number


def _object_schema(title: str, types: dict[str, str], description: str) -> dict[str, Any]:
    """A JSON Schema of an object whose fields have the given types (each may also be null)."""
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "type": "object", "description": description,
            "properties": {name: {"type": [kind, "null"]} for name, kind in types.items()}}


def _schema(columns: dict[str, np.ndarray]) -> dict[str, Any]:
    return _object_schema(
        TELEMETRY_SCHEMA,
        {name: "string" if values.dtype == object else "number"
         for name, values in columns.items()},
        "One control cycle of the ballplate deploy loop (telemetry.csv)")


def _read_summary(path: Path) -> dict[str, Any] | None:
    """``summary.json`` as an object, or None when the folder has none.

    Raises:
        TelemetryExportError: it is there but not a regular file, not JSON, nested too deeply,
            or not an object (named; remove it to export the telemetry without it).
    """
    if not path.exists():
        return None
    advice = "fix or remove it to export the telemetry without it"
    if not path.is_file():
        raise TelemetryExportError(f"{path} is not a regular file; {advice}")
    try:
        summary = json.loads(path.read_text())
    except RecursionError:
        raise TelemetryExportError(f"{path} is nested far too deeply to be a run summary; "
                                   f"{advice}") from None
    except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError, 4300+ digits
        raise TelemetryExportError(f"{path} is unreadable ({' '.join(str(exc).split())}); "
                                   f"{advice}") from None
    if not isinstance(summary, dict):
        raise TelemetryExportError(f"{path} is not a JSON object; {advice}")
    return summary


def _load_columns(csv_path: Path) -> dict[str, np.ndarray]:
    """The columns of ``csv_path``, once every row is checked to have the header's fields.

    Raises:
        TelemetryExportError: a row with more or fewer fields than the header, a field larger
            than the csv module reads (128 KiB), or a file that is not CSV text.
    """
    try:
        with open(csv_path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, [])
            for row in reader:
                if len(row) != len(header):
                    raise TelemetryExportError(
                        f"{csv_path}: line {reader.line_num} has {len(row)} fields, the header "
                        f"{len(header)}; not a telemetry.csv of ballplate-deploy or -demo as "
                        f"written")
        return load_telemetry(csv_path)
    except csv.Error as exc:
        raise TelemetryExportError(f"{csv_path}: not a telemetry CSV ({exc})") from None
    except UnicodeDecodeError as exc:
        raise TelemetryExportError(f"{csv_path}: not text ({exc})") from None


def _json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    return "object" if isinstance(value, dict) else "null"


def _summary_schema(summary: dict[str, Any]) -> dict[str, Any]:
    """The run summary's schema: each top-level key with the type it has (or null), so
    Foxglove's message-path completion offers them."""
    return _object_schema(SUMMARY_SCHEMA,
                          {key: _json_type(value) for key, value in summary.items()},
                          "The run's summary.json (ballplate-deploy or ballplate-demo)")


def export_mcap(run_dir: str | Path, output: str | Path | None = None) -> Path:
    """Write ``run_dir/telemetry.csv`` (and ``summary.json``) as an MCAP file; returns its path
    (default ``run_dir/telemetry.mcap``). Written to a temporary file and moved into place.

    Raises:
        TelemetryExportError: no ``telemetry.csv`` in ``run_dir``, it holds no cycles or
            malformed rows, or ``summary.json`` is there but unreadable.
        MissingExtraError: the ``mcap`` extra is not installed.
    """
    run_dir = Path(run_dir)
    csv_path = run_dir / "telemetry.csv"
    if not csv_path.is_file():
        partial = csv_path.with_name(csv_path.name + ".partial")
        hint = (f" ({partial.name} is there: the run did not finish; rename it to export it)"
                if partial.is_file() else "")
        raise TelemetryExportError(f"{run_dir} holds no telemetry.csv{hint}; give the --out "
                                   f"folder of a ballplate-deploy or ballplate-demo run")
    Writer = _import_mcap_writer()
    columns = _load_columns(csv_path)
    if "t_s" not in columns or columns["t_s"].size == 0:
        raise TelemetryExportError(f"{csv_path} holds no cycles")
    t = np.asarray(columns["t_s"], dtype=float)
    if not np.all(np.isfinite(t)):
        raise TelemetryExportError(f"{csv_path}: column t_s has empty or non-numeric cells")
    end_ns = int(csv_path.stat().st_mtime * 1e9)
    stamps = end_ns - np.round((t[-1] - t) * 1e9).astype(np.int64)
    summary_path = run_dir / "summary.json"
    summary = _read_summary(summary_path)

    out = Path(output) if output is not None else run_dir / "telemetry.mcap"
    names = list(columns)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as stream:
            writer = Writer(stream)
            writer.start(profile="", library="ballplate")
            schema_id = writer.register_schema(TELEMETRY_SCHEMA, "jsonschema",
                                               json.dumps(_schema(columns)).encode())
            channel = writer.register_channel(TELEMETRY_TOPIC, "json", schema_id)
            if summary is not None:
                summary_schema = writer.register_schema(
                    SUMMARY_SCHEMA, "jsonschema",
                    json.dumps(_summary_schema(summary)).encode())
                summary_channel = writer.register_channel(SUMMARY_TOPIC, "json", summary_schema)
                writer.add_message(summary_channel, int(stamps[0]), json.dumps(summary).encode(),
                                   int(stamps[0]))
            for i in range(t.size):
                row = {name: _cell(columns[name][i]) for name in names}
                writer.add_message(channel, int(stamps[i]), json.dumps(row).encode(),
                                   int(stamps[i]), sequence=i)
            writer.add_metadata("ballplate", {
                "source": str(run_dir.resolve()), "cycles": str(t.size),
                "time_base": "t_s of telemetry.csv, last cycle at the file's modification time"})
            writer.finish()

    write_atomic(out, write)
    log.info("%s: %d cycles -> %s", run_dir, t.size, out)
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ballplate-telemetry",
                                description="Export a deploy or demo run's telemetry.")
    sub = p.add_subparsers(dest="command", required=True)
    q = sub.add_parser("export", help="telemetry of a run folder as MCAP (for Foxglove)")
    q.add_argument("run_dir", metavar="RUN_DIR", type=Path,
                   help="the --out folder of a ballplate-deploy or ballplate-demo run")
    fmt = q.add_mutually_exclusive_group(required=True)
    fmt.add_argument("--mcap", action="store_true",
                     help="write MCAP (needs the 'mcap' extra: pip install 'ballplate[mcap]')")
    q.add_argument("-o", "--output", type=Path, default=None,
                   help="file to write (default: RUN_DIR/telemetry.mcap)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ballplate-telemetry`` (exit codes: 0 written, 2 bad input, 130
    interrupted; :mod:`ballplate.command`)."""
    return run_command("ballplate-telemetry", lambda: _run(argv),
                       usage_errors=(TelemetryExportError, OSError))


def _run(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    path = export_mcap(args.run_dir, args.output)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
