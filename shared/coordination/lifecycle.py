"""A run's life as its user drives it: start (generation 1 opens), cancel (queued work
dropped, running work stops at its next heartbeat), resume (unfinished work of the
current generation queued again)."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from robomorph.shared.coordination import evolution_state
from robomorph.shared.coordination.barrier import maybe_advance, open_generation
from robomorph.shared.coordination.outbox import GenerateTask, Task, Timers
from robomorph.shared.coordination.runs import StateError, get_run, run_config
from robomorph.shared.coordination.window import send_proposals
from robomorph.shared.db.models import (
    DesignRow,
    DesignStatus,
    EvalStatus,
    Evaluation,
    Run,
    RunStatus,
)


def start_run(s: Session, run: Run, *, now: datetime, timers: Timers) -> list[Task]:
    """pending -> running: the initial few-shots, then generation 1."""
    if run.status != RunStatus.PENDING:
        return []
    config = run_config(run)
    run.engine_state = evolution_state.initial_state(config)
    run.status = RunStatus.RUNNING
    run.started_at = run.updated_at = now
    return open_generation(s, run, config, 1, now=now, timers=timers)


def cancel_run(s: Session, run_id: str, *, now: datetime) -> Run:
    """Drop queued work, let running evaluations stop at their next heartbeat."""
    run = get_run(s, run_id, lock=True)
    if run.status in RunStatus.TERMINAL:
        return run
    s.execute(
        update(Evaluation)
        .where(
            Evaluation.run_id == run.id,
            Evaluation.status.in_((EvalStatus.QUEUED, EvalStatus.DISPATCHED)),
        )
        .values(status=EvalStatus.CANCELLED, finished_at=now, error_code="cancelled")
    )
    running = s.scalar(
        select(func.count())
        .select_from(Evaluation)
        .where(Evaluation.run_id == run.id, Evaluation.status == EvalStatus.RUNNING)
    )
    run.status = RunStatus.CANCELLING if running else RunStatus.CANCELLED
    if not running:
        run.finished_at = now
    run.updated_at = now
    return run


def resume_run(s: Session, run_id: str, *, now: datetime, timers: Timers) -> list[Task]:
    """A cancelled (or failed) run continues where it stopped: unfinished work of the
    current generation is queued again."""
    run = get_run(s, run_id, lock=True)
    if run.status == RunStatus.COMPLETED:
        raise StateError(f"run {run_id} is completed; nothing to resume")
    if run.status in (RunStatus.RUNNING, RunStatus.PENDING):
        return []
    if run.status == RunStatus.CANCELLING:
        raise StateError(f"run {run_id} is still stopping; resume it once it is cancelled")
    run.status = RunStatus.RUNNING
    run.finished_at = None
    run.error = None
    run.updated_at = now
    if run.current_generation == 0:
        run.status = RunStatus.PENDING
        return start_run(s, run, now=now, timers=timers)
    tasks: list[Task] = []
    rows = s.scalars(
        select(DesignRow).where(
            DesignRow.run_id == run.id, DesignRow.generation == run.current_generation
        )
    ).all()
    for row in rows:
        if row.status in (DesignStatus.PENDING, DesignStatus.CANCELLED) and row.design_id is None:
            row.status = DesignStatus.PENDING
            if row.attempt > 0:  # sent before; an unsent row waits for the window
                row.attempt += 1
                row.updated_at = now
                tasks.append(GenerateTask(row.id, row.attempt))
        elif row.status in (DesignStatus.CANCELLED, DesignStatus.EVALUATING):
            row.status = DesignStatus.EVALUATING
            ev = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).first()
            if ev is not None and ev.status == EvalStatus.CANCELLED:
                ev.status = EvalStatus.QUEUED
                ev.error_code = ev.error_message = None
                ev.finished_at = None
    config = run_config(run)
    tasks += send_proposals(s, run, config, run.current_generation, timers=timers, now=now)
    return tasks + maybe_advance(s, run, run.current_generation, now=now, timers=timers)
