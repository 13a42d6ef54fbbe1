"""The coordinator's Prometheus metrics, served at `/metrics` by `prometheus_client`.

Each app has its own `CollectorRegistry` (`AppMetrics.registry`), so several apps in one
process (the tests build many) never share or collide over a series. Three sources feed it:

- the database, read at each scrape (`DatabaseCollector`): runs, designs, evaluations and
  workers by status, and the LLM spend, the names and labels `/metrics` has always had;
- the requests this process served (`RequestLatency`, an ASGI middleware): a latency
  histogram by method, route template and status;
- the evaluation results workers delivered to this process (`AppMetrics.evaluation_done`):
  a counter by outcome and a histogram of the durations the workers measured;

plus the client library's process, platform and garbage-collector collectors.
Counters and histograms count from this process's start; the database gauges do not.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import Any

from prometheus_client import (
    CollectorRegistry,
    Counter,
    GCCollector,
    Histogram,
    PlatformCollector,
    ProcessCollector,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from sqlalchemy import func, select
from sqlalchemy.orm import Session
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from robomorph.shared.db.models import DesignRow, Evaluation, Run, Worker
from robomorph.shared.protocol.result import EvaluationResult

# An evaluation is a smoke training (seconds) up to a paper-budget one (`SimConfig.
# time_limit_s` defaults to an hour); the last bucket catches those given more.
EVALUATION_BUCKETS = (1, 5, 15, 30, 60, 120, 300, 600, 1200, 1800, 3600, 7200, math.inf)

UNMATCHED = "unmatched"  # the route label of a request no route matched (a 404, a 413)


class DatabaseCollector:
    """The service's state, counted in the database at each scrape."""

    def __init__(self, session_factory: Callable[[], Session]) -> None:
        self.session_factory = session_factory

    def collect(self) -> Iterator[Metric]:
        with self.session_factory() as s:
            yield _by(s, "robomorph_runs", "Runs by status.", Run.status)
            yield _by(s, "robomorph_designs", "Design rows by status.", DesignRow.status)
            yield _by(s, "robomorph_evaluations", "Evaluations by status.", Evaluation.status)
            yield _by(s, "robomorph_workers", "Workers by kind and status.", Worker.kind,
                      Worker.status)  # fmt: skip
            cost = s.scalar(select(func.coalesce(func.sum(Run.cost_usd), 0.0)))
            yield CounterMetricFamily(
                "robomorph_llm_cost_usd", "LLM spend over all runs.", value=float(cost or 0.0)
            )


def _by(s: Session, name: str, help_: str, *columns: Any) -> GaugeMetricFamily:
    """A gauge of row counts grouped by `columns`, labelled by the columns' names."""
    family = GaugeMetricFamily(name, help_, labels=[c.key for c in columns])
    for *values, n in s.execute(select(*columns, func.count()).group_by(*columns)).all():
        family.add_metric([str(v) for v in values], n)
    return family


class AppMetrics:
    """One app's registry and the metrics its middleware and routes record into."""

    def __init__(self, session_factory: Callable[[], Session]) -> None:
        self.registry = CollectorRegistry()
        ProcessCollector(registry=self.registry)
        PlatformCollector(registry=self.registry)
        GCCollector(registry=self.registry)
        self.registry.register(DatabaseCollector(session_factory))
        self.request_seconds = Histogram(
            "robomorph_http_request_duration_seconds",
            "Time to serve an HTTP request, by method, route template and status.",
            ["method", "route", "status"],
            registry=self.registry,
        )
        self.evaluation_results = Counter(
            "robomorph_evaluation_results",
            "Evaluation results workers delivered (a duplicate delivery is not counted), by outcome.",
            ["outcome"],
            registry=self.registry,
        )
        self.evaluation_seconds = Histogram(
            "robomorph_evaluation_duration_seconds",
            "Evaluation time as the worker measured it (the result's timings.total_s), by outcome.",
            ["outcome"],
            buckets=EVALUATION_BUCKETS,
            registry=self.registry,
        )

    def evaluation_done(self, outcome: str, result: EvaluationResult) -> None:
        """Count a recorded result (`outcome`: the evaluation's status, done or failed)
        and observe its duration where the worker reported one."""
        self.evaluation_results.labels(outcome=outcome).inc()
        total = result.timings.total_s if result.timings is not None else None
        if total is not None and math.isfinite(total) and total >= 0:
            self.evaluation_seconds.labels(outcome=outcome).observe(total)


class RequestLatency:
    """ASGI middleware: observe each HTTP request's duration under its route's template
    (`/v1/runs/{run_id}`, never the raw path, so the labels stay few). Outermost, so a
    request refused before routing is timed too (route `unmatched`); a request whose
    handler raised is recorded as the 500 it becomes."""

    def __init__(self, app: ASGIApp, *, histogram: Histogram) -> None:
        self.app = app
        self.histogram = histogram

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = 500
        started = time.perf_counter()

        async def send_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            route = scope.get("route")
            self.histogram.labels(
                method=scope["method"],
                route=getattr(route, "path", None) or UNMATCHED,
                status=str(status),
            ).observe(time.perf_counter() - started)
