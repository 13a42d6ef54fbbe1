"""The panel's tables in docs/results.md are their data files' tables."""

import json
import re
from pathlib import Path

import pytest

from benchmarks import panel_tables as pt
from benchmarks import rl_tables
from benchmarks.tables import TableError, committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    index = (pt.RESULTS / "README.md").read_text()
    linked = set()
    for block in pt.blocks():
        text = committed(doc, block)
        assert text == block.text, f"{block.begin}: run {pt.COMMAND}"
        linked |= set(re.findall(r"\.\./benchmarks/results/([^)]+)\)", text))
    read = {pt.FAST32, pt.BATCH32}
    read |= {n.partition("#")[0] for g in rl_tables.RG_PAPER.values() for n in g[0]}
    assert read <= linked
    for name in linked:
        row = next(line for line in index.splitlines() if f"`{name}`" in line)
        assert "benchmarks/panel_tables.py" in row, f"index row of {name}"


def test_a_broken_fast_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(rl_tables, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="fast32-h100.json: not a gpu_design.py file"):
        pt.fast()  # missing
    (tmp_path / pt.FAST32).write_text(json.dumps({"results": [{"design": "robogrammar-ridged"}]}))
    with pytest.raises(TableError, match="fast32-h100.json: not a gpu_design.py file"):
        pt.fast()
