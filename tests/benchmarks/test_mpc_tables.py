"""The MPPI tables of docs/results.md are their data files' tables."""

import json
from pathlib import Path

import pytest

from benchmarks import mpc_tables
from benchmarks.mpc_tables import TableError
from benchmarks.tables import committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    index = (mpc_tables.RESULTS / "README.md").read_text()
    for block in mpc_tables.blocks():
        text = committed(doc, block)
        assert text == block.text, (
            f"{block.begin}: run python benchmarks/mpc_tables.py --write docs/results.md"
        )
        for name in (mpc_tables.ROBOGRAMMAR, mpc_tables.EVOLVED, mpc_tables.FROZEN_WINNER,
                     mpc_tables.ELITE_DRAWS):  # fmt: skip
            if name in text:
                assert f"../benchmarks/results/{name}" in text and name in index


def _files(tmp_path, monkeypatch, **files) -> None:
    for name, data in files.items():
        (tmp_path / name).write_text(data if isinstance(data, str) else json.dumps(data))
    monkeypatch.setattr(mpc_tables, "RESULTS", tmp_path)


def test_robogrammar_needs_seeds_0_to_2_of_each_design_on_its_terrain(tmp_path, monkeypatch):
    runs = [{"design": f"robogrammar-{d}", "terrain": d, "seed": s, "fitness": 0.01 * (s + 1)}
            for d in mpc_tables.DESIGNS for s in (2, 0, 1)]  # fmt: skip
    _files(tmp_path, monkeypatch, **{mpc_tables.ROBOGRAMMAR: {"runs": runs}})
    assert "| RoboGrammar gap (gap) | 0.0100 | 0.0200 | 0.0300 | 0.0200 ± 0.0100 |" in (
        mpc_tables.robogrammar()
    )
    runs[0]["terrain"] = "flat"
    _files(tmp_path, monkeypatch, **{mpc_tables.ROBOGRAMMAR: {"runs": runs}})
    with pytest.raises(TableError, match="robogrammar-ridged is not seeds 0, 1, 2 on ridged"):
        mpc_tables.robogrammar()


def test_a_broken_or_missing_data_file_is_refused_by_name(tmp_path, monkeypatch):
    _files(tmp_path, monkeypatch, **{mpc_tables.EVOLVED: "{", mpc_tables.ELITE_DRAWS: {}})
    with pytest.raises(TableError, match="mpc-evolution-cpu.json: not a file of MPC evolutions"):
        mpc_tables.evolved()
    with pytest.raises(TableError, match="elite-draws-frozen-smoke-cpu.json: not an elite-draws"):
        mpc_tables.elite_draws()
    with pytest.raises(TableError, match="winner-vs-robogrammar-cpu.json: not a file of MPPI"):
        mpc_tables.frozen_winner()
