"""The torque-era SAC tables of docs/results.md are their data files' tables."""

import json
import re
from pathlib import Path

import pytest

from benchmarks import rl_tables
from benchmarks.rl_tables import TableError
from benchmarks.tables import committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    index = (rl_tables.RESULTS / "README.md").read_text()
    linked = set()
    for block in rl_tables.blocks():
        text = committed(doc, block)
        assert text == block.text, (
            f"{block.begin}: run python benchmarks/rl_tables.py --write docs/results.md"
        )
        linked |= set(re.findall(r"\.\./benchmarks/results/([^)]+)\)", text))
    read = {n.partition("#")[0] for gs in rl_tables.RG_PAPER.values() for g in gs for n in g}
    read |= {rl_tables.FAST32, rl_tables.EVOLVED_CPU, *rl_tables.EVOLVED_H100}
    assert read <= linked
    for name in linked:
        assert (rl_tables.RESULTS / name).is_file() and name in index, name


def _files(tmp_path, monkeypatch, **files) -> None:
    for name, data in files.items():
        (tmp_path / name).write_text(data if isinstance(data, str) else json.dumps(data))
    monkeypatch.setattr(rl_tables, "RESULTS", tmp_path)


def _job(design, seed, fitness, variant=0, preset="paper"):
    return {"design": design, "seed": seed, "fitness": fitness, "variant": variant,
            "preset": preset, "status": "ok"}  # fmt: skip


def test_jobs_are_read_from_every_shape_of_batch_file(tmp_path, monkeypatch):
    report = {"results": [_job("d", 1, 0.2), _job("d", 0, 0.1, variant=1)]}
    processes = {"calls": [{"processes": [{"report": report}]}]}
    _files(tmp_path, monkeypatch, **{"a.json": report, "b.json": {"calls": [report]},
           "c.json": {"calls": [{"report": report}]}, "d.json": processes})  # fmt: skip
    for name in ("a.json", "b.json", "c.json", "d.json"):
        assert rl_tables.fitness([name], "d") == [0.1, 0.2]  # by seed
    assert rl_tables.fitness(["a.json#1"], "d") == [0.1]
    assert rl_tables._seeds(["a.json", "b.json"], "d") == "seeds 0, 1, 0, 1"
    assert rl_tables._seeds(["a.json#0"], "d") == "seed 1"


def test_a_broken_file_or_a_missing_training_is_refused_by_name(tmp_path, monkeypatch):
    _files(tmp_path, monkeypatch, **{"a.json": "{", "b.json": {"calls": [{}]},
           "c.json": {"results": [_job("d", 0, 0.1)]}})  # fmt: skip
    with pytest.raises(TableError, match="a.json: not a gpu_design.py file"):
        rl_tables.jobs("a.json")
    with pytest.raises(TableError, match="b.json: not a gpu_design.py file"):
        rl_tables.jobs("b.json")
    with pytest.raises(TableError, match="c.json: no ok jobs of variant 1"):
        rl_tables.jobs("c.json#1")
    with pytest.raises(TableError, match="c.json: no fast training of d"):
        rl_tables.fitness(["c.json"], "d", "fast")
