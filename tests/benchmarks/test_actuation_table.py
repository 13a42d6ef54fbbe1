"""The joint-actuation table in docs/results.md is its data files' table, and the
sampled-designs benchmark measures both actuations of the same designs."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import actuation_table
from benchmarks.actuation_table import (
    BEGIN,
    END,
    HEAD_BEGIN,
    HEAD_END,
    SHARE_BEGIN,
    SHARE_END,
    TableError,
    headline,
    sampled,
    table,
    write_block,
)

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_table_is_built_from_its_data_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    committed = doc.partition(BEGIN)[2].partition(END)[0].lstrip("\n")
    assert committed == table(), "run: python benchmarks/actuation_table.py --write docs/results.md"
    for source, *_ in actuation_table.SOURCES:
        for name in actuation_table.files(source):
            file = actuation_table.file_of(name)
            assert (actuation_table.RESULTS / file).is_file()
            assert f"../benchmarks/results/{file}" in committed


def test_the_committed_sampled_designs_table_is_built_from_its_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    committed = doc.partition(SHARE_BEGIN)[2].partition(SHARE_END)[0].lstrip("\n")
    assert committed == sampled(), (
        "run: python benchmarks/actuation_table.py --write docs/results.md"
    )
    for name in actuation_table.SAMPLED:
        assert f"../benchmarks/results/{name}" in committed


def test_sampled_counts_designs_that_move_and_those_that_also_stay_whole(tmp_path, monkeypatch):
    def job(design, variant, fitness, whole):
        lengths = {"rollouts": 10, "full_length": whole}
        return {"design": design, "variant": variant, "status": "ok", "fitness": fitness,
                "lengths": lengths}  # fmt: skip

    variants = [{"fitness_per": "episode"}, {"fitness_per": "episode", "actuation": "torque"}]
    results = [job("s-0", 0, 0.30, 10), job("s-0", 1, 0.06, 0), job("s-1", 0, 0.049, 10),
               job("s-1", 1, 0.0, 10)]  # fmt: skip
    data = {"variants": variants, "results": results, "device": "gpu:NVIDIA H100 80GB HBM3"}
    (tmp_path / "a.json").write_text(json.dumps(data))
    monkeypatch.setattr(actuation_table, "RESULTS", tmp_path)
    monkeypatch.setattr(actuation_table, "SAMPLED", ("a.json",))
    text = sampled()
    assert "| s-0 | 0.300 (10/10) | 0.060 (0/10) |" in text
    assert "**1 of 2** (1 with ≥ 90% of rollouts whole) | **1 of 2** (0 with" in text
    assert "[H100](../benchmarks/results/a.json)" in text
    data["variants"] = variants[:1]
    (tmp_path / "a.json").write_text(json.dumps(data))
    with pytest.raises(TableError, match="not the same 2 variants"):
        sampled()


def test_a_variant_selector_takes_only_that_variants_jobs(tmp_path, monkeypatch):
    variants = [{"fitness_per": "episode"}, {"fitness_per": "episode", "fall_penalty": 10}]
    results = [{"design": "robogrammar-frozen", "variant": v, "seed": 0, "status": "ok"}
               for v in (0, 1)]  # fmt: skip
    (tmp_path / "f.json").write_text(json.dumps({"variants": variants, "results": results}))
    monkeypatch.setattr(actuation_table, "RESULTS", tmp_path)
    assert [r["variant"] for r in actuation_table.load("f.json#1")["rows"]] == [1]
    assert len(actuation_table.load("f.json")["rows"]) == 2
    assert actuation_table.file_of("f.json#1@frozen") == "f.json"
    assert len(actuation_table.load("f.json#1@frozen")["rows"]) == 1
    with pytest.raises(TableError, match="not every one of"):
        actuation_table.load("f.json@frozen+gap")
    with pytest.raises(TableError, match="f.json: no variant '2'"):
        actuation_table.load("f.json#2")


def test_the_committed_headline_is_built_from_the_same_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    committed = doc.partition(HEAD_BEGIN)[2].partition(HEAD_END)[0].lstrip("\n")
    assert committed == headline(), (
        "run: python benchmarks/actuation_table.py --write docs/results.md"
    )
    assert doc.index(HEAD_BEGIN) < doc.index(BEGIN)  # the answer first
    assert doc.index(HEAD_BEGIN) < doc.index("<!-- headline-torque:begin -->")  # the first table
    # each servo cell and MPPI's torque cell is one table row's source: its mean is the
    # table's; SAC's torque cell is RoboGrammar's trainings of rl_tables, eq. 2
    from benchmarks import rl_tables

    rows = table()
    for design in actuation_table.DESIGNS:
        lines = [x.split(" | ") for x in committed.splitlines() if x.startswith(f"| {design} |")]
        assert [line[1] for line in lines] == ["SAC, `paper`", "MPPI, `paper`"]
        for line in lines:
            servo, torque = (cell.strip("| *").split(" ")[0] for cell in (line[2], line[4]))
            assert servo in rows, (design, servo)
            if line[1].startswith("MPPI"):
                assert torque in rows, (design, torque)
            else:
                values = rl_tables.rg_paper(design)
                assert torque == f"{sum(values) / len(values):.3f}" and "eq. 2" in line[4]
                assert line[5].strip(" |") == "not kept"


def test_a_file_not_scored_per_episode_is_refused_by_name(tmp_path, monkeypatch):
    bad = {"variants": [{"fitness_per": "rollout"}], "results": [], "device": "cpu"}
    (tmp_path / "x.json").write_text(json.dumps(bad))
    monkeypatch.setattr(actuation_table, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="x.json: fitness is not per episode"):
        actuation_table.load("x.json")
    (tmp_path / "y.json").write_text("[]")
    with pytest.raises(TableError, match="y.json: not a results file"):
        actuation_table.load("y.json")


def test_write_block_replaces_only_what_lies_between_the_markers(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text(f"head\n{BEGIN}\nold\n{END}\ntail\n")
    write_block(doc, "new\n")
    assert doc.read_text() == f"head\n{BEGIN}\nnew\n{END}\ntail\n"
    doc.write_text(f"head\n{BEGIN}\n")
    with pytest.raises(TableError, match="holds only one of the markers"):
        write_block(doc, "new\n")


def test_sampled_designs_are_measured_under_both_actuations(tmp_path):
    out = tmp_path / "a.json"
    r = subprocess.run(
        [sys.executable, "benchmarks/actuation.py", "--count", "2", "--seed", "7",
         "--preset", "smoke", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["count"] == 2 and len(data["designs"]) == 2
    assert {c["actuation"] for c in data["configs"].values()} == {"torque", "position"}
    for row in data["designs"]:
        assert row["torque"]["status"] == row["position"]["status"] == "ok"
    moving = data["moving"]
    assert f"torque {moving['torque']}/2, position {moving['position']}/2" in r.stdout


def test_a_batched_copies_file_reads_as_one_seed_a_lane(tmp_path, monkeypatch):
    """`benchmarks/batched.py --copies`: lane i is seed first_seed + i, with its whole
    rollouts; a file not scored per episode is refused as a batch file is."""
    call = {"fitness": [0.2, 0.1], "whole": [[120, 128], [64, 128]]}
    data = {"copies": True, "design": "robogrammar-gap", "first_seed": 12,
            "overrides": {"fitness_per": "episode", "n_frames": 8},
            "rows": [{"B": 2, "calls": [call]}], "device": "gpu:NVIDIA H100 80GB HBM3"}  # fmt: skip
    (tmp_path / "c.json").write_text(json.dumps(data))
    monkeypatch.setattr(actuation_table, "RESULTS", tmp_path)
    rows = actuation_table.load("c.json")["rows"]
    assert [(r["seed"], r["fitness"], r["lengths"]["full_length"]) for r in rows] == [
        (12, 0.2, 120), (13, 0.1, 64)]  # fmt: skip
    assert actuation_table.cells(rows, "gap")[3] == "184/256"
    data["overrides"] = {}
    (tmp_path / "c.json").write_text(json.dumps(data))
    with pytest.raises(TableError, match="not per episode"):
        actuation_table.load("c.json")
