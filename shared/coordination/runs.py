"""The run row: created, looked up, its config read; a cancelled run's end; the release
of a dead driver's work. The verbs a user asks for (start, cancel, resume) are in
`lifecycle`."""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from robomorph.shared.coordination.outbox import Task
from robomorph.shared.db.models import EvalStatus, Evaluation, Run, RunStatus
from robomorph.shared.errors import NotFoundError, RoboMorphError
from robomorph.shared.runconfig import RunConfig


class StateError(RoboMorphError):
    """The request does not fit the run's state (e.g. resume a completed run)."""

    code = "conflict"


def create_run(s: Session, config: RunConfig, *, now: datetime, run_id: str | None = None) -> Run:
    run = Run(
        id=run_id or uuid.uuid4().hex,
        name=config.name,
        experiment=config.experiment,
        status=RunStatus.PENDING,
        config=config.model_dump(mode="json"),
        seed=config.seed,
        generations_total=config.evolution.generations,
        current_generation=0,
        cost_usd=0.0,
        prompt_tokens=0,
        completion_tokens=0,
        created_at=now,
        updated_at=now,
    )
    s.add(run)
    s.flush()
    return run


def get_run(s: Session, run_id: str, *, lock: bool = False) -> Run:
    q = select(Run).where(Run.id == run_id)
    if lock:
        q = q.with_for_update()
    run = s.scalars(q).first()
    if run is None:
        raise NotFoundError(f"no run {run_id!r}")
    return run


def run_config(run: Run) -> RunConfig:
    return RunConfig.model_validate(run.config)


def finish_cancelling(s: Session, run: Run, *, now: datetime) -> list[Task]:
    running = s.scalar(
        select(func.count())
        .select_from(Evaluation)
        .where(Evaluation.run_id == run.id, Evaluation.status == EvalStatus.RUNNING)
    )
    if not running:
        run.status = RunStatus.CANCELLED
        run.finished_at = run.updated_at = now
    return []


def release_interrupted(s: Session, run_ids: Sequence[str]) -> int:
    """The process that drove these runs died (killed, the machine restarted): their
    evaluations it had dispatched or was running go back to the backlog, each attempt
    marked `interrupted` in its history. Only for a driver known to be gone (the embedded
    runner holds its database file's lock); returns how many were released."""
    evs = s.scalars(
        select(Evaluation).where(
            Evaluation.run_id.in_(list(run_ids)),
            Evaluation.status.in_((EvalStatus.DISPATCHED, EvalStatus.RUNNING)),
        )
    ).all()
    for ev in evs:
        ev.history = [
            *ev.history,
            {"attempt": ev.attempt, "worker": ev.worker, "outcome": "interrupted"},
        ]
        ev.status = EvalStatus.QUEUED
        ev.worker = ev.claim_id = None
        ev.lease_expires_at = ev.heartbeat_at = None
        ev.progress = None
    return len(evs)
