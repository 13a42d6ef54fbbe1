"""The coordinator's REST API (in-process ASGI client, real database)."""

import pytest
from fastapi.testclient import TestClient

from robomorph.services.main import create_app
from robomorph.shared.db.engine import migrate
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.settings import Settings
from tests.db.conftest import postgres_db_url, sqlite_db_url  # noqa: F401

TOKEN = {"Authorization": "Bearer dev-api-token"}
WORKER = {"Authorization": "Bearer dev-worker-token"}


class Recorder:
    def __init__(self):
        self.sent = []

    def send(self, tasks):
        self.sent.extend(tasks)


@pytest.fixture(params=["sqlite", "postgres"])
def api(request):
    url = request.getfixturevalue(f"{request.param}_db_url")
    migrate(url)
    rec = Recorder()
    app = create_app(Settings(DATABASE_URL=url), dispatcher=rec, sweeper=False)
    with TestClient(app) as client:
        client.recorder = rec
        yield client


def small_run(**evolution):
    evo = {"generator": "mutation", "population": 2, "generations": 1, **evolution}
    return {
        "terrain": "flat",
        "controller": "mppi",
        "preset": "smoke",
        "evaluator": "synthetic",
        "pictures": False,
        "evolution": evo,
    }


def test_create_run_returns_201_and_dispatches_after_commit(api):
    r = api.post("/v1/runs", json=small_run(), headers=TOKEN)
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["status"] == "running" and body["current_generation"] == 1
    assert body["progress"]["pending"] == 2
    assert len(api.recorder.sent) == 2
    got = api.get(f"/v1/runs/{body['id']}").json()
    assert got["id"] == body["id"] and got["config"]["evolution"]["population"] == 2


def test_mutating_endpoints_need_the_api_token(api):
    assert api.post("/v1/runs", json=small_run()).status_code == 401
    assert (
        api.post("/v1/runs", json=small_run(), headers={"Authorization": "Bearer nope"}).status_code
        == 401
    )
    assert api.post("/v1/runs", json=small_run(), headers=WORKER).status_code == 401
    assert (
        api.post(
            "/v1/internal/workers/register",
            json={"protocol": PROTOCOL, "name": "x", "kind": "gpu"},
            headers=TOKEN,
        ).status_code
        == 401
    )


@pytest.mark.parametrize(
    "field,value",
    [
        ("terrain", "moon"),
        ("controller", "pid"),
        ("preset", "huge"),
        ("evaluator", "oracle"),
        ("grammar", "no-such-grammar"),
        ("max_attempts", 0),
        ("name", "x" * 201),
        ("experiment", "has space"),
        ("sim_overrides", {"not an identifier": 1}),
        ("sim_overrides", {"sac..tau": 1}),
        ("sim_overrides", {"no_such_setting": 1}),
        ("sim_overrides", {"sac.no_such_setting": 1}),
        ("sim_overrides", {"num_envs": 0}),
        ("sim_overrides", {"fitness_per": "distance"}),
        ("sim_overrides", {"actuation": "hydraulic"}),
        ("sim_overrides", {"servo.kv": 5.0}),  # unstable under the explicit integrator
        ("sim_overrides", {"health_rule": "vibes"}),
        ("sim_overrides", {"terrain_scan": [0.0, 99.0]}),
        ("sim_overrides", {"clock_hz": [[1.0]]}),
        ("sim_overrides", {"clock_hz": [1.0] * 65}),
        ("evolution.k", 0),
        ("evolution.population", 0),
        ("evolution.population", 5000),
        ("evolution.generations", 0),
        ("evolution.temperature", 3.0),
        ("evolution.few_shot_mode", "sometimes"),
        ("evolution.generator", "oracle"),
        ("evolution.llm_model", "has space"),
        ("evolution.llm_base_url", "ftp://x"),
        ("evolution.llm_base_url", "http://user:secret@llm.example/v1"),
        ("evolution.llm_base_url", "http://169.254.169.254/v1"),  # not an allowed endpoint
        ("evolution.llm_endpoint", "no-such-endpoint"),
        ("evolution.llm_endpoint", "has space"),
        ("evolution.seed", -1),
        ("evolution.budget_usd", -5),
        ("evolution.crossover_rate", 2),
        ("unknown_field", 1),
    ],
)
def test_every_bad_field_is_a_422_naming_it(api, field, value):
    body = small_run()
    target = body
    parts = field.split(".")
    for p in parts[:-1]:
        target = target[p]
    target[parts[-1]] = value
    r = api.post("/v1/runs", json=body, headers=TOKEN)
    assert r.status_code == 422, r.text
    fields = [e["field"] for e in r.json()["detail"]["errors"]]
    assert any(f == field or f.startswith(field) for f in fields), fields
    assert api.get("/v1/runs").json()["total"] == 0  # nothing stored


