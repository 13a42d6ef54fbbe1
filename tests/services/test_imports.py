"""The coordinator never loads the simulation stack: a run's whole life through the API
(submit, generate, compile its XML, evaluate, finish, a sweeper pass, every read route,
the dashboard, metrics) leaves no `robomorph.shared.sim`, JAX or MuJoCo module in the process and
XLA_FLAGS as it found them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from robomorph.shared.db.engine import migrate
from tests.db.conftest import sqlite_db_url  # noqa: F401
from tests.evolution.test_evolution_llm import DESIGN
from tests.services.test_api import small_run

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("robomorph.shared.sim", "jax", "jaxlib", "mujoco", "brax")

# In a fresh interpreter: the app plays the coordinator, the script the worker, whose
# proposal and result are written out by hand (the worker's own code imports MuJoCo).
SCRIPT = """
import json, os, sys
from fastapi.testclient import TestClient
from robomorph.services.main import create_app
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.settings import Settings

url, run_body, design_text = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
API = {"Authorization": "Bearer dev-api-token"}
WORKER = {"Authorization": "Bearer dev-worker-token"}

class Recorder:
    def __init__(self):
        self.sent = []
    def send(self, tasks):
        self.sent.extend(tasks)

app = create_app(Settings(DATABASE_URL=url), dispatcher=Recorder(), sweeper=False)
with TestClient(app) as api:
    bad = {**run_body, "sim_overrides": {"num_envs": 0}}
    assert api.post("/v1/runs", json=bad, headers=API).status_code == 422
    run = api.post("/v1/runs", json=run_body, headers=API)
    assert run.status_code == 201, run.text
    api.post("/v1/internal/workers/register", json={"protocol": PROTOCOL, "name": "w", "kind": "gpu"}, headers=WORKER)
    sent = app.state.dispatcher.sent
    row = sent[0].design_row
    got = api.get(f"/v1/internal/designs/{row}/task", params={"attempt": 1, "protocol": PROTOCOL}, headers=WORKER)
    assert got.status_code == 200, got.text
    proposal = {"protocol": PROTOCOL, "attempt": 1, "proposal": {"text": design_text}}
    assert api.post(f"/v1/internal/designs/{row}/proposal", json=proposal, headers=WORKER).status_code == 200
    xml = api.get(f"/v1/designs/{row}/robot.xml")
    assert xml.status_code == 200 and xml.text.startswith("<mujoco"), xml.text
    ev = sent[-1]
    claim = {"protocol": PROTOCOL, "attempt": ev.attempt, "worker": "w"}
    assert api.post(f"/v1/internal/evaluations/{ev.evaluation}/claim", json=claim, headers=WORKER).status_code == 200
    beat = {**claim, "progress": {"env_steps": 5}}
    assert api.post(f"/v1/internal/evaluations/{ev.evaluation}/heartbeat", json=beat, headers=WORKER).status_code == 200
    result = {"status": "ok", "fitness": 0.5, "timings": {"total_s": 2.0}}
    done = {"protocol": PROTOCOL, "attempt": ev.attempt, "worker": "w", "result": result}
    assert api.post(f"/v1/internal/evaluations/{ev.evaluation}/complete", json=done, headers=WORKER).status_code == 200
    run_id = run.json()["id"]
    assert api.get(f"/v1/runs/{run_id}").json()["status"] == "completed"
    assert api.get(f"/v1/internal/designs/{row}/video-task", params={"protocol": PROTOCOL}, headers=WORKER).status_code == 200
    from robomorph.services.background import tick
    from robomorph.shared.coordination.outbox import Timers
    tick(app.state.session_factory, app.state.dispatcher, Timers.from_settings(app.state.settings), resend_after_s=0)
    for path in (
        "/v1/runs", f"/v1/runs/{run_id}", f"/v1/runs/{run_id}/generations", f"/v1/runs/{run_id}/designs",
        f"/v1/designs/{row}", "/v1/workers", "/", f"/runs/{run_id}", f"/designs/{row}", "/workers",
        "/dashboard/api/options", f"/dashboard/api/experiments/{run_body['experiment']}",
        f"/dashboard/api/designs/{row}/lineage", f"/dashboard/api/runs/{run_id}/llm", "/healthz", "/metrics",
    ):
        assert api.get(path).status_code == 200, path
print(json.dumps({
    "loaded": sorted(m for m in sys.modules if any(m == p or m.startswith(p + ".") for p in HEAVY)),
    "xla_flags": os.environ.get("XLA_FLAGS"),
}))
"""


def test_the_api_process_never_imports_the_simulation_stack(sqlite_db_url):  # noqa: F811
    migrate(sqlite_db_url)
    body = {**small_run(population=1), "sim_overrides": {"num_envs": 32}, "experiment": "light"}
    env = {**os.environ, "XLA_FLAGS": "--xla_dump_to=/nonexistent/robomorph-test"}
    done = subprocess.run(
        [sys.executable, "-c", f"HEAVY = {HEAVY!r}\n{SCRIPT}", sqlite_db_url, json.dumps(body),
         DESIGN],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen["loaded"] == []
    assert seen["xla_flags"] == env["XLA_FLAGS"]
