"""The table of the RL searches' best designs under MPC in docs/results.md is its data
files' table."""

import json
from pathlib import Path

import pytest

from benchmarks import run_tables, winners_table
from benchmarks.tables import TableError, committed

ROOT = Path(__file__).resolve().parents[2]


def _read() -> list[str]:
    """Every data file the table reads, as named under benchmarks/results/."""
    names = [winners_table.RL_WINNERS, run_tables.RUNS[winners_table.RUN]]
    return names + [s for _, _, sources in winners_table.DESIGNS for s in sources if s != "run"]


def test_the_committed_table_is_built_from_its_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    index = (winners_table.RESULTS / "README.md").read_text()
    (block,) = winners_table.blocks()
    text = committed(doc, block)
    assert text == block.text, "run: python benchmarks/winners_table.py --write docs/results.md"
    for name in _read():
        assert f"../benchmarks/results/{name}" in text, name
        row = next(line for line in index.splitlines() if f"`{name}`" in line)
        assert "benchmarks/winners_table.py" in row, f"index row of {name}"


def test_a_training_repeated_for_its_lengths_counts_once():
    values = winners_table.trainings(
        "evolved-rl-paper-flat", ("run", winners_table.PAPER_FLAT, winners_table.LENGTHS)
    )
    assert len(values) == 3  # the run's, seeds 1 and 2; seed 1 again with its lengths
    assert [lengths is not None for _, lengths in values] == [True, True, False]


def test_the_sac_cell_says_what_the_recorded_lengths_say():
    whole = {"full": 128, "rollouts": 128, "fell": False}
    fell = {"full": 7, "rollouts": 128, "fell": True}
    cell = winners_table.sac_cell
    assert cell([(0.25, whole), (0.26, whole)]) == "0.255 (2 trainings, every rollout to the end)"
    assert cell([(0.5, fell), (0.6, None), (0.7, fell)]) == (
        "0.600 (3 trainings; the two with lengths recorded dive)"
    )
    assert cell([(0.04, None), (0.05, None)]) == "0.045 (2)"
    assert cell([(0.04, whole), (0.05, fell)]) == "0.045 (2)"


def test_a_broken_or_short_mppi_file_is_refused_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(winners_table, "RESULTS", tmp_path)
    path = tmp_path / winners_table.RL_WINNERS
    with pytest.raises(TableError, match="mpc-rl-winners-cpu.json: not a gpu_design.py file"):
        winners_table.rl_mpc()  # missing
    path.write_text(json.dumps({"results": [{"design": "evolved-rl-paper-flat-g3"}]}))
    with pytest.raises(TableError, match="mpc-rl-winners-cpu.json: not a gpu_design.py file"):
        winners_table.rl_mpc()
    ok = {"status": "ok", "fitness": 0.1, "lengths": {"median_length": 9, "episode_length": 1000}}
    runs = [{"design": "evolved-rl-paper-flat-g3", "seed": s, **ok} for s in (0, 2)]
    path.write_text(json.dumps({"results": runs}))
    with pytest.raises(
        TableError, match="evolved-rl-paper-flat-g3 is not planned on seeds 0, 1, 2"
    ):
        winners_table.rl_mpc()
