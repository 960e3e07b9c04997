"""World-state side channel: round trip, seqlock consistency under a concurrent writer, files."""

from __future__ import annotations

import multiprocessing as mp
import os
from pathlib import Path

import pytest

from ballplate.simulated.world_state import (
    WorldState,
    WorldStateError,
    WorldStateReader,
    WorldStateWriter,
)


def _state(i: int) -> WorldState:
    # every field derived from i, so a torn read shows up as fields that disagree
    return WorldState(float(i), (i * 1e-3, -i * 1e-3, i * 2e-3), 0.02, (i * 1e-4, -i * 1e-4),
                      0.15, bool(i % 2), i, bool(i % 3 == 0))


def _consistent(s: WorldState) -> bool:
    i = int(s.t_s)
    return s == _state(i)


def test_missing_then_empty_then_written(tmp_path: Path) -> None:
    path = tmp_path / "world"
    reader = WorldStateReader(path)
    assert reader.read() is None
    writer = WorldStateWriter(path)
    assert reader.read() is None
    writer.write(_state(7))
    assert reader.read() == _state(7)
    writer.write(_state(8))
    assert reader.read() == _state(8)


def test_a_recreated_file_is_picked_up(tmp_path: Path) -> None:
    path = tmp_path / "world"
    WorldStateWriter(path).write(_state(1))
    reader = WorldStateReader(path)
    assert reader.read() == _state(1)
    WorldStateWriter(path).write(_state(2))  # a restarted device replaces the file atomically
    assert reader.read() == _state(2)


def test_foreign_file_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "world"
    path.write_bytes(b"not a world state" * 20)
    with pytest.raises(WorldStateError, match="magic"):
        WorldStateReader(path).read()
    path.write_bytes(b"short")
    with pytest.raises(WorldStateError, match="128-byte"):
        WorldStateReader(path).read()


def _writer_process(path: str, n: int) -> None:
    writer = WorldStateWriter(path)
    for i in range(1, n + 1):
        writer.write(_state(i))


def test_reads_are_never_torn_while_another_process_writes(tmp_path: Path) -> None:
    path = str(tmp_path / "world")
    WorldStateWriter(path)  # exists before the reader starts
    ctx = mp.get_context("fork")
    proc = ctx.Process(target=_writer_process, args=(path, 60_000))
    reader = WorldStateReader(path)
    proc.start()
    seen, last = 0, 0
    while proc.is_alive() or seen == 0:
        s = reader.read()
        if s is None:
            continue
        assert _consistent(s), s
        assert s.t_s >= last  # never goes back in time
        last = s.t_s
        seen += 1
    proc.join()
    assert proc.exitcode == 0
    assert reader.read() == _state(60_000)
    assert seen > 10


def test_no_temporary_files_left_behind(tmp_path: Path) -> None:
    WorldStateWriter(tmp_path / "world").write(_state(3))
    assert os.listdir(tmp_path) == ["world"]
