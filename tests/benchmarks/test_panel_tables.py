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
    read = {pt.FAST32, pt.BATCH32, *(n for _, n in pt.PASSES)}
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


def test_a_broken_pass_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(rl_tables, "RESULTS", tmp_path)
    monkeypatch.setattr(pt, "RESULTS", tmp_path)
    (tmp_path / pt.BATCH32).write_text(
        (rl_tables.ROOT / "benchmarks" / "results" / pt.BATCH32).read_text()
    )
    s8 = pt.PASSES[0][1]
    with pytest.raises(TableError, match=f"{s8}: not a gpu_design.py file"):
        pt.sampled()  # missing
    job = {"design": "sampled-0", "preset": "paper", "seed": 0, "status": "ok", "fitness": 0.1}
    (tmp_path / s8).write_text(json.dumps({"results": [job]}))
    with pytest.raises(TableError, match=f"{s8}: not one seed-0 paper training of sampled-0"):
        pt.sampled()  # no lengths


def test_a_broken_panel_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(pt, "PANEL", tmp_path / "panel.json")
    with pytest.raises(TableError, match="panel.json: not the panel file"):
        pt.sampled()
    (tmp_path / "panel.json").write_text(json.dumps({"designs": [{"name": "sampled-0"}]}))
    with pytest.raises(TableError, match="panel.json: not the panel file"):
        pt.sampled()
