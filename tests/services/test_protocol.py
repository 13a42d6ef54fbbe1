"""The worker protocol at the coordinator: a message of another version (or of none) or
of a malformed shape is a typed 422 naming the field and changes nothing; a valid one
round-trips, its non-finite numbers included (SQLite and Postgres)."""

import json
import math

import pytest

from robomorph.shared.db.models import Evaluation
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.protocol.result import EvaluationResult
from tests.db.conftest import postgres_db_url, sqlite_db_url  # noqa: F401
from tests.services.test_api import TOKEN, WORKER, _one_design, api, small_run  # noqa: F401


def _claimed(api):  # noqa: F811
    run = api.post("/v1/runs", json=small_run(population=1), headers=TOKEN).json()
    _one_design(api, run, "w0")
    return run, api.recorder.sent[-1]


def _complete(api, ev, result, **message):  # noqa: F811
    body = {"protocol": PROTOCOL, "attempt": ev.attempt, "worker": "w0", "result": result,
            **message}  # fmt: skip
    # as text: json= would refuse the NaN a sender of another language may write
    return api.post(f"/v1/internal/evaluations/{ev.evaluation}/complete", content=json.dumps(body),
                    headers={**WORKER, "Content-Type": "application/json"})  # fmt: skip


def _status(api, ev):  # noqa: F811
    with api.app.state.session_factory() as s:
        return s.get(Evaluation, ev.evaluation).status


OK = {"status": "ok", "fitness": 0.5, "timings": {"total_s": 2.0}}


@pytest.mark.parametrize("version", [None, 0, PROTOCOL + 1, "1"])
def test_a_message_of_another_version_is_a_typed_422(api, version):  # noqa: F811
    _, ev = _claimed(api)
    body = {"protocol": version} if version is not None else {}
    r = api.post(f"/v1/internal/evaluations/{ev.evaluation}/complete", headers=WORKER,
                 json={"attempt": ev.attempt, "worker": "w0", "result": OK, **body})  # fmt: skip
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail["code"] == "protocol_mismatch" and detail["protocol"] == PROTOCOL
    assert [e["field"] for e in detail["errors"]] == ["protocol"]
    assert f"protocol {PROTOCOL}" in detail["message"]
    assert _status(api, ev) == "running"  # nothing recorded


def test_an_old_workers_requests_are_refused_on_every_endpoint(api):  # noqa: F811
    """A worker from before versioning: its bodies and queries name no protocol."""
    run, ev = _claimed(api)
    old = [
        ("post", "/v1/internal/workers/register", {"json": {"name": "old", "kind": "gpu"}}),
        ("post", "/v1/internal/workers/w0/heartbeat", {"json": {"draining": False}}),
        ("post", "/v1/internal/workers/w0/deregister", {"json": {}}),
        ("get", f"/v1/internal/designs/{ev.evaluation}/task", {"params": {"attempt": 1}}),
        ("get", f"/v1/internal/designs/{ev.evaluation}/video-task", {}),
        ("post", f"/v1/internal/evaluations/{ev.evaluation}/claim",
         {"json": {"attempt": ev.attempt, "worker": "w0"}}),
        ("post", f"/v1/internal/evaluations/{ev.evaluation}/heartbeat",
         {"json": {"attempt": ev.attempt, "worker": "w0"}}),
    ]  # fmt: skip
    for method, path, kw in old:
        r = getattr(api, method)(path, headers=WORKER, **kw)
        assert r.status_code == 422, (path, r.text)
        assert r.json()["detail"]["code"] == "protocol_mismatch", path


@pytest.mark.parametrize(
    ("result", "field", "kind"),
    [
        ({"status": "ok", "timings": {"total_s": 1.0}}, "result.fitness", "value_error"),
        ({**OK, "fitness": "fast"}, "result.fitness", "float_parsing"),
        ({**OK, "fitness": float("nan")}, "result.fitness", "finite_number"),
        ({**OK, "fitness": float("inf")}, "result.fitness", "finite_number"),
        ({**OK, "status": "done"}, "result.status", "literal_error"),
        ({**OK, "timings": {"total_s": "long"}}, "result.timings.total_s", "float_parsing"),
        ({**OK, "speed": 3.0}, "result.speed", "extra_forbidden"),
        ({"status": "failed", "failure": {"code": "x"}}, "result.failure.message", "missing"),
    ],
)
def test_a_malformed_result_is_a_422_naming_its_field(api, result, field, kind):  # noqa: F811
    _, ev = _claimed(api)
    r = _complete(api, ev, result)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail["code"] == "validation_error"
    assert [(e["field"], e["type"]) for e in detail["errors"]] == [(field, kind)]
    assert _status(api, ev) == "running"
    assert _complete(api, ev, OK).status_code == 200  # the attempt is still open
    assert _status(api, ev) == "done"


def test_a_diverged_evaluations_nan_numbers_are_stored_and_served(api):  # noqa: F811
    """NaN/Infinity have no JSON form: a failed result's non-finite rollout numbers, sent
    as JSON's NaN tokens or as the strings the protocol writes, are stored as strings
    (Postgres' JSON column refuses NaN) and served back."""
    run, ev = _claimed(api)
    result = {
        "status": "failed", "failure": {"code": "nan_state", "message": "diverged", "phase": "evaluate"},
        "rollouts": {"lengths": [4, 9], "averages": [float("nan"), "Infinity"], "std": float("nan"),
                     "min": float("-inf"), "max": float("inf"), "nonfinite": 2},
        "training_curve": [[100, 1.5], [200, float("nan")]],
    }  # fmt: skip
    r = _complete(api, ev, result)
    assert r.status_code == 200, r.text
    design = api.get(f"/v1/runs/{run['id']}/designs").json()["items"][0]
    detail = api.get(f"/v1/designs/{design['id']}").json()
    stored = detail["evaluation"]["result"]
    assert (
        stored["rollouts"]["averages"] == ["NaN", "Infinity"]
        and stored["rollouts"]["min"] == "-Infinity"
    )
    assert stored["training_curve"] == [[100, 1.5], [200, "NaN"]]
    back = EvaluationResult.model_validate(stored)
    assert math.isnan(back.rollouts.std) and back.rollouts.max == math.inf
    assert (
        detail["evaluation"]["status"] == "failed"
        and detail["evaluation"]["error_code"] == "nan_state"
    )


def test_replies_name_the_protocol(api):  # noqa: F811
    _, ev = _claimed(api)
    beat = api.post(f"/v1/internal/evaluations/{ev.evaluation}/heartbeat", headers=WORKER,
                    json={"protocol": PROTOCOL, "attempt": ev.attempt, "worker": "w0"})  # fmt: skip
    assert beat.json() == {"protocol": PROTOCOL, "ok": True, "cancel": False}
    assert _complete(api, ev, OK).json() == {"protocol": PROTOCOL, "ok": True}
