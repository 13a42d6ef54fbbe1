"""End to end: coordinator, a generate worker and two CPU "GPU" workers as separate
processes on real Redis and Postgres run a 2-generation evolution; the embedded runner
with the same seed gives the same designs and fitness."""

from sqlalchemy import select

from robomorph.shared.coordination.embedded import EmbeddedRunner
from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.db.models import DesignRow, Evaluation
from robomorph.shared.runconfig import RunConfig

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


def test_submit_takes_the_run_options_and_the_coordinator_checks_them(service, tmp_path):
    """`robomorph submit` against a real coordinator: the options change the config file's
    fields (or stand alone), and a value the coordinator refuses names its field."""
    import json
    import subprocess
    import sys

    from tests.e2e.conftest import ROOT

    service.coordinator()

    def submit(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "robomorph.shared.cli", "submit", *args, "--url", service.url],
            cwd=ROOT, env=service.env, capture_output=True, text=True, timeout=60,
        )  # fmt: skip

    config = tmp_path / "run.json"
    config.write_text(json.dumps({**RUN, "name": "from a file"}))
    done = submit(str(config), "--terrain", "gap", "--population", "3", "--k", "1",
                  "--sim", "synthetic_seconds=0.1", "--fitness", "episode")  # fmt: skip
    assert done.returncode == 0, done.stderr
    run = service.api("GET", f"/v1/runs/{done.stdout.strip()}").json()
    assert run["name"] == "from a file" and run["terrain"] == "gap"
    evolution = run["config"]["evolution"]
    assert (evolution["population"], evolution["k"], evolution["seed"]) == (3, 1, 21)
    assert run["config"]["sim_overrides"] == {"synthetic_seconds": 0.1, "fitness_per": "episode"}

    alone = submit("--controller", "mppi", "--preset", "smoke", "--generator", "mutation",
                   "--generations", "1", "--experiment", "cli")  # fmt: skip
    assert alone.returncode == 0, alone.stderr
    run = service.api("GET", f"/v1/runs/{alone.stdout.strip()}").json()
    assert (run["controller"], run["preset"], run["experiment"]) == ("mppi", "smoke", "cli")
    assert run["config"]["evolution"]["population"] == 32  # the field's default

    refused = submit(str(config), "--sim", "num_envs=0")  # checked by the coordinator
    assert refused.returncode != 0 and "HTTP 422" in refused.stderr
    assert "num_envs" in refused.stderr
    out_of_bounds = submit("--population", "0")  # the field's bound, in the CLI
    assert out_of_bounds.returncode == 2 and "population" in out_of_bounds.stderr
    assert service.api("GET", "/v1/runs").json()["total"] == 2


def test_a_worker_fails_a_task_message_of_another_protocol_and_works_on(service):
    """A message in a coordinator's old format (positional ids) on a real worker's queue
    fails its task with a ProtocolError, before the coordinator is asked; the worker then
    completes a run as usual."""
    from celery import Celery
    from kombu import Queue

    from robomorph.shared.queues import TASK_EVALUATE, celery_config
    from robomorph.shared.settings import Settings

    service.coordinator()
    service.generate_worker()
    service.gpu_worker("cpu0")
    service.wait(lambda: len([w for w in service.api("GET", "/v1/workers").json() if w["status"] == "online"]) == 2,
                 90, "two workers registered")  # fmt: skip
    producer = Celery("old-coordinator")
    producer.conf.update(celery_config(Settings(REDIS_URL=service.env["REDIS_URL"])))
    producer.send_task(
        TASK_EVALUATE, args=[424242, 1], queue=Queue("gpu.cpu0", routing_key="gpu.cpu0")
    )
    service.wait(lambda: "ProtocolError" in service.logs(), 60, "the old message refused")
    assert "424242" not in "".join(
        line for line in service.logs().splitlines() if "/v1/internal/evaluations/" in line
    )
    run = {**RUN, "evolution": {**RUN["evolution"], "generations": 1, "population": 2}}
    r = service.api("POST", "/v1/runs", json=run)
    assert r.status_code == 201, r.text
    assert service.wait_run(r.json()["id"])["status"] == "completed"
