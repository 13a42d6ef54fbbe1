"""Faults against the real services (docs/reliability.md lists each case and its result).

Evaluations use the synthetic evaluator with a few seconds of simulated work per design,
so a worker can be killed in the middle of one."""

import signal
import threading
import time

import redis
from sqlalchemy import func, select

from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.db.models import DesignRow, Evaluation, Generation
from tests.e2e.conftest import REDIS_URL


def run_config(population=4, generations=2, seconds=2.0, **overrides):
    return {
        "terrain": "flat", "controller": "mppi", "preset": "smoke", "evaluator": "synthetic", "pictures": False,
        "sim_overrides": {"synthetic_seconds": seconds, **overrides.pop("sim", {})},
        "evolution": {"generator": "mutation", "generations": generations, "population": population, "k": 2, "seed": 3},
        **overrides,
    }  # fmt: skip


def db(url):
    engine = make_engine(url)
    return engine, make_session_factory(engine)


def check_invariants(url, run_id):
    """Exactly one evaluation row per evaluated design, a terminal one; generations in order."""
    engine, sessions = db(url)
    with sessions() as s:
        rows = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)).all()
        for row in rows:
            evs = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).all()
            assert len(evs) <= 1
            if evs:
                assert evs[0].status in ("done", "failed"), (row.id, evs[0].status)
        gens = s.scalars(
            select(Generation).where(Generation.run_id == run_id).order_by(Generation.number)
        ).all()
        for g in gens[:-1]:
            assert g.status == "done"
            # the next generation was opened only after every design of this one ended
            later = s.scalars(
                select(DesignRow).where(
                    DesignRow.run_id == run_id, DesignRow.generation == g.number
                )
            ).all()
            assert all(r.updated_at <= gens[g.number].started_at for r in later)
        history = [
            h
            for ev in s.scalars(select(Evaluation).where(Evaluation.run_id == run_id)).all()
            for h in ev.history
        ]
    engine.dispose()
    return rows, history


def start_all(service, gpus=("cpu0", "cpu1")):
    service.coordinator()
    service.generate_worker()
    for g in gpus:
        service.gpu_worker(g)
    service.wait(lambda: len([w for w in service.api("GET", "/v1/workers").json() if w["status"] == "online"]) == len(gpus) + 1,
                 90, "workers registered")  # fmt: skip


def running_on(service, worker):
    ws = {w["name"]: w for w in service.api("GET", "/v1/workers").json()}
    return [t for t in ws.get(worker, {}).get("current_tasks", []) if t["status"] == "running"]


def test_kill_9_a_gpu_worker_mid_evaluation(service, postgres_db_url):
    start_all(service)
    run = service.api("POST", "/v1/runs", json=run_config(seconds=4.0)).json()
    service.wait(lambda: running_on(service, "cpu0"), 60, "cpu0 running an evaluation")
    service.kill("cpu0")
    done = service.wait_run(run["id"], timeout=180)
    rows, history = check_invariants(postgres_db_url, run["id"])
    assert any(h["outcome"] == "lease_expired" and h["worker"] == "cpu0" for h in history)
    assert done["status"] == "completed"


def test_sigterm_drains_a_gpu_worker(service, postgres_db_url):
    start_all(service, gpus=("cpu0",))
    run = service.api(
        "POST", "/v1/runs", json=run_config(population=2, generations=1, seconds=4.0)
    ).json()
    service.wait(lambda: running_on(service, "cpu0"), 60, "cpu0 running")
    service.signal("cpu0", signal.SIGTERM)
    proc = service.procs["cpu0"]
    assert proc.wait(timeout=60) is not None  # it exits
    engine, sessions = db(postgres_db_url)
    with sessions() as s:
        done = s.scalar(
            select(func.count())
            .select_from(Evaluation)
            .where(Evaluation.run_id == run["id"], Evaluation.status == "done")
        )
    engine.dispose()
    assert done >= 1  # the running evaluation was finished before exiting
    workers = {w["name"]: w for w in service.api("GET", "/v1/workers").json()}
    assert workers["cpu0"]["status"] == "offline"  # it deregistered on the way out
    service.gpu_worker("cpu1")
    service.wait_run(run["id"], timeout=120)
    check_invariants(postgres_db_url, run["id"])


def test_coordinator_killed_and_restarted(service, postgres_db_url):
    start_all(service)
    run = service.api(
        "POST", "/v1/runs", json=run_config(population=4, generations=2, seconds=3.0)
    ).json()
    service.wait(
        lambda: running_on(service, "cpu0") or running_on(service, "cpu1"),
        60,
        "an evaluation running",
    )
    service.kill("coordinator")
    time.sleep(6)  # workers finish evaluations while it is down and keep retrying delivery
    service.coordinator()
    service.wait_run(run["id"], timeout=180)
    check_invariants(postgres_db_url, run["id"])


