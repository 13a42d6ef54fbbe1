"""The 10-slot table in docs/benchmarks.md is its batch file's table."""

import json
from pathlib import Path

import pytest

from benchmarks import batch_table
from benchmarks.batch_table import BEGIN, END, SOURCE, TableError, table

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_table_is_built_from_its_batch_file():
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    assert BEGIN in doc and END in doc
    committed = doc.partition(BEGIN)[2].partition(END)[0].lstrip("\n")
    assert committed == table(), "run: python benchmarks/batch_table.py --write docs/benchmarks.md"
    assert f"../benchmarks/results/{SOURCE}" in committed


def test_a_file_whose_calls_do_not_add_up_is_refused_by_name(tmp_path, monkeypatch):
    bad = {"calls": [{"jobs": 2}], "results": [{}], "batch_total": {}, "device": "gpu:X"}
    (tmp_path / "b.json").write_text(json.dumps(bad))
    monkeypatch.setattr(batch_table, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="b.json: its calls' jobs do not add up"):
        table("b.json")
    (tmp_path / "c.json").write_text("{}")
    with pytest.raises(TableError, match="c.json: not a gpu_design.py batch file"):
        table("c.json")
