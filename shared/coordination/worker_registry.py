"""The worker registry: workers register with their queue and slots, heartbeat, and
leave; a leaving worker's unclaimed work goes back to the backlog."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy.orm import Session

from robomorph.shared.coordination.dispatch import dispatch_evaluations, unclaimed_back_to_backlog
from robomorph.shared.coordination.outbox import Task, Timers
from robomorph.shared.db.models import Worker
from robomorph.shared.errors import NotFoundError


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
    unclaimed_back_to_backlog(s, [name])
    return dispatch_evaluations(s, now=now, timers=timers)