def test_redis_emptied_mid_run(service, postgres_db_url):
    start_all(service, gpus=("cpu0",))
    run = service.api(
        "POST", "/v1/runs", json=run_config(population=6, generations=1, seconds=1.5)
    ).json()
    service.wait(lambda: running_on(service, "cpu0"), 60, "an evaluation running")
    redis.Redis.from_url(REDIS_URL).flushdb()  # the queues and their messages are gone
    service.wait_run(run["id"], timeout=180)
    check_invariants(postgres_db_url, run["id"])


def test_poison_design_is_failed_and_never_blocks(service, postgres_db_url):
    start_all(service, gpus=("cpu0",))
    run = service.api(
        "POST",
        "/v1/runs",
        json=run_config(population=3, generations=2, seconds=0.2, sim={"synthetic_nan": True}),
    ).json()
    done = service.wait_run(run["id"], timeout=120)
    rows, _ = check_invariants(postgres_db_url, run["id"])
    assert done["best_fitness"] is None
    engine, sessions = db(postgres_db_url)
    with sessions() as s:
        evs = s.scalars(select(Evaluation).where(Evaluation.run_id == run["id"])).all()
        assert evs and all(e.status == "failed" and e.error_code == "nonfinite" for e in evs)
    engine.dispose()


def test_cancel_mid_generation_then_resume(service, postgres_db_url):
    start_all(service, gpus=("cpu0",))
    run = service.api(
        "POST", "/v1/runs", json=run_config(population=4, generations=1, seconds=5.0)
    ).json()
    service.wait(lambda: running_on(service, "cpu0"), 60, "an evaluation running")
    t0 = time.monotonic()
    assert service.api("POST", f"/v1/runs/{run['id']}/cancel").json()["status"] in (
        "cancelling",
        "cancelled",
    )
    service.wait_run(run["id"], timeout=30, statuses=("cancelled",))
    assert time.monotonic() - t0 < 10  # within a couple of heartbeats
    service.wait(lambda: not running_on(service, "cpu0"), 20, "the evaluation to stop")
    assert service.api("POST", f"/v1/runs/{run['id']}/resume").json()["status"] == "running"
    service.wait_run(run["id"], timeout=120)
    check_invariants(postgres_db_url, run["id"])


def test_the_same_task_delivered_twice_has_one_effect(service, postgres_db_url):
    start_all(service, gpus=("cpu0", "cpu1"))
    from celery import Celery
    from kombu import Queue

    from robomorph.shared.protocol.messages import EvaluateMessage
    from robomorph.shared.queues import TASK_EVALUATE, celery_config
    from robomorph.shared.settings import Settings

    producer = Celery("dup")
    producer.conf.update(celery_config(Settings(REDIS_URL=REDIS_URL)))
    sent = []
    stop = threading.Event()

    def duplicate():  # re-send every evaluation task we see dispatched, to both queues
        engine, sessions = db(postgres_db_url)
        while not stop.is_set():
            with sessions() as s:
                for ev in s.scalars(
                    select(Evaluation).where(Evaluation.status.in_(("dispatched", "running")))
                ).all():
                    if (ev.id, ev.attempt) not in sent:
                        sent.append((ev.id, ev.attempt))
                        for q in ("gpu.cpu0", "gpu.cpu1"):
                            producer.send_task(
                                TASK_EVALUATE,
                                args=[
                                    EvaluateMessage.build(
                                        evaluation=ev.id, attempt=ev.attempt
                                    ).wire()
                                ],
                                queue=Queue(q, routing_key=q),
                            )
            time.sleep(0.2)
        engine.dispose()

    thread = threading.Thread(target=duplicate, daemon=True)
    thread.start()
    run = service.api(
        "POST", "/v1/runs", json=run_config(population=4, generations=1, seconds=1.0)
    ).json()
    try:
        service.wait_run(run["id"], timeout=120)
    finally:
        stop.set()
        thread.join(timeout=10)
    rows, history = check_invariants(postgres_db_url, run["id"])
    assert sent
    assert all(h["outcome"] == "ok" for h in history)  # every duplicate was fenced off


def test_postgres_connections_dropped_under_load(service, postgres_db_url):
    """Every connection to the run's database is terminated repeatedly mid-run: requests
    fail and are retried (workers retry 5xx; pools pre-ping), nothing is half-written."""
    from sqlalchemy import create_engine, text

    start_all(service, gpus=("cpu0",))
    run = service.api(
        "POST", "/v1/runs", json=run_config(population=4, generations=2, seconds=0.5)
    ).json()
    name = postgres_db_url.rsplit("/", 1)[1]
    admin = create_engine(
        "postgresql+psycopg://postgres@127.0.0.1:5432/postgres", isolation_level="AUTOCOMMIT"
    )
    killed = 0
    deadline = time.monotonic() + 20
    with admin.connect() as conn:
        while time.monotonic() < deadline:
            killed += conn.execute(
                text(
                    "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE datname = :d AND pid <> pg_backend_pid()"
                ),
                {"d": name},
            ).scalar()
            time.sleep(1.5)
    admin.dispose()
    assert killed > 0
    service.wait_run(run["id"], timeout=180)
    check_invariants(postgres_db_url, run["id"])
