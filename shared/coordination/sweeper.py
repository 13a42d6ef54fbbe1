"""The sweeper: recovery from lost messages and dead workers, from the database alone
(the source of truth; the broker is only transport). Safe to run any number of times."""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from robomorph.shared.coordination.attempts import complete_evaluation
from robomorph.shared.coordination.barrier import maybe_advance
from robomorph.shared.coordination.columns import aware
from robomorph.shared.coordination.dispatch import dispatch_evaluations, unclaimed_back_to_backlog
from robomorph.shared.coordination.outbox import EvaluateTask, GenerateTask, Task, Timers
from robomorph.shared.coordination.runs import finish_cancelling, run_config
from robomorph.shared.coordination.videos import resend_lost_videos
from robomorph.shared.coordination.window import send_proposals
from robomorph.shared.db.models import (
    DesignRow,
    DesignStatus,
    EvalStatus,
    Evaluation,
    Run,
    RunStatus,
    Worker,
)


def sweep(s: Session, *, now: datetime, timers: Timers) -> list[Task]:
    """Recover from lost messages and dead workers; safe to run any number of times."""
    tasks: list[Task] = []
    cutoff = now - timedelta(seconds=timers.worker_offline_s)
    for w in s.scalars(select(Worker).where(Worker.status != "offline")).all():
        if aware(w.last_heartbeat) < cutoff:
            w.status = "offline"
    # Sent to a worker now offline and never claimed: its message waits in a queue no one
    # reads. Back to the backlog now, not at the dispatch timeout (600 s by default).
    offline = select(Worker.name).where(Worker.status == "offline")
    unclaimed_back_to_backlog(s, offline, outcome="worker_offline")
    expired = s.scalars(
        select(Evaluation)
        .where(
            Evaluation.status.in_((EvalStatus.DISPATCHED, EvalStatus.RUNNING)),
            Evaluation.lease_expires_at < now,
        )
        .with_for_update(skip_locked=True)
    ).all()
    for ev in expired:
        if aware(ev.lease_expires_at) >= now:
            continue
        ev.history = [
            *ev.history,
            {"attempt": ev.attempt, "worker": ev.worker, "outcome": "lease_expired"},
        ]
        run = s.get(Run, ev.run_id)
        if ev.attempt >= ev.max_attempts:
            tasks += complete_evaluation(
                s, ev.id, ev.attempt,
                {"status": "failed", "failure": {"code": "attempts_exhausted",
                 "message": f"no result after {ev.attempt} attempts (last worker {ev.worker}: lease expired)"}},
                now=now, timers=timers,
            )  # fmt: skip
        elif run is not None and run.status == RunStatus.CANCELLING:
            ev.status = EvalStatus.CANCELLED
            ev.finished_at = now
            finish_cancelling(s, run, now=now)
        else:
            ev.status = EvalStatus.QUEUED
            ev.worker = None
            ev.lease_expires_at = None
    tasks += resend_lost_videos(s, now=now, timers=timers)
    stale = now - timedelta(seconds=timers.generate_timeout_s)
    rows = s.scalars(
        select(DesignRow)
        .join(Run, Run.id == DesignRow.run_id)
        .where(
            DesignRow.status == DesignStatus.PENDING,
            DesignRow.attempt > 0,  # sent; an unsent row waits for its run's window
            Run.status == RunStatus.RUNNING,
            DesignRow.updated_at < stale,
        )
    ).all()
    for row in rows:
        if aware(row.updated_at) >= stale:
            continue
        row.attempt += 1
        row.updated_at = now
        tasks.append(GenerateTask(row.id, row.attempt))
    for run in s.scalars(select(Run).where(Run.status == RunStatus.RUNNING)).all():
        # a window left short (a proposal recorded while another transaction held the
        # rows it would have sent) fills up here
        config = run_config(run)
        tasks += send_proposals(s, run, config, run.current_generation, timers=timers, now=now)
        tasks += maybe_advance(s, run, run.current_generation, now=now, timers=timers)
    for run in s.scalars(select(Run).where(Run.status == RunStatus.CANCELLING)).all():
        finish_cancelling(s, run, now=now)
    return tasks + dispatch_evaluations(s, now=now, timers=timers)


def resend_undelivered(s: Session, *, now: datetime, older_than_s: float = 0.0) -> list[Task]:
    """Tasks whose messages may be lost (a broker restart, a coordinator crash between
    commit and send): pending generate tasks and dispatched-but-unclaimed evaluations not
    touched for `older_than_s`, with their current attempt. Duplicates are harmless: the
    attempt number and the claim fence them."""
    cutoff = now - timedelta(seconds=older_than_s)
    tasks: list[Task] = []
    for row in s.scalars(
        select(DesignRow)
        .join(Run, Run.id == DesignRow.run_id)
        .where(
            DesignRow.status == DesignStatus.PENDING,
            DesignRow.attempt > 0,
            Run.status == RunStatus.RUNNING,
        )
    ).all():
        if aware(row.updated_at) <= cutoff:
            row.updated_at = now
            tasks.append(GenerateTask(row.id, row.attempt))
    workers = {w.name: w for w in s.scalars(select(Worker)).all()}
    for ev in s.scalars(select(Evaluation).where(Evaluation.status == EvalStatus.DISPATCHED)).all():
        w = workers.get(ev.worker or "")
        if w is not None and aware(ev.dispatched_at) <= cutoff:
            tasks.append(EvaluateTask(ev.id, ev.attempt, w.queue, w.name))
    return tasks
