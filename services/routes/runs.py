"""Runs: create, list, inspect, cancel, resume; their generations and designs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, status
from sqlalchemy import func, select

from robomorph.services.deps import (
    ApiAuth,
    ReadAuth,
    RunId,
    SessionDep,
    commit_and_send,
    now,
    timers,
)
from robomorph.services.schemas import DesignsPublic, GenerationPublic, RunPublic, RunsPublic
from robomorph.services.views import design_public, run_public
from robomorph.shared.coordination import lifecycle, runs
from robomorph.shared.db.models import DesignRow, Evaluation, Generation, Run
from robomorph.shared.llm.endpoints import EndpointNotAllowed, resolve_endpoint
from robomorph.shared.runconfig import RunConfig

router = APIRouter(prefix="/v1/runs", tags=["runs"], dependencies=[ReadAuth])


@router.post(
    "", status_code=status.HTTP_201_CREATED, response_model=RunPublic, dependencies=[ApiAuth]
)
def create_run(config: RunConfig, s: SessionDep, request: Request) -> RunPublic:
    """Start a run. Every bad field of the RunConfig gives a 422 naming it; so does an
    LLM endpoint (`evolution.llm_endpoint` or `llm_base_url`) the operator does not allow."""
    evolution = config.evolution
    try:
        resolve_endpoint(
            request.app.state.settings.llm_endpoints,
            name=evolution.llm_endpoint,
            base_url=evolution.llm_base_url,
        )
    except EndpointNotAllowed as exc:
        exc.field = f"evolution.{exc.field}"
        raise
    t = now()
    run = runs.create_run(s, config, now=t)
    tasks = lifecycle.start_run(s, run, now=t, timers=timers(request))
    commit_and_send(request, s, tasks)
    return run_public(s, run, detail=True)


@router.get("", response_model=RunsPublic)
def list_runs(
    s: SessionDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
    experiment: Annotated[str | None, Query(max_length=64)] = None,
) -> RunsPublic:
    q = select(Run)
    if experiment:
        q = q.where(Run.experiment == experiment)
    total = s.scalar(select(func.count()).select_from(q.subquery()))
    page = s.scalars(q.order_by(Run.created_at.desc(), Run.id).limit(limit).offset(offset)).all()
    return RunsPublic(
        items=[run_public(s, r) for r in page], total=total or 0, limit=limit, offset=offset
    )


@router.get("/{run_id}", response_model=RunPublic)
def get_run(run_id: RunId, s: SessionDep) -> RunPublic:
    return run_public(s, runs.get_run(s, run_id), detail=True)


@router.get("/{run_id}/generations", response_model=list[GenerationPublic])
def generations(run_id: RunId, s: SessionDep) -> list[GenerationPublic]:
    runs.get_run(s, run_id)
    gens = s.scalars(
        select(Generation).where(Generation.run_id == run_id).order_by(Generation.number)
    ).all()
    return [
        GenerationPublic(
            number=g.number,
            status=g.status,
            fewshots=g.fewshots or [],
            stats=g.stats,
            started_at=g.started_at,
            finished_at=g.finished_at,
        )  # fmt: skip
        for g in gens
    ]


@router.get("/{run_id}/designs", response_model=DesignsPublic)
def designs(
    run_id: RunId,
    s: SessionDep,
    generation: Annotated[int | None, Query(ge=0, le=100_000)] = None,
    limit: Annotated[int, Query(ge=1, le=5000)] = 1000,
    order: Annotated[str, Query(pattern="^(slot|fitness)$")] = "slot",
) -> DesignsPublic:
    runs.get_run(s, run_id)
    q = select(DesignRow, Evaluation).outerjoin(Evaluation, Evaluation.design_row == DesignRow.id)
    q = q.where(DesignRow.run_id == run_id)
    if generation is not None:
        q = q.where(DesignRow.generation == generation)
    if order == "fitness":
        q = q.where(DesignRow.fitness.is_not(None)).order_by(DesignRow.fitness.desc(), DesignRow.id)
    else:
        q = q.order_by(DesignRow.generation, DesignRow.slot)
    rows = s.execute(q.limit(limit)).all()
    return DesignsPublic(items=[design_public(r, e) for r, e in rows], total=len(rows))


@router.post("/{run_id}/cancel", response_model=RunPublic, dependencies=[ApiAuth])
def cancel(run_id: RunId, s: SessionDep) -> RunPublic:
    run = lifecycle.cancel_run(s, run_id, now=now())
    return run_public(s, run, detail=True)


@router.post("/{run_id}/resume", response_model=RunPublic, dependencies=[ApiAuth])
def resume(run_id: RunId, s: SessionDep, request: Request) -> RunPublic:
    commit_and_send(request, s, lifecycle.resume_run(s, run_id, now=now(), timers=timers(request)))
    return run_public(s, runs.get_run(s, run_id), detail=True)
