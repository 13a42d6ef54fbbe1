"""Turning rows into API models (shared by the routes and the dashboard)."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from robomorph.services.schemas import (
    DesignPublic,
    EvaluationPublic,
    Progress,
    RunPublic,
    WorkerPublic,
)
from robomorph.shared.db.models import DesignRow, EvalStatus, Evaluation, Run, Worker


def _aware(dt):
    return dt if dt is None or dt.tzinfo else dt.replace(tzinfo=UTC)


def progress(s: Session, run: Run) -> Progress:
    counts = dict(
        s.execute(
            select(DesignRow.status, func.count())
            .where(DesignRow.run_id == run.id, DesignRow.generation == run.current_generation)
            .group_by(DesignRow.status)
        ).all()
    )
    evs = dict(
        s.execute(
            select(Evaluation.status, func.count())
            .where(Evaluation.run_id == run.id, Evaluation.status.in_(EvalStatus.OPEN))
            .group_by(Evaluation.status)
        ).all()
    )
    return Progress(
        designs=sum(counts.values()),
        **{
            k: counts.get(k, 0)
            for k in ("pending", "invalid", "evaluating", "evaluated", "failed", "reused")
        },
        evaluations_running=evs.get(EvalStatus.RUNNING, 0),
        evaluations_queued=evs.get(EvalStatus.QUEUED, 0) + evs.get(EvalStatus.DISPATCHED, 0),
    )


def run_public(s: Session, run: Run, *, detail: bool = False) -> RunPublic:
    cfg = run.config
    started, finished = _aware(run.started_at), _aware(run.finished_at)
    elapsed = None
    if started is not None:
        elapsed = ((finished or datetime.now(UTC)) - started).total_seconds()
    return RunPublic(
        id=run.id, name=run.name, experiment=run.experiment, status=run.status,
        terrain=cfg["terrain"], generator=cfg["evolution"]["generator"],
        controller=cfg["controller"], preset=cfg["preset"], seed=run.seed,
        current_generation=run.current_generation, generations_total=run.generations_total,
        best_fitness=run.best_fitness, best_design=run.best_design, cost_usd=run.cost_usd,
        prompt_tokens=run.prompt_tokens, completion_tokens=run.completion_tokens,
        error=run.error, created_at=_aware(run.created_at), started_at=started,
        finished_at=finished, elapsed_s=elapsed,
        progress=progress(s, run) if detail else None,
        config=cfg if detail else None,
    )  # fmt: skip


def evaluation_public(
    ev: Evaluation | None, *, with_result: bool = False
) -> EvaluationPublic | None:
    if ev is None:
        return None
    return EvaluationPublic(
        id=ev.id, status=ev.status, attempt=ev.attempt, max_attempts=ev.max_attempts,
        worker=ev.worker, fitness=ev.fitness, error_code=ev.error_code,
        error_message=ev.error_message, progress=ev.progress, device=ev.device,
        history=ev.history or [], result=ev.result if with_result else None,
    )  # fmt: skip


def design_fields(row: DesignRow, ev: Evaluation | None, *, with_result: bool = False) -> dict:
    return dict(
        id=row.id, run_id=row.run_id, generation=row.generation, slot=row.slot,
        status=row.status, design_id=row.design_id, text=row.text, reasoning=row.reasoning,
        error_code=row.error_code, error_message=row.error_message, fitness=row.fitness,
        reused_from=row.reused_from, plan=row.plan, parents=row.parents,
        has_picture=bool(row.has_picture), has_video=bool(row.has_video),
        evaluation=evaluation_public(ev, with_result=with_result),
    )  # fmt: skip


def design_public(row: DesignRow, ev: Evaluation | None) -> DesignPublic:
    return DesignPublic(**design_fields(row, ev))


def worker_public(s: Session, w: Worker) -> WorkerPublic:
    tasks = s.scalars(
        select(Evaluation).where(
            Evaluation.worker == w.name,
            Evaluation.status.in_((EvalStatus.DISPATCHED, EvalStatus.RUNNING)),
        )
    ).all()
    age = (datetime.now(UTC) - _aware(w.last_heartbeat)).total_seconds()
    return WorkerPublic(
        name=w.name, kind=w.kind, queue=w.queue, slots=w.slots, host=w.host, device=w.device,
        status=w.status, last_heartbeat=_aware(w.last_heartbeat), heartbeat_age_s=age,
        current_tasks=[
            {"evaluation": t.id, "run_id": t.run_id, "attempt": t.attempt, "status": t.status,
             "progress": t.progress}
            for t in tasks
        ],
    )  # fmt: skip
