"""A generation's proposals in flight: at most N of its generate tasks out at once.

N is the run's `evolution.proposals_in_flight`, capped by the operator's
`Timers.proposals_in_flight_max` (`ROBOMORPH_PROPOSALS_IN_FLIGHT_MAX`). A design row not
sent yet has attempt 0; sending it makes attempt 1. A recorded proposal frees its place,
which the next row (lowest slot first) takes in the same transaction, so the rest wait in
the database as evaluations wait for GPU slots, and the sweeper resends only rows that
were sent (attempt > 0). An LLM call is I/O: N calls in flight cost N waits, not N cores.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from robomorph.shared.coordination.outbox import GenerateTask, Task, Timers
from robomorph.shared.db.models import DesignRow, DesignStatus, Run, RunStatus
from robomorph.shared.runconfig import RunConfig


def in_flight_limit(config: RunConfig, timers: Timers) -> int:
    """How many of the run's proposals may be in flight: its own setting, capped."""
    return min(config.evolution.proposals_in_flight, timers.proposals_in_flight_max)


def send_proposals(
    s: Session, run: Run, config: RunConfig, generation: int, *, timers: Timers, now: datetime
) -> list[Task]:
    """Generate tasks for the generation's unsent rows, as many as its window has room
    for. Two transactions freeing places at once each count the other's row as still in
    flight and skip the rows the other locked, so neither overfills the window."""
    if run.status != RunStatus.RUNNING:
        return []
    pending = (
        DesignRow.run_id == run.id,
        DesignRow.generation == generation,
        DesignRow.status == DesignStatus.PENDING,
    )
    out = s.scalar(
        select(func.count()).select_from(DesignRow).where(*pending, DesignRow.attempt > 0)
    )
    room = in_flight_limit(config, timers) - out
    if room <= 0:
        return []
    rows = s.scalars(
        select(DesignRow)
        .where(*pending, DesignRow.attempt == 0)
        .order_by(DesignRow.slot)
        .limit(room)
        .with_for_update(skip_locked=True)
    ).all()
    tasks: list[Task] = []
    for row in rows:
        row.attempt = 1
        row.updated_at = now
        tasks.append(GenerateTask(row.id, row.attempt))
    return tasks
