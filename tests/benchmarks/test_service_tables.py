"""The service's tables of docs/benchmarks.md are their data files' rows."""

import json
from pathlib import Path

import pytest

from benchmarks import service_tables
from benchmarks.service_tables import TableError, utilisation
from benchmarks.tables import committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_tables_are_built_from_their_files():
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    for block in service_tables.blocks():
        assert committed(doc, block) == block.text, (
            f"{block.begin}: run python benchmarks/service_tables.py --write docs/benchmarks.md"
        )


def test_a_calls_samples_count_busy_idle_and_peak_memory(tmp_path):
    csv = tmp_path / "u.csv"
    csv.write_text("t0, 0 %, 0 MiB\nt1, 95 %, 900 MiB\nt2, 90 %, 1200 MiB\nt3, 40 %, 10 MiB\n")
    assert utilisation(csv) == {"samples": 4, "busy": 2, "idle": 1, "peak_mib": 1200}
    csv.write_text("t0, busy, 0 MiB\n")
    with pytest.raises(TableError, match="u.csv: not nvidia-smi samples"):
        utilisation(csv)


def test_a_broken_or_missing_data_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(service_tables, "RESULTS", tmp_path)
    with pytest.raises(TableError, match="evolution-h100.json: not a generation.py output"):
        service_tables.evolution_fast()  # missing
    (tmp_path / service_tables.EVOLUTION_FAST).write_text(json.dumps({"rows": [{}]}))
    with pytest.raises(TableError, match="evolution-h100.json: not a generation.py output"):
        service_tables.evolution_fast()
    (tmp_path / service_tables.PROPOSALS).write_text(json.dumps({"population": 32, "rows": []}))
    with pytest.raises(TableError, match="proposals-in-flight-cpu.json: not a proposals.py output"):
        service_tables.proposals()
    episode = json.loads(
        (ROOT / "benchmarks/results" / service_tables.EVOLUTION_EPISODE).read_text()
    )
    (tmp_path / service_tables.EVOLUTION_EPISODE).write_text(json.dumps(episode))
    with pytest.raises(TableError, match="call1-util-h200.csv: not nvidia-smi samples"):
        service_tables.evolution_episode()  # its samples are missing
