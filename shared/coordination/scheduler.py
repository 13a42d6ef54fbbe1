"""The scheduler: every state change of a run, as short database transactions.

Shared by the coordinator (tasks go to Celery queues) and the embedded runner (tasks go
to in-process executors): each function takes an open `Session`, changes rows, and
returns the tasks to send *after* the caller commits (the outbox rule: never enqueue
inside a transaction). Principles (ARCHITECTURE.md, CELERY_OPS.md §2):

- The database is the source of truth; a lost message is re-sent by `sweep`.
- An evaluation attempt is fenced by its attempt number: claiming, heartbeating and
  completing all name the attempt, and a stale one changes nothing.
- No backlog on a GPU queue: an evaluation is dispatched only to a worker with a free
  slot; the rest wait in the database as `queued`.
- The generation barrier: completions of one generation serialise on its row
  (`FOR UPDATE` on Postgres, `BEGIN IMMEDIATE` on SQLite) and the advance is one
  conditional update that exactly one transaction wins.
"""

from __future__ import annotations

import base64
import binascii
import re
import uuid
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from shared.coordination import engine
from shared.db.models import (
    DesignRow,
    DesignStatus,
    EvalStatus,
    Evaluation,
    Generation,
    GenerationStatus,
    LLMCall,
    Run,
    RunStatus,
    Worker,
)
from shared.errors import NotFoundError, RoboMorphError
from shared.runconfig import RunConfig


@dataclass(frozen=True)
class GenerateTask:
    design_row: int
    attempt: int


@dataclass(frozen=True)
class EvaluateTask:
    evaluation: int
    attempt: int
    queue: str
    worker: str


@dataclass(frozen=True)
class VideoTask:
    """Render the trained policy's recorded rollout of a design (best-effort)."""

    design_row: int


Task = GenerateTask | EvaluateTask | VideoTask


VIDEO_ATTEMPTS = 3  # video tasks sent per design at most (best effort, bounded)


@dataclass(frozen=True)
class Timers:
    lease_s: float = 120.0
    dispatch_timeout_s: float = 600.0
    generate_timeout_s: float = 900.0
    worker_offline_s: float = 60.0

    @classmethod
    def from_settings(cls, settings: Any) -> Timers:
        return cls(
            lease_s=settings.lease_s,
            dispatch_timeout_s=settings.dispatch_timeout_s,
            generate_timeout_s=settings.generate_time_limit_s,
            worker_offline_s=settings.worker_offline_s,
        )


class StateError(RoboMorphError):
    """The request does not fit the run's state (e.g. resume a completed run)."""

    code = "conflict"


def _aware(dt: datetime | None) -> datetime | None:
    """SQLite returns naive datetimes; everything here is UTC."""
    if dt is None or dt.tzinfo is not None:
        return dt
    from datetime import UTC

    return dt.replace(tzinfo=UTC)


# ---------------------------------------------------------------------------- runs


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


def start_run(s: Session, run: Run, *, now: datetime) -> list[Task]:
    """pending -> running: the initial few-shots, then generation 1."""
    if run.status != RunStatus.PENDING:
        return []
    config = run_config(run)
    run.engine_state = engine.initial_state(config)
    run.status = RunStatus.RUNNING
    run.started_at = run.updated_at = now
    return _open_generation(s, run, config, 1, now=now)


def _open_generation(
    s: Session, run: Run, config: RunConfig, number: int, *, now: datetime
) -> list[Task]:
    fewshots = engine.fewshots(run.engine_state, config)
    s.add(
        Generation(
            run_id=run.id,
            number=number,
            status=GenerationStatus.GENERATING,
            fewshots=fewshots,
            started_at=now,
        )  # fmt: skip
    )
    run.current_generation = number
    tasks: list[Task] = []
    parents = _fewshot_rows(s, run.id, number, fewshots)
    for slot in range(config.evolution.population):
        row = DesignRow(
            run_id=run.id, generation=number, slot=slot, status=DesignStatus.PENDING,
            attempt=1, parents=parents, created_at=now, updated_at=now,
        )  # fmt: skip
        s.add(row)
        s.flush()
        tasks.append(GenerateTask(row.id, 1))
    return tasks


