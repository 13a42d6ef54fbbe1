"""Batch-aware dispatch at the worker (issue 41): an evaluate task of a worker started with
`--batch N` claims its attempt and up to N - 1 queued ones of its topology and settings
through the coordinator's API, trains them in one request to its warm evaluator,
heartbeats each attempt, drops one the coordinator cancels (that design alone) and
completes every other with its own result. The real app (in process, SQLite), the real
task and evaluator process; synthetic SAC runs (no physics: the stand-in evaluates a
batch's designs one after another)."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import httpx
import pytest
from sqlalchemy import select

from robomorph.shared.coordination.evaluation import evaluate_payload
from robomorph.shared.coordination.evaluator_process import EvaluatorProcess
from robomorph.shared.coordination.outbox import EvaluateTask, GenerateTask
from robomorph.shared.db.models import DesignRow, Evaluation
from robomorph.shared.errors import ProtocolError
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.settings import Settings
from robomorph.workers import runtime, tasks
from tests.db.conftest import sqlite_db_url  # noqa: F401
from tests.services.test_api import TOKEN, small_run
from tests.workers.test_worker_protocol import _answering, app_client  # noqa: F401


def sac_run(seed: int) -> dict:
    run = small_run(population=3, seed=seed)
    run["controller"] = "sac"  # SAC runs train in batches
    run["sim_overrides"] = {"synthetic_seconds": 0.3}  # heartbeats happen meanwhile
    return run


@pytest.fixture
def worker(app_client, monkeypatch):  # noqa: F811
    """The task's runtime: this coordinator, worker "w", batches of up to 8, heartbeats
    every 0.1 s, one evaluator process; the client's heartbeats and completions logged."""
    evaluator = EvaluatorProcess()
    monkeypatch.setenv(runtime.BATCH_ENV, "8")
    monkeypatch.setattr(runtime, "client", lambda: app_client)
    monkeypatch.setattr(runtime, "worker_name", lambda: "w")
    monkeypatch.setattr(runtime, "evaluator", lambda: evaluator)
    monkeypatch.setattr(runtime, "settings", lambda: Settings(ROBOMORPH_HEARTBEAT_S=0.1))
    calls: list[tuple[str, int, int]] = []
    for verb in ("heartbeat", "complete"):
        real = getattr(app_client, verb)

        def logged(evaluation, attempt, *args, _real=real, _verb=verb):
            calls.append((_verb, evaluation, attempt))
            return _real(evaluation, attempt, *args)

        monkeypatch.setattr(app_client, verb, logged)
    app_client.calls = calls
    yield app_client
    evaluator.close()


def queue_runs(client, runs: list[dict]) -> list[str]:
    """Start `runs` and record every proposal while no worker is registered (so all
    wait queued), their designs given one topology key; then register worker "w" with
    one slot. Returns the run ids."""
    app, http = client.app, client._http
    ids = [http.post("/v1/runs", json=run, headers=TOKEN).json()["id"] for run in runs]
    for t in [t for t in app.state.dispatcher.sent if isinstance(t, GenerateTask)]:
        payload = client.generate_task(t.design_row, t.attempt)
        from robomorph.shared.coordination.generation import generate_proposal

        client.proposal(t.design_row, t.attempt, generate_proposal(payload))
    with app.state.session_factory() as s:
        for row in s.scalars(select(DesignRow)).all():
            row.topology = "a" * 16
        s.commit()
    client.register(name="w", kind="gpu", slots=1, host=None, device=None)
    return ids


def evaluations(client) -> list[SimpleNamespace]:
    """Every evaluation row as it stands, with its payload's fields (read in one session)."""
    from robomorph.shared.coordination import evolution_state
    from robomorph.shared.db.models import Run

    out = []
    with client.app.state.session_factory() as s:
        for ev in s.scalars(select(Evaluation).order_by(Evaluation.id)).all():
            row, run = s.get(DesignRow, ev.design_row), s.get(Run, ev.run_id)
            seed = evolution_state.evaluation_seed(run.seed, row.generation, row.slot)
            out.append(SimpleNamespace(
                id=ev.id, run_id=ev.run_id, status=ev.status, attempt=ev.attempt,
                fitness=ev.fitness, result=ev.result,
                payload={"design_text": row.text, "config": run.config, "seed": seed},
            ))  # fmt: skip
    return out


