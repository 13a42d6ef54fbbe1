"""Batch claims (issue 41): a worker that trains designs in batches (`robomorph worker gpu
--batch N`) claims, beside the attempt it was sent, up to N - 1 queued evaluations of the
same topology and batch settings (`claim_batch`); each becomes an attempt of its own
(`attempts.hold`), with its own lease, heartbeats and result, as if it had been dispatched
and claimed. To compile the next batches' programs ahead it may also look, read-only, at
what is queued (`peek_batches`), which claims nothing."""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from robomorph.shared.coordination.attempts import hold, payload
from robomorph.shared.coordination.dispatch import DISPATCH_WINDOW
from robomorph.shared.coordination.evaluation import batch_key
from robomorph.shared.coordination.outbox import Timers
from robomorph.shared.coordination.runs import run_config
from robomorph.shared.db.models import DesignRow, EvalStatus, Evaluation, Run, RunStatus, Worker
from robomorph.shared.protocol.messages import EvaluatePayload


def _held(s: Session, evaluation: int, attempt: int, worker: str, claim_id: str, *,
          lock: bool) -> tuple[Evaluation, Run, str] | None:  # fmt: skip
    """The running attempt `claim_id` holds, its running run and that run's `batch_key`;
    None for a stale attempt, another claim, a run not running or one that does not batch."""
    ev = s.get(Evaluation, evaluation, with_for_update=lock)
    if (
        ev is None
        or ev.attempt != attempt
        or ev.status != EvalStatus.RUNNING
        or (ev.worker, ev.claim_id) != (worker, claim_id)
    ):
        return None
    run = s.get(Run, ev.run_id)
    if run is None or run.status != RunStatus.RUNNING:
        return None
    key = batch_key(run_config(run))
    return None if key is None else (ev, run, key)


def _batches_with(run: Run, key: str) -> Callable[[Run], bool]:
    """Whether another run's designs train in one batch with `run`'s (whose `batch_key`
    is `key`): the same key, each run's read once."""
    keys: dict[str, str | None] = {run.id: key}

    def same(other: Run) -> bool:
        if other.id not in keys:
            keys[other.id] = batch_key(run_config(other))
        return keys[other.id] == key

    return same


def _with_run_and_row():
    """Evaluations joined with their run and design row (what a batch claim reads)."""
    return (
        select(Evaluation, Run, DesignRow)
        .join(Run, Run.id == Evaluation.run_id)
        .join(DesignRow, DesignRow.id == Evaluation.design_row)
    )


def claim_batch(
    s: Session, evaluation: int, attempt: int, worker: str, *, claim_id: str, more: int,
    now: datetime, timers: Timers,
) -> list[EvaluatePayload]:  # fmt: skip
    """Beside the attempt `claim_id` holds (claimed by `claim_evaluation`), up to `more`
    queued evaluations that can train in one batch with it: their design has its
    design's topology key, their run is running with its `batch_key`; its own run's
    first, then oldest first. Each gets its next attempt number, held by `claim_id` as
    a claimed attempt is (running, leased), so a message of an older attempt is stale.

    Idempotent: the same call again (a lost reply) returns what `claim_id` holds
    already, topped up to `more`. Nothing for a stale attempt, a design without a
    topology, a run that does not batch (`batch_key` None) or a worker that is not
    online (a draining one finishes its work and takes no more). Other topologies and
    settings stay queued for dispatch."""
    mine = _held(s, evaluation, attempt, worker, claim_id, lock=True)  # one claim at a time
    if mine is None:
        return []
    ev, run, key = mine
    row, w = s.get(DesignRow, ev.design_row), s.get(Worker, worker)
    if row.topology is None:
        return []
    held = s.execute(
        _with_run_and_row()
        .where(
            Evaluation.status == EvalStatus.RUNNING,
            Evaluation.worker == worker,
            Evaluation.claim_id == claim_id,
            Evaluation.id != ev.id,
        )
        .order_by(Evaluation.id)
    ).all()
    claimed = [tuple(r) for r in held][:more]
    if len(claimed) < more and w is not None and w.status == "online":
        queued = s.execute(
            _with_run_and_row()
            .where(
                Evaluation.status == EvalStatus.QUEUED,
                Run.status == RunStatus.RUNNING,
                DesignRow.topology == row.topology,
            )
            .order_by(Evaluation.id)
            .limit(DISPATCH_WINDOW)
            .with_for_update(of=Evaluation, skip_locked=True)
        ).all()
        same = _batches_with(run, key)
        for other, other_run, other_row in sorted(queued, key=lambda r: r[0].run_id != run.id):
            if len(claimed) == more:
                break
            if not same(other_run):
                continue
            other.attempt += 1
            other.dispatched_at = now
            hold(other, worker, claim_id, now=now, timers=timers)
            claimed.append((other, other_run, other_row))
    return [payload(e, r, d) for e, r, d in claimed]


def peek_batches(
    s: Session, evaluation: int, attempt: int, worker: str, *, claim_id: str, most: int,
    groups: int,
) -> list[list[EvaluatePayload]]:  # fmt: skip
    """Read-only, for compiling programs ahead: beside the attempt `claim_id` holds, up
    to `groups` topologies of queued (or dispatched, not yet claimed) evaluations whose
    run is running with its `batch_key`, each with up to `most` payloads, in the order
    their oldest came (dispatch sends a topology's first design first, so these are the
    batches slots claim next; its own topology's rest among them). Locks, claims and
    changes nothing: a payload's attempt number is the moment's. Nothing for a stale
    attempt or a run that does not batch."""
    mine = _held(s, evaluation, attempt, worker, claim_id, lock=False)
    if mine is None:
        return []
    _, run, key = mine
    waiting = s.execute(
        _with_run_and_row()
        .where(
            Evaluation.status.in_((EvalStatus.QUEUED, EvalStatus.DISPATCHED)),
            Run.status == RunStatus.RUNNING,
            DesignRow.topology.is_not(None),
        )
        .order_by(Evaluation.id)
        .limit(DISPATCH_WINDOW)
    ).all()
    same = _batches_with(run, key)
    found: dict[str, list[EvaluatePayload]] = {}
    for other, other_run, other_row in waiting:
        if not same(other_run):
            continue
        group = found.get(other_row.topology)
        if group is None:
            if len(found) == groups:
                continue
            group = found[other_row.topology] = []
        if len(group) < most:
            group.append(payload(other, other_run, other_row))
    return list(found.values())