def _fewshot_rows(s: Session, run_id: str, number: int, fewshots: list[dict]) -> list[int]:
    """The design rows behind a generation's few-shots, in few-shot order: for each elite
    (a design id told at an earlier barrier) the first row of the run that evaluated it.
    The initial random few-shots were never evaluated and have no row."""
    wanted = [f["design_id"] for f in fewshots if f.get("design_id")]
    if not wanted:
        return []
    first: dict[str, int] = {}
    rows = s.execute(
        select(DesignRow.design_id, DesignRow.id)
        .where(
            DesignRow.run_id == run_id,
            DesignRow.generation < number,
            DesignRow.design_id.in_(wanted),
            DesignRow.status == DesignStatus.EVALUATED,
        )
        .order_by(DesignRow.generation, DesignRow.slot)
    )
    for design_id, row_id in rows:
        first.setdefault(design_id, row_id)
    return [first[d] for d in dict.fromkeys(wanted) if d in first]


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


def resume_run(s: Session, run_id: str, *, now: datetime) -> list[Task]:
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
        return start_run(s, run, now=now)
    tasks: list[Task] = []
    rows = s.scalars(
        select(DesignRow).where(
            DesignRow.run_id == run.id, DesignRow.generation == run.current_generation
        )
    ).all()
    for row in rows:
        if row.status in (DesignStatus.PENDING, DesignStatus.CANCELLED) and row.design_id is None:
            row.status = DesignStatus.PENDING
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
    return tasks + _maybe_advance(s, run, run.current_generation, now=now)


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


# ------------------------------------------------------------------ generation


def generate_payload(s: Session, design_row: int, attempt: int, *, now: datetime) -> dict | None:
    """What a generate task needs, or None when the attempt is stale."""
    row = s.get(DesignRow, design_row)
    if row is None or row.attempt != attempt or row.status != DesignStatus.PENDING:
        return None
    run = s.get(Run, row.run_id)
    if run is None or run.status != RunStatus.RUNNING:
        return None
    gen = s.scalars(
        select(Generation).where(Generation.run_id == run.id, Generation.number == row.generation)
    ).one()
    row.updated_at = now  # taken: the sweeper resends only long-untouched generate tasks
    if row.taken_at is None:
        row.taken_at = now
    return {
        "design_row": row.id,
        "attempt": attempt,
        "run_id": run.id,
        "generation": row.generation,
        "slot": row.slot,
        "config": run.config,
        "fewshots": gen.fewshots,
        "remeasure": engine.remeasure(run.engine_state, run_config(run), row.slot),
    }


