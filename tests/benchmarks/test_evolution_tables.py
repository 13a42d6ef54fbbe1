"""The torque-era RL evolutions' tables of docs/results.md are their data files' tables."""

import json
import re
from pathlib import Path

import pytest

from benchmarks import evolution_tables as et
from benchmarks.tables import TableError, committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    index = (et.RESULTS / "README.md").read_text()
    linked = set()
    for block in et.blocks():
        text = committed(doc, block)
        assert text == block.text, (
            f"{block.begin}: run python benchmarks/evolution_tables.py --write docs/results.md"
        )
        linked |= set(re.findall(r"\.\./benchmarks/results/([^)]+)\)", text))
    read = {et.RL_EVOLUTIONS, et.RL_EVOLUTION_GAP, et.RETRAIN_FAST, et.RETRAIN_PAPER,
            et.RETRAIN_GAP, et.EVOLUTION_FAST, et.FAST32, et.RIDGED_EPISODE,
            et.FLAT_EPISODE}  # fmt: skip
    assert read <= linked
    for name in linked:
        assert (et.RESULTS / name).is_file() and name in index, name


def _generation(number, evaluated, reused, top):
    return {"generation": number, "evaluated": evaluated, "reused": reused, "max": top,
            "mean": top / 2}  # fmt: skip


def test_a_generation_short_of_the_population_says_whether_a_repeat_was_reused(
    tmp_path, monkeypatch
):
    reason = "reason: Crossover (swap) of two parents: 2 body segments; 1 leg pair."
    best = {"fitness": 0.05, "generation": 2, "text": f"title: x\n{reason}"}
    runs = {t: {"generations": [_generation(1, 6, 0, 0.01), _generation(2, 5, 1, 0.05),
                                _generation(3, 5, 0, 0.02)], "best": best}
            for t in ("ridged", "frozen")}  # fmt: skip
    (tmp_path / et.RL_EVOLUTIONS).write_text(json.dumps({"runs": runs}))
    (tmp_path / et.RL_EVOLUTION_GAP).write_text(json.dumps({"run": runs["ridged"]}))
    monkeypatch.setattr(et, "RESULTS", tmp_path)
    monkeypatch.setattr(et, "rg_fast", lambda terrain: "—")
    rows = et.evolutions().splitlines()[4:]
    assert rows[0] == (
        "| ridged | 0.0100 / 0.0050 | **0.0500** / 0.0250 (5 + 1 repeat reused) | "
        "0.0200 / 0.0100 (5 + 1 duplicate) | 2 segments, 1 leg pair (generation 2, a crossover) | — |"
    )
    (tmp_path / et.RL_EVOLUTION_GAP).write_text(json.dumps({"runs": {}}))
    with pytest.raises(TableError, match="rl-evolution-gap-cpu.json: no gap run"):
        et.evolutions()


def test_the_flat_pair_of_runs_reads_its_file_and_refuses_a_broken_one(tmp_path, monkeypatch):
    index = (et.RESULTS / "README.md").read_text()
    row = next(line for line in index.splitlines() if f"`{et.FLAT_EPISODE}`" in line)
    assert "benchmarks/evolution_tables.py" in row
    assert et._lengths([32, 10, 32, 25, 29, 32]) == "10, 25, 29, 32 × 3"
    monkeypatch.setattr(et, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="rl-evolution-episode-cpu.json: not a file of two"):
        et.flat_episode()  # missing
    (tmp_path / et.FLAT_EPISODE).write_text(json.dumps({"runs": {"rollout": {"designs": []}}}))
    with pytest.raises(TableError, match="rl-evolution-episode-cpu.json: not two RL evolutions"):
        et.flat_episode()