def test_one_task_trains_a_batch_and_completes_each_design_with_its_own_result(worker):
    run_a, run_b = queue_runs(worker, [sac_run(1), sac_run(2)])
    sent = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    assert len(sent) == 1  # one slot: one message; the rest wait queued
    queued = evaluations(worker)
    assert len(queued) >= 4

    tasks.evaluate_design.run(sent[0].message().wire())

    done = evaluations(worker)
    assert {e.status for e in done} == {"done"}  # every queued one joined the batch
    assert {e.attempt for e in done} == {1}
    sent = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    assert len(sent) == 1  # ... and no other message was sent for them
    for ev in done:
        assert ev.fitness == evaluate_payload(ev.payload).fitness  # its own result
        assert ev.result["worker"] == "w"
    beats = {(e, a) for verb, e, a in worker.calls if verb == "heartbeat"}
    assert beats == {(e.id, 1) for e in done}  # every attempt heartbeated, each its own
    completes = [(e, a) for verb, e, a in worker.calls if verb == "complete"]
    assert sorted(completes) == [(e.id, 1) for e in done]
    runs = {r["id"]: r for r in worker._http.get("/v1/runs", headers=TOKEN).json()["items"]}
    assert runs[run_a]["status"] == runs[run_b]["status"] == "completed"


def test_a_cancelled_attempt_drops_its_design_alone(worker):
    run_a, run_b = queue_runs(worker, [sac_run(1), sac_run(2)])
    (task,) = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    thread = threading.Thread(target=tasks.evaluate_design.run, args=(task.message().wire(),))
    thread.start()
    deadline = time.monotonic() + 30
    while not any(e.run_id == run_b and e.status == "running" for e in evaluations(worker)):
        assert time.monotonic() < deadline, "run b's designs never joined the batch"
        time.sleep(0.05)
    assert worker._http.post(f"/v1/runs/{run_b}/cancel", headers=TOKEN).status_code == 200
    thread.join(timeout=60)
    assert not thread.is_alive()

    evs = evaluations(worker)
    completed = {e for verb, e, _ in worker.calls if verb == "complete"}
    a_ids = {e.id for e in evs if e.run_id == run_a}
    b_ids = {e.id for e in evs if e.run_id == run_b}
    assert completed == a_ids  # run b's designs were dropped, not reported
    assert all(e.status == "done" for e in evs if e.id in a_ids)
    assert all(e.status in ("running", "cancelled") and e.result is None
               for e in evs if e.id in b_ids)  # fmt: skip
    runs = {r["id"]: r for r in worker._http.get("/v1/runs", headers=TOKEN).json()["items"]}
    assert runs[run_a]["status"] == "completed"


def _topologies(client, keys: dict[str, str]) -> None:
    """Give each run's designs its own topology key (run id -> one letter)."""
    from robomorph.shared.db.models import Run  # noqa: F401  (the rows' run ids)

    with client.app.state.session_factory() as s:
        for row in s.scalars(select(DesignRow)).all():
            row.topology = keys[row.run_id] * 16
        s.commit()


def test_compiling_ahead_sends_the_next_batch_seen_not_claimed_and_trains_as_without(
    worker, monkeypatch
):
    """With `--compile-ahead` the task hands its evaluator the next queued batch (another
    topology's designs, read-only from the coordinator) beside its own; they stay
    queued, and its own designs complete with the results they get without it."""
    monkeypatch.setenv(runtime.COMPILE_AHEAD_ENV, "1")
    monkeypatch.setenv(runtime.SLOTS_ENV, "1")
    run_a, run_b = queue_runs(worker, [sac_run(1), sac_run(2)])
    _topologies(worker, {run_a: "a", run_b: "b"})
    (task,) = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    evaluator = runtime.evaluator()
    sent: list[list] = []
    real = evaluator.run_batch

    def run_batch(payloads, **kwargs):
        ahead = [p.evaluation for g in kwargs.get("ahead", ()) for p in g]
        sent.append((ahead, {e.id: e.status for e in evaluations(worker) if e.id in ahead}))
        return real(payloads, **kwargs)

    monkeypatch.setattr(evaluator, "run_batch", run_batch)
    b_ids = sorted(e.id for e in evaluations(worker) if e.run_id == run_b)
    tasks.evaluate_design.run(task.message().wire())

    # run b's designs: the next batch, to compile, and while it trained still queued
    assert sent == [(b_ids, dict.fromkeys(b_ids, "queued"))]
    for ev in evaluations(worker):
        if ev.run_id == run_a:
            assert ev.status == "done" and ev.fitness == evaluate_payload(ev.payload).fitness


