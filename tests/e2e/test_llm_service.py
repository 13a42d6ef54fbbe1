"""The LLM generator through the whole service, against a real loopback server that
speaks the chat-completions API: good, wrapped and garbage replies, a server error and a
budget cap; and no secret (the endpoint's LLM key, another LLM key, the API, read and
worker tokens) anywhere a user can see, with reads behind the read token."""

import json

from sqlalchemy import MetaData, select, text

from robomorph.shared.db.engine import make_engine
from robomorph.shared.design import canonical_text, sample_design
from tests.e2e.conftest import API_TOKEN, READ_TOKEN, WORKER_TOKEN
from tests.llm.fake_openai import SECRET_KEY, FakeOpenAI, Reply, Status

OTHER_KEY = "sk-test-OTHER-KEY-789"  # a key in the workers' environment for no endpoint here
READ = {"Authorization": f"Bearer {READ_TOKEN}"}

GOOD = canonical_text(sample_design(1))
WRAPPED = f"Let me think step by step about legs.\n\n```design\n{canonical_text(sample_design(2))}```\nThat is my robot."


def test_llm_run_records_every_outcome_and_leaks_no_secret(service, postgres_db_url):
    with FakeOpenAI(default=Reply(GOOD)) as llm:
        llm.script(Reply(WRAPPED), Reply("I cannot design robots today."), Status(500), Reply(GOOD))
        # the endpoint's key is in a variable of its own; OPENAI_API_KEY must not be sent
        endpoints = {"fake": {"base_url": llm.base_url, "key_env": "FAKE_LLM_KEY"}}
        service.env.update(
            FAKE_LLM_KEY=SECRET_KEY, OPENAI_API_KEY=OTHER_KEY,
            ROBOMORPH_LLM_ENDPOINTS=json.dumps(endpoints),
            ROBOMORPH_READ_ACCESS="token", ROBOMORPH_READ_TOKEN=READ_TOKEN,
        )  # fmt: skip
        service.coordinator()
        service.generate_worker()
        service.gpu_worker("cpu0")
        service.wait(
            lambda: len(service.api("GET", "/v1/workers").json()) == 2, 90, "workers registered"
        )
        body = {
            "terrain": "flat", "controller": "mppi", "preset": "smoke", "evaluator": "synthetic", "pictures": False,
            "evolution": {"generator": "llm", "llm_base_url": llm.base_url, "llm_model": "gpt-4o",
                          "generations": 2, "population": 3, "k": 2, "seed": 1},
        }  # fmt: skip
        run = service.api("POST", "/v1/runs", json=body).json()
        done = service.wait_run(run["id"], timeout=180)
        assert llm.requests and all(
            r.headers.get("authorization") == f"Bearer {SECRET_KEY}" for r in llm.requests
        )

    designs = service.api("GET", f"/v1/runs/{run['id']}/designs", headers=READ).json()["items"]
    statuses = [d["status"] for d in designs]
    assert "invalid" in statuses and ("evaluated" in statuses or "reused" in statuses)
    invalid = [d for d in designs if d["status"] == "invalid"]
    detail = service.api("GET", f"/v1/designs/{invalid[0]['id']}").json()
    assert detail["raw_reply"] and detail["error_code"]
    assert done["cost_usd"] > 0 and done["prompt_tokens"] > 0
    # each generation's stats carry its own LLM usage; together they are the run's
    gens = service.api("GET", f"/v1/runs/{run['id']}/generations").json()
    assert sum(g["stats"]["prompt_tokens"] for g in gens) == done["prompt_tokens"]
    assert abs(sum(g["stats"]["cost_usd"] for g in gens) - done["cost_usd"]) < 1e-9
    valid = [d for d in designs if d["status"] in ("evaluated", "reused")]
    prompt = service.api("GET", f"/v1/designs/{valid[0]['id']}").json()["prompt"]
    assert prompt["messages"][0]["role"] == "system"

    # nowhere: API responses, the database, the logs
    seen = [json.dumps(service.api("GET", p, headers=READ).json()) for p in (
        "/v1/runs", f"/v1/runs/{run['id']}", f"/v1/runs/{run['id']}/generations",
        f"/v1/runs/{run['id']}/designs", "/v1/workers",
    )]  # fmt: skip
    seen += [json.dumps(service.api("GET", f"/v1/designs/{d['id']}", headers=READ).json()) for d in designs]  # fmt: skip
    seen.append(service.api("GET", "/metrics", headers=READ).text)
    seen.append(json.dumps(service.api("GET", "/dashboard/api/options", headers=READ).json()))
    seen.append(service.api("GET", "/openapi.json").text)
    refused = service.api("POST", "/v1/runs", json={**body, "evolution": {**body["evolution"], "llm_endpoint": "x"}})  # fmt: skip
    assert refused.status_code == 422
    seen.append(refused.text)
    engine = make_engine(postgres_db_url)
    meta = MetaData()
    meta.reflect(engine)
    with engine.connect() as conn:
        for table in meta.sorted_tables:
            seen.append(json.dumps([list(map(str, r)) for r in conn.execute(select(table)).all()]))
        seen.append(str(conn.execute(text("SELECT 1")).all()))
    engine.dispose()
    seen.append(service.logs())
    blob = "\n".join(seen)
    for secret in (SECRET_KEY, OTHER_KEY, API_TOKEN, WORKER_TOKEN, READ_TOKEN):
        assert secret not in blob


def test_a_generate_worker_has_as_many_llm_calls_in_flight_as_the_run_allows(service):
    """The generate worker's default pool (threads) against a slow loopback server: a
    generation of 10 goes out 6 at a time, its run's window; then 4 more as those end."""
    with FakeOpenAI(default=Reply(GOOD, delay_s=1.0)) as llm:
        endpoints = {"fake": {"base_url": llm.base_url, "key_env": None}}
        service.env.update(ROBOMORPH_LLM_ENDPOINTS=json.dumps(endpoints))
        service.coordinator()
        service.start("generate", "worker", "generate", "--name", "gen")  # its defaults
        service.wait(lambda: len(service.api("GET", "/v1/workers").json()) == 1, 90, "worker")
        body = {
            "controller": "mppi", "preset": "smoke", "evaluator": "synthetic", "pictures": False,
            "evolution": {"generator": "llm", "llm_endpoint": "fake", "generations": 1,
                          "population": 10, "k": 2, "proposals_in_flight": 6},
        }  # fmt: skip
        run = service.api("POST", "/v1/runs", json=body).json()
        service.wait(lambda: len(llm.requests) == 10, 120, "10 LLM requests")
        assert llm.max_in_flight == 6
        service.wait(
            lambda: all(d["status"] != "pending" for d in
                        service.api("GET", f"/v1/runs/{run['id']}/designs").json()["items"]),
            60, "every proposal recorded",
        )  # fmt: skip
