"""End to end: coordinator, a generate worker and two CPU "GPU" workers as separate
processes on real Redis and Postgres run a 2-generation evolution; the embedded runner
with the same seed gives the same designs and fitness."""

from sqlalchemy import select

from shared.coordination.embedded import EmbeddedRunner
from shared.db.engine import make_engine, make_session_factory
from shared.db.models import DesignRow, Evaluation
from shared.runconfig import RunConfig

RUN = {
    "terrain": "flat",
    "controller": "mppi",
    "preset": "smoke",
    "evaluator": "synthetic",
    "sim_overrides": {"synthetic_seconds": 0.3},
    "evolution": {"generator": "mutation", "generations": 2, "population": 6, "k": 2, "seed": 21},
}


def test_a_run_completes_across_processes_and_matches_embedded(service, postgres_db_url, tmp_path):
    service.coordinator()
    service.generate_worker()
    service.gpu_worker("cpu0")
    service.gpu_worker("cpu1")
    service.wait(lambda: len([w for w in service.api("GET", "/v1/workers").json() if w["status"] == "online"]) == 3,
                 90, "three workers registered")  # fmt: skip
    r = service.api("POST", "/v1/runs", json=RUN)
    assert r.status_code == 201, r.text
    run = service.wait_run(r.json()["id"])
    assert run["current_generation"] == 2 and run["best_fitness"] is not None

    engine = make_engine(postgres_db_url)
    with make_session_factory(engine)() as s:
        rows = s.scalars(
            select(DesignRow)
            .where(DesignRow.run_id == run["id"])
            .order_by(DesignRow.generation, DesignRow.slot)
        ).all()
        assert len(rows) == 12
        workers = set()
        assert all(r.picture and r.picture.startswith(b"\x89PNG") for r in rows if r.design_id), (
            "a picture of every valid design"
        )
        for row in rows:
            evs = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).all()
            if row.status == "evaluated":
                assert len(evs) == 1 and evs[0].status == "done"
                workers.add(evs[0].worker)
            else:
                assert row.status in ("invalid", "reused") and not evs
        service_run = [(r.generation, r.slot, r.design_id, r.fitness) for r in rows]
    engine.dispose()
    assert workers == {"cpu0", "cpu1"}  # the work was spread over both GPU queues

    url = f"sqlite:///{tmp_path / 'embedded.db'}"
    runner = EmbeddedRunner(url)
    ids = runner.create([RunConfig.model_validate(RUN)])
    runner.run(ids)
    with runner._sessions() as s:
        rows = s.scalars(
            select(DesignRow)
            .where(DesignRow.run_id == ids[0])
            .order_by(DesignRow.generation, DesignRow.slot)
        ).all()
        embedded_run = [(r.generation, r.slot, r.design_id, r.fitness) for r in rows]
    runner.close()
    assert embedded_run == service_run


def test_a_gpu_worker_told_no_slot_count_takes_one_where_jax_sees_no_gpu(service):
    service.coordinator()
    service.gpu_worker("cpu0", slots=None)
    service.wait(lambda: [w for w in service.api("GET", "/v1/workers").json() if w["status"] == "online"],
                 90, "the worker registered")  # fmt: skip
    (worker,) = service.api("GET", "/v1/workers").json()
    assert worker["name"] == "cpu0" and worker["slots"] == 1
    assert "1 slot(s): the evaluators' JAX sees no GPU" in service.logs()


def test_a_gpu_worker_told_deterministic_runs_every_evaluation_so(service, postgres_db_url):
    """`worker gpu --deterministic`: its evaluator processes (two slots) inherit XLA's
    deterministic GPU ops, and each stored result says so (`versions.xla_flags`)."""
    service.coordinator()
    service.generate_worker()
    service.gpu_worker("cpu0", 2, "--deterministic")
    service.wait(lambda: len([w for w in service.api("GET", "/v1/workers").json() if w["status"] == "online"]) == 2,
                 90, "two workers registered")  # fmt: skip
    run = {k: v for k, v in RUN.items() if k not in ("evaluator", "sim_overrides")}
    run["evolution"] = {**RUN["evolution"], "generations": 1, "population": 2}
    r = service.api("POST", "/v1/runs", json=run)
    assert r.status_code == 201, r.text
    assert service.wait_run(r.json()["id"])["status"] == "completed"

    engine = make_engine(postgres_db_url)
    with make_session_factory(engine)() as s:
        results = s.scalars(select(Evaluation.result).where(Evaluation.status == "done")).all()
    engine.dispose()
    assert results and all(
        "--xla_gpu_deterministic_ops=true" in r["versions"]["xla_flags"].split() for r in results
    )
