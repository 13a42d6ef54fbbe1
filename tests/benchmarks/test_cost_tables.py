"""The training-cost tables of docs/benchmarks.md are their batch files' rows."""

import json
from pathlib import Path

import pytest

from benchmarks import cost_tables
from benchmarks.cost_tables import TABLES, TableError, markers, row, table

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    for name, rows in TABLES.items():
        begin, end = markers(name)
        assert begin in doc and end in doc, name
        committed = doc.partition(begin)[2].partition(end)[0].lstrip("\n")
        assert committed == table(name), (
            "run: python benchmarks/cost_tables.py --write docs/benchmarks.md"
        )
        for _, file in rows:
            assert f"../benchmarks/results/{file}" in committed


def test_a_row_sums_its_calls_and_spans_its_jobs(tmp_path, monkeypatch):
    data = {
        "calls": [{"jobs": 2, "slots": 4, "wall_s": 100.0}, {"jobs": 2, "slots": 4, "wall_s": 60.0}],
        "results": [{"compile_s": c, "train_s": t} for c, t in ((8.2, 100), (30.6, 140), (9, 99.6), (8, 120))],
    }  # fmt: skip
    (tmp_path / "a.json").write_text(json.dumps(data))
    monkeypatch.setattr(cost_tables, "RESULTS", tmp_path)
    assert row("x", "a.json") == (
        "| x | 4 | 160.0 s | 40.0 | 8–31 s | 100–140 s | [`a`](../benchmarks/results/a.json) |"
    )
    (tmp_path / "b.json").write_text(json.dumps({"calls": [], "results": []}))
    with pytest.raises(TableError, match="b.json: its calls ran no jobs"):
        row("x", "b.json")
    (tmp_path / "c.json").write_text("[]")
    with pytest.raises(TableError, match="c.json: not a gpu_design.py batch file"):
        row("x", "c.json")
