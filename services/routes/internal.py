"""Endpoints for workers (worker token): registration, heartbeats, claims, results.

Every call is idempotent and fenced by an attempt number, so a worker may retry a
delivery until it gets an answer: a duplicate has no second effect. Requests and replies
are the protocol's models (`robomorph.shared.protocol.messages`), each naming its version: a POST
in its body, a GET as its `protocol` query parameter; another version is a 422
`protocol_mismatch`.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request

from robomorph.services.deps import (
    Attempt,
    RowId,
    SessionDep,
    WorkerAuth,
    WorkerName,
    commit_and_send,
    now,
    timers,
)
from robomorph.shared.coordination import (
    attempts,
    batch_claims,
    dispatch,
    proposals,
    videos,
    worker_registry,
)
from robomorph.shared.protocol.messages import (
    PROTOCOL,
    Ack,
    BatchClaimed,
    BatchClaimIn,
    BatchPeek,
    BatchPeekIn,
    ClaimIn,
    CompleteIn,
    EvaluatePayload,
    GeneratePayload,
    HeartbeatIn,
    HeartbeatReply,
    Message,
    ProposalIn,
    Registered,
    TaskReply,
    VideoIn,
    VideoPayload,
    VideoStored,
    WorkerBeat,
    WorkerRegister,
    WorkerState,
)
from robomorph.shared.queues import GENERATE_QUEUE, gpu_queue

router = APIRouter(prefix="/v1/internal", tags=["internal"], dependencies=[WorkerAuth])


# a GET's protocol version (a POST names it in its body)
Protocol = Annotated[
    int, Query(ge=PROTOCOL, le=PROTOCOL, description="The worker protocol version.")
]


def _task(payload):
    return TaskReply.build(stale=payload is None, task=payload)


@router.post("/workers/register")
def register(body: WorkerRegister, s: SessionDep, request: Request) -> Registered:
    queue = gpu_queue(body.name) if body.kind == "gpu" else GENERATE_QUEUE
    w = worker_registry.register_worker(
        s, name=body.name, kind=body.kind, queue=queue, slots=body.slots,
        host=body.host, device=body.device, now=now(),
    )  # fmt: skip
    tasks = dispatch.dispatch_evaluations(s, now=now(), timers=timers(request))
    commit_and_send(request, s, tasks)
    return Registered.build(name=w.name, queue=w.queue, slots=w.slots)


@router.post("/workers/{name}/heartbeat")
def worker_heartbeat(
    name: WorkerName, body: WorkerBeat, s: SessionDep, request: Request
) -> WorkerState:
    w = worker_registry.worker_heartbeat(s, name, now=now(), draining=body.draining)
    tasks = (
        [] if body.draining else dispatch.dispatch_evaluations(s, now=now(), timers=timers(request))
    )
    commit_and_send(request, s, tasks)
    return WorkerState.build(name=w.name, status=w.status)


@router.post("/workers/{name}/deregister")
def deregister(name: WorkerName, body: Message, s: SessionDep, request: Request) -> WorkerState:
    commit_and_send(
        request, s, worker_registry.deregister_worker(s, name, now=now(), timers=timers(request))
    )
    return WorkerState.build(name=name, status="offline")


@router.get("/designs/{row_id}/task")
def generate_task(
    row_id: RowId, attempt: Attempt, protocol: Protocol, s: SessionDep
) -> TaskReply[GeneratePayload]:
    return _task(proposals.generate_payload(s, row_id, attempt, now=now()))


@router.post("/designs/{row_id}/proposal")
def proposal(row_id: RowId, body: ProposalIn, s: SessionDep, request: Request) -> Ack:
    tasks = proposals.record_proposal(
        s, row_id, body.attempt, body.proposal, now=now(), timers=timers(request)
    )
    commit_and_send(request, s, tasks)
    return Ack.build()


@router.get("/designs/{row_id}/video-task")
def video_task(row_id: RowId, protocol: Protocol, s: SessionDep) -> TaskReply[VideoPayload]:
    return _task(videos.video_payload(s, row_id))


@router.post("/designs/{row_id}/video")
def video(row_id: RowId, body: VideoIn, s: SessionDep) -> VideoStored:
    return VideoStored.build(stored=videos.record_video(s, row_id, body.video_b64, now=now()))


@router.post("/evaluations/{eval_id}/claim")
def claim(
    eval_id: RowId, body: ClaimIn, s: SessionDep, request: Request
) -> TaskReply[EvaluatePayload]:
    payload = attempts.claim_evaluation(
        s,
        eval_id,
        body.attempt,
        body.worker,
        claim_id=body.claim_id,
        now=now(),
        timers=timers(request),
    )
    return _task(payload)


@router.post("/evaluations/{eval_id}/claim-batch")
def claim_batch(
    eval_id: RowId, body: BatchClaimIn, s: SessionDep, request: Request
) -> BatchClaimed:
    """Up to `more` queued evaluations that train in one batch with this claimed one."""
    tasks = batch_claims.claim_batch(
        s, eval_id, body.attempt, body.worker, claim_id=body.claim_id, more=body.more,
        now=now(), timers=timers(request),
    )  # fmt: skip
    return BatchClaimed.build(tasks=tasks)


@router.post("/evaluations/{eval_id}/peek-batches")
def peek_batches(eval_id: RowId, body: BatchPeekIn, s: SessionDep) -> BatchPeek:
    """Read-only: queued evaluations that may train in the next batches, to compile
    their programs ahead (nothing is claimed)."""
    groups = batch_claims.peek_batches(
        s, eval_id, body.attempt, body.worker, claim_id=body.claim_id, most=body.most,
        groups=body.groups,
    )  # fmt: skip
    return BatchPeek.build(groups=groups)


@router.post("/evaluations/{eval_id}/heartbeat")
def heartbeat(eval_id: RowId, body: HeartbeatIn, s: SessionDep, request: Request) -> HeartbeatReply:
    return attempts.heartbeat_evaluation(
        s, eval_id, body.attempt, body.worker, body.progress, now=now(), timers=timers(request)
    )


@router.post("/evaluations/{eval_id}/complete")
def complete(eval_id: RowId, body: CompleteIn, s: SessionDep, request: Request) -> Ack:
    recorded: list[str] = []  # the outcome, when this delivery is the one recorded
    tasks = attempts.complete_evaluation(
        s, eval_id, body.attempt, body.result, now=now(), timers=timers(request),
        on_recorded=recorded.append,
    )  # fmt: skip
    commit_and_send(request, s, tasks)
    for outcome in recorded:
        request.app.state.metrics.evaluation_done(outcome, body.result)
    return Ack.build()
