"""`robomorph recheck` keeps each seed's result in the run's database (SQLite and
Postgres), and `robomorph report` draws the stored seeds (`versus`). The trainings are
stood in for (each seed's result is given), so that these tests check what is stored and
drawn, not the simulator: `tests/cli/test_cli.py` rechecks a real MPPI run."""

import csv
import json
from datetime import UTC, datetime

import pytest
from sqlalchemy import select, text
from sqlalchemy.orm import undefer

import robomorph.shared.cli.evaluate
import robomorph.shared.cli.recheck  # noqa: F401  (registers `recheck`)
import robomorph.shared.cli.report  # noqa: F401  (registers `report`)
from robomorph.shared.cli import main
from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.db.models import DesignRow, Recheck
from robomorph.shared.evolution.metrics import mean_confidence_interval
from robomorph.shared.protocol.result import EvaluationResult, Rollouts, Timings
from tests.conftest import ROBOGRAMMAR_DESIGNS
from tests.db.conftest import db_url, postgres_db_url, sqlite_db_url  # noqa: F401  (fixtures)


def design_text(terrain: str) -> str:
    from robomorph.shared.design import canonical_text, from_rule_indices

    return canonical_text(from_rule_indices(ROBOGRAMMAR_DESIGNS[terrain]))


@pytest.fixture
def run_db(db_url, tmp_path):  # noqa: F811
    """A simulated MPPI run (smoke) with one evaluated design, stored by hand, and a
    design file (RoboGrammar's frozen design)."""
    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.evolution.config import EvolutionConfig
    from robomorph.shared.runconfig import RunConfig

    runner = EmbeddedRunner(db_url)  # migrates
    try:
        [run_id] = runner.create([RunConfig(
            terrain="flat", controller="mppi", preset="smoke", pictures=False, videos=False,
            evolution=EvolutionConfig(generator="mutation", generations=1, population=2, k=1),
        )])  # fmt: skip
    finally:
        runner.close()
    engine = make_engine(db_url)
    now = datetime.now(UTC)
    with make_session_factory(engine)() as s, s.begin():
        s.add(DesignRow(run_id=run_id, generation=1, slot=0, status="evaluated",
                        design_id="dflat0000000000001", text=design_text("flat"), fitness=0.3,
                        created_at=now, updated_at=now))  # fmt: skip
    engine.dispose()
    reference = tmp_path / "robogrammar-frozen.design"
    reference.write_text(design_text("frozen"))
    return {"url": db_url, "run": run_id, "file": reference}