def record_proposal(
    s: Session, design_row: int, attempt: int, proposal: dict, *, now: datetime, timers: Timers
) -> list[Task]:
    """Store a generated proposal: invalid ones are recorded with their error and skipped;
    valid ones are evaluated (or reuse an earlier evaluation of the same design, unless
    the slot re-measures a member of Q)."""
    row = s.get(DesignRow, design_row, with_for_update=True)
    if row is None or row.attempt != attempt or row.status != DesignStatus.PENDING:
        return []  # a duplicate or stale delivery: one effect only
    run = get_run(s, row.run_id)
    config = run_config(run)
    row.raw_reply = _clip(proposal.get("raw_reply"), 200_000)
    row.reasoning = _clip(proposal.get("reasoning"), 50_000)
    row.prompt = proposal.get("prompt")
    row.updated_at = now
    usage = proposal.get("usage") or {}
    if usage:
        _record_llm_call(s, run, row, usage, now=now)
    checked = engine.check_proposal(proposal, config)
    row.text = checked.text
    if checked.ok and proposal.get("picture_b64"):
        row.picture = _decode_picture(proposal["picture_b64"])
    if not checked.ok:
        row.status = DesignStatus.INVALID
        row.error_code, row.error_message = checked.error_code, _clip(checked.error_message, 5000)
        return _maybe_advance(s, run, row.generation, now=now)
    row.design_id, row.plan = checked.design_id, checked.plan
    row.topology = _topology_key(proposal.get("topology"))
    planned = engine.remeasure(run.engine_state, config, row.slot)
    remeasure = planned is not None and planned["design_id"] == checked.design_id
    if not config.evolution.reevaluate_duplicates and not remeasure:
        # The same design evaluated earlier, or being evaluated now (a repeat within the
        # generation): reuse it. A repeat of one in flight gets its fitness (or failure)
        # when that evaluation ends (`_settle_repeats`); the barrier waits for it anyway.
        earlier = s.scalars(
            select(DesignRow)
            .where(
                DesignRow.run_id == run.id,
                DesignRow.design_id == checked.design_id,
                DesignRow.status.in_((DesignStatus.EVALUATED, DesignStatus.EVALUATING)),
                DesignRow.id != row.id,
            )
            .order_by(DesignRow.status != DesignStatus.EVALUATED, DesignRow.id)
        ).first()
        if earlier is not None:
            row.status = DesignStatus.REUSED
            # the engine's fitness for it (a mean, where it was drawn again), as the engine
            # will tell this record at the barrier; a repeat of one in flight has none yet
            remembered = engine.remembered_fitness(run.engine_state, checked.design_id)
            row.fitness = earlier.fitness if remembered is None else remembered
            row.reused_from = earlier.id
            return _maybe_advance(s, run, row.generation, now=now)
    row.status = DesignStatus.EVALUATING
    s.add(
        Evaluation(
            design_row=row.id,
            run_id=run.id,
            generation=row.generation,
            status=EvalStatus.QUEUED,
            attempt=0,
            max_attempts=config.max_attempts,
            history=[],
            created_at=now,
        )  # fmt: skip
    )
    s.flush()
    return dispatch_evaluations(s, now=now, timers=timers)


def _record_llm_call(s: Session, run: Run, row: DesignRow, usage: dict, *, now: datetime) -> None:
    call = LLMCall(
        run_id=run.id, design_row=row.id, model=str(usage.get("model", "")),
        prompt_tokens=int(usage.get("prompt_tokens") or 0),
        completion_tokens=int(usage.get("completion_tokens") or 0),
        cost_usd=usage.get("cost_usd"), latency_s=usage.get("latency_s"),
        attempts=int(usage.get("attempts") or 1), error_code=usage.get("error_code"), created_at=now,
    )  # fmt: skip
    s.add(call)
    # In SQL, not read-modify-write: proposals of one run are recorded concurrently, and
    # on Postgres two such transactions would otherwise lose one's tokens and cost (the
    # budget cap reads cost_usd).
    s.execute(
        update(Run)
        .where(Run.id == run.id)
        .values(
            prompt_tokens=Run.prompt_tokens + call.prompt_tokens,
            completion_tokens=Run.completion_tokens + call.completion_tokens,
            cost_usd=Run.cost_usd + (call.cost_usd or 0.0),
        )
        .execution_options(synchronize_session=False)
    )
    s.expire(run, ["prompt_tokens", "completion_tokens", "cost_usd"])


def _clip(text: str | None, limit: int) -> str | None:
    return None if text is None else str(text)[:limit]


# ----------------------------------------------------------------- evaluation


def _lock_live_workers(s: Session, *, now: datetime, timers: Timers) -> list[Worker]:
    """GPU workers that take work (online, a heartbeat within `worker_offline_s`) whose
    rows this transaction can lock now (FOR UPDATE SKIP LOCKED, read afresh), held until
    it commits; see `dispatch_evaluations`."""
    cutoff = now - timedelta(seconds=timers.worker_offline_s)
    workers = s.scalars(
        select(Worker)
        .where(Worker.kind == "gpu", Worker.status == "online")
        .order_by(Worker.name)
        .with_for_update(skip_locked=True)
        .execution_options(populate_existing=True)
    ).all()
    return [w for w in workers if _aware(w.last_heartbeat) >= cutoff]


