"""Evaluation attempts, fenced by their attempt number: a worker claims one, renews its
lease with heartbeats (which also carry cancellation) and completes it; claiming,
heartbeating and completing all name the attempt, and a stale one changes nothing.
The attempts a batch worker claims beside its own (`batch_claims`) are held here as any
other: `hold` and `payload` are what a claim does to an attempt and what it sends."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from robomorph.shared.coordination import evolution_state
from robomorph.shared.coordination.barrier import lock_generation, maybe_advance
from robomorph.shared.coordination.columns import clip, decode_picture
from robomorph.shared.coordination.dispatch import dispatch_evaluations
from robomorph.shared.coordination.outbox import Task, Timers
from robomorph.shared.coordination.runs import finish_cancelling, get_run
from robomorph.shared.db.models import (
    DesignRow,
    DesignStatus,
    EvalStatus,
    Evaluation,
    Run,
    RunStatus,
)
from robomorph.shared.protocol.messages import EvaluatePayload, HeartbeatReply, Progress, jsonable
from robomorph.shared.protocol.result import EvaluationResult


def claim_evaluation(
    s: Session, evaluation: int, attempt: int, worker: str, *, claim_id: str = "",
    now: datetime, timers: Timers,
) -> EvaluatePayload | None:  # fmt: skip
    """A worker starts an attempt: returns what it needs, or None if the attempt is stale
    (superseded, cancelled, finished, or already claimed by another execution: a
    duplicate message) and must not run. Retrying the same claim is idempotent."""
    ev = s.get(Evaluation, evaluation, with_for_update=True)
    if (
        ev is None
        or ev.attempt != attempt
        or ev.status not in (EvalStatus.DISPATCHED, EvalStatus.RUNNING)
    ):
        return None
    if ev.status == EvalStatus.RUNNING and (ev.worker != worker or ev.claim_id != claim_id):
        return None
    run = s.get(Run, ev.run_id)
    if run is None or run.status != RunStatus.RUNNING:
        return None
    hold(ev, worker, claim_id, now=now, timers=timers)
    return payload(ev, run, s.get(DesignRow, ev.design_row))


def hold(ev: Evaluation, worker: str, claim_id: str, *, now: datetime, timers: Timers) -> None:
    ev.status = EvalStatus.RUNNING
    ev.worker = worker
    ev.claim_id = claim_id
    ev.heartbeat_at = now
    ev.lease_expires_at = now + timedelta(seconds=timers.lease_s)


def payload(ev: Evaluation, run: Run, row: DesignRow) -> EvaluatePayload:
    return EvaluatePayload(
        evaluation=ev.id,
        attempt=ev.attempt,
        run_id=run.id,
        design_row=row.id,
        design_id=row.design_id,
        design_text=row.text,
        config=run.config,
        seed=evolution_state.evaluation_seed(run.seed, row.generation, row.slot),
    )


def heartbeat_evaluation(
    s: Session, evaluation: int, attempt: int, worker: str,
    progress: Progress | Mapping[str, Any] | None, *, now: datetime, timers: Timers,
) -> HeartbeatReply:  # fmt: skip
    """Renew a lease. The reply says whether the worker should stop (`cancel`). The
    progress is stored as the worker sent it."""
    ev = s.get(Evaluation, evaluation, with_for_update=True)
    if (
        ev is None
        or ev.attempt != attempt
        or ev.worker != worker
        or ev.status != EvalStatus.RUNNING
    ):
        return HeartbeatReply.build(ok=False, cancel=True)
    run = s.get(Run, ev.run_id)
    cancel = run is None or run.status != RunStatus.RUNNING
    ev.heartbeat_at = now
    ev.lease_expires_at = now + timedelta(seconds=timers.lease_s)
    if progress is not None:
        ev.progress = jsonable(Progress.model_validate(progress), exclude_unset=True)
    return HeartbeatReply.build(ok=True, cancel=cancel)


def complete_evaluation(
    s: Session,
    evaluation: int,
    attempt: int,
    result: EvaluationResult | Mapping[str, Any],
    *,
    now: datetime,
    timers: Timers,
    on_recorded: Callable[[EvalStatus], None] | None = None,
) -> list[Task]:
    """Record an attempt's result once; a stale or duplicate delivery changes nothing.
    `on_recorded` is called with the evaluation's new status when this call recorded it.
    The result is stored as its model's JSON (every field; the picture goes to the row)."""
    result = EvaluationResult.model_validate(result)
    ev = s.get(Evaluation, evaluation)
    if ev is None:
        return []
    lock_generation(s, ev.run_id, ev.generation)
    s.refresh(ev, with_for_update=True)
    if ev.attempt != attempt or ev.status not in (EvalStatus.DISPATCHED, EvalStatus.RUNNING):
        return []
    run = get_run(s, ev.run_id)
    row = s.get(DesignRow, ev.design_row)
    if result.picture_b64 is not None and not row.has_picture:
        row.picture = decode_picture(result.picture_b64)
    ok = result.ok  # an ok result has a finite fitness (the model checks it)
    ev.finished_at = now
    ev.result = jsonable(result, exclude={"picture_b64"})
    ev.device = clip(result.device, 128)
    ev.progress = None
    ev.history = [
        *ev.history,
        {"attempt": attempt, "worker": ev.worker, "outcome": "ok" if ok else "failed"},
    ]
    if ok:
        ev.status = EvalStatus.DONE
        ev.fitness = result.fitness
        row.status, row.fitness = DesignStatus.EVALUATED, ev.fitness
    else:
        ev.status = EvalStatus.FAILED
        failure = result.failure
        ev.error_code = clip(failure.code if failure else "evaluation_failed", 64)
        ev.error_message = clip(failure.message if failure else None, 5000)
        row.status = DesignStatus.FAILED
    row.updated_at = now
    _settle_repeats(s, row, ev, now=now)
    if on_recorded is not None:
        on_recorded(ev.status)
    if run.status == RunStatus.CANCELLING:
        return finish_cancelling(s, run, now=now)
    return maybe_advance(s, run, ev.generation, now=now, timers=timers) + dispatch_evaluations(
        s, now=now, timers=timers
    )


def _settle_repeats(s: Session, row: DesignRow, ev: Evaluation, *, now: datetime) -> None:
    """Rows that reused `row` while it was being evaluated take its outcome."""
    repeats = s.scalars(
        select(DesignRow).where(
            DesignRow.reused_from == row.id,
            DesignRow.status == DesignStatus.REUSED,
            DesignRow.fitness.is_(None),
        )
    ).all()
    for r in repeats:
        r.updated_at = now
        if row.status == DesignStatus.EVALUATED:
            r.fitness = row.fitness
        else:
            r.status = DesignStatus.FAILED
            r.error_code = ev.error_code
            r.error_message = clip(
                f"the same design (row {row.id}) failed: {ev.error_message}", 5000
            )
