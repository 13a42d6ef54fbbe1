"""The per-generation tables in docs/results.md are their run databases' tables, and
reading a database leaves the committed file as it was."""

import hashlib
import shutil
from pathlib import Path

import pytest

from benchmarks import run_tables
from benchmarks.run_tables import RUNS, TABLES, TableError, markers

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", sorted(TABLES))
def test_the_committed_table_is_built_from_its_run_database(name):
    doc = (ROOT / "docs" / "results.md").read_text()
    begin, end = markers(name)
    assert begin in doc and end in doc, f"docs/results.md has no {begin} … {end} block"
    committed = doc.partition(begin)[2].partition(end)[0].lstrip("\n")
    assert committed == TABLES[name](), f"run: {run_tables.COMMAND}"


def test_every_run_database_here_feeds_a_table():
    here = sorted(p.name for p in run_tables.RESULTS.glob("*.db"))
    assert here == sorted(set(RUNS.values())), "a run database no table reads: drop it"


def test_reading_a_database_leaves_it_and_its_folder_untouched(tmp_path, monkeypatch):
    name = RUNS["paper-eq2"]
    shutil.copy(run_tables.RESULTS / name, tmp_path / name)
    before = hashlib.sha256((tmp_path / name).read_bytes()).hexdigest()
    monkeypatch.setattr(run_tables, "RESULTS", tmp_path)
    run_tables.paper_eq2()
    assert hashlib.sha256((tmp_path / name).read_bytes()).hexdigest() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no -wal or -shm beside it


def test_a_missing_database_is_named(tmp_path, monkeypatch):
    monkeypatch.setattr(run_tables, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="no such run database"):
        run_tables.load_run("paper-eq2")
