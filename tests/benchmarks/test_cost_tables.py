"""The training-cost tables of docs/benchmarks.md are their batch files' rows."""

import json
from pathlib import Path

import pytest

from benchmarks import cost_tables
from benchmarks.cost_tables import TABLES, TableError, file_calls, markers, row, table_of
from benchmarks.tables import committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    for name, rows in TABLES.items():
        begin, end = markers(name)
        assert begin in doc and end in doc, name
        text = committed(doc, cost_tables.Block("", begin, end))
        assert text == table_of(name), (
            "run: python benchmarks/cost_tables.py --write docs/benchmarks.md"
        )
        for _, file in rows:
            assert f"../benchmarks/results/{file}" in text
    for block in cost_tables.blocks():  # the per-call tables too
        assert committed(doc, block) == block.text, block.begin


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


def test_a_files_calls_are_its_reports_calls_with_their_jobs(tmp_path, monkeypatch):
    def report(*jobs):
        return {"calls": [{"jobs": n, "wall_s": 1.0} for n in jobs],
                "results": [{"design": f"d{i}"} for i in range(sum(jobs))]}  # fmt: skip

    (tmp_path / "one.json").write_text(json.dumps(report(2, 1)))
    (tmp_path / "many.json").write_text(json.dumps({"calls": [report(1), report(2)]}))
    (tmp_path / "bad.json").write_text(json.dumps(report(2) | {"results": [{}]}))
    monkeypatch.setattr(cost_tables, "RESULTS", tmp_path)
    assert [len(jobs) for _, jobs in file_calls("one.json")] == [2, 1]
    assert [jobs[-1]["design"] for _, jobs in file_calls("one.json")] == ["d1", "d2"]
    assert [len(jobs) for _, jobs in file_calls("many.json")] == [1, 2]
    with pytest.raises(TableError, match="bad.json: its calls' jobs do not add up"):
        file_calls("bad.json")
    with pytest.raises(TableError, match="gone.json: not a gpu_design.py batch file"):
        file_calls("gone.json")


def test_a_call_of_several_processes_needs_each_ones_report(tmp_path, monkeypatch):
    monkeypatch.setattr(cost_tables, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="release-fix-paper-trainings-h100.json: not a file of"):
        cost_tables.release()  # missing
    (tmp_path / cost_tables.RELEASE).write_text(json.dumps({"calls": [{"processes": [{}]}] * 2}))
    with pytest.raises(TableError, match="release-fix-paper-trainings-h100.json: not a file of"):
        cost_tables.release()
