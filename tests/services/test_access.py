"""Who may read and write what (in-process ASGI client, real database): with token read
access every public GET of the OpenAPI document (and every dashboard JSON route) is a 401
without a read-capable token and a 200 or a 404 with one; each token keeps to its role;
a run's LLM endpoint must be an allowed one; request bodies are bounded."""

from __future__ import annotations

import base64
import re

import pytest
from fastapi.testclient import TestClient

from robomorph.services.main import create_app
from robomorph.shared.db.engine import migrate
from robomorph.shared.db.models import DesignRow
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.settings import Settings
from tests.db.conftest import sqlite_db_url  # noqa: F401
from tests.services.test_api import Recorder, small_run

API_TOKEN = "api-token-0123456789abcdef"
READ_TOKEN = "read-token-0123456789abcdef"
WORKER_TOKEN = "worker-token-0123456789abcdef"


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


API, READ, WORKER = bearer(API_TOKEN), bearer(READ_TOKEN), bearer(WORKER_TOKEN)
OPEN_PATHS = {"/healthz"}  # the only public GET that needs no token
ENDPOINTS = {
    "fake": {"base_url": "http://127.0.0.1:9/v1"},
    "other": {"base_url": "https://llm.example/v1", "key_env": "OTHER_KEY"},
}


def client_for(url: str, **env: object) -> TestClient:
    migrate(url)
    settings = Settings(
        DATABASE_URL=url, ROBOMORPH_API_TOKEN=API_TOKEN, ROBOMORPH_WORKER_TOKEN=WORKER_TOKEN,
        ROBOMORPH_READ_TOKEN=READ_TOKEN, ROBOMORPH_LLM_ENDPOINTS=ENDPOINTS, **env,
    )  # fmt: skip
    app = create_app(settings, dispatcher=Recorder(), sweeper=False)
    return TestClient(app)


@pytest.fixture
def guarded(sqlite_db_url):  # noqa: F811
    with client_for(sqlite_db_url, ROBOMORPH_READ_ACCESS="token") as client:
        yield client


def _seed(client: TestClient) -> dict[str, str]:
    """A finished one-design run with a picture and a video: values for every path
    parameter of the public GET routes."""
    from robomorph.shared.coordination.evaluation import evaluate_payload
    from robomorph.shared.coordination.generation import generate_proposal

    body = {**small_run(population=1), "experiment": "walk"}
    run = client.post("/v1/runs", json=body, headers=API).json()
    client.post("/v1/internal/workers/register", json={"protocol": PROTOCOL, "name": "cpu0", "kind": "gpu"}, headers=WORKER)  # fmt: skip
    sent = client.app.state.dispatcher.sent
    row = sent[0].design_row
    task = client.get(f"/v1/internal/designs/{row}/task", params={"attempt": 1, "protocol": PROTOCOL}, headers=WORKER).json()["task"]  # fmt: skip
    client.post(f"/v1/internal/designs/{row}/proposal", json={"protocol": PROTOCOL, "attempt": 1, "proposal": generate_proposal(task).model_dump(mode="json")}, headers=WORKER)  # fmt: skip
    ev = sent[-1]
    claim = client.post(f"/v1/internal/evaluations/{ev.evaluation}/claim", json={"protocol": PROTOCOL, "attempt": ev.attempt, "worker": "cpu0"}, headers=WORKER).json()  # fmt: skip
    client.post(f"/v1/internal/evaluations/{ev.evaluation}/complete",
                json={"protocol": PROTOCOL, "attempt": ev.attempt, "worker": "cpu0", "result": evaluate_payload(claim["task"]).model_dump(mode="json")}, headers=WORKER)  # fmt: skip
    with client.app.state.session_factory() as s:
        design = s.get(DesignRow, row)
        design.picture = base64.b64decode(
            "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR4nGNgYGD4DwABBAEAwS2OUAAAAABJRU5ErkJggg=="
        )
        design.video = b"\x00\x00\x00\x18ftypmp42"
        s.commit()
    return {"run_id": run["id"], "row_id": str(row), "experiment": "walk"}


UNKNOWN = {"run_id": "no-such-run", "row_id": "999999", "experiment": "no-such-experiment"}


def public_get_paths(client: TestClient) -> list[str]:
    """Every GET the coordinator serves outside /v1/internal: the OpenAPI document's, and
    the dashboard's JSON routes (left out of the document)."""
    spec = client.get("/openapi.json").json()
    paths = [
        p for p, ops in spec["paths"].items() if "get" in ops and not p.startswith("/v1/internal")
    ]
    from robomorph.services import dashboard  # its router has no prefix: these are the served paths

    paths += [r.path for r in dashboard.router.routes
              if r.path.startswith("/dashboard/api/") and "GET" in r.methods]  # fmt: skip
    return paths


