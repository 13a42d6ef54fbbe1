"""`/metrics` (robomorph.services.metrics): Prometheus' text format as `prometheus_client` parses
it, with the series the endpoint has always had, request latencies under route
templates, evaluation results counted once, one registry per app, and its access rule."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from robomorph.services.main import create_app
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.settings import Settings
from tests.db.conftest import postgres_db_url, sqlite_db_url  # noqa: F401
from tests.services.test_access import READ, client_for
from tests.services.test_api import (
    TOKEN,
    WORKER,
    Recorder,
    _one_design,
    api,  # noqa: F401  (the fixture)
    small_run,
)


def scrape(client: TestClient, **kwargs) -> dict:
    """The families of one scrape, by name (a counter's name without `_total`)."""
    r = client.get("/metrics", **kwargs)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/plain")
    return {f.name: f for f in text_string_to_metric_families(r.text)}


def samples(family, suffix: str = "", **labels: str) -> list[float]:
    """The values of `family`'s samples named `<family><suffix>` whose labels include `labels`."""
    return [
        s.value for s in family.samples
        if s.name == family.name + suffix and labels.items() <= s.labels.items()
    ]  # fmt: skip


def test_the_database_series_keep_their_names_types_and_labels(api):  # noqa: F811
    run = api.post("/v1/runs", json=small_run(), headers=TOKEN)
    assert run.status_code == 201, run.text
    api.post(
        "/v1/internal/workers/register",
        json={"protocol": PROTOCOL, "name": "g0", "kind": "gpu"},
        headers=WORKER,
    )
    families = scrape(api)
    expected = {
        "robomorph_runs": "gauge",
        "robomorph_designs": "gauge",
        "robomorph_evaluations": "gauge",
        "robomorph_workers": "gauge",
        "robomorph_llm_cost_usd": "counter",
    }
    assert {name: families[name].type for name in expected} == expected
    assert samples(families["robomorph_runs"], status="running") == [1]
    assert sum(samples(families["robomorph_designs"])) == 2  # the run's population
    assert samples(families["robomorph_workers"], kind="gpu", status="online") == [1]
    assert samples(families["robomorph_llm_cost_usd"], "_total") == [0.0]
    assert "process_cpu_seconds" in families and "python_info" in families


def test_a_request_is_timed_under_its_route_template(api):  # noqa: F811
    assert api.get("/v1/runs/no-such-run").status_code == 404
    assert api.get("/no/such/path").status_code == 404
    latency = scrape(api)["robomorph_http_request_duration_seconds"]
    assert latency.type == "histogram"
    one = {"method": "GET", "route": "/v1/runs/{run_id}", "status": "404"}
    assert samples(latency, "_count", **one) == [1]
    assert samples(latency, "_sum", **one)[0] > 0
    assert samples(latency, "_count", route="unmatched", status="404") == [1]
    assert not any("no-such-run" in s.labels.get("route", "") for s in latency.samples)


def test_an_evaluation_result_is_counted_once_with_its_duration(api):  # noqa: F811
    run = api.post("/v1/runs", json=small_run(population=1), headers=TOKEN).json()
    _one_design(api, run, "g1")
    ev = api.recorder.sent[-1]
    result = {"status": "ok", "fitness": 0.25, "timings": {"total_s": 42.0}}
    for _ in range(2):  # the retried delivery changes nothing, so it is not counted
        done = api.post(f"/v1/internal/evaluations/{ev.evaluation}/complete",
                        json={"protocol": PROTOCOL, "attempt": ev.attempt, "worker": "g1", "result": result},
                        headers=WORKER)  # fmt: skip
        assert done.status_code == 200, done.text
    families = scrape(api)
    assert samples(families["robomorph_evaluation_results"], "_total", outcome="done") == [1]
    seconds = families["robomorph_evaluation_duration_seconds"]
    assert samples(seconds, "_count", outcome="done") == [1]
    assert samples(seconds, "_sum", outcome="done") == [42.0]
    assert samples(seconds, "_bucket", outcome="done", le="30.0") == [0]
    assert samples(seconds, "_bucket", outcome="done", le="60.0") == [1]


def test_each_app_has_its_own_registry(sqlite_db_url):  # noqa: F811
    from robomorph.shared.db.engine import migrate

    migrate(sqlite_db_url)
    apps = [
        create_app(Settings(DATABASE_URL=sqlite_db_url), dispatcher=Recorder(), sweeper=False)
        for _ in range(2)
    ]
    with TestClient(apps[0]) as first, TestClient(apps[1]) as second:
        first.get("/v1/runs")
        assert samples(scrape(first)["robomorph_http_request_duration_seconds"], "_count",
                       route="/v1/runs") == [1]  # fmt: skip
        assert samples(scrape(second)["robomorph_http_request_duration_seconds"], "_count",
                       route="/v1/runs") == []  # fmt: skip


@pytest.mark.parametrize("access", ["token", "open"])
def test_metrics_access_follows_its_setting(sqlite_db_url, access):  # noqa: F811
    with client_for(
        sqlite_db_url, ROBOMORPH_READ_ACCESS="open", ROBOMORPH_METRICS_ACCESS=access
    ) as client:
        anonymous = client.get("/metrics")
        if access == "token":
            assert anonymous.status_code == 401 and "robomorph_runs" not in anonymous.text
            assert (
                client.get("/metrics", headers={"Authorization": "Bearer nope"}).status_code == 401
            )
        else:
            assert "robomorph_runs" in scrape(client)
        assert "robomorph_runs" in scrape(client, headers=READ)
