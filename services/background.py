"""The coordinator's background loop: sweep leases, start runs, resend lost messages.

One thread per coordinator process. Every step is a compare-and-set in the database,
so two coordinators (or a restart in the middle of a step) do no harm.
"""

from __future__ import annotations

import logging
import threading
from datetime import UTC, datetime

from sqlalchemy import select

from robomorph.shared.coordination import lifecycle, outbox, sweeper
from robomorph.shared.db.models import Run, RunStatus

log = logging.getLogger(__name__)


def tick(session_factory, dispatcher, timers: outbox.Timers, *, resend_after_s: float) -> int:
    """One pass; returns how many tasks it sent."""
    now = datetime.now(UTC)
    with session_factory() as s:
        tasks: list[outbox.Task] = []
        for run in s.scalars(select(Run).where(Run.status == RunStatus.PENDING)).all():
            tasks += lifecycle.start_run(s, run, now=now, timers=timers)
        tasks += sweeper.sweep(s, now=now, timers=timers)
        tasks += sweeper.resend_undelivered(s, now=now, older_than_s=resend_after_s)
        s.commit()
    if tasks:
        dispatcher.send(tasks)
    return len(tasks)


class Sweeper:
    def __init__(self, session_factory, dispatcher, settings) -> None:
        self._args = (session_factory, dispatcher, outbox.Timers.from_settings(settings))
        self._interval = settings.sweep_s
        self._resend_after = settings.resend_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="robomorph-sweeper", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                tick(*self._args, resend_after_s=self._resend_after)
            except Exception:  # the database may be briefly unreachable: try again next tick
                log.exception("sweeper tick failed")
            self._stop.wait(self._interval)