def fill(path: str, values: dict[str, str]) -> str:
    return re.sub(r"\{(\w+)\}", lambda m: values[m.group(1)], path)


def test_every_public_get_needs_a_read_capable_token(guarded):
    ids = _seed(guarded)
    paths = public_get_paths(guarded)
    # the walk sees what it must: a new route is in it without anyone listing it
    assert {"/v1/runs", "/v1/runs/{run_id}", "/v1/designs/{row_id}/picture.png", "/v1/workers",
            "/metrics", "/dashboard/api/runs/{run_id}/llm"} <= set(paths)  # fmt: skip
    for path in paths:
        url = fill(path, ids)
        if path in OPEN_PATHS:
            assert guarded.get(url).status_code == 200, path
            continue
        for headers in ({}, WORKER, bearer("wrong"), {"Authorization": READ_TOKEN}):
            r = guarded.get(url, headers=headers)
            assert r.status_code == 401, (path, headers, r.status_code)
            assert r.json()["detail"]["code"] == "unauthorized"
            assert r.headers["www-authenticate"] == "Bearer"
        for headers in (READ, API):
            r = guarded.get(url, headers=headers)
            assert r.status_code == 200, (path, r.status_code, r.text[:200])
        if "{" in path:  # an unknown id: a 404 with a token, still a 401 without
            unknown = fill(path, UNKNOWN)
            assert guarded.get(unknown, headers=READ).status_code == 404, path
            assert guarded.get(unknown).status_code == 401, path


def test_each_token_keeps_to_its_role(guarded):
    run = guarded.post("/v1/runs", json=small_run(), headers=API)
    assert run.status_code == 201
    run_id = run.json()["id"]
    # the read token reads, never writes
    assert guarded.post("/v1/runs", json=small_run(), headers=READ).status_code == 401
    for action in ("cancel", "resume"):
        assert guarded.post(f"/v1/runs/{run_id}/{action}", headers=READ).status_code == 401
    # the worker token neither reads nor writes the public API
    assert guarded.post("/v1/runs", json=small_run(), headers=WORKER).status_code == 401
    assert guarded.post(f"/v1/runs/{run_id}/cancel", headers=WORKER).status_code == 401
    # API and read tokens cannot call the workers' endpoints
    register = {"protocol": PROTOCOL, "name": "x", "kind": "gpu"}
    for headers in (API, READ, {}):
        assert guarded.post("/v1/internal/workers/register", json=register, headers=headers).status_code == 401  # fmt: skip
        assert guarded.get("/v1/internal/designs/1/task", params={"attempt": 1, "protocol": PROTOCOL}, headers=headers).status_code == 401  # fmt: skip
    assert guarded.post("/v1/internal/workers/register", json=register, headers=WORKER).status_code == 200  # fmt: skip
    assert guarded.get("/v1/runs", headers=API).json()["total"] == 1


def test_open_read_access_and_metrics_on_their_own_setting(sqlite_db_url):  # noqa: F811
    with client_for(sqlite_db_url, ROBOMORPH_READ_ACCESS="open") as client:
        assert client.get("/v1/runs").status_code == 200
        assert client.get("/metrics").status_code == 200  # metrics follow reads by default
    with client_for(
        sqlite_db_url, ROBOMORPH_READ_ACCESS="token", ROBOMORPH_METRICS_ACCESS="open"
    ) as client:
        assert client.get("/metrics").status_code == 200
        assert client.get("/v1/runs").status_code == 401
    with client_for(
        sqlite_db_url, ROBOMORPH_READ_ACCESS="open", ROBOMORPH_METRICS_ACCESS="token"
    ) as client:
        assert client.get("/metrics").status_code == 401
        assert client.get("/metrics", headers=READ).status_code == 200
        assert client.get("/healthz").status_code == 200


@pytest.mark.parametrize(
    "env,host,access",
    [
        ({}, "127.0.0.1", "open"),
        ({}, "localhost", "open"),
        ({}, "::1", "open"),
        ({}, "0.0.0.0", "token"),
        ({}, "10.1.2.3", "token"),
        ({"ROBOMORPH_ENV": "production"}, "127.0.0.1", "token"),
        ({"ROBOMORPH_READ_ACCESS": "open"}, "0.0.0.0", "open"),
        ({"ROBOMORPH_READ_ACCESS": "token"}, "127.0.0.1", "token"),
    ],
)
def test_read_access_defaults_to_token_unless_development_on_loopback(env, host, access):
    tokens = {"ROBOMORPH_API_TOKEN": API_TOKEN, "ROBOMORPH_WORKER_TOKEN": WORKER_TOKEN}
    assert Settings(**tokens, **env).read_access_for(host) == access


