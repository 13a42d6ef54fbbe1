"""The slot sweep's per-call table: the committed one is its files', a call's busy samples
are those within its wall time, and a call's files that are not that call are refused."""

import json
from datetime import datetime, timedelta
from pathlib import Path

import pytest

from benchmarks import sweep_calls
from benchmarks.sweep_calls import BEGIN, END, TableError, busy_in_call, calls_table, samples
from benchmarks.tables import Block, committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_table_is_built_from_the_passes_and_their_calls_files():
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    assert committed(doc, Block(calls_table(), BEGIN, END)) == calls_table(), (
        "run: python benchmarks/sweep_calls.py --write docs/benchmarks.md"
    )


def _csv(start: datetime, rows: list[tuple[int, int]], header: bool = True) -> str:
    lines = ["timestamp, utilization.gpu [%], memory.used [MiB]"] if header else []
    for i, (gpu, mib) in enumerate(rows):
        t = start + timedelta(seconds=5 * i, milliseconds=3)
        lines.append(f"{t:%Y/%m/%d %H:%M:%S}.{t.microsecond // 1000:03d}, {gpu} %, {mib} MiB")
    return "\n".join(lines) + "\n"


def test_only_the_samples_within_the_call_before_the_card_is_freed_count(tmp_path):
    # another process (busy), the call's 30 s (4 busy, 2 idle), then the card freed
    rows = [(100, 900)] * 4 + [(0, 537), (95, 800), (100, 800), (5, 800), (90, 800), (99, 800)]
    rows += [(0, 0)] * 5
    path = tmp_path / "u.csv"
    path.write_text(_csv(datetime(2026, 1, 1, 12), rows) + "6/01/01 12:00:01.000, 0 %, 0 MiB\n")
    read = samples(path)
    assert len(read) == len(rows)  # the header and the torn line are no samples
    assert busy_in_call(read, 30.0) == {"samples": 6, "busy": 4, "idle": 2}
    assert busy_in_call(read, 29.0)["samples"] == 6 and busy_in_call(read, 24.0)["samples"] == 5
    path.write_text("timestamp, utilization.gpu [%], memory.used [MiB]\n")
    with pytest.raises(TableError, match="u.csv: not nvidia-smi samples"):
        samples(path)
    with pytest.raises(TableError, match="no sample with card memory in use"):
        busy_in_call([(datetime(2026, 1, 1), 0, 0)], 10.0)


def _pass(folder: Path, wall_s: float = 20.0) -> Path:
    data = {"mode": "batch", "designs": ["robogrammar-flat", "sampled-0", "sampled-1"],
            "results": [{"design": "sampled-0", "compile_s": 30.2},
                        {"design": "robogrammar-flat", "compile_s": 6.0}],
            "calls": [{"jobs": 2, "slots": 2, "wall_s": wall_s, "gpu_s_per_design": wall_s / 2}]}  # fmt: skip
    path = folder / "2026-01-02-slot-sweep-paper-s2-h100.json"
    path.write_text(json.dumps(data))
    return path


def test_a_call_without_samples_is_marked_and_named_under_the_table(tmp_path):
    (tmp_path / "2026-01-01-slot-sweep-paper-s2-call1-h100.log").write_text(
        "batch: 2 jobs (2 ok, 0 left) through 2 slot(s) in 20.0s: 360.0 designs/h\n"
    )
    text = calls_table([_pass(tmp_path)])
    assert (
        "| 2 slots, H100 | 1 | 2026-01-01 | robogrammar-flat, sampled-0 | 20.0 s | 10.0 "
        "| 30 s; 1 from the cache, 6 s | — |" in text
    )
    assert text.endswith("—: no `nvidia-smi` samples were kept for 2 slots, H100, call 1.\n")
    (tmp_path / "2026-01-01-slot-sweep-paper-s2-call1-util-h100.csv").write_text(
        _csv(datetime(2026, 1, 1, 12), [(0, 0), (0, 537), (100, 900), (100, 900), (3, 900)])
    )
    text = calls_table([_pass(tmp_path)])
    assert "| 2 / 2 of 4 |" in text and "no `nvidia-smi` samples" not in text


def test_a_log_that_is_not_the_call_in_the_pass_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep_calls, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="no slot-sweep pass files"):
        calls_table()
    (tmp_path / "2026-01-01-slot-sweep-paper-s2-call1-h100.log").write_text(
        "batch: 2 jobs (2 ok, 0 left) through 2 slot(s) in 84.1s\n"  # another call's
    )
    _pass(tmp_path)
    with pytest.raises(TableError, match="call1-h100.log: its batch line is not call 1"):
        calls_table()
