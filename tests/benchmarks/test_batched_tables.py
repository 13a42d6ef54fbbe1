"""The batched-training tables of docs/benchmarks.md are their files' tables."""

import io
import json
import sqlite3
import tarfile
from pathlib import Path

import pytest

from benchmarks import batched_tables as bt
from benchmarks.tables import TableError, committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    index = (bt.RESULTS / "README.md").read_text()
    names = [bt.COPIES.format(d) for d in bt.DESIGNS]
    names += [bt.GENERATION, bt.GENERATION_LOGS, *bt.RUN_DATABASES]
    for block in bt.blocks():
        assert committed(doc, block) == block.text, f"run: {bt.COMMAND}"
    for name in names:
        assert f"../benchmarks/results/{name}" in doc, name
        row = next(line for line in index.splitlines() if f"`{name}`" in line)
        assert "benchmarks/batched_tables.py" in row, f"index row of {name}"


def test_the_worker_log_gives_the_batches_it_trained(tmp_path):
    log = (
        b"[12:21:13] evaluations [4, 15, 22] trained as one batch\n"
        b"[12:21:15] evaluation 3: batches of 8 of its topology fit in memory\n"
        b"[12:21:16] evaluations [3, 16] trained as one batch\n"
    )
    path = tmp_path / "logs.tar.gz"
    with tarfile.open(path, "w:gz") as tar:
        info = tarfile.TarInfo("g1-s4/gpu0.log")
        info.size = len(log)
        tar.addfile(info, io.BytesIO(log))
    assert bt._batches(path) == [3, 2]
    (tmp_path / "not.tar.gz").write_text("text")
    with pytest.raises(TableError, match="not.tar.gz: not a tarball of worker logs"):
        bt._batches(tmp_path / "not.tar.gz")


def test_broken_files_are_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(bt, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="batched-copies-flat-paper-h200.json"):
        bt.copies()  # missing
    flat = {"copies": True, "design": "robogrammar-gap", "first_seed": 8, "device": "gpu:X",
            "rows": [{"B": 1, "calls": [{"fitness": [0.1], "wall_s": 1.0}], "peak_bytes": 1,
                      "ahead": {"wall_s": 1.0, "peak_bytes_estimate": 1}}]}  # fmt: skip
    (tmp_path / bt.COPIES.format("flat")).write_text(json.dumps(flat))
    with pytest.raises(TableError, match="not a benchmarks/batched.py --copies file of robog"):
        bt.copies()  # another design's batch
    (tmp_path / bt.GENERATION).write_text(json.dumps({"rows": []}))
    with pytest.raises(TableError, match="generation-batch8-paper-h200.json: not a benchmarks/"):
        bt.generation()
    with pytest.raises(TableError, match="no such run database"):
        bt.topologies()


def test_topologies_count_distinct_designs_per_generation(tmp_path, monkeypatch):
    monkeypatch.setattr(bt, "RESULTS", tmp_path)
    monkeypatch.setattr(bt, "RUN_DATABASES", ("runs.db",))
    with sqlite3.connect(tmp_path / "runs.db") as db:
        db.execute("create table runs (id text, config text, created_at text)")
        db.execute("create table designs (run_id text, generation int, topology text, "
                   "reused_from text)")  # fmt: skip
        db.execute("insert into runs values ('r1', ?, '1')", (json.dumps({"terrain": "gap"}),))
        db.executemany("insert into designs values ('r1', ?, ?, ?)", [
            (1, "a", None), (1, "a", None), (1, "b", None), (1, "a", "7"), (2, "c", None),
        ])  # fmt: skip
    rows = bt.topologies().splitlines()[-1]
    assert rows == "| gap | `r1` | 3/2/2 | 1/1/1 | 83% |"  # the reused design left out
