"""The table of the longer MPC searches on frozen in docs/results.md is its files' table."""

import json
from pathlib import Path

import pytest

from benchmarks import frozen_runs_table as fr
from benchmarks.tables import TableError, committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_table_is_built_from_its_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    index = (fr.RESULTS / "README.md").read_text()
    (block,) = fr.blocks()
    text = committed(doc, block)
    assert text == block.text, f"run: {fr.COMMAND}"
    for name in [n for _, n in fr.RUNS] + list(fr.RECHECKS.values()):
        assert f"../benchmarks/results/{name}" in text, name
        row = next(line for line in index.splitlines() if f"`{name}`" in line)
        assert "benchmarks/frozen_runs_table.py" in row, f"index row of {name}"


def test_a_run_of_designs_gives_its_best_so_far_by_generation():
    designs = [{"generation": 1, "fitness": 0.2, "design_id": "a"},
               {"generation": 1, "fitness": None, "design_id": "b"},
               {"generation": 2, "fitness": 0.1, "design_id": "c"},
               {"generation": 3, "fitness": 0.3, "design_id": "d"}]  # fmt: skip
    assert fr.curve({"designs": designs}) == ([0.2, 0.2, 0.3], "d")


def test_a_broken_run_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(fr, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="frozen48-cpu.json: not an MPC run's file"):
        fr.frozen_runs()  # missing
    (tmp_path / fr.RUNS[0][1]).write_text(json.dumps({"generations": [{"generation": 1}]}))
    with pytest.raises(TableError, match="frozen48-cpu.json: not an MPC run's file"):
        fr.frozen_runs()


def test_a_broken_recheck_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(fr, "RESULTS", tmp_path)
    name = fr.RECHECKS["2026-12-22-mpc-evolution-frozen48-survival-cpu.json"]
    with pytest.raises(TableError, match="survival-recheck-cpu.json: not a file of MPPI"):
        fr.recheck(name, "d2497edcd7dc163da")  # missing
    seeds = {"seeds": [{"seed": 0, "lengths": [1000]}]}
    (tmp_path / name).write_text(json.dumps({"designs": {"d2497edcd7dc163da": seeds}}))
    with pytest.raises(TableError, match="survival-recheck-cpu.json: not a file of MPPI"):
        fr.recheck(name, "d2497edcd7dc163da")