def test_a_peek_that_fails_leaves_the_training_as_it_was(worker, monkeypatch):
    monkeypatch.setenv(runtime.COMPILE_AHEAD_ENV, "1")
    run_a, run_b = queue_runs(worker, [sac_run(1), sac_run(2)])
    _topologies(worker, {run_a: "a", run_b: "b"})

    def unreachable(*_a, **_k):
        raise ConnectionError("coordinator unreachable")

    monkeypatch.setattr(worker, "peek_batches", unreachable)
    (task,) = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    tasks.evaluate_design.run(task.message().wire())
    assert {e.status for e in evaluations(worker) if e.run_id == run_a} == {"done"}


def test_with_batch_fit_the_task_claims_as_many_as_fit(worker, monkeypatch):
    """`--batch-fit`: the evaluator's answer (from the programs' memory; here 2 of the
    worker's 8) is the batch's size, asked for the worker's share of the device."""
    monkeypatch.setenv(runtime.BATCH_FIT_ENV, "1")
    monkeypatch.setenv(runtime.SLOTS_ENV, "3")
    queue_runs(worker, [sac_run(1), sac_run(2)])
    asked = []
    evaluator = runtime.evaluator()
    monkeypatch.setattr(evaluator, "fit_batch",
                        lambda payload, *, most, share: asked.append((most, share)) or 2)  # fmt: skip
    (task,) = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    tasks.evaluate_design.run(task.message().wire())
    assert asked == [(8, 3)]
    assert [e.status for e in evaluations(worker)].count("done") == 2


def test_with_batch_fit_a_design_without_a_queued_twin_trains_alone_unfitted(worker, monkeypatch):
    """A design whose topology no queued design shares trains alone at once: no batch
    programs are compiled to size a batch it would not have (on a card, 44-123 s of
    compiling each; docs/benchmarks.md, "Batched SAC")."""
    monkeypatch.setenv(runtime.BATCH_FIT_ENV, "1")
    (run,) = queue_runs(worker, [sac_run(1)])
    with worker.app.state.session_factory() as s:  # every design a topology of its own
        for i, row in enumerate(s.scalars(select(DesignRow)).all()):
            row.topology = f"{i:016x}"
        s.commit()
    evaluator = runtime.evaluator()

    def never(*_a, **_k):
        raise AssertionError("a design alone was fitted")

    monkeypatch.setattr(evaluator, "fit_batch", never)
    (task,) = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    tasks.evaluate_design.run(task.message().wire())
    done = [e for e in evaluations(worker) if e.status == "done"]
    assert [e.id for e in done] == [task.evaluation]
    assert done[0].fitness == evaluate_payload(done[0].payload).fitness
    assert "batch_size" not in done[0].result  # trained alone


def test_a_twin_held_that_does_not_fit_trains_after_it_alone(worker, monkeypatch):
    """With one twin claimed and a fit of 1 (no batch of two fits its share of memory),
    the two train one after the other, never as a batch that would not fit, and no more
    are claimed."""
    monkeypatch.setenv(runtime.BATCH_FIT_ENV, "1")
    queue_runs(worker, [sac_run(1)])
    evaluator = runtime.evaluator()
    monkeypatch.setattr(evaluator, "fit_batch", lambda payload, *, most, share: 1)

    def no_batch(*_a, **_k):
        raise AssertionError("trained as a batch")

    monkeypatch.setattr(evaluator, "run_batch", no_batch)
    (task,) = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    tasks.evaluate_design.run(task.message().wire())
    evs = evaluations(worker)
    assert [e.status for e in evs].count("done") == 2
    assert all(e.status in ("queued", "dispatched") for e in evs[2:])  # not claimed by it
    assert all("batch_size" not in e.result for e in evs[:2])


def test_a_worker_without_batches_runs_one_design_per_task(worker, monkeypatch):
    monkeypatch.setenv(runtime.BATCH_ENV, "1")
    queue_runs(worker, [sac_run(1)])
    (task,) = [t for t in worker.app.state.dispatcher.sent if isinstance(t, EvaluateTask)]
    tasks.evaluate_design.run(task.message().wire())
    assert [e.status for e in evaluations(worker)].count("done") == 1
    assert {e for verb, e, _ in worker.calls} == {task.evaluation}


