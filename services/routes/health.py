"""Liveness (open to all) and Prometheus metrics (`ROBOMORPH_METRICS_ACCESS`)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import PlainTextResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from sqlalchemy import text

from robomorph.services.deps import MetricsAuth, SessionDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz(s: SessionDep) -> dict:
    s.execute(text("SELECT 1"))
    return {"status": "ok"}


@router.get("/metrics", response_class=PlainTextResponse, dependencies=[MetricsAuth])
def metrics(request: Request) -> Response:
    """Prometheus text exposition format (`robomorph.services.metrics` lists the series)."""
    body = generate_latest(request.app.state.metrics.registry)
    return Response(body, media_type=CONTENT_TYPE_LATEST)
