"""Endpoints for workers (worker token): registration, heartbeats, claims, results.

Every call is idempotent and fenced by an attempt number, so a worker may retry a
delivery until it gets an answer: a duplicate has no second effect.
"""

from __future__ import annotations

from fastapi import APIRouter, Request

from services.deps import (
    Attempt,
    RowId,
    SessionDep,
    WorkerAuth,
    WorkerName,
    commit_and_send,
    now,
    timers,
)
from services.schemas import (
    ClaimIn,
    CompleteIn,
    HeartbeatIn,
    ProposalIn,
    VideoIn,
    WorkerBeat,
    WorkerRegister,
)
from shared.coordination import attempts, dispatch, proposals, videos, worker_registry
from shared.queues import GENERATE_QUEUE, gpu_queue

router = APIRouter(prefix="/v1/internal", tags=["internal"], dependencies=[WorkerAuth])


@router.post("/workers/register")
def register(body: WorkerRegister, s: SessionDep, request: Request) -> dict:
    queue = gpu_queue(body.name) if body.kind == "gpu" else GENERATE_QUEUE
    w = worker_registry.register_worker(
        s, name=body.name, kind=body.kind, queue=queue, slots=body.slots,
        host=body.host, device=body.device, now=now(),
    )  # fmt: skip
    tasks = dispatch.dispatch_evaluations(s, now=now(), timers=timers(request))
    commit_and_send(request, s, tasks)
    return {"name": w.name, "queue": w.queue, "slots": w.slots}


@router.post("/workers/{name}/heartbeat")
def worker_heartbeat(name: WorkerName, body: WorkerBeat, s: SessionDep, request: Request) -> dict:
    w = worker_registry.worker_heartbeat(s, name, now=now(), draining=body.draining)
    tasks = (
        [] if body.draining else dispatch.dispatch_evaluations(s, now=now(), timers=timers(request))
    )
    commit_and_send(request, s, tasks)
    return {"name": w.name, "status": w.status}


@router.post("/workers/{name}/deregister")
def deregister(name: WorkerName, s: SessionDep, request: Request) -> dict:
    commit_and_send(
        request, s, worker_registry.deregister_worker(s, name, now=now(), timers=timers(request))
    )
    return {"name": name, "status": "offline"}


@router.get("/designs/{row_id}/task")
def generate_task(row_id: RowId, attempt: Attempt, s: SessionDep) -> dict:
    payload = proposals.generate_payload(s, row_id, attempt, now=now())
    return {"stale": payload is None, "task": payload}


@router.post("/designs/{row_id}/proposal")
def proposal(row_id: RowId, body: ProposalIn, s: SessionDep, request: Request) -> dict:
    tasks = proposals.record_proposal(
        s, row_id, body.attempt, body.proposal, now=now(), timers=timers(request)
    )
    commit_and_send(request, s, tasks)
    return {"ok": True}


@router.get("/designs/{row_id}/video-task")
def video_task(row_id: RowId, s: SessionDep) -> dict:
    payload = videos.video_payload(s, row_id)
    return {"stale": payload is None, "task": payload}


@router.post("/designs/{row_id}/video")
def video(row_id: RowId, body: VideoIn, s: SessionDep) -> dict:
    return {"stored": videos.record_video(s, row_id, body.video_b64, now=now())}


@router.post("/evaluations/{eval_id}/claim")
def claim(eval_id: RowId, body: ClaimIn, s: SessionDep, request: Request) -> dict:
    payload = attempts.claim_evaluation(
        s,
        eval_id,
        body.attempt,
        body.worker,
        claim_id=body.claim_id,
        now=now(),
        timers=timers(request),
    )
    return {"stale": payload is None, "task": payload}


@router.post("/evaluations/{eval_id}/heartbeat")
def heartbeat(eval_id: RowId, body: HeartbeatIn, s: SessionDep, request: Request) -> dict:
    return attempts.heartbeat_evaluation(
        s, eval_id, body.attempt, body.worker, body.progress, now=now(), timers=timers(request)
    )


@router.post("/evaluations/{eval_id}/complete")
def complete(eval_id: RowId, body: CompleteIn, s: SessionDep, request: Request) -> dict:
    recorded: list[str] = []  # the outcome, when this delivery is the one recorded
    tasks = attempts.complete_evaluation(
        s, eval_id, body.attempt, body.result, now=now(), timers=timers(request),
        on_recorded=recorded.append,
    )  # fmt: skip
    commit_and_send(request, s, tasks)
    for outcome in recorded:
        request.app.state.metrics.evaluation_done(outcome, body.result)
    return {"ok": True}