def _unclaimed_back_to_backlog(s: Session, workers, *, outcome: str | None = None) -> None:
    """Evaluations sent to `workers` (names, or a subquery of them) and not claimed go
    back to the queue, to be dispatched afresh with the next attempt number, so a late
    claim of the old one is refused. Rows a claim holds right now are left to it."""
    for ev in s.scalars(
        select(Evaluation)
        .where(Evaluation.status == EvalStatus.DISPATCHED, Evaluation.worker.in_(workers))
        .with_for_update(skip_locked=True)
    ).all():
        if outcome is not None:
            ev.history = [
                *ev.history,
                {"attempt": ev.attempt, "worker": ev.worker, "outcome": outcome},
            ]
        ev.status = EvalStatus.QUEUED
        ev.worker = None
        ev.lease_expires_at = None


DISPATCH_WINDOW = 512  # queued evaluations (oldest first) one dispatch orders and picks from
_TOPOLOGY_KEY = re.compile(r"^[0-9a-f]{1,32}$")


def _topology_key(value: Any) -> str | None:
    """A proposal's topology key (`shared.compiler.topology`), or None if it has none or
    it is not one: the key only orders dispatch, so a bad one is dropped, not an error."""
    return value if isinstance(value, str) and _TOPOLOGY_KEY.match(value) else None


def topology_order(queued: list[tuple[Any, str, str | None]], in_flight: Counter) -> list[Any]:
    """`queued` items (item, run id, topology; oldest first) in dispatch order: each
    item's rank is how many of its run's evaluations of its topology are ahead of it (in
    flight, or queued before it), and items go by rank, then age. So a generation starts
    one design per topology first, and the rest of a topology follow once its first has
    compiled the programs they share (`SimConfig.model_in_state`) — while any other
    work is waiting; no slot is left idle for it. Items without a topology rank 0."""
    ahead = Counter(in_flight)
    ranked = []
    for age, (item, run_id, topology) in enumerate(queued):
        rank = 0
        if topology is not None:
            rank = ahead[(run_id, topology)]
            ahead[(run_id, topology)] += 1
        ranked.append((rank, age, item))
    return [item for _, _, item in sorted(ranked, key=lambda r: r[:2])]


def dispatch_evaluations(s: Session, *, now: datetime, timers: Timers) -> list[Task]:
    """Send queued evaluations to workers with free slots (least loaded first), one
    design per topology ahead of the rest (`topology_order`).

    Every path that changes the backlog or a worker's load calls this, often several at
    once (proposals from a generate worker's processes, results, heartbeats, the
    sweeper). Each locks the rows of the workers it fills, skipping those another
    transaction holds, so two can never both count the same free slot: the second finds
    the first's dispatches committed, or leaves that worker to the next dispatch (a
    heartbeat or the sweeper's tick, seconds later). Without it a worker was sent more
    than its slots, and the extra message sat in its queue, lost with it if it died."""
    workers = _lock_live_workers(s, now=now, timers=timers)
    if not workers:
        return []
    active = (EvalStatus.DISPATCHED, EvalStatus.RUNNING)
    busy = dict(
        s.execute(
            select(Evaluation.worker, func.count())
            .where(Evaluation.status.in_(active))
            .group_by(Evaluation.worker)
        ).all()
    )
    free = {w.name: w.slots - busy.get(w.name, 0) for w in workers}
    n_free = sum(max(0, f) for f in free.values())
    if n_free <= 0:
        return []
    queued = s.execute(
        select(Evaluation, DesignRow.topology)
        .join(Run, Run.id == Evaluation.run_id)
        .join(DesignRow, DesignRow.id == Evaluation.design_row)
        .where(Evaluation.status == EvalStatus.QUEUED, Run.status == RunStatus.RUNNING)
        .order_by(Evaluation.id)
        .limit(DISPATCH_WINDOW)
        .with_for_update(of=Evaluation, skip_locked=True)
    ).all()
    in_flight = Counter(
        (run_id, topology)
        for run_id, topology in s.execute(
            select(Evaluation.run_id, DesignRow.topology)
            .join(DesignRow, DesignRow.id == Evaluation.design_row)
            .where(Evaluation.status.in_(active), DesignRow.topology.is_not(None))
        )
    )
    ordered = topology_order([(ev, ev.run_id, topology) for ev, topology in queued], in_flight)
    by_name = {w.name: w for w in workers}
    tasks: list[Task] = []
    for ev in ordered[:n_free]:
        name = max(free, key=lambda n: (free[n], n))
        if free[name] <= 0:
            break
        free[name] -= 1
        ev.attempt += 1
        ev.status = EvalStatus.DISPATCHED
        ev.worker = name
        ev.dispatched_at = now
        ev.heartbeat_at = None
        ev.lease_expires_at = now + timedelta(seconds=timers.dispatch_timeout_s)
        tasks.append(EvaluateTask(ev.id, ev.attempt, by_name[name].queue, name))
    return tasks