def test_one_token_cannot_serve_two_roles():
    for read in (API_TOKEN, WORKER_TOKEN):
        with pytest.raises(ValueError, match="must all be different"):
            Settings(ROBOMORPH_API_TOKEN=API_TOKEN, ROBOMORPH_WORKER_TOKEN=WORKER_TOKEN, ROBOMORPH_READ_TOKEN=read)  # fmt: skip
    with pytest.raises(ValueError, match="must all be different"):
        Settings(ROBOMORPH_API_TOKEN=API_TOKEN, ROBOMORPH_WORKER_TOKEN=API_TOKEN)
    with pytest.raises(ValueError, match="ROBOMORPH_READ_TOKEN"):
        Settings(ROBOMORPH_ENV="production", ROBOMORPH_API_TOKEN=API_TOKEN,
                 ROBOMORPH_WORKER_TOKEN=WORKER_TOKEN, ROBOMORPH_READ_TOKEN="short")  # fmt: skip


@pytest.mark.parametrize(
    "evolution,field",
    [
        ({"generator": "llm", "llm_base_url": "http://169.254.169.254/v1"}, "evolution.llm_base_url"),
        ({"generator": "llm", "llm_base_url": "http://127.0.0.1:10/v1"}, "evolution.llm_base_url"),
        ({"generator": "llm", "llm_endpoint": "openai"}, "evolution.llm_endpoint"),  # not in this table
        ({"generator": "llm", "llm_endpoint": "fake", "llm_base_url": "https://llm.example/v1"}, "evolution.llm_base_url"),
        ({"generator": "mutation", "llm_base_url": "http://evil.example/v1"}, "evolution.llm_base_url"),
    ],
)  # fmt: skip
def test_a_run_naming_an_endpoint_that_is_not_allowed_is_a_422(guarded, evolution, field):
    r = guarded.post("/v1/runs", json=small_run(**evolution), headers=API)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail["code"] == "llm_endpoint_not_allowed" and detail["allowed"] == ["fake", "other"]
    assert [e["field"] for e in detail["errors"]] == [field]
    assert "allowed endpoints: fake, other" in detail["message"]
    assert guarded.get("/v1/runs", headers=API).json()["total"] == 0  # nothing stored


def test_a_run_may_name_an_allowed_endpoint_or_give_its_url(guarded):
    for evolution in ({"llm_endpoint": "other"}, {"llm_base_url": "http://127.0.0.1:9/v1/"},
                      {"llm_endpoint": "fake", "llm_base_url": "http://127.0.0.1:9/v1"}, {}):  # fmt: skip
        r = guarded.post("/v1/runs", json=small_run(generator="llm", **evolution), headers=API)
        assert r.status_code == 201, r.text
    names = guarded.get("/dashboard/api/options", headers=READ).json()["llm_endpoints"]
    assert names == ["fake", "other"]


def test_bodies_over_the_limit_are_a_413_whatever_their_declared_length(sqlite_db_url):  # noqa: F811
    with client_for(sqlite_db_url, ROBOMORPH_MAX_BODY_BYTES="4096",
                    ROBOMORPH_MAX_UPLOAD_BYTES="65536") as client:  # fmt: skip
        big = {**small_run(), "name": "x" * 8000}
        r = client.post("/v1/runs", json=big, headers=API)
        assert r.status_code == 413
        assert r.json()["detail"]["code"] == "body_too_large"
        assert "4096 bytes (ROBOMORPH_MAX_BODY_BYTES)" in r.json()["detail"]["message"]

        def chunks():  # no Content-Length: counted as it arrives
            yield b'{"name": "'
            for _ in range(10):
                yield b"x" * 1000
            yield b'"}'

        r = client.post("/v1/runs", content=chunks(), headers={**API, "Content-Type": "application/json"})  # fmt: skip
        assert r.status_code == 413
        assert client.get("/v1/runs").json()["total"] == 0
        assert client.post("/v1/runs", json=small_run(), headers=API).status_code == 201
        # worker uploads have their own limit
        video = {"protocol": PROTOCOL, "video_b64": "A" * 100_000, "format": "mp4"}
        r = client.post("/v1/internal/designs/1/video", json=video, headers=WORKER)
        assert r.status_code == 413 and "ROBOMORPH_MAX_UPLOAD_BYTES" in r.text
        small = {"protocol": PROTOCOL, "video_b64": "A" * 10_000, "format": "mp4"}
        assert client.post("/v1/internal/designs/1/video", json=small, headers=WORKER).status_code == 200  # fmt: skip
