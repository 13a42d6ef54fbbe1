"""The worker protocol at the worker: queue messages and coordinator replies are read with
the protocol's models, and one of another version fails the task with a `ProtocolError`
before any work; the client's requests round-trip through the real app."""

import httpx
import pytest
from fastapi.testclient import TestClient

from robomorph.services.main import create_app
from robomorph.shared.coordination.evaluator_process import _result
from robomorph.shared.db.engine import migrate
from robomorph.shared.errors import ProtocolError
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.protocol.messages import EvaluateMessage, GenerateMessage, Progress, read_task
from robomorph.shared.protocol.result import EvaluationResult
from robomorph.shared.settings import Settings
from robomorph.workers import tasks
from robomorph.workers.client import CoordinatorClient
from tests.db.conftest import sqlite_db_url  # noqa: F401
from tests.services.test_api import TOKEN, Recorder, small_run


def test_a_queue_message_is_read_as_its_model():
    message = EvaluateMessage.build(evaluation=5, attempt=2)
    assert read_task(EvaluateMessage, [message.wire()], {}) == message
    assert message.wire() == {"protocol": PROTOCOL, "evaluation": 5, "attempt": 2}


@pytest.mark.parametrize(
    ("args", "kwargs", "says"),
    [
        ([5, 2], {}, "arguments [5, 2]"),  # a coordinator from before versioning
        ([{"protocol": PROTOCOL + 1, "evaluation": 5, "attempt": 2}], {}, "protocol"),
        ([{"evaluation": 5, "attempt": 2}], {}, "protocol: Field required"),
        ([{"protocol": PROTOCOL, "evaluation": "five", "attempt": 2}], {}, "evaluation"),
        ([], {"evaluation": 5, "attempt": 2}, "arguments"),
    ],
)
def test_a_queue_message_of_another_version_or_shape_is_a_protocol_error(args, kwargs, says):
    with pytest.raises(ProtocolError) as refused:
        read_task(EvaluateMessage, args, kwargs)
    assert refused.value.code == "protocol_mismatch" and says in refused.value.message


@pytest.mark.parametrize("task", [tasks.generate_design, tasks.evaluate_design, tasks.render_video])
def test_a_task_given_an_old_message_fails_before_asking_the_coordinator(task, monkeypatch):
    def no_client():
        raise AssertionError("the coordinator was asked")

    monkeypatch.setattr(tasks.runtime, "client", no_client)
    with pytest.raises(ProtocolError):
        task.run(7, 1)


def test_an_evaluators_result_that_is_no_evaluation_result_is_a_failed_one():
    bad = _result({"status": "ok", "fitness": float("nan")})
    assert bad.status == "failed" and bad.failure.code == "invalid_result"
    assert "fitness" in bad.failure.message
    assert _result({"status": "ok", "fitness": 1.0}).fitness == 1.0


def test_a_results_batch_size_is_written_only_where_a_batch_trained_it():
    """A reader from before `batch_size` (strict: an unknown field is refused) still reads
    a design trained alone; one trained in a batch carries its size both ways."""
    alone = EvaluationResult(status="ok", fitness=1.0)
    assert "batch_size" not in alone.model_dump_json()
    assert EvaluationResult.model_validate_json(alone.model_dump_json()) == alone
    batched = alone.model_copy(update={"batch_size": 4})
    assert EvaluationResult.model_validate_json(batched.model_dump_json()).batch_size == 4
    with pytest.raises(ValueError):
        EvaluationResult(status="ok", fitness=1.0, batch_size=0)


@pytest.fixture
def app_client(sqlite_db_url):  # noqa: F811
    """A `CoordinatorClient` whose HTTP goes to the real app, in process."""
    migrate(sqlite_db_url)
    app = create_app(Settings(DATABASE_URL=sqlite_db_url), dispatcher=Recorder(), sweeper=False)
    with TestClient(app) as http:
        http.headers["Authorization"] = "Bearer dev-worker-token"
        client = CoordinatorClient("http://testserver", "dev-worker-token")
        client._http = http
        client.app = app
        yield client


def test_a_whole_attempt_through_the_client_is_typed_both_ways(app_client):
    from robomorph.shared.coordination.evaluation import evaluate_payload
    from robomorph.shared.coordination.generation import generate_proposal

    app, http = app_client.app, app_client._http
    http.post("/v1/runs", json=small_run(population=1), headers=TOKEN)
    assert (
        app_client.register(name="w", kind="gpu", slots=1, host=None, device=None).queue == "gpu.w"
    )
    generate = app.state.dispatcher.sent[0]
    assert isinstance(generate.message(), GenerateMessage)
    payload = app_client.generate_task(generate.design_row, generate.attempt)
    app_client.proposal(generate.design_row, generate.attempt, generate_proposal(payload))
    ev = app.state.dispatcher.sent[-1]
    task = app_client.claim(ev.evaluation, ev.attempt, "w", "c")
    assert task.evaluation == ev.evaluation and task.design_text
    beat = app_client.heartbeat(ev.evaluation, ev.attempt, "w", Progress(env_steps=3))
    assert (beat.ok, beat.cancel) == (True, False)
    result = evaluate_payload(task)
    app_client.complete(ev.evaluation, ev.attempt, "w", result)
    assert app_client.claim(ev.evaluation, ev.attempt, "w", "c") is None  # done: stale
    run = http.get("/v1/runs", headers=TOKEN).json()["items"][0]
    assert run["status"] == "completed" and run["best_fitness"] == result.fitness


def _answering(reply: dict, status: int = 200) -> CoordinatorClient:
    client = CoordinatorClient("http://coordinator", "t")
    client._http = httpx.Client(
        base_url="http://coordinator",
        transport=httpx.MockTransport(lambda request: httpx.Response(status, json=reply)),
    )
    return client


def test_a_reply_of_another_version_is_a_protocol_error():
    old = _answering({"stale": False, "task": None})  # a coordinator from before versioning
    with pytest.raises(ProtocolError, match="protocol: Field required"):
        old.claim(1, 1, "w", "c")
    newer = _answering({"protocol": PROTOCOL + 1, "ok": True, "cancel": False})
    with pytest.raises(ProtocolError, match="reply to POST"):
        newer.heartbeat(1, 1, "w", None)


def test_a_coordinator_refusing_the_message_is_a_protocol_error():
    detail = {"code": "protocol_mismatch", "message": "this coordinator speaks worker protocol 2"}
    refusing = _answering({"detail": detail}, status=422)
    with pytest.raises(ProtocolError, match="speaks worker protocol 2"):
        refusing.complete(1, 1, "w", EvaluationResult.failed("x", "y"))