def claim_evaluation(
    s: Session, evaluation: int, attempt: int, worker: str, *, claim_id: str = "",
    now: datetime, timers: Timers,
) -> dict | None:  # fmt: skip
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
    row = s.get(DesignRow, ev.design_row)
    ev.status = EvalStatus.RUNNING
    ev.worker = worker
    ev.claim_id = claim_id
    ev.heartbeat_at = now
    ev.lease_expires_at = now + timedelta(seconds=timers.lease_s)
    return {
        "evaluation": ev.id,
        "attempt": ev.attempt,
        "run_id": run.id,
        "design_row": row.id,
        "design_id": row.design_id,
        "design_text": row.text,
        "config": run.config,
        "seed": engine.evaluation_seed(run.seed, row.generation, row.slot),
    }


def heartbeat_evaluation(
    s: Session, evaluation: int, attempt: int, worker: str, progress: dict | None,
    *, now: datetime, timers: Timers,
) -> dict:  # fmt: skip
    """Renew a lease. The reply says whether the worker should stop (`cancel`)."""
    ev = s.get(Evaluation, evaluation, with_for_update=True)
    if (
        ev is None
        or ev.attempt != attempt
        or ev.worker != worker
        or ev.status != EvalStatus.RUNNING
    ):
        return {"ok": False, "cancel": True}
    run = s.get(Run, ev.run_id)
    cancel = run is None or run.status != RunStatus.RUNNING
    ev.heartbeat_at = now
    ev.lease_expires_at = now + timedelta(seconds=timers.lease_s)
    if progress is not None:
        ev.progress = progress
    return {"ok": True, "cancel": cancel}


def complete_evaluation(
    s: Session, evaluation: int, attempt: int, result: dict, *, now: datetime, timers: Timers
) -> list[Task]:
    """Record an attempt's result once; a stale or duplicate delivery changes nothing."""
    ev = s.get(Evaluation, evaluation)
    if ev is None:
        return []
    _lock_generation(s, ev.run_id, ev.generation)
    s.refresh(ev, with_for_update=True)
    if ev.attempt != attempt or ev.status not in (EvalStatus.DISPATCHED, EvalStatus.RUNNING):
        return []
    run = get_run(s, ev.run_id)
    row = s.get(DesignRow, ev.design_row)
    result = dict(result)
    picture = result.pop("picture_b64", None)
    if picture is not None and not row.has_picture:
        row.picture = _decode_picture(picture)
    ok = result.get("status") == "ok" and _finite(result.get("fitness"))
    ev.finished_at = now
    ev.result = result
    ev.device = _clip(result.get("device"), 128)
    ev.progress = None
    ev.history = [
        *ev.history,
        {"attempt": attempt, "worker": ev.worker, "outcome": "ok" if ok else "failed"},
    ]
    if ok:
        ev.status = EvalStatus.DONE
        ev.fitness = float(result["fitness"])
        row.status, row.fitness = DesignStatus.EVALUATED, ev.fitness
    else:
        ev.status = EvalStatus.FAILED
        failure = result.get("failure") or {}
        ev.error_code = _clip(
            failure.get("code") or result.get("error_code") or "evaluation_failed", 64
        )
        ev.error_message = _clip(failure.get("message") or result.get("error_message"), 5000)
        row.status = DesignStatus.FAILED
    row.updated_at = now
    _settle_repeats(s, row, ev, now=now)
    if run.status == RunStatus.CANCELLING:
        return _finish_cancelling(s, run, now=now)
    return _maybe_advance(s, run, ev.generation, now=now) + dispatch_evaluations(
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
            r.error_message = _clip(
                f"the same design (row {row.id}) failed: {ev.error_message}", 5000
            )


def _decode_picture(data: str) -> bytes | None:
    try:
        return base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError, TypeError):
        return None  # a broken picture is no reason to lose a result


