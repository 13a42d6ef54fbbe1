"""The per-job tables of docs/benchmarks.md are their data files' rows."""

import json
from pathlib import Path

import pytest

from benchmarks import job_tables
from benchmarks.job_tables import TableError
from benchmarks.tables import committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    for block in job_tables.blocks():
        assert committed(doc, block) == block.text, (
            f"{block.begin}: run python benchmarks/job_tables.py --write docs/benchmarks.md"
        )


def _files(tmp_path, monkeypatch, **files) -> None:
    for name, data in files.items():
        (tmp_path / name).write_text(data if isinstance(data, str) else json.dumps(data))
    monkeypatch.setattr(job_tables, "RESULTS", tmp_path)


def test_an_ab_pair_is_variant_0_then_1_and_a_later_phase_bolds_the_reuse(tmp_path, monkeypatch):
    def job(design, variant, compile_s, fitness):
        return {"design": design, "variant": variant, "compile_s": compile_s, "train_s": 50.0,
                "eval_s": 10.0, "total_s": compile_s + 60, "fitness": fitness}  # fmt: skip

    data = {"calls": [{"results": [job("s-10", 1, 40, 0.2), job("s-10", 0, 41, -0.1),
                                   job("s-9", 0, 30, 0.1), job("s-9", 1, 31, 0.1)]},
                      {"results": [job("s-2", 0, 40, 0.1), job("s-2", 1, 7, 0.1)]}]}  # fmt: skip
    _files(tmp_path, monkeypatch, **{"ab.json": data})
    rows = job_tables.ab("ab.json", list("abcdefg")).splitlines()[4:]
    assert rows == [
        "| 1 | s-9 | 30.0 / 31.0 s | 50.0 / 50.0 s | 10.0 / 10.0 s | 90.0 / 91.0 s | 0.1000 / 0.1000 (identical) |",
        "| 1 | s-10 | 41.0 / 40.0 s | 50.0 / 50.0 s | 10.0 / 10.0 s | 101.0 / 100.0 s | −0.1000 / 0.2000 |",
        "| 2 | s-2 | 40.0 / **7.0 s** | 50.0 / 50.0 s | 10.0 / 10.0 s | 100.0 / **67.0 s** | 0.1000 / 0.1000 (identical) |",
    ]  # fmt: skip
    data["calls"][1]["results"].pop()
    _files(tmp_path, monkeypatch, **{"ab.json": data})
    with pytest.raises(TableError, match="ab.json: s-2 in phase 2 is not one job per variant"):
        job_tables.ab("ab.json", [])


def test_a_broken_or_missing_data_file_is_refused_by_name(tmp_path, monkeypatch):
    _files(tmp_path, monkeypatch, **{job_tables.FLAT: "{", job_tables.FROZEN_8: {"results": []}})
    with pytest.raises(TableError, match="flat-h100.json: not a gpu_design.py file"):
        job_tables.flat()
    with pytest.raises(TableError, match="frozen-8slots-h100.json: not a gpu_design.py file"):
        job_tables.frozen_8slots()
    with pytest.raises(TableError, match="compile-ab-h100.json: not a compile A/B file"):
        job_tables.compile_ab()


def test_the_early_stop_report_must_be_what_its_batch_gives(tmp_path, monkeypatch):
    report = json.loads((job_tables.RESULTS / job_tables.EARLY_STOP).read_text())
    report["points"][1]["spearman"] = 0.9
    batch = (job_tables.RESULTS / job_tables.EARLY_BATCH).read_text()
    _files(tmp_path, monkeypatch, **{job_tables.EARLY_STOP: report, job_tables.EARLY_BATCH: batch})
    with pytest.raises(TableError, match="not what early_stop.py makes of"):
        job_tables.early_stop()