def test_list_paginates_and_unknown_ids_are_404(api):
    for _ in range(3):
        api.post("/v1/runs", json=small_run(), headers=TOKEN)
    page = api.get("/v1/runs", params={"limit": 2}).json()
    assert page["total"] == 3 and len(page["items"]) == 2
    assert len(api.get("/v1/runs", params={"limit": 2, "offset": 2}).json()["items"]) == 1
    assert api.get("/v1/runs/nope").status_code == 404
    assert api.get("/v1/designs/999999").status_code == 404
    assert api.get("/v1/runs", params={"limit": 0}).status_code == 422


def test_worker_flow_through_the_internal_api(api):
    run = api.post("/v1/runs", json=small_run(population=1), headers=TOKEN).json()
    reg = api.post(
        "/v1/internal/workers/register",
        json={"protocol": PROTOCOL, "name": "cpu0", "kind": "gpu", "slots": 1},
        headers=WORKER,
    )
    assert reg.json()["queue"] == "gpu.cpu0"
    (gen_task,) = api.recorder.sent
    from robomorph.shared.coordination.evaluation import evaluate_payload
    from robomorph.shared.coordination.generation import generate_proposal

    task = api.get(
        f"/v1/internal/designs/{gen_task.design_row}/task",
        params={"attempt": 1, "protocol": PROTOCOL},
        headers=WORKER,
    ).json()["task"]
    api.post(f"/v1/internal/designs/{gen_task.design_row}/proposal",
             json={"protocol": PROTOCOL, "attempt": 1, "proposal": generate_proposal(task).model_dump(mode="json")}, headers=WORKER)  # fmt: skip
    ev_task = api.recorder.sent[-1]
    assert ev_task.queue == "gpu.cpu0"
    claim = api.post(f"/v1/internal/evaluations/{ev_task.evaluation}/claim",
                     json={"protocol": PROTOCOL, "attempt": ev_task.attempt, "worker": "cpu0", "claim_id": "k"}, headers=WORKER).json()  # fmt: skip
    assert not claim["stale"]
    beat = api.post(f"/v1/internal/evaluations/{ev_task.evaluation}/heartbeat",
                    json={"protocol": PROTOCOL, "attempt": ev_task.attempt, "worker": "cpu0", "progress": {"env_steps": 5}}, headers=WORKER).json()  # fmt: skip
    assert beat == {"protocol": PROTOCOL, "ok": True, "cancel": False}
    workers = api.get("/v1/workers").json()
    assert workers[0]["current_tasks"][0]["progress"] == {"env_steps": 5}
    result = evaluate_payload(claim["task"]).model_dump(mode="json")
    for _ in range(2):  # a retried delivery is harmless
        api.post(f"/v1/internal/evaluations/{ev_task.evaluation}/complete",
                 json={"protocol": PROTOCOL, "attempt": ev_task.attempt, "worker": "cpu0", "result": result}, headers=WORKER)  # fmt: skip
    done = api.get(f"/v1/runs/{run['id']}").json()
    assert done["status"] == "completed" and done["best_fitness"] == result["fitness"]
    designs = api.get(f"/v1/runs/{run['id']}/designs", params={"generation": 1}).json()["items"]
    assert designs[0]["evaluation"]["status"] == "done"
    detail = api.get(f"/v1/designs/{designs[0]['id']}").json()
    assert detail["text"].startswith(("title:", "reason:", "1."))
    xml = api.get(detail["xml_url"])
    assert xml.status_code == 200 and xml.text.startswith("<mujoco")
    gens = api.get(f"/v1/runs/{run['id']}/generations").json()
    assert gens[0]["status"] == "done" and gens[0]["stats"]["best_fitness"] == result["fitness"]


def _one_design(api, run: dict, worker: str) -> tuple[dict, dict]:
    """Generate generation 1's only design of `run` through the internal API and claim
    its evaluation: (the design's detail, the evaluation task)."""
    from robomorph.shared.coordination.generation import generate_proposal

    api.post("/v1/internal/workers/register", json={"protocol": PROTOCOL, "name": worker, "kind": "gpu", "slots": 1},
             headers=WORKER)  # fmt: skip
    gen_task = next(t for t in api.recorder.sent if getattr(t, "design_row", None)
                    and api.get(f"/v1/designs/{t.design_row}").json()["run_id"] == run["id"])  # fmt: skip
    task = api.get(f"/v1/internal/designs/{gen_task.design_row}/task", params={"attempt": 1, "protocol": PROTOCOL},
                   headers=WORKER).json()["task"]  # fmt: skip
    api.post(f"/v1/internal/designs/{gen_task.design_row}/proposal",
             json={"protocol": PROTOCOL, "attempt": 1, "proposal": generate_proposal(task).model_dump(mode="json")}, headers=WORKER)  # fmt: skip
    ev_task = api.recorder.sent[-1]
    claim = api.post(f"/v1/internal/evaluations/{ev_task.evaluation}/claim",
                     json={"protocol": PROTOCOL, "attempt": ev_task.attempt, "worker": worker, "claim_id": worker},
                     headers=WORKER).json()  # fmt: skip
    return api.get(f"/v1/designs/{gen_task.design_row}").json(), claim["task"]