def test_a_batch_claim_of_another_protocol_version_is_refused_both_ways(app_client):  # noqa: F811
    http = app_client._http
    old = {"protocol": PROTOCOL + 1, "attempt": 1, "worker": "w", "claim_id": "c", "more": 3}
    refused = http.post("/v1/internal/evaluations/1/claim-batch", json=old)
    assert refused.status_code == 422 and refused.json()["detail"]["code"] == "protocol_mismatch"
    none = http.post("/v1/internal/evaluations/1/claim-batch", json={**old, "protocol": PROTOCOL})
    assert none.status_code == 200 and none.json() == {"protocol": PROTOCOL, "tasks": []}
    with pytest.raises(ProtocolError, match="reply to POST"):
        _answering({"protocol": PROTOCOL + 1, "tasks": []}).claim_batch(1, 1, "w", "c", 3)
    # a coordinator from before batch claims has no such endpoint: the design runs alone
    assert _answering({"detail": "Not Found"}, status=404).claim_batch(1, 1, "w", "c", 3) == []
    with pytest.raises(httpx.HTTPStatusError):
        _answering({"detail": "no"}, status=403).claim_batch(1, 1, "w", "c", 3)


def test_a_batch_peek_of_another_protocol_version_is_refused_and_an_old_coordinator_has_none(
    app_client,  # noqa: F811
):
    http = app_client._http
    old = {"protocol": PROTOCOL + 1, "attempt": 1, "worker": "w", "claim_id": "c", "most": 3}
    refused = http.post("/v1/internal/evaluations/1/peek-batches", json=old)
    assert refused.status_code == 422 and refused.json()["detail"]["code"] == "protocol_mismatch"
    none = http.post("/v1/internal/evaluations/1/peek-batches", json={**old, "protocol": PROTOCOL})
    assert none.status_code == 200 and none.json() == {"protocol": PROTOCOL, "groups": []}
    peek = lambda client: client.peek_batches(1, 1, "w", "c", most=3, groups=1)  # noqa: E731
    with pytest.raises(ProtocolError, match="reply to POST"):
        peek(_answering({"protocol": PROTOCOL + 1, "groups": []}))
    assert peek(_answering({"detail": "Not Found"}, status=404)) == []  # no compile ahead


def test_the_batch_option_reaches_the_evaluate_tasks_of_the_pool(monkeypatch):
    """`robomorph worker gpu --batch 3` hands its pool children (through the
    environment they inherit) the batch size their evaluate tasks read."""
    from typer.testing import CliRunner

    from robomorph.shared.cli import _register, app
    from robomorph.workers import celery_app

    for name in (runtime.BATCH_ENV, runtime.BATCH_FIT_ENV, runtime.COMPILE_AHEAD_ENV,
                 runtime.SLOTS_ENV, "ROBOMORPH_QUEUES", "ROBOMORPH_WORKER_NAME",
                 "CUDA_VISIBLE_DEVICES", "CUDA_DEVICE_ORDER"):  # fmt: skip
        monkeypatch.setenv(name, "unset")  # restored after the command set it

    class Coordinator:  # the command registers, beats and deregisters
        def __getattr__(self, _name):
            return lambda *a, **k: None

    seen = {}
    monkeypatch.setattr(runtime, "client", lambda: Coordinator())
    monkeypatch.setattr(celery_app.app, "worker_main", lambda argv: seen.update(
        batch=runtime.batch_size(), fit=runtime.batch_fit(), ahead=runtime.compile_ahead(),
        slots=runtime.slots(),
    ))  # fmt: skip
    _register()
    out = CliRunner().invoke(app, ["worker", "gpu", "--slots", "1", "--batch", "3", "--name", "w"])
    assert out.exit_code == 0, out.output
    assert seen == {"batch": 3, "fit": False, "ahead": False, "slots": 1}
    assert "batches of up to 3" in out.output
    out = CliRunner().invoke(app, ["worker", "gpu", "--slots", "2", "--batch", "4", "--batch-fit",
                                   "--compile-ahead", "--name", "w"])  # fmt: skip
    assert out.exit_code == 0, out.output
    assert seen == {"batch": 4, "fit": True, "ahead": True, "slots": 2}
    assert "sized by memory, compiling ahead" in out.output
    assert CliRunner().invoke(app, ["worker", "gpu", "--batch", "0"]).exit_code == 2  # bounded