def _finite(x: Any) -> bool:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return False
    return v == v and abs(v) != float("inf")


def _lock_generation(s: Session, run_id: str, number: int) -> Generation | None:
    return s.scalars(
        select(Generation)
        .where(Generation.run_id == run_id, Generation.number == number)
        .with_for_update()
    ).first()


def _finish_cancelling(s: Session, run: Run, *, now: datetime) -> list[Task]:
    running = s.scalar(
        select(func.count())
        .select_from(Evaluation)
        .where(Evaluation.run_id == run.id, Evaluation.status == EvalStatus.RUNNING)
    )
    if not running:
        run.status = RunStatus.CANCELLED
        run.finished_at = run.updated_at = now
    return []


# ----------------------------------------------------------------- the barrier


def _maybe_advance(s: Session, run: Run, number: int, *, now: datetime) -> list[Task]:
    """If every design of generation `number` is terminal, advance exactly once."""
    gen = _lock_generation(s, run.id, number)
    if gen is None or gen.status == GenerationStatus.DONE or run.status != RunStatus.RUNNING:
        return []
    rows = s.scalars(
        select(DesignRow)
        .where(DesignRow.run_id == run.id, DesignRow.generation == number)
        .order_by(DesignRow.slot)
    ).all()
    if any(r.status not in DesignStatus.TERMINAL for r in rows):
        if gen.status == GenerationStatus.GENERATING and all(
            r.status != DesignStatus.PENDING for r in rows
        ):
            gen.status = GenerationStatus.EVALUATING
        return []
    won = s.execute(
        update(Generation)
        .where(Generation.id == gen.id, Generation.status != GenerationStatus.DONE)
        .values(status=GenerationStatus.DONE, finished_at=now)
        .execution_options(synchronize_session=False)
    ).rowcount
    if won != 1:
        return []
    s.refresh(gen)
    config = run_config(run)
    usage = {  # a call without a price (unknown model) leaves its design's cost unknown
        design_row: (int(p or 0), int(c or 0), float(cost or 0.0) if priced == calls else None)
        for design_row, p, c, cost, priced, calls in s.execute(
            select(LLMCall.design_row, func.sum(LLMCall.prompt_tokens),
                   func.sum(LLMCall.completion_tokens), func.sum(LLMCall.cost_usd),
                   func.count(LLMCall.cost_usd), func.count())
            .where(LLMCall.design_row.in_([r.id for r in rows]))
            .group_by(LLMCall.design_row)
        )
    }  # fmt: skip
    state, stats = engine.select(run.engine_state, config, number, rows, usage=usage)
    run.engine_state = state
    run.best_fitness = stats.get("best_fitness")
    if stats.get("best_generation") is not None:
        run.best_design = s.scalar(
            select(DesignRow.id).where(
                DesignRow.run_id == run.id,
                DesignRow.generation == stats["best_generation"],
                DesignRow.slot == stats["best_slot"],
            )
        )
    stats["best_design_row"] = run.best_design
    gen.stats = stats
    run.updated_at = now
    videos = _video_tasks(s, run, config, rows, stats, now=now)
    budget = config.evolution.budget_usd
    over_budget = budget is not None and run.cost_usd >= budget
    if state.get("phase") == "done" or number >= config.evolution.generations or over_budget:
        run.status = RunStatus.COMPLETED
        run.finished_at = now
        if over_budget or state.get("stop_reason"):
            run.error = f"stopped early: LLM budget of {budget} USD spent"
        return videos + _final_videos(s, run, config, state, now=now)
    # the next generation's tasks go first: they are on the critical path, videos are not
    return _open_generation(s, run, config, number + 1, now=now) + videos


