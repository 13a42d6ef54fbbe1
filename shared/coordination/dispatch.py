"""Dispatch: queued evaluations go to GPU workers with free slots, never more than a
worker has (no backlog on a GPU queue; the rest wait in the database as `queued`), one
design per topology ahead of the rest."""

from __future__ import annotations

import re
from collections import Counter
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from robomorph.shared.coordination.columns import aware
from robomorph.shared.coordination.outbox import EvaluateTask, Task, Timers
from robomorph.shared.db.models import DesignRow, EvalStatus, Evaluation, Run, RunStatus, Worker

DISPATCH_WINDOW = 512  # queued evaluations (oldest first) one dispatch orders and picks from


_TOPOLOGY_KEY = re.compile(r"^[0-9a-f]{1,32}$")


def topology_key(value: Any) -> str | None:
    """A proposal's topology key (`robomorph.shared.compiler.topology`), or None if it has none or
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
    return [w for w in workers if aware(w.last_heartbeat) >= cutoff]


def unclaimed_back_to_backlog(s: Session, workers, *, outcome: str | None = None) -> None:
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


def slots_in_use(s: Session) -> Counter:
    """Per worker, the slots its evaluations hold: one for each sent and not yet claimed,
    one for each task execution that claimed some (its `claim_id`). A batch (a slot that
    claimed more beside its own, `batch_claims.claim_batch`) holds one slot however many
    designs it trains, so a worker's other slots still get work meanwhile."""
    used: Counter = Counter()
    executions: set[tuple[str, str]] = set()
    for worker, status, claim_id in s.execute(
        select(Evaluation.worker, Evaluation.status, Evaluation.claim_id).where(
            Evaluation.status.in_((EvalStatus.DISPATCHED, EvalStatus.RUNNING))
        )
    ):
        if status == EvalStatus.RUNNING and claim_id:
            if (worker, claim_id) in executions:
                continue
            executions.add((worker, claim_id))
        used[worker] += 1
    return used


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
    busy = slots_in_use(s)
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
