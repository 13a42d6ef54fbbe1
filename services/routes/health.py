"""Liveness (open to all) and Prometheus metrics (`ROBOMORPH_METRICS_ACCESS`)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import PlainTextResponse
from sqlalchemy import func, select, text

from services.deps import MetricsAuth, SessionDep
from shared.db.models import DesignRow, Evaluation, Run, Worker

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz(s: SessionDep) -> dict:
    s.execute(text("SELECT 1"))
    return {"status": "ok"}


@router.get("/metrics", response_class=PlainTextResponse, dependencies=[MetricsAuth])
def metrics(s: SessionDep, request: Request) -> str:
    """Prometheus text exposition format."""
    lines: list[str] = []

    def family(name: str, kind: str, help_: str, samples: list[tuple[dict, float]]) -> None:
        lines.append(f"# HELP {name} {help_}")
        lines.append(f"# TYPE {name} {kind}")
        for labels, value in samples:
            lab = ",".join(
                f'{k}="{str(v).replace(chr(34), "")}"' for k, v in sorted(labels.items())
            )
            lines.append(f"{name}{{{lab}}} {value}" if lab else f"{name} {value}")

    runs = s.execute(select(Run.status, func.count()).group_by(Run.status)).all()
    family("robomorph_runs", "gauge", "Runs by status.", [({"status": st}, n) for st, n in runs])
    designs = s.execute(select(DesignRow.status, func.count()).group_by(DesignRow.status)).all()
    family(
        "robomorph_designs",
        "gauge",
        "Design rows by status.",
        [({"status": st}, n) for st, n in designs],
    )
    evs = s.execute(select(Evaluation.status, func.count()).group_by(Evaluation.status)).all()
    family(
        "robomorph_evaluations",
        "gauge",
        "Evaluations by status.",
        [({"status": st}, n) for st, n in evs],
    )
    workers = s.execute(
        select(Worker.kind, Worker.status, func.count()).group_by(Worker.kind, Worker.status)
    ).all()
    family(
        "robomorph_workers",
        "gauge",
        "Workers by kind and status.",
        [({"kind": k, "status": st}, n) for k, st, n in workers],
    )
    cost = s.scalar(select(func.coalesce(func.sum(Run.cost_usd), 0.0)))
    family(
        "robomorph_llm_cost_usd_total",
        "counter",
        "LLM spend over all runs.",
        [({}, float(cost or 0.0))],
    )
    return "\n".join(lines) + "\n"