def _request_video(row: DesignRow, *, now: datetime) -> VideoTask:
    """A video task, remembered so the sweeper can send it again if it is lost."""
    row.video_requested_at = now
    row.video_attempts = (row.video_attempts or 0) + 1
    return VideoTask(row.id)


def _video_tasks(
    s: Session, run: Run, config: RunConfig, rows, stats: dict, *, now: datetime
) -> list[Task]:
    """The generation's best evaluated design gets a video of its trained policy."""
    if not config.videos:
        return []
    scored = [r for r in rows if r.status == DesignStatus.EVALUATED and r.fitness is not None]
    if not scored:
        return []
    best = max(scored, key=lambda r: (r.fitness, -r.slot))
    return [] if best.has_video or best.video_requested_at else [_request_video(best, now=now)]


def _final_videos(
    s: Session, run: Run, config: RunConfig, state: dict, *, now: datetime
) -> list[Task]:
    """At the end, the final top-K (Q) get videos too."""
    if not config.videos:
        return []
    tasks: list[Task] = []
    for elite in state.get("q", []):
        row = s.scalars(
            select(DesignRow).where(
                DesignRow.run_id == run.id,
                DesignRow.generation == elite["generation"],
                DesignRow.slot == elite["slot"],
            )
        ).first()
        if (
            row is not None and not row.has_video and not row.video_requested_at
            and row.status == DesignStatus.EVALUATED
        ):  # fmt: skip
            tasks.append(_request_video(row, now=now))
    return tasks


def video_payload(s: Session, design_row: int, *, even_if_stored: bool = False) -> dict | None:
    """What a video task needs: the design, its terrain and the recorded rollout."""
    row = s.get(DesignRow, design_row)
    if row is None or (row.has_video and not even_if_stored) or not row.text:
        return None
    ev = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).first()
    trajectory = (ev.result or {}).get("trajectory") if ev is not None else None
    if not trajectory:
        row.video_attempts = VIDEO_ATTEMPTS  # nothing to draw from: asking again won't help
        return None
    run = s.get(Run, row.run_id)
    return {
        "design_row": row.id,
        "design_text": row.text,
        "config": run.config,
        "trajectory": trajectory,
    }


def record_video(s: Session, design_row: int, video_b64: str, *, now: datetime) -> bool:
    row = s.get(DesignRow, design_row, with_for_update=True)
    if row is None or row.has_video:
        return False  # a duplicate: the first video stays
    row.video = _decode_picture(video_b64)
    row.updated_at = now
    return row.video is not None


# --------------------------------------------------------------------- the sweeper


