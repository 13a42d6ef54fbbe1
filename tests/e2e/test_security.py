"""Credentials stay with the operator, tried from outside as an attacker with an API token
would, against the real coordinator (uvicorn) and a real generate worker (Celery on
Redis), with loopback chat servers: the allowed endpoint, and a trap on another host
(127.0.0.2) that must never see a request. A run naming the trap is refused at
submission; a run row forged in the database to name it fails its proposals in the
worker with a typed error; a redirect from the allowed endpoint to the trap is not
followed. Reads need a token, bodies are bounded, and no secret shows anywhere."""

from __future__ import annotations

import json

import httpx

from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.db.models import Run
from tests.e2e.conftest import API_TOKEN, READ_TOKEN, WORKER_TOKEN
from tests.llm.fake_openai import SECRET_KEY, FakeOpenAI, Status


def llm_run(**evolution) -> dict:
    evo = {"generator": "llm", "generations": 1, "population": 2, "k": 2, "seed": 1, **evolution}
    return {"terrain": "flat", "controller": "mppi", "preset": "smoke", "evaluator": "synthetic",
            "pictures": False, "evolution": evo}  # fmt: skip


def guard(service, llm: FakeOpenAI) -> None:
    service.env.update(
        OPENAI_API_KEY=SECRET_KEY,
        ROBOMORPH_LLM_ENDPOINTS=json.dumps({"fake": {"base_url": llm.base_url}}),
        ROBOMORPH_READ_ACCESS="token",
        ROBOMORPH_READ_TOKEN=READ_TOKEN,
    )


def test_a_run_naming_another_endpoint_is_refused_and_reads_need_a_token(service):
    with FakeOpenAI() as llm, FakeOpenAI(host="127.0.0.2") as trap:
        guard(service, llm)
        service.coordinator()
        service.generate_worker()
        for evolution, field in (
            ({"llm_base_url": trap.base_url}, "evolution.llm_base_url"),
            ({"llm_base_url": "http://169.254.169.254/latest"}, "evolution.llm_base_url"),
            ({"llm_endpoint": "trap"}, "evolution.llm_endpoint"),
            ({"llm_endpoint": "fake", "llm_base_url": trap.base_url}, "evolution.llm_base_url"),
        ):
            r = service.api("POST", "/v1/runs", json=llm_run(**evolution))
            assert r.status_code == 422, r.text
            detail = r.json()["detail"]
            assert detail["code"] == "llm_endpoint_not_allowed" and detail["allowed"] == ["fake"]
            assert [e["field"] for e in detail["errors"]] == [field]

        big = json.dumps({**llm_run(), "name": "x" * (2 * 1024 * 1024)})
        r = service.api("POST", "/v1/runs", content=big, headers={
            "Authorization": f"Bearer {API_TOKEN}", "Content-Type": "application/json"})  # fmt: skip
        assert r.status_code == 413 and r.json()["detail"]["code"] == "body_too_large"

        for path in ("/v1/runs", "/v1/workers", "/metrics"):
            assert httpx.get(service.url + path).status_code == 401
            worker = {"Authorization": f"Bearer {WORKER_TOKEN}"}
            assert httpx.get(service.url + path, headers=worker).status_code == 401
            read = {"Authorization": f"Bearer {READ_TOKEN}"}
            assert httpx.get(service.url + path, headers=read).status_code == 200
        assert httpx.get(service.url + "/healthz").status_code == 200
        assert service.api("GET", "/v1/runs").json()["total"] == 0  # nothing stored
        assert trap.requests == [] and llm.requests == []
    assert "reads: token, metrics: token" in service.logs()


def test_a_forged_run_row_or_a_redirect_sends_no_key_to_another_host(service, postgres_db_url):
    with FakeOpenAI() as llm, FakeOpenAI(host="127.0.0.2") as trap:
        # every answer of the allowed endpoint sends the client on to the trap
        llm.default = Status(307, headers={"Location": f"{trap.base_url}/chat/completions"})
        guard(service, llm)
        service.coordinator()
        forged = service.api("POST", "/v1/runs", json=llm_run(llm_endpoint="fake")).json()
        redirected = service.api("POST", "/v1/runs", json=llm_run(llm_endpoint="fake")).json()
        # written straight into the database, as by another coordinator or an intruder,
        # before any worker has read it
        engine = make_engine(postgres_db_url)
        with make_session_factory(engine)() as s:
            run = s.get(Run, forged["id"])
            evolution = {k: v for k, v in run.config["evolution"].items() if k != "llm_endpoint"}
            run.config = {**run.config, "evolution": {**evolution, "llm_base_url": trap.base_url}}
            s.commit()
        engine.dispose()
        service.generate_worker()
        for run in (forged, redirected):
            service.wait_run(run["id"], timeout=120, statuses=("completed", "failed"))

        codes = {}
        for run in (forged, redirected):
            items = service.api("GET", f"/v1/runs/{run['id']}/designs").json()["items"]
            codes[run["id"]] = {(d["status"], d["error_code"]) for d in items}
            assert len(items) == 2
        assert codes[forged["id"]] == {("invalid", "llm_endpoint_not_allowed")}
        assert codes[redirected["id"]] == {("invalid", "llm_redirect")}
        forged_design = service.api("GET", f"/v1/runs/{forged['id']}/designs").json()["items"][0]
        assert "allowed endpoints: fake" in forged_design["error_message"]

        assert trap.requests == []  # neither the forged run nor the redirect reached it
        # only the redirected run's two proposals were sent, to their endpoint (at least
        # once each: on a loaded machine a proposal whose lease ran out is sent again)
        assert len(llm.requests) >= 2
        assert all(r.headers["authorization"] == f"Bearer {SECRET_KEY}" for r in llm.requests)
    logs = service.logs()
    for secret in (SECRET_KEY, API_TOKEN, WORKER_TOKEN, READ_TOKEN):
        assert secret not in logs