def test_a_runs_joint_actuation_reaches_its_worker_its_xml_and_its_result(api):
    """sim_overrides.actuation is the run's: the worker compiles its models with it, the
    result records it, and the design's XML is the one that was simulated."""
    from robomorph.shared.coordination.evaluation import evaluate_payload

    body = {**small_run(population=1), "evaluator": "simulation"}
    torque = api.post("/v1/runs", json={**body, "sim_overrides": {"actuation": "torque"}},
                      headers=TOKEN).json()  # fmt: skip
    design, task = _one_design(api, torque, "cpu-torque")
    assert task["config"]["sim_overrides"] == {"actuation": "torque"}
    xml = api.get(design["xml_url"]).text
    assert "<motor" in xml and 'biastype="affine" biasprm="0 -' not in xml
    result = evaluate_payload(task)
    assert result.status == "ok" and result.config["actuation"] == "torque"

    servo = api.post("/v1/runs", json=body, headers=TOKEN).json()  # the default: servos
    design, task = _one_design(api, servo, "cpu-servo")
    xml = api.get(design["xml_url"]).text
    assert "<motor" not in xml and 'biastype="affine" biasprm="0 -5 -0.2"' in xml


def test_a_runs_observation_extras_reach_its_worker(api):
    """sim_overrides may hold lists of numbers (terrain_scan, clock_hz): the run keeps
    them and its worker's task carries them to the SimConfig it evaluates under."""
    from robomorph.shared.sim.config import checked_preset

    extras = {"terrain_scan": [-0.1, 0.0, 0.25], "clock_hz": [1.5]}
    body = {**small_run(population=1), "sim_overrides": extras}
    run = api.post("/v1/runs", json=body, headers=TOKEN)
    assert run.status_code == 201, run.text
    _, task = _one_design(api, run.json(), "cpu-extras")
    overrides = task["config"]["sim_overrides"]
    assert overrides == extras
    config = checked_preset(task["config"]["preset"], **overrides)
    assert config.terrain_scan == (-0.1, 0.0, 0.25) and config.clock_hz == (1.5,)


def test_cancel_and_resume(api):
    run = api.post("/v1/runs", json=small_run(), headers=TOKEN).json()
    assert api.post(f"/v1/runs/{run['id']}/cancel").status_code == 401
    assert api.post(f"/v1/runs/{run['id']}/cancel", headers=TOKEN).json()["status"] == "cancelled"
    assert api.post(f"/v1/runs/{run['id']}/resume", headers=TOKEN).json()["status"] == "running"


def test_health_metrics_and_openapi(api):
    assert api.get("/healthz").json() == {"status": "ok"}
    text = api.get("/metrics").text
    assert "# TYPE robomorph_runs gauge" in text
    spec = api.get("/openapi.json").json()
    assert "/v1/runs" in spec["paths"] and spec["info"]["version"] == "1"
    assert api.get("/docs").status_code == 200


def test_production_refuses_placeholder_secrets():
    with pytest.raises(ValueError, match="ROBOMORPH_API_TOKEN"):
        Settings(ROBOMORPH_ENV="production")
    ok = Settings(
        ROBOMORPH_ENV="production", ROBOMORPH_API_TOKEN="a" * 32, ROBOMORPH_WORKER_TOKEN="b" * 32
    )
    assert ok.environment == "production"


def _preflight(client, origin):
    return client.options(
        "/v1/runs",
        headers={"Origin": origin, "Access-Control-Request-Method": "POST",
                 "Access-Control-Request-Headers": "authorization"},
    )  # fmt: skip


def test_cors_is_off_by_default(sqlite_db_url):  # noqa: F811
    migrate(sqlite_db_url)
    app = create_app(Settings(DATABASE_URL=sqlite_db_url), dispatcher=Recorder(), sweeper=False)
    with TestClient(app) as client:
        r = _preflight(client, "https://evil.example")
        assert "access-control-allow-origin" not in r.headers
        r = client.get("/healthz", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in r.headers


def test_cors_allows_only_the_configured_origins(sqlite_db_url):  # noqa: F811
    migrate(sqlite_db_url)
    settings = Settings(DATABASE_URL=sqlite_db_url, ROBOMORPH_CORS_ORIGINS="https://lab.example")
    app = create_app(settings, dispatcher=Recorder(), sweeper=False)
    with TestClient(app) as client:
        r = _preflight(client, "https://lab.example")
        assert r.headers.get("access-control-allow-origin") == "https://lab.example"
        r = _preflight(client, "https://evil.example")
        assert "access-control-allow-origin" not in r.headers