def given_results(monkeypatch, outcomes):
    """Each training in turn gives the next of `outcomes`: a fitness, "failed", or
    "interrupt" (Ctrl-C during it). Every ok result has three rollouts, one to the end,
    one diverged (a NaN average: JSON has none, Postgres refuses one)."""
    calls = iter(outcomes)

    def evaluate_one(train_xml, eval_xml, config, seed, label):
        outcome = next(calls)
        if outcome == "interrupt":
            raise KeyboardInterrupt
        if outcome == "failed":
            return EvaluationResult.failed("nan_state", "diverged", phase="evaluate", device="cpu")
        episode = config.episode_length
        return EvaluationResult(
            status="ok", fitness=outcome, device="cpu", config=config.model_dump(mode="json"),
            timings=Timings(xla_compile_s=0.0, train_s=0.0, eval_s=0.0, total_s=0.0),
            rollouts=Rollouts(lengths=(episode, episode // 3, 2),
                              averages=(outcome, outcome, float("nan")),
                              std=0.0, min=outcome, max=outcome, nonfinite=1),
        )  # fmt: skip

    monkeypatch.setattr(robomorph.shared.cli.evaluate, "_evaluate_one", evaluate_one)


def stored(url):
    engine = make_engine(url)
    with make_session_factory(engine)() as s:
        rows = s.scalars(
            select(Recheck).options(undefer(Recheck.result)).order_by(Recheck.id)
        ).all()
    engine.dispose()
    return rows


def own_rows(url):
    engine = make_engine(url)
    with engine.connect() as conn:
        out = {
            table: sorted(tuple(map(str, r)) for r in conn.execute(text(f"SELECT * FROM {table}")))
            for table in ("runs", "generations", "designs", "evaluations")
        }
    engine.dispose()
    return out


def recheck(run_db, *args):
    return main(["recheck", run_db["run"], "--database-url", run_db["url"], "--top", "1",
                 "--with", str(run_db["file"]), *args])  # fmt: skip


def test_recheck_stores_each_seed_as_it_ends_and_an_interrupted_one_as_failed(
    run_db, monkeypatch, capsys, tmp_path
):
    before = own_rows(run_db["url"])
    given_results(monkeypatch, [0.25, "failed", "interrupt"])
    assert recheck(run_db, "--seed", "4", "--seeds", "3") == 130  # Ctrl-C
    err = capsys.readouterr().err
    assert "the 2 seed result(s) measured so far are stored, and seed 6 as interrupted" in err
    rows = stored(run_db["url"])
    assert [(r.seed, r.status, r.error_code) for r in rows] == [
        (4, "ok", None), (5, "failed", "nan_state"), (6, "failed", "interrupted"),
    ]  # fmt: skip
    ok = rows[0]
    assert ok.run_id == run_db["run"] and ok.design_id == "dflat0000000000001"
    assert (ok.source, ok.source_name, ok.search_rank, ok.search_fitness) == ("run", None, 1, 0.3)
    assert (ok.generation, ok.slot, ok.text) == (1, 0, design_text("flat"))
    assert (ok.terrain, ok.controller, ok.preset, ok.fitness_per) == (
        "flat", "mppi", "smoke", "rollout"
    )  # fmt: skip
    assert (ok.fitness, ok.rollouts, ok.full_rollouts, ok.device) == (0.25, 3, 1, "cpu")
    assert ok.result["rollouts"]["averages"][2] == "NaN"
    assert ok.settings["controller"] == "mppi" and len(ok.settings_hash) == 16
    assert ok.result["fitness"] == 0.25 and ok.result.get("trajectory") is None
    assert len({r.batch for r in rows}) == 1 and len({r.settings_hash for r in rows}) == 1
    assert rows[1].fitness is None and rows[1].error_message == "diverged"
    assert own_rows(run_db["url"]) == before  # the run's own rows are untouched

    # --resume: the stored seeds are read back, the interrupted one is measured again
    given_results(monkeypatch, [0.35, 0.1, 0.2, 0.3])
    out = tmp_path / "resumed.json"
    assert recheck(run_db, "--seed", "4", "--seeds", "3", "--resume", "--json", str(out)) == 2
    text = capsys.readouterr().out
    assert "seed 4: stored: fitness 0.2500" in text and "seed 5: stored: failed: nan_state" in text
    rows = stored(run_db["url"])
    assert [(r.seed, r.source, r.fitness) for r in rows[3:]] == [
        (6, "run", 0.35), (4, "file", 0.1), (5, "file", 0.2), (6, "file", 0.3),
    ]  # fmt: skip
    [ours, _] = json.loads(out.read_text())["designs"]
    assert [r["fitness"] for r in ours["results"]] == [0.25, None, 0.35]
    assert ours["summary"]["n"] == 2 and ours["summary"]["failed"][0]["seed"] == 5
    assert own_rows(run_db["url"]) == before


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_report_draws_the_runs_best_against_the_file_design_from_stored_seeds(
    run_db, monkeypatch, tmp_path, capsys
):
    out = tmp_path / "report"
    assert main(["report", run_db["run"], "-o", str(out), "--database-url", run_db["url"]]) == 0
    assert not (out / "versus.png").exists()  # no rechecks yet: skipped, with a note
    [row] = read_csv(out / "versus.csv")
    assert row["design_id"] == "" and "no recheck is stored" in row["note"]
    assert "versus figure skipped" in capsys.readouterr().err

    ours, theirs = [0.1, 0.2, 0.45], [0.3, "failed", 0.5]
    given_results(monkeypatch, ours + theirs)
    assert recheck(run_db, "--seeds", "3", "--json", str(tmp_path / "r.json")) == 2
    assert "some seeds failed for robogrammar-frozen.design" in capsys.readouterr().err
    assert (tmp_path / "r.json").is_file()  # --json as before
    given_results(monkeypatch, [0.2, 0.6])  # seed 2 again: the later row counts
    assert recheck(run_db, "--seed", "2", "--seeds", "1") == 0
    assert len(stored(run_db["url"])) == 8

    assert main(["report", run_db["run"], "-o", str(out), "--database-url", run_db["url"]]) == 0
    rows = read_csv(out / "versus.csv")
    assert [(r["role"], r["label"]) for r in rows] == [
        ("best", "dflat0000000000001"), ("file", "robogrammar-frozen.design"),
    ]  # fmt: skip
    for r, values, failed in ((rows[0], [0.1, 0.2, 0.2], 0), (rows[1], [0.3, 0.6], 1)):
        mean, low, high = mean_confidence_interval(values, 0.95)
        assert (int(r["n"]), int(r["failed"])) == (len(values), failed)
        assert float(r["mean_fitness"]) == pytest.approx(mean, rel=1e-12)
        assert float(r["ci_low"]) == pytest.approx(low, rel=1e-12)
        assert float(r["ci_high"]) == pytest.approx(high, rel=1e-12)
        assert [float(v) for v in r["fitness"].split()] == values
        assert float(r["full_share"]) == 1 / 3  # one of each seed's three ran to the end
        assert (r["terrain"], r["controller"], r["family"]) == ("flat", "mppi", "MPC")
        assert r["runs"] == run_db["run"]
    assert rows[0]["search_rank"] == "1" and rows[1]["search_rank"] == ""
    assert (out / "versus.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    page = (out / "report.html").read_text(encoding="utf-8")
    assert 'download="versus.csv"' in page and "Rechecked designs against reference" in page


def test_recheck_batch_of_a_run_that_cannot_batch_is_refused_before_any_training(
    run_db, monkeypatch, capsys
):
    """`--batch` trains SAC seeds together: on this MPPI run it is a typed error, and
    nothing is trained or stored."""
    given_results(monkeypatch, [])  # any training would end the iterator: StopIteration
    assert recheck(run_db, "--seeds", "2", "--batch", "2") == 2
    assert "bad_arguments: --batch 2 trains SAC seeds together" in capsys.readouterr().err
    assert stored(run_db["url"]) == []


def test_recheck_batch_trains_a_designs_seeds_in_chunks_and_stores_each(
    run_db, monkeypatch, capsys
):
    """`--batch 2` over 3 seeds of a SAC run: seeds 0 and 1 of each design train in one
    batch, seed 2 alone, and every seed's result is stored under the run's settings."""
    from robomorph.shared.db.models import Run

    engine = make_engine(run_db["url"])
    with make_session_factory(engine)() as s, s.begin():  # the fixture's run, made SAC
        run = s.get(Run, run_db["run"])
        run.config = {**run.config, "controller": "sac"}
    engine.dispose()
    chunks: list[list[int]] = []

    def together(train_xml, eval_xml, config, chunk, prefix, programs):
        chunks.append(list(chunk))
        assert config.controller == "sac" and programs is not None
        one = robomorph.shared.cli.evaluate._evaluate_one  # given_results' stand-in
        return [one(train_xml, eval_xml, config, seed, "").model_copy(update={"batch_size": 2})
                for seed in chunk]  # fmt: skip

    given_results(monkeypatch, [0.1, 0.2, 0.5, 0.3, 0.4, 0.6])  # in the order they train
    monkeypatch.setattr(robomorph.shared.cli.evaluate, "_evaluate_together", together)
    assert recheck(run_db, "--seeds", "3", "--batch", "2") == 0, capsys.readouterr().err
    assert chunks == [[0, 1], [0, 1]]  # each design's first two seeds together
    rows = stored(run_db["url"])
    assert [(r.source, r.seed, r.fitness) for r in rows] == [
        ("run", 0, 0.1), ("run", 1, 0.2), ("run", 2, 0.5),
        ("file", 0, 0.3), ("file", 1, 0.4), ("file", 2, 0.6),
    ]  # fmt: skip
    assert [r.result.get("batch_size") for r in rows] == [2, 2, None, 2, 2, None]