def sweep(s: Session, *, now: datetime, timers: Timers) -> list[Task]:
    """Recover from lost messages and dead workers; safe to run any number of times."""
    tasks: list[Task] = []
    cutoff = now - timedelta(seconds=timers.worker_offline_s)
    for w in s.scalars(select(Worker).where(Worker.status != "offline")).all():
        if _aware(w.last_heartbeat) < cutoff:
            w.status = "offline"
    # Sent to a worker now offline and never claimed: its message waits in a queue no one
    # reads. Back to the backlog now, not at the dispatch timeout (600 s by default).
    offline = select(Worker.name).where(Worker.status == "offline")
    _unclaimed_back_to_backlog(s, offline, outcome="worker_offline")
    expired = s.scalars(
        select(Evaluation)
        .where(
            Evaluation.status.in_((EvalStatus.DISPATCHED, EvalStatus.RUNNING)),
            Evaluation.lease_expires_at < now,
        )
        .with_for_update(skip_locked=True)
    ).all()
    for ev in expired:
        if _aware(ev.lease_expires_at) >= now:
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
            _finish_cancelling(s, run, now=now)
        else:
            ev.status = EvalStatus.QUEUED
            ev.worker = None
            ev.lease_expires_at = None
    tasks += _resend_lost_videos(s, now=now, timers=timers)
    stale = now - timedelta(seconds=timers.generate_timeout_s)
    rows = s.scalars(
        select(DesignRow)
        .join(Run, Run.id == DesignRow.run_id)
        .where(
            DesignRow.status == DesignStatus.PENDING,
            Run.status == RunStatus.RUNNING,
            DesignRow.updated_at < stale,
        )
    ).all()
    for row in rows:
        if _aware(row.updated_at) >= stale:
            continue
        row.attempt += 1
        row.updated_at = now
        tasks.append(GenerateTask(row.id, row.attempt))
    for run in s.scalars(select(Run).where(Run.status == RunStatus.RUNNING)).all():
        tasks += _maybe_advance(s, run, run.current_generation, now=now)
    for run in s.scalars(select(Run).where(Run.status == RunStatus.CANCELLING)).all():
        _finish_cancelling(s, run, now=now)
    return tasks + dispatch_evaluations(s, now=now, timers=timers)


def _resend_lost_videos(s: Session, *, now: datetime, timers: Timers) -> list[Task]:
    """A video asked for but not stored within the generate time limit: its message or
    its worker was lost. Ask again, up to VIDEO_ATTEMPTS times in all."""
    stale = now - timedelta(seconds=timers.generate_timeout_s)
    rows = s.scalars(
        select(DesignRow).where(
            DesignRow.video_requested_at < stale,
            DesignRow.video_attempts < VIDEO_ATTEMPTS,
            DesignRow.video.is_(None),
            DesignRow.status == DesignStatus.EVALUATED,
        )
    ).all()
    return [_request_video(row, now=now) for row in rows if _aware(row.video_requested_at) < stale]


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
        .where(DesignRow.status == DesignStatus.PENDING, Run.status == RunStatus.RUNNING)
    ).all():
        if _aware(row.updated_at) <= cutoff:
            row.updated_at = now
            tasks.append(GenerateTask(row.id, row.attempt))
    workers = {w.name: w for w in s.scalars(select(Worker)).all()}
    for ev in s.scalars(select(Evaluation).where(Evaluation.status == EvalStatus.DISPATCHED)).all():
        w = workers.get(ev.worker or "")
        if w is not None and _aware(ev.dispatched_at) <= cutoff:
            tasks.append(EvaluateTask(ev.id, ev.attempt, w.queue, w.name))
    return tasks


# --------------------------------------------------------------------- workers


def register_worker(
    s: Session, *, name: str, kind: str, queue: str, slots: int, host: str | None,
    device: str | None, now: datetime,
) -> Worker:  # fmt: skip
    w = s.get(Worker, name, with_for_update=True)
    if w is None:
        w = Worker(name=name, registered_at=now)
        s.add(w)
    w.kind, w.queue, w.slots, w.host, w.device = kind, queue, slots, host, device
    w.status = "online"
    w.last_heartbeat = now
    s.flush()
    return w


def worker_heartbeat(s: Session, name: str, *, now: datetime, draining: bool = False) -> Worker:
    w = s.get(Worker, name, with_for_update=True)
    if w is None:
        raise NotFoundError(f"no worker {name!r}; register first")
    w.last_heartbeat = now
    w.status = "draining" if draining else ("online" if w.status != "draining" else "draining")
    return w


def deregister_worker(s: Session, name: str, *, now: datetime, timers: Timers) -> list[Task]:
    """A worker leaving on purpose: its dispatched (unclaimed) work goes back to the backlog."""
    w = s.get(Worker, name, with_for_update=True)
    if w is None:
        return []
    w.status = "offline"
    w.last_heartbeat = now
    _unclaimed_back_to_backlog(s, [name])
    return dispatch_evaluations(s, now=now, timers=timers)
